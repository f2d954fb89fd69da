//! The CiA 402 profile: standard CANopen servo drives in cyclic synchronous torque mode.
//!
//! Start-up ([`startup`], before the 1 kHz loop): quartet-canopen's master start-up
//! ([`quartet_canopen::master`]), then the profile built on what the drives reported.
//!
//! Cyclic ([`Cia402`] as the bridge's [`DriveProfile`]): per cycle the RPDO with the four
//! target torques, then SYNC (the drives apply the RPDO at the SYNC and answer with their
//! TPDOs); the state machine walked to Operation enabled by controlword writes over SDO;
//! EMCY frames name the fault; a safe-stop's disable writes controlword 0 and sends the
//! drives to NMT pre-operational.

use quartet_can::transport::Bus;
use quartet_canopen::ds402::{self, Command, State};
use quartet_canopen::nmt;
use quartet_canopen::sdo::{self, Address, Request, Value};
use quartet_dbc::{CanFrame, FaultCode};

use super::{Alarm, DriveFlags, DriveProfile, DriveView, Frames, Wire};
use crate::supervisor::Action;

pub use quartet_canopen::master::{DriveInfo, StartupConfig, StartupError, SHARED_RPDO, SYNC};

/// Boots and configures the four drives ([`quartet_canopen::master::startup`]); on success
/// the profile that runs them (`kt`: the motors' torque constant, N m/A, which turns the
/// controller's currents into ‰ of the rated torque each drive reported) and what they
/// reported.
pub fn startup(
    bus: &mut dyn Bus,
    cfg: &StartupConfig,
    kt: f64,
) -> Result<(Cia402, [DriveInfo; 4]), StartupError> {
    let info = quartet_canopen::master::startup(bus, cfg)?;
    Ok((Cia402::new(cfg.node_ids, &info, kt), info))
}

/// The drives' start-up report as a recording keeps it (`[[drive]]` tables with `u`,
/// `node_id`, `device_type`, `identity`, `rated_torque_mnm`), for replay.
pub fn parse_drive_info(text: &str) -> Result<[DriveInfo; 4], String> {
    #[derive(serde::Deserialize)]
    struct One {
        u: u8,
        device_type: u32,
        identity: [u32; 4],
        rated_torque_mnm: u32,
        /// Recordings before 0x608F was read have none.
        #[serde(default)]
        encoder_resolution: (u32, u32),
    }
    #[derive(serde::Deserialize)]
    struct All {
        drive: Vec<One>,
    }
    let all: All = toml::from_str(text).map_err(|e: toml::de::Error| e.message().to_string())?;
    let mut out = [None; 4];
    for d in all.drive {
        let slot = out
            .get_mut((d.u as usize).wrapping_sub(1))
            .ok_or_else(|| format!("drive u{} does not exist", d.u))?;
        *slot = Some(DriveInfo {
            device_type: d.device_type,
            identity: d.identity,
            rated_torque_mnm: d.rated_torque_mnm,
            encoder_resolution: d.encoder_resolution,
        });
    }
    let mut info = [DriveInfo::default(); 4];
    for (i, o) in out.into_iter().enumerate() {
        info[i] = o.ok_or_else(|| format!("drive u{} is missing", i + 1))?;
        if info[i].rated_torque_mnm == 0 {
            return Err(format!("drive u{}: rated torque 0", i + 1));
        }
    }
    Ok(info)
}

/// The start-up report as [`parse_drive_info`] reads it.
pub fn format_drive_info(node_ids: &[u8; 4], info: &[DriveInfo; 4]) -> String {
    let mut text = String::new();
    for (i, (node, inf)) in node_ids.iter().zip(info).enumerate() {
        text += &format!(
            "[[drive]]\nu = {}\nnode_id = {node}\ndevice_type = {:#010x}\nidentity = [{:#x}, {:#x}, {:#x}, {:#x}]\nrated_torque_mnm = {}\nencoder_resolution = [{}, {}]\n\n",
            i + 1,
            inf.device_type,
            inf.identity[0],
            inf.identity[1],
            inf.identity[2],
            inf.identity[3],
            inf.rated_torque_mnm,
            inf.encoder_resolution.0,
            inf.encoder_resolution.1
        );
    }
    text
}

/// The cyclic side of the profile.
#[derive(Debug)]
pub struct Cia402 {
    node_ids: [u8; 4],
    /// Target torque (‰ of rated) per ampere of motor current, per drive.
    permille_per_amp: [f64; 4],
    states: [Option<State>; 4],
    controlword: [u16; 4],
    /// While enabling: the state each drive was in when its last step was sent, and the
    /// cycles since (a step is repeated when the statusword has not moved after
    /// [`STEP_RETRY_CYCLES`]).
    step: [Option<(State, u32)>; 4],
    /// Heartbeat consumer time in cycles (0 = not supervised): counted in the loop's
    /// cycles, not on the wall clock, so that it means the same in lockstep (where a cycle
    /// is one simulated period however long it takes) as on the rig.
    heartbeat_timeout_cycles: u64,
    /// The cycle each drive's last heartbeat arrived in (None: none yet; the loop's first
    /// cycle starts the count).
    last_heartbeat_k: [Option<u64>; 4],
    /// The loop's period (µs), to report a silence in ms.
    period_us: u64,
    /// A boot-up message arrived during the run (latched until the next enable request).
    rebooted: [bool; 4],
    /// The kernel sends the SYNC (`drives.sync = "kernel"`): the cyclic command is the RPDO
    /// alone, and the SYNC read back is the loop's clock.
    kernel_sync: bool,
    /// Receive time of the last SYNC read back (ns, CLOCK_MONOTONIC).
    last_sync_ns: Option<u64>,
}

