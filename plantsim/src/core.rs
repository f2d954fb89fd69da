//! The four drives and the mechanism as one deterministic state machine in simulated time:
//! frames in, physics advanced, frames out. The runners ([`crate::runner`]) put it on a
//! bus in lockstep or real-time mode.
//!
//! Each drive behaves like a current-controlled servo drive on a SYNC-style protocol:
//! - on a valid `CurrentCommand` (CRC good, alive counter new) it latches its encoder and
//!   current, applies its new setpoint and answers with `DriveFeedback` after its processing
//!   delay, the four answers serialised on the 1 Mbit/s bus in arbitration (ID) order;
//! - frames with a bad CRC or a repeated/stale counter are ignored and counted;
//! - Disabled → Enabled on request; in Enabled, no valid command for the watchdog time →
//!   zero current, watchdog bit, Fault (cleared by ClearFault, then Enable again);
//! - faults (watchdog, overcurrent, I²t, injected) send one `DriveEmergency` and show in the
//!   heartbeat (every 100 ms, and at once on every state change).

#![allow(clippy::needless_range_loop)] // four drives, indexed like the equations

use quartet_dbc::busload::frame_bits_exact;
use quartet_dbc::unwrap::wrap;
use quartet_dbc::{
    decode, CanFrame, CurrentEnable, DecodeError, DriveEmergency, DriveFeedback, DriveHeartbeat,
    DriveState, FaultCode, Message, Request, BITRATE,
};
use quartet_model::integrate::MechState;
use quartet_model::kinematics::{KinematicsError, Pose};
use quartet_model::rng::SplitMix64;
use quartet_model::{Description, Robot};

use crate::drive::{CurrentSensor, MotorParams};
use crate::faults::{FaultPlan, Injected, Injector};
use crate::mechanism::Mechanism;
use crate::node::Node;

pub use crate::node::ENCODER_BITS;

/// Identifier base of the sensor frames of an external drive (`SimSensor{n}` = base + n, not
/// in the DBC: the wire from the emulated motor's encoder and current sensor to a drive
/// whose electronics are another node). Payload: the 20-bit encoder counts as u32 LE, the
/// measured current as i16 LE in 5 mA steps (what `MotorCurrent` would carry).
pub const SIM_SENSOR_BASE: u16 = 0x7F0;

/// Settings of the emulation that are not properties of the robot.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantConfig {
    /// Simulated time per command frame in lockstep mode (s).
    pub period_s: f64,
    /// Time from receiving a command to the feedback being ready to send (s).
    pub processing_delay_s: f64,
    /// Command watchdog (s).
    pub watchdog_s: f64,
    /// Heartbeat period (s).
    pub heartbeat_s: f64,
    /// Longest RK4 step of the mechanism (s); the current loops run at their PWM rate.
    pub mech_step_s: f64,
    /// Seed of sensor noise, sensor offsets and fault injection.
    pub seed: u64,
    /// The pose the robot's encoders, read through the nominal model, report at start.
    pub start: Pose,
    /// A drive (1..4) whose electronics are another node on the bus: its motor and the
    /// mechanism are still simulated, but instead of its frames the plant sends its sensor
    /// readings ([`SIM_SENSOR_BASE`]).
    pub external_drive: Option<u8>,
}

impl Default for PlantConfig {
    fn default() -> Self {
        PlantConfig {
            period_s: 1e-3,
            processing_delay_s: 100e-6,
            watchdog_s: 20e-3,
            heartbeat_s: 0.1,
            mech_step_s: 0.5e-3,
            seed: 1,
            start: quartet_model::trajectory::Trajectory::fig7().sample(0.0).x,
            external_drive: None,
        }
    }
}

/// A frame waiting for its send time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outgoing {
    /// What a drive sends (feedback, heartbeat, emergency).
    pub frame: CanFrame,
    /// Simulated time at which it is on the bus (complete).
    pub due: f64,
}

/// A fault as it happened.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultEvent {
    /// Simulated time (s).
    pub t: f64,
    /// Drive 1..4.
    pub drive: u8,
    /// Code.
    pub code: FaultCode,
    /// Injected by the fault plan?
    pub injected: bool,
}

/// The most ground-truth samples kept until drained (about 11 MB; a truth log drains them
/// every 100 ms of simulated time).
pub const TRUTH_LIMIT: usize = 1 << 16;

