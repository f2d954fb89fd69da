//! The emulated drives as CiA 402 nodes: a CANopen front-end in front of the same plant
//! ([`PlantCore`]: motors, current loops, sensors, I²t, mechanism, fault plan, lockstep).
//! Each node has an object dictionary ([`od`], described for CANopen tools by
//! `plantsim/cia402.eds`), an expedited SDO server with CiA 301's abort codes, an NMT slave
//! with boot-up and heartbeat producer, EMCY, PDO mapping changeable over SDO, and the CiA
//! 402 state machine; cyclic synchronous torque (mode 10) is the only mode.
//!
//! Inside, the front-end speaks quartet.dbc to the plant: a SYNC becomes the native
//! `CurrentCommand` (target torque ‰ × rated torque → current), the native feedback becomes
//! each node's TPDO, state changes of the state machine become `DriveControl` requests, and
//! the plant's faults become EMCY frames and the Fault state. Each node's RPDO event timer
//! (0x1400:05) is its own deadline, armed by its first RPDO and off while 0 (CiA 301
//! 7.2.2.2.4): the plant's shared command watchdog of the native profile is off here.

pub mod od;

use quartet_canopen::ds402::{self, Command, State};
use quartet_canopen::emcy::{error_register_bits, Emcy};
use quartet_canopen::nmt::{self, Command as NmtCommand};
use quartet_canopen::sdo::{self, AbortCode, Address, ObjectServer, Response, Value};
use quartet_dbc::busload::frame_bits_exact;
use quartet_dbc::e2e::AliveCounter;
use quartet_dbc::emcy::emcy_code;
use quartet_dbc::unwrap::Unwrapper;
use quartet_dbc::{
    decode, CanFrame, CurrentCommand, CurrentEnable, DriveControl, DriveState, Message, BITRATE,
};

use crate::core::{Outgoing, PlantConfig, PlantCore, PlantError, TruthSample};
use crate::runner::Emulation;
use od::Node;

/// NMT states (quartet-canopen's): what each node's heartbeat reports.
pub use quartet_canopen::nmt::State as Nmt;

/// Counters of the CANopen side for the exit summary.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Cia402Stats {
    /// SDO requests answered (all nodes).
    pub sdo_requests: u64,
    /// Of those, aborted.
    pub sdo_aborts: u64,
    /// NMT commands obeyed (per node).
    pub nmt_commands: u64,
    /// SYNC frames.
    pub syncs: u64,
    /// RPDOs taken.
    pub rpdos: u64,
    /// RPDOs not processed: shorter than their mapping.
    pub short_rpdos: u64,
    /// EMCY frames sent.
    pub emcys: u64,
}

/// The four drives as CiA 402 nodes in front of the plant.
pub struct Cia402Plant {
    core: PlantCore,
    nodes: [Node; 4],
    own: Vec<Outgoing>,
    native: Vec<CanFrame>,
    cmd_counter: AliveCounter,
    ctl_counter: AliveCounter,
    unwrap: [Unwrapper; 4],
    counts: [i64; 4],
    stats: Cia402Stats,
    bus_free_at: f64,
    /// When each node last received its RPDO while operational (s): the RPDO event
    /// timer's deadline monitoring runs from there (CiA 301 7.2.2.2.4), armed by the first.
    rpdo_at: [Option<f64>; 4],
}

pub use quartet_canopen::master::check_node_ids;

impl Cia402Plant {
    /// Nodes `node_ids` (drive u1..u4, each 1..=127, distinct) in front of `core`.
    pub fn new(mut core: PlantCore, node_ids: [u8; 4]) -> Result<Self, String> {
        check_node_ids(&node_ids)?;
        // One deadline per node (its 0x1400:05), not the plant's one for all four.
        core.set_watchdog_s(f64::INFINITY);
        let m = *core.motor();
        Ok(Cia402Plant {
            nodes: std::array::from_fn(|i| Node::new(node_ids[i], i, &m)),
            core,
            own: Vec::with_capacity(64),
            native: Vec::with_capacity(64),
            cmd_counter: AliveCounter::default(),
            ctl_counter: AliveCounter::default(),
            rpdo_at: [None; 4],
            unwrap: [Unwrapper::signed(crate::node::ENCODER_BITS); 4],
            counts: [0; 4],
            stats: Cia402Stats::default(),
            bus_free_at: 0.0,
        })
    }