/// Heartbeat periods of silence after which a drive counts as lost (the consumer time).
pub const HEARTBEAT_PERIODS_LOST: u64 = 3;

/// Cycles a state-machine step waits for the statusword to show it before it is repeated.
pub const STEP_RETRY_CYCLES: u32 = 10;

impl Cia402 {
    /// The profile for drives with these node ids and rated torques; 1 A of motor current
    /// is `kt` N m of motor torque. Heartbeats are not supervised until
    /// [`Self::supervise_heartbeat`].
    pub fn new(node_ids: [u8; 4], info: &[DriveInfo; 4], kt: f64) -> Self {
        Cia402 {
            heartbeat_timeout_cycles: 0,
            last_heartbeat_k: [None; 4],
            period_us: 1000,
            rebooted: [false; 4],
            kernel_sync: false,
            last_sync_ns: None,
            node_ids,
            // ‰ = I · Kt · 1000 mN m/N m / rated (mN m) · 1000 ‰
            permille_per_amp: std::array::from_fn(|i| kt * 1e6 / info[i].rated_torque_mnm as f64),
            states: [None; 4],
            controlword: [0; 4],
            step: [None; 4],
        }
    }

    /// Consumes the drives' heartbeats (CiA 301): produced every `heartbeat_ms`, a drive
    /// silent for [`HEARTBEAT_PERIODS_LOST`] of them, counted in loop cycles of
    /// `period_us`, raises [`Alarm::HeartbeatLost`]; a boot-up message, [`Alarm::Rebooted`].
    pub fn supervise_heartbeat(mut self, heartbeat_ms: u16, period_us: u64) -> Self {
        let period_us = period_us.max(1);
        self.period_us = period_us;
        self.heartbeat_timeout_cycles =
            (HEARTBEAT_PERIODS_LOST * heartbeat_ms as u64 * 1000).div_ceil(period_us);
        self
    }

    fn drive_of(&self, node: u8) -> Option<usize> {
        self.node_ids.iter().position(|n| *n == node)
    }

    fn controlword_frame(&mut self, i: usize, cw: u16) -> CanFrame {
        self.controlword[i] = cw;
        let r = Request::Download {
            at: Address {
                index: 0x6040,
                sub: 0,
            },
            value: Value::u16(cw),
        };
        CanFrame::new(
            (sdo::REQUEST_BASE + self.node_ids[i] as u16) as u32,
            &r.encode(),
        )
        .expect("8 bytes")
    }
}

impl DriveProfile for Cia402 {
    fn take(&mut self, frame: &CanFrame, rx_ns: u64, drives: &mut [DriveView; 4], wire: Wire) {
        let Some(id) = frame.std_id() else {
            wire.stats.foreign += 1;
            return;
        };
        let d = frame.data();
        let node = (id & 0x7F) as u8;
        match (id & !0x7F, self.drive_of(node)) {
            (0x180, Some(i)) if d.len() == 6 => {
                let status = u16::from_le_bytes([d[0], d[1]]);
                let pos = i32::from_le_bytes([d[2], d[3], d[4], d[5]]);
                let state = State::from_statusword(status);
                self.states[i] = state;
                let v = &mut drives[i];
                v.statusword = Some(status);
                if !v.started {
                    v.counts = pos as i64;
                    v.started = true;
                } else {
                    // Position actual wraps at 32 bits.
                    v.counts += (pos.wrapping_sub(v.counts_raw as i32)) as i64;
                }
                v.counts_raw = pos as u32;
                v.current_a = 0.0; // not in the TPDO: the drive guards its own current
                let fault = matches!(state, Some(State::Fault | State::FaultReactionActive));
                v.flags = DriveFlags {
                    enabled: state == Some(State::OperationEnabled),
                    fault,
                    ..DriveFlags::default()
                };
                v.rx_ns = rx_ns;
                v.fresh = true;
                if state == Some(State::OperationEnabled) {
                    v.fault = FaultCode::NoFault;
                    v.emergency = None;
                }
                wire.stats.feedback_ok += 1;
            }
            (0x080, Some(i)) if node != 0 && d.len() == 8 => {
                let code = u16::from_le_bytes([d[0], d[1]]);
                drives[i].fault = quartet_dbc::emcy::fault_of_emcy(code);
                drives[i].emergency = (code != 0).then_some((code, d[2]));
            }
            // Heartbeat (CiA 301): the NMT state; 0 is a boot-up message, i.e. the node
            // reset since start-up.
            (0x700, Some(i)) if d.len() == 1 => {
                self.last_heartbeat_k[i] = Some(wire.k);
                if d[0] == 0 {
                    self.rebooted[i] = true;
                }
            }
            (0x580, Some(_)) => {} // SDO answers to controlword writes
            // The kernel's SYNC, looped back to this socket. (With the loop's own SYNC a
            // SYNC read here is another producer's: foreign, and a conflict.)
            (0x080, None) if node == 0 && d.is_empty() && self.kernel_sync => {
                self.last_sync_ns = Some(rx_ns);
            }
            _ => wire.stats.foreign += 1,
        }
    }