/// One sample of the ground truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthSample {
    /// Simulated time (s).
    pub t: f64,
    /// True pose.
    pub x: Pose,
    /// True drive angles (rad).
    pub q1: [f64; 4],
    /// True motor currents (A).
    pub current: [f64; 4],
    /// Current setpoints in force (A).
    pub setpoint: [f64; 4],
    /// Drive states.
    pub state: [DriveState; 4],
    /// Time of each drive's last valid command (s), what its watchdog measures from.
    pub last_cmd: [f64; 4],
}

/// Counters for the exit summary.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stats {
    /// Frames received (all).
    pub frames_rx: u64,
    /// Frames sent (all, duplicates included).
    pub frames_tx: u64,
    /// Valid commands per drive.
    pub commands: [u64; 4],
    /// Frames ignored for a bad CRC, per drive.
    pub crc_rejected: [u64; 4],
    /// Frames ignored for a repeated or stale counter, per drive.
    pub counter_rejected: [u64; 4],
    /// Frames of unknown identifier, wrong length, extended or remote.
    pub foreign: u64,
    /// Faults, in order.
    pub faults: Vec<FaultEvent>,
}

/// The whole emulated plant.
pub struct PlantCore {
    cfg: PlantConfig,
    mech: Mechanism,
    motor: MotorParams,
    t: f64,
    drives: [Node; 4],
    rng: SplitMix64,
    faults: Injector,
    outbox: Vec<Outgoing>,
    bus_free_at: f64,
    next_heartbeat: f64,
    stats: Stats,
    truth: Vec<TruthSample>,
    keep_truth: bool,
    truth_dropped: u64,
    next_truth: f64,
}

/// Why the plant cannot go on.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// The mechanism left its workspace.
    #[error("the mechanism left its workspace at t = {t:.3} s: {err}")]
    Kinematics {
        /// Simulated time (s).
        t: f64,
        /// What the kinematics found (out of reach, singular).
        err: KinematicsError,
    },
}

impl PlantCore {
    /// The as-built robot of `desc` at rest where its controller will believe it is at
    /// `cfg.start`, drives Disabled.
    pub fn new(desc: &Description, cfg: PlantConfig, plan: FaultPlan) -> Result<Self, PlantError> {
        let robot = Robot::as_built(desc);
        let nominal = Robot::nominal(desc);
        let kin = |err| PlantError::Kinematics { t: 0.0, err };
        let x0 = robot.pose_seen_as(&nominal, &cfg.start).map_err(kin)?;
        let motor = MotorParams::from_description(&desc.drives);
        let mut rng = SplitMix64::new(cfg.seed);
        let lsb = quartet_dbc::message_by_id(0x181)
            .and_then(|m| m.signal("MotorCurrent"))
            .map_or(0.005, |s| s.factor);
        let drives = std::array::from_fn(|i| {
            let sensor = CurrentSensor {
                lsb,
                offset: rng.normal() * desc.drives.current_sensor_offset_a,
                noise: motor.sensor_noise,
            };
            Node::new(i as u8 + 1, motor, sensor)
        });
        let mut core = PlantCore {
            cfg,
            mech: Mechanism::new(robot, MechState::at_rest(x0)),
            motor,
            t: 0.0,
            drives,
            rng,
            faults: Injector::new(plan),
            outbox: Vec::with_capacity(64),
            bus_free_at: 0.0,
            next_heartbeat: 0.0,
            stats: Stats::default(),
            truth: Vec::with_capacity(1024),
            keep_truth: false,
            truth_dropped: 0,
            next_truth: 0.0,
        };
        for i in 0..4 {
            core.drives[i].last_counts = core.true_counts(i).map_err(kin)?;
        }
        Ok(core)
    }

    /// The emulation settings.
    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The true mechanical state.
    pub fn mechanism(&self) -> &MechState {
        &self.mech.state
    }

    /// The as-built robot.
    pub fn robot(&self) -> &Robot {
        &self.mech.robot
    }

    /// Drive `node`'s state.
    pub fn drive_state(&self, node: u8) -> DriveState {
        self.drives[node as usize - 1].state
    }

    /// Drive `node`'s true winding current (A).
    pub fn current(&self, node: u8) -> f64 {
        self.drives[node as usize - 1].current_loop.current
    }

    /// Drive `node`'s fault code (NoFault unless in Fault).
    pub fn fault_code(&self, node: u8) -> FaultCode {
        self.drives[node as usize - 1].fault
    }

    /// The motor and drive parameters.
    pub fn motor(&self) -> &MotorParams {
        &self.motor
    }

    /// Sets the command watchdog of every drive (s): a CiA 402 front-end maps the RPDO
    /// event timer onto it.
    pub fn set_watchdog_s(&mut self, s: f64) {
        self.cfg.watchdog_s = s;
    }