    /// The plant behind the nodes.
    pub fn core(&self) -> &PlantCore {
        &self.core
    }

    /// The CANopen counters.
    pub fn stats(&self) -> &Cia402Stats {
        &self.stats
    }

    /// Node `i` (drive u(i+1)).
    pub fn node(&self, i: usize) -> &Node {
        &self.nodes[i]
    }

    /// Fault injection: node `id` answers SDO reads of `at` with `value` (a drive that
    /// reports another mode in 0x6061 than it was asked for, a Fault in 0x6041, an error
    /// code in 0x603F); false when no node has that id.
    pub fn misreport(&mut self, id: u8, at: Address, value: u32) -> bool {
        self.with_node(id, |n| n.misreports.push((at, value)))
    }

    /// Fault injection ends: node `id` hears controlwords again.
    pub fn hear_controlwords(&mut self, id: u8) -> bool {
        self.with_node(id, |n| n.deaf = false)
    }

    /// Fault injection: node `id` ignores every controlword (a drive that stays in Switch
    /// on disabled); false when no node has that id.
    pub fn ignore_controlwords(&mut self, id: u8) -> bool {
        self.with_node(id, |n| n.deaf = true)
    }

    /// `f` on node `id`; false when no node has that id.
    fn with_node(&mut self, id: u8, f: impl FnOnce(&mut Node)) -> bool {
        self.nodes.iter_mut().find(|n| n.id == id).map(f).is_some()
    }

    fn queue(&mut self, frame: CanFrame, ready: f64) {
        // The nodes' own frames wait for each other on the bus, then take their bit times.
        let start = ready.max(self.bus_free_at);
        let due = start + frame_bits_exact(&frame) as f64 / BITRATE as f64;
        self.bus_free_at = due;
        self.own.push(Outgoing { frame, due });
    }

    fn native_control(&mut self, i: usize, r: quartet_dbc::Request) -> Result<(), PlantError> {
        let mut c = DriveControl::new();
        c.set_request(r);
        let _ = c.set_target_node(i as u8 + 1);
        let f = c.seal(self.ctl_counter.next_value());
        self.core.handle(&f)?;
        Ok(())
    }

    /// The state machine of node `i` takes `cmd`; the plant follows (enable, disable, clear).
    fn fsa(&mut self, i: usize, cmd: Option<Command>) -> Result<(), PlantError> {
        let before = self.nodes[i].state;
        // Quick stop active is a state of its own (zero torque: a torque drive's quick stop
        // is immediate), left by Enable operation (16) or Disable voltage (12): as with
        // quick stop option code 6, it stays there until told.
        let after = ds402::drive_transition(before, cmd, false);
        self.nodes[i].state = after;
        use quartet_dbc::Request as R;
        match (
            before == State::OperationEnabled,
            after == State::OperationEnabled,
        ) {
            (false, true) => self.native_control(i, R::Enable)?,
            (true, false) => self.native_control(i, R::Disable)?,
            _ => {}
        }
        if before == State::Fault && after == State::SwitchOnDisabled {
            self.native_control(i, R::ClearFault)?;
            self.nodes[i].error_register = 0;
            self.emcy(i, 0x0000); // error reset
        }
        Ok(())
    }

    fn emcy(&mut self, i: usize, code: u16) {
        let n = &self.nodes[i];
        let f = Emcy {
            code,
            register: n.error_register,
        }
        .frame(n.id);
        let t = self.core.time();
        self.queue(f, t);
        self.stats.emcys += 1;
    }

    /// A plant fault puts the node in Fault with an EMCY (and its error register's bits).
    fn follow_plant_faults(&mut self) {
        for i in 0..4 {
            let native = self.core.drive_state(i as u8 + 1);
            if native == DriveState::Fault
                && !matches!(
                    self.nodes[i].state,
                    State::Fault | State::FaultReactionActive
                )
            {
                self.nodes[i].state = State::Fault;
                let code = emcy_code(self.core.fault_code(i as u8 + 1));
                self.nodes[i].error_register |= error_register_bits(code);
                self.nodes[i].last_error = code;
                self.emcy(i, code);
            }
        }
    }