    fn end_drain(&mut self, drives: &mut [DriveView; 4], wire: Wire) {
        for (i, view) in drives.iter_mut().enumerate() {
            let last = *self.last_heartbeat_k[i].get_or_insert(wire.k);
            let silent = wire.k - last;
            view.alarm = if self.rebooted[i] {
                Some(Alarm::Rebooted)
            } else if self.heartbeat_timeout_cycles > 0 && silent > self.heartbeat_timeout_cycles {
                Some(Alarm::HeartbeatLost {
                    ms: (silent * self.period_us / 1000) as u32,
                })
            } else {
                None
            };
        }
    }

    fn request(&mut self, action: Action) -> Frames {
        let mut out = Frames::new();
        match action {
            Action::None => {}
            Action::ClearFaultAndEnable => {
                // (Re)start the walk: `enabling` takes each drive one step per statusword.
                // A drive that rebooted is configured again only by a new start-up
                // (`quartet run`), which also clears its latch.
                self.step = [None; 4];
                return self.enabling();
            }
            Action::QuickStop => {
                // Transition 11 (Operation enabled → Quick stop active); from the states
                // before it, 7 and 10 (→ Switch on disabled). Zero torque is in the RPDO
                // already; the disable follows after the safe-stop's hold.
                for i in 0..4 {
                    out.push(self.controlword_frame(i, Command::QuickStop.controlword()));
                }
            }
            Action::Disable => {
                for i in 0..4 {
                    out.push(self.controlword_frame(i, Command::DisableVoltage.controlword()));
                }
                // NMT pre-operational: the PDOs end; whatever a drive's communication error
                // reaction (0x6007) is, no torque remains.
                out.push(nmt::command_frame(nmt::Command::EnterPreOperational, 0));
            }
        }
        out
    }

    /// One step of the state machine per drive and statusword: the next controlword is
    /// written once the TPDO shows the previous one took effect (an SDO server takes one
    /// request at a time).
    ///
    /// The last step, Enable operation, waits until every drive is Switched on, then goes to
    /// all four in the same batch: the drives start to follow their targets in the same SYNC
    /// period, never one axis a period before the others.
    fn enabling(&mut self) -> Frames {
        let mut out = Frames::new();
        let all_switched_on = self
            .states
            .iter()
            .all(|s| matches!(s, Some(State::SwitchedOn) | Some(State::OperationEnabled)));
        for i in 0..4 {
            let Some(state) = self.states[i] else {
                continue; // no TPDO yet
            };
            let Some(cmd) = ds402::towards_enabled(state) else {
                continue;
            };
            if cmd == Command::EnableOperation && !all_switched_on {
                continue; // the others are not there yet
            }
            match &mut self.step[i] {
                Some((sent_in, waited)) if *sent_in == state && *waited < STEP_RETRY_CYCLES => {
                    *waited += 1;
                    continue;
                }
                _ => {}
            }
            let cw = match cmd {
                Command::FaultReset if self.controlword[i] & 0x80 != 0 => 0, // edge: low first
                c => c.controlword(),
            };
            self.step[i] = Some((state, 0));
            out.push(self.controlword_frame(i, cw));
        }
        out
    }

    fn command(&mut self, currents_a: [f64; 4], apply: bool) -> Frames {
        let mut data = [0u8; 8];
        for i in 0..4 {
            let permille = if apply {
                (currents_a[i] * self.permille_per_amp[i])
                    .round()
                    .clamp(-5000.0, 5000.0) as i16
            } else {
                0
            };
            data[2 * i..2 * i + 2].copy_from_slice(&permille.to_le_bytes());
        }
        let mut out = Frames::new();
        out.push(CanFrame::new(SHARED_RPDO as u32, &data).expect("8 bytes"));
        if !self.kernel_sync {
            out.push(sync_frame());
        }
        out
    }

    fn sync_seen_ns(&self) -> Option<u64> {
        self.last_sync_ns
    }

    fn cyclic_frame(&self) -> Option<CanFrame> {
        Some(sync_frame())
    }

    /// The SYNC comes from the kernel's broadcast manager, started on the bus before the
    /// loop ([`quartet_can::transport::Bus::start_cyclic`]): the cyclic command leaves it
    /// out, and each SYNC read back tells the loop where the bus's period begins.
    fn cyclic_by_kernel(&mut self) {
        self.kernel_sync = true;
    }
}

/// The SYNC (CiA 301 7.2.5): no data, no counter.
pub fn sync_frame() -> CanFrame {
    CanFrame::new(SYNC as u32, &[]).expect("0 bytes")
}

#[cfg(test)]
mod tests {
    use super::*;
    use quartet_can::transport::embedded::{EmbeddedBus, EmbeddedNode};
    use quartet_can::transport::Received;
    use quartet_model::Description;
    use quartet_plantsim::cia402::Cia402Plant;
    use quartet_plantsim::{FaultPlan, Mode, PlantConfig, PlantCore, Stop, Timing};
    use quartet_record::BridgeStats;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    use std::time::{Duration, Instant};

    /// What the emulated nodes report at start-up.
    fn emulated_info() -> [DriveInfo; 4] {
        [DriveInfo {
            device_type: 0x20192,
            identity: [0; 4],
            rated_torque_mnm: 47,
            encoder_resolution: (2000, 1),
        }; 4]
    }