    /// Counters so far.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// What the fault plan injected so far.
    pub fn injected(&self) -> &Injected {
        &self.faults.injected
    }

    /// Keeps a ground-truth sample every period from now on (for a truth log that drains
    /// them), or none (the default: nobody reads them, and an hour would be 600 MB).
    pub fn keep_truth(&mut self, on: bool) {
        self.keep_truth = on;
        if !on {
            self.truth.clear();
        }
    }

    /// Samples not kept because [`TRUTH_LIMIT`] were waiting to be drained.
    pub fn truth_dropped(&self) -> u64 {
        self.truth_dropped
    }

    /// Takes the ground-truth samples recorded since the last call (one per period).
    pub fn drain_truth(&mut self, into: &mut Vec<TruthSample>) {
        into.append(&mut self.truth);
    }

    fn true_counts(&self, i: usize) -> Result<i64, KinematicsError> {
        self.mech.counts(i, &self.motor)
    }

    fn enter_fault(&mut self, i: usize, code: FaultCode, injected: bool) {
        let t = self.t;
        let d = &mut self.drives[i];
        if !d.fault(code) {
            return;
        }
        let code_i = d.sensor.sample(d.current_loop.current, &mut self.rng);
        let frame = d.emergency(code_i, t);
        self.stats.faults.push(FaultEvent {
            t,
            drive: i as u8 + 1,
            code,
            injected,
        });
        self.queue(frame, t);
        self.queue_heartbeat(i, t);
    }

    fn queue(&mut self, frame: CanFrame, ready: f64) {
        // The frame waits for the bus and then takes its bit times on it.
        let start = ready.max(self.bus_free_at);
        let due = start + frame_bits_exact(&frame) as f64 / BITRATE as f64;
        self.bus_free_at = due;
        self.outbox.push(Outgoing { frame, due });
    }

    fn queue_heartbeat(&mut self, i: usize, t: f64) {
        let frame = self.drives[i].heartbeat(self.motor.supply_v);
        self.queue(frame, t);
    }

    /// Power-up: every drive announces itself with a heartbeat at t = 0 (then every
    /// heartbeat period). Call once before the first frame.
    pub fn power_up(&mut self) {
        if self.next_heartbeat == 0.0 {
            for i in 0..4 {
                self.queue_heartbeat(i, 0.0);
            }
            self.next_heartbeat = self.cfg.heartbeat_s;
        }
    }

    /// Integrates the plant up to simulated time `t_end` and raises the time-driven events
    /// (watchdog, I²t, overcurrent, planned faults, heartbeats, truth samples).
    pub fn advance_to(&mut self, t_end: f64) -> Result<(), PlantError> {
        while self.t < t_end - 1e-12 {
            let h = (t_end - self.t).min(self.cfg.mech_step_s);
            let currents = self
                .mech
                .step(h, &self.motor, &mut self.drives)
                .map_err(|err| PlantError::Kinematics { t: self.t, err })?;
            self.t += h;
            self.time_events(&currents, h);
        }
        Ok(())
    }

    fn time_events(&mut self, currents: &[f64; 4], h: f64) {
        let t = self.t;
        for i in 0..4 {
            let (state, last, trip_i2t, over) = {
                let d = &mut self.drives[i];
                let trip = crate::drive::thermal_step(&mut d.thermal, currents[i], &self.motor, h);
                (
                    d.state,
                    d.last_valid_cmd,
                    trip,
                    d.current_loop.current.abs() > self.motor.overcurrent_trip,
                )
            };
            if state == DriveState::Enabled && t - last > self.cfg.watchdog_s {
                self.enter_fault(i, FaultCode::CommandWatchdog, false);
            }
            if trip_i2t {
                self.enter_fault(i, FaultCode::I2tOvertemperature, false);
            }
            if over {
                self.enter_fault(i, FaultCode::Overcurrent, false);
            }
        }
        while let Some((i, code)) = self.faults.next_due_fault(t) {
            self.enter_fault(i, code, true);
        }
        self.faults.count_glitches(t);
        while t >= self.next_heartbeat - 1e-12 {
            let due = self.next_heartbeat;
            for i in 0..4 {
                self.queue_heartbeat(i, due);
            }
            self.next_heartbeat += self.cfg.heartbeat_s;
        }
        let sample = t >= self.next_truth - 1e-12;
        if sample {
            self.next_truth += self.cfg.period_s;
        }
        if sample && self.keep_truth && self.truth.len() >= TRUTH_LIMIT {
            self.truth_dropped += 1;
        } else if sample && self.keep_truth {
            let q = self
                .mech
                .robot
                .drive_angles(&self.mech.state.x)
                .unwrap_or_default();
            self.truth.push(TruthSample {
                t,
                x: self.mech.state.x,
                q1: std::array::from_fn(|i| q[i]),
                current: std::array::from_fn(|i| self.drives[i].current_loop.current),
                setpoint: std::array::from_fn(|i| self.drives[i].setpoint_in_force()),
                state: std::array::from_fn(|i| self.drives[i].state),
                last_cmd: std::array::from_fn(|i| self.drives[i].last_valid_cmd),
            });
        }
    }