    fn nmt(&mut self, i: usize, cmd: NmtCommand) -> Result<(), PlantError> {
        self.stats.nmt_commands += 1;
        let t = self.core.time();
        let was_operational = self.nodes[i].nmt == Nmt::Operational;
        match cmd {
            NmtCommand::Start => self.nodes[i].nmt = Nmt::Operational,
            NmtCommand::Stop => self.nodes[i].nmt = Nmt::Stopped,
            NmtCommand::EnterPreOperational => self.nodes[i].nmt = Nmt::PreOperational,
            NmtCommand::ResetNode | NmtCommand::ResetCommunication => {
                // Reset node / communication: back to defaults (node: the whole dictionary),
                // boot-up, pre-operational; the drive is disabled.
                if self.nodes[i].state == State::OperationEnabled {
                    self.fsa(i, Some(Command::DisableVoltage))?;
                }
                let m = *self.core.motor();
                let keep_app = cmd == NmtCommand::ResetCommunication;
                self.nodes[i].reset(&m, keep_app);
                self.boot_up(i, t);
                self.rpdo_at[i] = None; // its deadline disarmed until its next RPDO
                return Ok(());
            }
        }
        if was_operational
            && self.nodes[i].nmt != Nmt::Operational
            && self.nodes[i].state == State::OperationEnabled
        {
            // Leaving Operational ends the PDOs: the drive must not keep the last torque.
            self.fsa(i, Some(Command::DisableVoltage))?;
        }
        Ok(())
    }

    fn boot_up(&mut self, i: usize, t: f64) {
        self.queue(nmt::heartbeat(self.nodes[i].id, Nmt::BootUp), t);
        self.nodes[i].nmt = Nmt::PreOperational;
        self.nodes[i].next_hb = t + self.nodes[i].heartbeat_ms as f64 * 1e-3;
    }

    fn sdo(&mut self, i: usize, data: &[u8]) -> Result<(), PlantError> {
        let t = self.core.time();
        if self.nodes[i].nmt == Nmt::Stopped {
            return Ok(()); // no SDO in Stopped
        }
        self.stats.sdo_requests += 1;
        let mut server = NodeServer {
            plant: self,
            i,
            t,
            failed: None,
        };
        let resp = sdo::serve(&mut server, data);
        if let Some(e) = server.failed {
            return Err(e);
        }
        let Some(resp) = resp else {
            return Ok(()); // the client aborted: no answer
        };
        if matches!(resp, Response::Abort { .. }) {
            self.stats.sdo_aborts += 1;
        }
        let id = self.nodes[i].id;
        let f =
            CanFrame::new(sdo::RESPONSE_BASE as u32 + id as u32, &resp.encode()).expect("8 bytes");
        let ready = t + self.core.config().processing_delay_s;
        self.queue(f, ready);
        Ok(())
    }

    /// SYNC: the RPDOs received since the last SYNC are applied (one native command for the
    /// four drives), the TPDOs answer with the inputs latched now.
    fn sync(&mut self) -> Result<bool, PlantError> {
        self.stats.syncs += 1;
        let mut cmd = CurrentCommand::new();
        let kt = self.core.motor().kt;
        for i in 0..4 {
            let n = &self.nodes[i];
            let apply =
                n.nmt == Nmt::Operational && n.state == State::OperationEnabled && n.mode == 10;
            let permille = n
                .target_torque
                .clamp(-(n.max_torque as i16), n.max_torque as i16);
            // ‰ of the rated torque 0x6076 (as the drive reports it, in whole mN m) → current.
            let torque_nm = permille as f64 * 1e-3 * n.rated_torque_mnm as f64 * 1e-3;
            let amps = if apply { torque_nm / kt } else { 0.0 };
            let _ = cmd.set_current_setpoint_a(i as u8 + 1, amps.clamp(-10.0, 10.0));
            let _ = cmd.set_current_enable(
                i as u8 + 1,
                if apply {
                    CurrentEnable::ApplySetpoint
                } else {
                    CurrentEnable::ZeroCurrent
                },
            );
        }
        let f = cmd.seal(self.cmd_counter.next_value());
        self.core.handle(&f)
    }