    fn cfg(node_ids: [u8; 4]) -> StartupConfig {
        StartupConfig {
            node_ids,
            event_timer_ms: 20,
            heartbeat_ms: 100,
            sdo_timeout: Duration::from_millis(500),
            boot_timeout: Duration::from_millis(500),
            counts_per_motor_rev: 2000,
        }
    }

    /// Emulated CiA 402 drives with `ids` on a fresh bus, in lockstep on their own thread
    /// until told to stop; the thread hands back the drives and their bus node.
    fn drives(
        bus: &EmbeddedBus,
        ids: [u8; 4],
    ) -> (
        Arc<AtomicBool>,
        std::thread::JoinHandle<(Cia402Plant, EmbeddedNode)>,
    ) {
        drives_faulty(bus, ids, |_| {})
    }

    /// The same, with faults injected into the nodes by `fault` before they start.
    fn drives_faulty(
        bus: &EmbeddedBus,
        ids: [u8; 4],
        fault: impl FnOnce(&mut Cia402Plant),
    ) -> (
        Arc<AtomicBool>,
        std::thread::JoinHandle<(Cia402Plant, EmbeddedNode)>,
    ) {
        let mut node = bus.node("drives");
        let core = PlantCore::new(
            &Description::default_robot(),
            PlantConfig::default(),
            FaultPlan::default(),
        )
        .unwrap();
        let mut plant = Cia402Plant::new(core, ids).unwrap();
        fault(&mut plant);
        let stop = Arc::new(AtomicBool::new(false));
        let s2 = stop.clone();
        let h = std::thread::spawn(move || {
            let stop = Stop {
                flag: &s2,
                after_s: None,
            };
            let mode = Mode::LOCKSTEP;
            quartet_plantsim::run(&mut plant, &mut node, mode, stop, None, &mut Timing::new())
                .unwrap();
            (plant, node)
        });
        (stop, h)
    }

    #[test]
    fn the_start_up_configures_every_drive_and_reads_what_it_reports() {
        let bus = EmbeddedBus::new(1 << 12);
        let mut me = bus.node("daemon");
        let ids = [3, 7, 11, 127];
        let (stop, h) = drives(&bus, ids);
        let (mut p, info) = startup(&mut me, &cfg(ids), 0.0234).unwrap();
        stop.store(true, Ordering::Relaxed);
        h.join().unwrap();
        for (i, inf) in info.iter().enumerate() {
            assert_eq!(inf.device_type, 0x0002_0192);
            assert_eq!(inf.identity[3], ids[i] as u32, "serial = node id");
            assert_eq!(inf.rated_torque_mnm, 47);
            assert_eq!(
                inf.encoder_resolution,
                (2000, 1),
                "4 × 500 lines per motor revolution"
            );
        }
        // 1 A of a 0.0234 N m/A motor is 23.4 mN m: 498 ‰ of 47 mN m.
        let cmd = p.command([1.0, -1.0, 0.0, 20.0], true);
        let f = cmd.as_slice();
        assert_eq!(
            (f.len(), f[0].id(), f[1].id(), f[1].len()),
            (2, 0x200, 0x080, 0),
            "RPDO, then SYNC"
        );
        let t: Vec<i16> = f[0]
            .data()
            .chunks(2)
            .map(|c| i16::from_le_bytes([c[0], c[1]]))
            .collect();
        assert_eq!(t, [498, -498, 0, 5000], "saturated at the DBC's ±5000 ‰");
        let off = p.command([1.0; 4], false);
        assert_eq!(off.as_slice()[0].data(), [0; 8]);
        // The recorded report reads back.
        let text = format_drive_info(&ids, &info);
        assert_eq!(parse_drive_info(&text).unwrap(), info);
        assert_eq!(parse_drive_info("").unwrap_err(), "missing field `drive`");
    }

    #[test]
    fn a_drive_whose_encoder_resolution_is_not_the_robots_is_refused() {
        let bus = EmbeddedBus::new(1 << 12);
        let mut me = bus.node("daemon");
        let (stop, h) = drives(&bus, [1, 2, 3, 4]);
        let wrong = StartupConfig {
            counts_per_motor_rev: 4000,
            ..cfg([1, 2, 3, 4])
        };
        let e = startup(&mut me, &wrong, 0.0234).unwrap_err();
        stop.store(true, Ordering::Relaxed);
        h.join().unwrap();
        assert_eq!(
            e.to_string(),
            "drive u1 (node 1): position encoder resolution 0x608F is 2000 increments per 1 motor revolution(s); the robot description has 4000 counts per revolution (4 × drives.encoder_lines)"
        );
        // A recording made before 0x608F was read has no resolution: read as unchecked.
        let old = "[[drive]]\nu = 1\nnode_id = 1\ndevice_type = 0x00020192\nidentity = [0x0, 0x0, 0x0, 0x1]\nrated_torque_mnm = 47\n";
        let all: String = (1..=4)
            .map(|u| old.replace("u = 1", &format!("u = {u}")))
            .collect();
        let info = parse_drive_info(&all).unwrap();
        assert_eq!(info.map(|i| i.encoder_resolution), [(0, 0); 4]);
    }