    /// Handles a received frame at the current simulated time. Returns true when it was a
    /// `CurrentCommand` frame (valid or not): the SYNC that advances lockstep time.
    pub fn handle(&mut self, frame: &CanFrame) -> Result<bool, PlantError> {
        let t = self.t;
        self.stats.frames_rx += 1;
        if self.faults.plan.silent(t) {
            self.faults.injected.silenced += 1;
            // Nobody hears it, but the controller's clock ticked: lockstep time goes on
            // through the silence (else it could never end).
            return Ok(frame.std_id() == Some(quartet_dbc::CurrentCommand::ID));
        }
        let Some(id) = frame.std_id() else {
            self.stats.foreign += 1;
            return Ok(false);
        };
        let is_sync = id == quartet_dbc::CurrentCommand::ID;
        let msg = match decode(id, frame.data()) {
            Ok(m) => Ok(m),
            Err(DecodeError::BadCrc { .. }) => Err(true),
            Err(_) => Err(false),
        };
        let mut latched = [None; 4];
        for i in 0..4 {
            if self.rng.uniform() < self.faults.plan.drop_rx_of(i) {
                self.faults.injected.dropped_rx[i] += 1;
                continue;
            }
            let d = &mut self.drives[i];
            match &msg {
                Err(true) if is_sync || id == quartet_dbc::DriveControl::ID => {
                    d.rx_crc_errors += 1;
                    self.stats.crc_rejected[i] += 1;
                }
                Err(_) => {
                    if i == 0 {
                        self.stats.foreign += 1;
                    }
                }
                Ok(Message::CurrentCommand(cmd)) => {
                    if !d.cmd_checker.check(cmd.alive_counter()).accepted() {
                        d.rx_counter_errors += 1;
                        self.stats.counter_rejected[i] += 1;
                        continue;
                    }
                    self.stats.commands[i] += 1;
                    d.last_valid_cmd = t;
                    latched[i] = Some((
                        d.current_loop.current,
                        cmd.current_setpoint_a(d.node).unwrap_or(0.0),
                        cmd.current_enable(d.node) == Some(CurrentEnable::ApplySetpoint),
                    ));
                }
                Ok(Message::DriveControl(ctl)) => {
                    if !d.ctl_checker.check(ctl.alive_counter()).accepted() {
                        d.rx_counter_errors += 1;
                        self.stats.counter_rejected[i] += 1;
                        continue;
                    }
                    let target = ctl.target_node();
                    if target == 0 || target == d.node {
                        self.request(i, ctl.request());
                    }
                }
                Ok(_) => {} // traffic of the other drives
            }
        }
        // SYNC: latch and answer, then apply the new setpoints.
        let ready = t + self.cfg.processing_delay_s + self.latency();
        for i in 0..4 {
            let Some((current, setpoint, apply)) = latched[i] else {
                continue;
            };
            let counts = if self.faults.plan.stuck(i, t) {
                self.faults.injected.stuck_samples += 1;
                self.drives[i].last_counts
            } else {
                let c = self
                    .true_counts(i)
                    .map_err(|err| PlantError::Kinematics { t, err })?
                    + self.faults.plan.glitch_offset(i, t);
                self.drives[i].last_counts = c;
                c
            };
            let d = &mut self.drives[i];
            let code = d.sensor.sample(current, &mut self.rng);
            if self.cfg.external_drive == Some(d.node) {
                // The reading as the feedback frame would carry it (5 mA steps).
                let mut fb = DriveFeedback::new(d.node).expect("nodes 1..4");
                fb.set_motor_current_a(code as f64 * d.sensor.lsb)
                    .expect("12-bit code");
                let steps = (fb.motor_current_a() / 0.005).round() as i16;
                let mut data = [0u8; 6];
                data[..4].copy_from_slice(&(wrap(counts, ENCODER_BITS) as u32).to_le_bytes());
                data[4..].copy_from_slice(&steps.to_le_bytes());
                let frame = CanFrame::new((SIM_SENSOR_BASE + d.node as u16) as u32, &data)
                    .expect("6 bytes");
                d.setpoint = setpoint;
                d.apply = apply;
                self.queue(frame, ready);
                continue;
            }
            let frame = d.feedback(counts, code);
            d.setpoint = setpoint;
            d.apply = apply;
            self.queue(frame, ready);
        }
        Ok(is_sync)
    }