    fn rpdo(&mut self, id: u16, data: &[u8]) {
        let t = self.core.time();
        for (n, at) in self.nodes.iter_mut().zip(&mut self.rpdo_at) {
            if n.nmt == Nmt::Operational && n.rpdo.valid() && n.rpdo.can_id() == id {
                if n.take_rpdo(data) {
                    self.stats.rpdos += 1;
                    *at = Some(t);
                } else {
                    self.stats.short_rpdos += 1;
                }
            }
        }
    }

    /// The RPDO deadline, node by node: an enabled node whose RPDO has not come for its own
    /// event time faults (EMCY 0x8250), whether or not SYNC still comes; a node whose timer
    /// is 0 is not monitored, and none is before its first RPDO.
    /// The earliest deadline of an enabled, monitored node that has not tripped yet (s).
    fn next_rpdo_deadline(&self) -> Option<f64> {
        let t = self.core.time();
        (0..4)
            .filter_map(|i| {
                let n = &self.nodes[i];
                let armed = n.nmt == Nmt::Operational
                    && n.rpdo.event_timer_ms > 0
                    && n.state == State::OperationEnabled;
                let at = self.rpdo_at[i].filter(|_| armed)?;
                Some(at + n.watchdog_s())
            })
            .filter(|d| *d > t + 1e-12)
            .min_by(f64::total_cmp)
    }

    fn monitor_rpdo_deadline(&mut self) {
        let t = self.core.time();
        for i in 0..4 {
            let n = &self.nodes[i];
            if n.nmt != Nmt::Operational || n.rpdo.event_timer_ms == 0 {
                self.rpdo_at[i] = None; // disarmed until the next RPDO
                continue;
            }
            if let Some(at) = self.rpdo_at[i] {
                if n.state == State::OperationEnabled && t - at >= n.watchdog_s() - 1e-9 {
                    self.core
                        .raise_fault(i, quartet_dbc::FaultCode::CommandWatchdog);
                }
            }
        }
    }

    /// A native frame from the plant, as the node's TPDO (feedback) or nothing.
    fn convert(&mut self, f: &CanFrame, out: &mut Vec<CanFrame>) {
        let Some(id) = f.std_id() else { return };
        let Ok(Message::DriveFeedback(fb)) = decode(id, f.data()) else {
            return; // native heartbeats and emergencies: the nodes send their own
        };
        let i = fb.node() as usize - 1;
        self.counts[i] = self.unwrap[i].update(fb.encoder_counts() as u64);
        let n = &mut self.nodes[i];
        if n.nmt != Nmt::Operational || !n.tpdo.valid() || !n.tpdo_due() {
            return;
        }
        if let Some(frame) = n.tpdo(self.counts[i], &self.core) {
            out.push(frame);
        }
    }
}

/// Node `i`'s dictionary as the SDO server reaches it: an upload reads it, a download
/// writes it and hands a controlword to the state machine (unless the node is deaf) and
/// restarts the heartbeat's count. A plant error on the way is kept for the caller.
struct NodeServer<'a> {
    plant: &'a mut Cia402Plant,
    i: usize,
    t: f64,
    failed: Option<PlantError>,
}

impl ObjectServer for NodeServer<'_> {
    fn upload(&mut self, at: Address) -> Result<Value, AbortCode> {
        let p = &*self.plant;
        p.nodes[self.i].read(at, &p.core, &p.counts)
    }

    fn download(&mut self, at: Address, value: Value) -> Result<(), AbortCode> {
        let (p, i) = (&mut *self.plant, self.i);
        let effect = p.nodes[i].write(at, value)?;
        if let Some(cw) = effect.controlword.filter(|_| !p.nodes[i].deaf) {
            let prev = p.nodes[i].controlword_prev;
            p.nodes[i].controlword_prev = cw;
            if let Err(e) = p.fsa(i, Command::from_controlword(cw, prev)) {
                self.failed = Some(e);
            }
        }
        if at.index == 0x1017 {
            // A new heartbeat time counts from now.
            let n = &mut p.nodes[i];
            n.next_hb = self.t + n.heartbeat_ms as f64 * 1e-3;
        }
        Ok(())
    }
}

impl Emulation for Cia402Plant {
    fn core(&self) -> &PlantCore {
        &self.core
    }