    #[test]
    fn a_drive_that_shows_another_mode_or_is_in_fault_at_start_up_is_named() {
        // Issue 30, D5: a drive that took 0x6060 = 10 but showed 8 in 0x6061 was enabled
        // and commanded in torque; a drive in Fault at start-up (a safety input low) met
        // only "not every drive enabled in time".
        let ids = [10, 20, 30, 40];
        let at = |index| Address { index, sub: 0 };
        let bus = EmbeddedBus::new(1 << 12);
        let mut me = bus.node("daemon");
        let (stop, h) = drives_faulty(&bus, ids, |p| {
            assert!(p.misreport(20, at(0x6061), 8));
        });
        let t = Instant::now();
        let e = startup(&mut me, &cfg(ids), 0.0234).unwrap_err();
        stop.store(true, Ordering::Relaxed);
        h.join().unwrap();
        assert_eq!(
            e.to_string(),
            "drive u2 (node 20): modes of operation display 0x6061 = 8 (cyclic synchronous position) 500 ms after 0x6060 = 10 was written: it does not run in cyclic synchronous torque"
        );
        assert!(
            t.elapsed() >= Duration::from_millis(500),
            "it waited for the display"
        );
        let bus = EmbeddedBus::new(1 << 12);
        let mut me = bus.node("daemon");
        let (stop, h) = drives_faulty(&bus, ids, |p| {
            assert!(p.misreport(30, at(0x6041), 0x0008));
            assert!(p.misreport(30, at(0x603F), 0x5441));
        });
        let e = startup(&mut me, &cfg(ids), 0.0234).unwrap_err();
        stop.store(true, Ordering::Relaxed);
        h.join().unwrap();
        assert_eq!(
            e.to_string(),
            "drive u3 (node 30) is in Fault at start-up and stays there after a fault reset (statusword 0x0008): error code 0x603F = 0x5441 (device hardware); clear its cause (a safe torque off input, a latched fault) before the start-up"
        );
    }

    #[test]
    fn drives_that_never_boot_are_named() {
        let bus = EmbeddedBus::new(1 << 12);
        let mut me = bus.node("daemon");
        let (stop, h) = drives(&bus, [1, 2, 3, 4]);
        // Node 9 is not on the bus.
        let e = startup(&mut me, &cfg([1, 2, 3, 9]), 0.0234).unwrap_err();
        stop.store(true, Ordering::Relaxed);
        h.join().unwrap();
        assert_eq!(
            e.to_string(),
            "drive u4 (node 9) sent no boot-up message within 500 ms after NMT reset communication: is it powered, on the bus, at 1 Mbit/s, with that node id?"
        );
        // Nobody at all: the first drive is named.
        let bus = EmbeddedBus::new(1 << 12);
        let mut me = bus.node("daemon");
        let e = startup(&mut me, &cfg([1, 2, 3, 4]), 0.0234).unwrap_err();
        assert!(
            matches!(
                e,
                StartupError::NoBootUp {
                    drive: 1,
                    node: 1,
                    ..
                }
            ),
            "{e}"
        );
    }

    /// The bridge over CiA 402 drives after a real start-up, in lockstep in this thread;
    /// `keep(frame)` decides which of the drives' frames reach the daemon. Runs until a
    /// safe-stop (or `max` cycles); returns the reason and the cycle.
    fn run_until_safe_stop(
        max: u64,
        reboot: Option<(u64, u8)>,
        keep: impl Fn(u64, &CanFrame) -> bool,
        after_startup: impl FnOnce(&mut Cia402Plant),
    ) -> (crate::safety::Reason, u64) {
        run_with(max, reboot, keep, after_startup, |_, _| {}, |_| false).0
    }

    /// The loop of [`run_until_safe_stop`] with a hook on the plant before each cycle
    /// (`each`), every frame the daemon sends seen by `sent` (cycle, frame), until a
    /// safe-stop or until `done(bridge)`: the reason and cycle of the safe-stop, if any.
    fn run_with(
        max: u64,
        reboot: Option<(u64, u8)>,
        keep: impl Fn(u64, &CanFrame) -> bool,
        after_startup: impl FnOnce(&mut Cia402Plant),
        mut each: impl FnMut(u64, &mut Cia402Plant),
        done: impl Fn(&crate::bridge::Bridge) -> bool,
    ) -> ((crate::safety::Reason, u64), Vec<(u64, CanFrame)>) {
        use crate::bridge::Bridge;
        use crate::config::DaemonConfig;
        use crate::safety::SafetyState;
        use quartet_model::trajectory::Trajectory;
        use quartet_model::Robot;
        use quartet_plantsim::runner::Emulation;
        let ids = [1, 2, 3, 4];
        let bus = EmbeddedBus::new(1 << 14);
        let mut me = bus.node("daemon");
        // Start-up with the drives on a thread of their own (it waits for their answers).
        let (stop, h) = drives(&bus, ids);
        let (profile, _) = startup(&mut me, &cfg(ids), 0.0234).unwrap();
        stop.store(true, Ordering::Relaxed);
        let (mut plant, mut node) = h.join().unwrap();
        after_startup(&mut plant);
        let cfg_d = DaemonConfig {
            controller: quartet_control::ControllerKind::PsdProjection,
            ..DaemonConfig::default()
        };
        let desc = Description::default_robot();
        let profile = Box::new(profile.supervise_heartbeat(100, 1000));
        let mut bridge =
            Bridge::with_profile(&cfg_d, Robot::nominal(&desc), Trajectory::fig7(), profile);
        let mut out = Vec::new();
        let mut wire = Vec::new();
        for k in 0..max {
            each(k, &mut plant);
            let now = 1_000_000_000 + k * 1_000_000;
            bridge.cycle(now, &mut me, None, &mut |_| {});
            if bridge.state() == SafetyState::SafeStop {
                return ((bridge.reason(), k), wire);
            }
            if done(&bridge) {
                return ((bridge.reason(), k), wire);
            }
            if reboot.is_some_and(|(at, _)| at == k) {
                // The node resets as after a power glitch: boot-up, pre-operational.
                let n = reboot.unwrap().1;
                plant
                    .handle(&CanFrame::new(0x000, &[129, n]).unwrap())
                    .unwrap();
            }
            while let Some(Received::Frame(rx)) = node.recv(Duration::ZERO).unwrap() {
                wire.push((k, rx.frame));
                let sync = plant.handle(&rx.frame).unwrap();
                plant.take_due(f64::INFINITY, &mut out);
                if sync {
                    plant.advance_to(plant.time() + 1e-3).unwrap();
                    plant.take_due(f64::INFINITY, &mut out);
                }
            }
            for f in out.drain(..) {
                if keep(k, &f) {
                    node.send(&f).unwrap();
                }
            }
        }
        panic!("no safe-stop in {max} cycles: {:?}", bridge.state());
    }