    fn latency(&mut self) -> f64 {
        (self.faults.plan.extra_latency_us + self.faults.plan.jitter_us * self.rng.uniform()) * 1e-6
    }

    fn request(&mut self, i: usize, r: Request) {
        if self.drives[i].request(r, self.t) {
            self.queue_heartbeat(i, self.t);
        }
    }

    /// Moves the frames due by `t` into `out`, in bus order, with the transmit faults of the
    /// plan applied (drop, duplicate, corrupt CRC, bus silence).
    pub fn take_due(&mut self, t: f64, out: &mut Vec<CanFrame>) {
        self.outbox.sort_by(|a, b| a.due.total_cmp(&b.due));
        let n = self
            .outbox
            .iter()
            .take_while(|o| o.due <= t + 1e-12)
            .count();
        // The due frames are the first n; they leave the outbox after (no copy of them).
        for k in 0..n {
            let o = self.outbox[k];
            if self.faults.plan.silent(o.due) {
                self.faults.injected.silenced += 1;
                continue;
            }
            let drive = o.frame.id() as usize & 0x7;
            let di = drive.saturating_sub(1).min(3);
            if self.rng.uniform() < self.faults.plan.drop_tx_of(di) {
                self.faults.injected.dropped_tx[di] += 1;
                continue;
            }
            let mut f = o.frame;
            if self.rng.uniform() < self.faults.plan.corrupt_crc {
                self.faults.injected.corrupted += 1;
                let mut data = [0u8; 8];
                let n = f.len();
                data[..n].copy_from_slice(f.data());
                if let Some(cb) = quartet_dbc::message_by_id(f.id() as u16).and_then(|m| m.crc_byte)
                {
                    data[cb] ^= 0x5A;
                }
                f = CanFrame::new(f.id(), &data[..n]).expect("same frame");
            }
            let duplicate = self.rng.uniform() < self.faults.plan.duplicate;
            if let Some(n) = self.cfg.external_drive {
                // The external node speaks for that drive; its frames are dropped only
                // here, after the fault plan's draws, so that the random stream (and so
                // everything else) stays the same as with the drive emulated.
                let id = f.id() as u16;
                if DriveHeartbeat::node_of(id) == Some(n) || DriveEmergency::node_of(id) == Some(n)
                {
                    continue;
                }
            }
            out.push(f);
            self.stats.frames_tx += 1;
            if duplicate {
                self.faults.injected.duplicated += 1;
                out.push(f);
                self.stats.frames_tx += 1;
            }
        }
        self.outbox.drain(..n);
    }

    /// Whether a frame crossing the bus at `t` is lost to a planned bus silence (counted
    /// as such if so): for a front-end that sends and hears frames of its own.
    pub fn silenced(&mut self, t: f64) -> bool {
        let silent = self.faults.plan.silent(t);
        self.faults.injected.silenced += silent as u64;
        silent
    }

    /// Drive `i` (0-based) faults with `code` now, as its own supervision would raise it
    /// (a front-end's: the CiA 402 RPDO deadline).
    pub fn raise_fault(&mut self, i: usize, code: FaultCode) {
        self.enter_fault(i, code, false);
    }

    /// Whether the plan loses any heartbeats.
    pub fn plan_has_heartbeat_loss(&self) -> bool {
        !self.faults.plan.heartbeat_loss.is_empty()
    }

    /// Whether drive `i`'s (0-based) heartbeat at `t` is lost by the plan (counted if so).
    pub fn heartbeat_lost(&mut self, i: usize, t: f64) -> bool {
        let lost = self.faults.plan.heartbeat_lost(i, t);
        self.faults.injected.heartbeats_lost[i] += lost as u64;
        lost
    }

    /// The earliest due time of a queued frame, if any.
    pub fn next_due(&self) -> Option<f64> {
        self.outbox.iter().map(|o| o.due).min_by(f64::total_cmp)
    }

    /// The next heartbeat time.
    pub fn next_heartbeat(&self) -> f64 {
        self.next_heartbeat
    }
}