    fn protocol_summary(&self) -> Option<String> {
        let s = self.stats();
        Some(format!(
            "CANopen: SYNC {}, RPDOs {}, SDO requests {} ({} aborted), NMT commands {}, EMCY {}",
            s.syncs, s.rpdos, s.sdo_requests, s.sdo_aborts, s.nmt_commands, s.emcys
        ))
    }

    fn config(&self) -> &PlantConfig {
        self.core.config()
    }

    fn time(&self) -> f64 {
        self.core.time()
    }

    fn power_up(&mut self) {
        self.core.power_up();
        self.core.take_due(f64::INFINITY, &mut self.native); // the native heartbeats: not ours
        self.native.clear();
        for i in 0..4 {
            self.boot_up(i, 0.0);
        }
    }

    fn handle(&mut self, frame: &CanFrame) -> Result<bool, PlantError> {
        let Some(id) = frame.std_id() else {
            return Ok(false);
        };
        let d = frame.data();
        if self.core.silenced(self.core.time()) {
            // Nobody hears it; a SYNC still ticks lockstep time (else silence never ends).
            return Ok(id == 0x080);
        }
        let sync = match id {
            nmt::COMMAND_ID => {
                for i in 0..4 {
                    if let Some(cmd) = nmt::command_for(d, self.nodes[i].id) {
                        self.nmt(i, cmd)?;
                    }
                }
                false
            }
            0x080 => self.sync()?,
            _ if (sdo::REQUEST_BASE + 1..=sdo::REQUEST_BASE + 127).contains(&id) => {
                if let Some(i) = self
                    .nodes
                    .iter()
                    .position(|n| n.id as u16 == id - sdo::REQUEST_BASE)
                {
                    self.sdo(i, d)?;
                }
                false
            }
            _ => {
                self.rpdo(id, d);
                false
            }
        };
        self.follow_plant_faults();
        Ok(sync)
    }

    fn advance_to(&mut self, t_end: f64) -> Result<(), PlantError> {
        // To each node's RPDO deadline first, if it falls inside: the fault comes at its
        // time, not at the end of a longer step (an idle tick of the lockstep runner).
        while let Some(d) = self.next_rpdo_deadline().filter(|d| *d < t_end) {
            self.core.advance_to(d)?;
            self.monitor_rpdo_deadline();
            self.follow_plant_faults(); // its EMCY at that time too
        }
        self.core.advance_to(t_end)?;
        self.monitor_rpdo_deadline();
        self.follow_plant_faults();
        for i in 0..4 {
            while self.nodes[i].heartbeat_ms > 0 && self.nodes[i].next_hb <= t_end + 1e-12 {
                let n = &mut self.nodes[i];
                let (id, state, due) = (n.id, n.nmt, n.next_hb);
                n.next_hb += n.heartbeat_ms as f64 * 1e-3;
                if self.core.heartbeat_lost(i, due) {
                    continue;
                }
                self.queue(nmt::heartbeat(id, state), due);
            }
        }
        Ok(())
    }

    fn take_due(&mut self, t: f64, out: &mut Vec<CanFrame>) {
        let mut native = std::mem::take(&mut self.native);
        native.clear();
        self.core.take_due(t, &mut native);
        for f in &native {
            self.convert(f, out);
        }
        self.native = native;
        // Frames ready together go out in arbitration order (lower identifier first).
        self.own.sort_by(|a, b| {
            a.due
                .total_cmp(&b.due)
                .then(a.frame.id().cmp(&b.frame.id()))
        });
        let n = self.own.iter().take_while(|o| o.due <= t + 1e-12).count();
        for o in self.own.drain(..n) {
            if !self.core.silenced(o.due) {
                out.push(o.frame);
            }
        }
    }

    fn next_due(&self) -> Option<f64> {
        let own = self.own.iter().map(|o| o.due).min_by(f64::total_cmp);
        match (self.core.next_due(), own) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    fn next_heartbeat(&self) -> f64 {
        self.nodes
            .iter()
            .filter(|n| n.heartbeat_ms > 0)
            .map(|n| n.next_hb)
            .fold(self.core.next_heartbeat(), f64::min)
    }

    fn keep_truth(&mut self, on: bool) {
        self.core.keep_truth(on)
    }

    fn drain_truth(&mut self, into: &mut Vec<TruthSample>) {
        self.core.drain_truth(into)
    }
}

#[cfg(test)]
mod tests;