    #[test]
    fn all_four_drives_are_enabled_in_the_same_sync_period() {
        // Issue 30: axes that start one SYNC apart. Drive u2 deaf to controlwords for its
        // first 40 cycles: the others wait in Switched on, then Enable operation goes to
        // all four in one cycle's batch.
        use crate::safety::SafetyState;
        let ((why, k), wire) = run_with(
            2000,
            None,
            |_, _| true,
            |p| assert!(p.ignore_controlwords(2)),
            |k, p| {
                if k == 40 {
                    p.hear_controlwords(2);
                }
            },
            |b| b.state() == SafetyState::Running,
        );
        assert!(k < 1000, "running at cycle {k} ({why:?})");
        let enables: Vec<(u64, u32)> = wire
            .iter()
            .filter(|(_, f)| (0x601..=0x604).contains(&f.id()))
            .filter(|(_, f)| f.data()[..4] == [0x2B, 0x40, 0x60, 0x00] && f.data()[4] == 0x0F)
            .map(|(k, f)| (*k, f.id()))
            .collect();
        assert_eq!(enables.len(), 4, "{enables:?}");
        assert!(enables.iter().all(|e| e.0 == enables[0].0), "{enables:?}");
        assert!(enables[0].0 > 40, "after drive u2 caught up: {enables:?}");
    }

    #[test]
    fn a_drive_that_ignores_shutdown_is_named_with_its_state_at_the_enable_timeout() {
        // Issue 30, D4: a node that ignored Shutdown got 0x06 seven times, then "safe-stop:
        // not every drive enabled in time", naming nobody.
        use crate::safety::Reason;
        let (why, k) = run_until_safe_stop(
            3000,
            None,
            |_, _| true,
            |p| {
                assert!(p.ignore_controlwords(4));
            },
        );
        // The others wait for it in Switched on (all four are enabled together).
        assert_eq!(
            why,
            Reason::EnableTimeout {
                drives: 0b1111,
                statuswords: [Some(0x0233), Some(0x0233), Some(0x0233), Some(0x0240)],
                errors: [None; 4],
            },
            "at cycle {k}"
        );
        assert_eq!(
            why.describe(),
            "not every drive enabled in time: drive 1 in switched on (statusword 0x0233); drive 2 in switched on (statusword 0x0233); drive 3 in switched on (statusword 0x0233); drive 4 in switch on disabled (statusword 0x0240)"
        );
        assert!(
            (500..=502).contains(&k),
            "at the 0.5 s enable timeout: cycle {k}"
        );
    }

    #[test]
    fn a_drive_whose_heartbeat_stops_or_that_reboots_means_safe_stop_naming_it() {
        use crate::safety::Reason;
        // Drive u2's heartbeats lost from cycle 1000 on, its TPDOs still arriving: its
        // last heartbeat came at most 100 cycles before; 300 silent cycles are tolerated.
        let (why, k) =
            run_until_safe_stop(3000, None, |k, f| !(k >= 1000 && f.id() == 0x702), |_| {});
        let Reason::HeartbeatLost { drive: 2, ms } = why else {
            panic!("{why:?} at cycle {k}")
        };
        assert!((301..=302).contains(&ms), "{ms} ms");
        assert!((1201..=1302).contains(&k), "safe-stop in cycle {k}");
        assert_eq!(
            why.describe(),
            format!("heartbeat of drive 2 lost: silent for {ms} ms")
        );
        // Drive u3 resets at cycle 800: its boot-up message stops the run in the cycle it
        // arrives, before its missing TPDOs would.
        let (why, k) = run_until_safe_stop(3000, Some((800, 3)), |_, _| true, |_| {});
        assert_eq!(why, Reason::DriveRebooted { drive: 3 });
        assert_eq!(k, 801, "the cycle after the reset");
        assert_eq!(
            why.describe(),
            "drive 3 rebooted during the run (boot-up message)"
        );
    }

    #[test]
    fn a_silent_heartbeat_and_a_boot_up_during_the_run_raise_alarms() {
        let info = emulated_info();
        let ids = [5, 6, 7, 8];
        // 100 ms heartbeats, 1 ms cycles: lost after 300 silent cycles.
        let mut p = Cia402::new(ids, &info, 0.0234).supervise_heartbeat(100, 1000);
        let mut d = [DriveView::default(); 4];
        let mut stats = BridgeStats::default();
        let mut burst = None;
        let mut cycle = |p: &mut Cia402, k: u64, frames: &[CanFrame], d: &mut [DriveView; 4]| {
            for f in frames {
                let wire = Wire {
                    k,
                    stats: &mut stats,
                    e2e_burst: &mut burst,
                };
                p.take(f, 1, d, wire);
            }
            let wire = Wire {
                k,
                stats: &mut stats,
                e2e_burst: &mut burst,
            };
            p.end_drain(d, wire);
            d.map(|v| v.alarm)
        };
        let hb = |node: u8, state: u8| CanFrame::new(0x700 + node as u32, &[state]).unwrap();
        let all: Vec<CanFrame> = ids.iter().map(|n| hb(*n, 5)).collect();
        // The loop's first cycle starts the count; heartbeats in cycle 100 restart it.
        assert_eq!(cycle(&mut p, 10, &[], &mut d), [None; 4]);
        assert_eq!(cycle(&mut p, 100, &all, &mut d), [None; 4]);
        assert_eq!(
            cycle(&mut p, 400, &[], &mut d),
            [None; 4],
            "300 silent cycles: not yet"
        );
        // Drive u2 keeps beating, the others fall silent.
        let lost = Some(Alarm::HeartbeatLost { ms: 301 });
        assert_eq!(
            cycle(&mut p, 401, &[hb(6, 5)], &mut d),
            [lost, None, lost, lost]
        );
        // Drive u3 sends a boot-up message: it reset. Latched, whatever follows.
        let after = [hb(5, 5), hb(6, 5), hb(7, 0), hb(8, 5)];
        let rebooted = Some(Alarm::Rebooted);
        assert_eq!(
            cycle(&mut p, 402, &after, &mut d),
            [None, None, rebooted, None]
        );
        assert_eq!(
            cycle(&mut p, 403, &all, &mut d),
            [None, None, rebooted, None]
        );
        // Not supervised: silence is no alarm (the TPDOs' freshness still is).
        let mut q = Cia402::new(ids, &info, 0.0234);
        assert_eq!(cycle(&mut q, 0, &[], &mut d), [None; 4]);
        assert_eq!(cycle(&mut q, 100_000, &[], &mut d), [None; 4]);
        assert_eq!(stats.foreign, 0, "heartbeats are the drives' own frames");
    }

    #[test]
    fn with_the_kernels_sync_the_command_is_the_rpdo_alone_and_the_sync_read_back_is_the_clock() {
        let info = emulated_info();
        let mut p = Cia402::new([5, 6, 7, 8], &info, 0.0234);
        let mut d = [DriveView::default(); 4];
        let mut stats = BridgeStats::default();
        let mut burst = None;
        let mut take = |p: &mut Cia402, f: CanFrame, rx_ns: u64, stats: &mut BridgeStats| {
            p.take(
                &f,
                rx_ns,
                &mut d,
                Wire {
                    k: 0,
                    stats,
                    e2e_burst: &mut burst,
                },
            )
        };
        let ids = |f: Frames| f.as_slice().iter().map(|f| f.id()).collect::<Vec<_>>();
        // The loop's SYNC: RPDO then SYNC; a SYNC read back is another producer's.
        assert_eq!(ids(p.command([0.1; 4], true)), [0x200, 0x080]);
        assert_eq!(p.cyclic_frame(), Some(sync_frame()));
        take(&mut p, sync_frame(), 5_000, &mut stats);
        assert_eq!((p.sync_seen_ns(), stats.foreign), (None, 1));
        // The kernel's: the RPDO alone, every SYNC read back moves the clock.
        p.cyclic_by_kernel();
        assert_eq!(ids(p.command([0.1; 4], true)), [0x200]);
        assert_eq!(ids(p.command([0.0; 4], false)), [0x200]);
        take(&mut p, sync_frame(), 7_000, &mut stats);
        assert_eq!(p.sync_seen_ns(), Some(7_000));
        take(&mut p, sync_frame(), 1_007_000, &mut stats);
        assert_eq!((p.sync_seen_ns(), stats.foreign), (Some(1_007_000), 1));
        // A frame on 0x080 with data is no SYNC (a counter SYNC, CiA 301's optional byte,
        // is not what the kernel was given): foreign, the clock unmoved.
        take(
            &mut p,
            CanFrame::new(0x080, &[1]).unwrap(),
            9_000,
            &mut stats,
        );
        assert_eq!((p.sync_seen_ns(), stats.foreign), (Some(1_007_000), 2));
    }

    /// `f` received by the profile `p` into the views `d`, counted in `stats`.
    fn feed(p: &mut Cia402, f: CanFrame, d: &mut [DriveView; 4], stats: &mut BridgeStats) {
        let mut burst = None;
        p.take(
            &f,
            1,
            d,
            Wire {
                k: 0,
                stats,
                e2e_burst: &mut burst,
            },
        );
    }

    #[test]
    fn an_emcy_names_the_fault_and_the_error_reset_clears_it() {
        let mut p = Cia402::new([5, 6, 7, 8], &emulated_info(), 0.0234);
        let (mut drives, mut stats) = ([DriveView::default(); 4], BridgeStats::default());
        // EMCY 0x8250 from node 7 (u3): its watchdog fault.
        let emcy = CanFrame::new(0x87, &[0x50, 0x82, 1, 0, 0, 0, 0, 0]).unwrap();
        feed(&mut p, emcy, &mut drives, &mut stats);
        assert_eq!(drives[2].fault, FaultCode::CommandWatchdog);
        assert_eq!(drives[2].emergency, Some((0x8250, 1)));
        // The error reset (code 0) clears it.
        let reset = CanFrame::new(0x87, &[0, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        feed(&mut p, reset, &mut drives, &mut stats);
        assert_eq!(
            (drives[2].fault, drives[2].emergency),
            (FaultCode::NoFault, None)
        );
        assert_eq!((stats.foreign, stats.feedback_ok), (0, 0));
    }

    #[test]
    fn tpdos_and_the_enabling_requests_on_the_wire() {
        let info = emulated_info();
        let mut p = Cia402::new([5, 6, 7, 8], &info, 0.0234);
        let mut drives = [DriveView::default(); 4];
        let mut stats = BridgeStats::default();
        let mut take =
            |p: &mut Cia402, f: CanFrame, d: &mut [DriveView; 4]| feed(p, f, d, &mut stats);
        // Drive u2 (node 6): switch on disabled at position -5, then enabled at +3.
        let tpdo = |sw: u16, pos: i32| {
            let mut d = sw.to_le_bytes().to_vec();
            d.extend(pos.to_le_bytes());
            CanFrame::new(0x186, &d).unwrap()
        };
        take(&mut p, tpdo(0x0240, -5), &mut drives);
        assert_eq!(
            (drives[1].fresh, drives[1].counts, drives[1].flags.enabled),
            (true, -5, false)
        );
        take(&mut p, tpdo(0x0237, 3), &mut drives);
        assert_eq!((drives[1].counts, drives[1].flags.bits()), (3, 0b0001));
        // Across the 32-bit wrap the counts go on.
        take(&mut p, tpdo(0x0237, i32::MAX), &mut drives);
        take(&mut p, tpdo(0x0237, i32::MIN), &mut drives);
        assert_eq!(drives[1].counts, i32::MAX as i64 + 1);
        take(&mut p, CanFrame::new(0x123, &[0]).unwrap(), &mut drives);
        // Enabling walks each drive one step per request, as its statusword says.
        take(&mut p, tpdo(0x0240, 0), &mut drives); // u2 switch on disabled
        let cw = |f: &Frames| -> Vec<(u32, u16)> {
            f.as_slice()
                .iter()
                .map(|f| (f.id(), u16::from_le_bytes([f.data()[4], f.data()[5]])))
                .collect()
        };
        assert_eq!(
            cw(&p.request(Action::ClearFaultAndEnable)),
            [(0x606, 0x0006)],
            "only u2 has reported"
        );
        // Until the statusword shows the step, nothing more; after 10 cycles, again.
        for _ in 0..STEP_RETRY_CYCLES {
            assert!(p.enabling().as_slice().is_empty());
        }
        assert_eq!(cw(&p.enabling()), [(0x606, 0x0006)], "repeated");
        take(&mut p, tpdo(0x0221, 0), &mut drives); // ready to switch on
        assert_eq!(cw(&p.enabling()), [(0x606, 0x0007)]);
        take(&mut p, tpdo(0x0208, 0), &mut drives); // fault
        assert_eq!(cw(&p.enabling()), [(0x606, 0x0080)]);
        for _ in 0..STEP_RETRY_CYCLES {
            p.enabling();
        }
        assert_eq!(
            cw(&p.enabling()),
            [(0x606, 0x0000)],
            "a new edge needs bit 7 low first"
        );
        take(&mut p, tpdo(0x0237, 0), &mut drives); // enabled
        assert!(p.enabling().as_slice().is_empty(), "nothing left to do");
        assert_eq!((stats.foreign, stats.feedback_ok), (1, 8));
    }

    #[test]
    fn a_quick_stop_and_a_disable_reach_every_drive() {
        let mut p = Cia402::new([5, 6, 7, 8], &emulated_info(), 0.0234);
        let cw = |f: &Frames| -> Vec<(u32, u16)> {
            f.as_slice()
                .iter()
                .map(|f| (f.id(), u16::from_le_bytes([f.data()[4], f.data()[5]])))
                .collect()
        };
        // Quick stop: controlword 0x0002 to every drive.
        assert_eq!(
            cw(&p.request(Action::QuickStop)),
            [
                (0x605, 0x0002),
                (0x606, 0x0002),
                (0x607, 0x0002),
                (0x608, 0x0002)
            ]
        );
        // Disable: controlword 0 to every drive, then NMT pre-operational to all.
        let d = p.request(Action::Disable);
        let ids: Vec<u32> = d.as_slice().iter().map(|f| f.id()).collect();
        assert_eq!(ids, [0x605, 0x606, 0x607, 0x608, 0x000]);
        assert_eq!(d.as_slice()[4].data(), [128, 0]);
    }
}
