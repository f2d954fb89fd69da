//! One 1 ms control cycle of the bridge, as a plain struct the runtime calls each
//! period: drain feedback → check CRC, counter, age → unwrap counts → estimate → controller
//! → DEMUX and saturate → command frame → send; the safety state machine around it.
//! Allocation-free after construction; knows nothing of threads or files.

use std::time::Duration;

use nalgebra::Vector4;
use quartet_can::transport::{Bus, BusEvent, Received};
use quartet_dbc::CanFrame;
use quartet_model::kinematics::{KinematicsError, Pose};
use quartet_model::trajectory::check::{
    check_span, within_conditioning, Exceeded, Limits, Report, Violation,
};
use quartet_model::trajectory::Trajectory;
use quartet_model::Robot;

use super::config::{approach_plan, ApproachMode, DaemonConfig};
use super::controllers::ControllerLog;
pub use super::drive::DriveView;
use super::drive::{native::Native, DriveProfile, Frames, Wire};
use super::operator::command::Command;
use super::safety::{BurstDetector, Reason, SafetyState};
use super::supervisor::{self, Action, Decision, Inputs, Outcome};
use super::triggers::{self, Found, Notices};
use quartet_control::estimator::Estimator;
use quartet_control::step::{ControlStep, StepError};
use quartet_control::time_scaling::PathClock;
use quartet_control::ControllerKind;
use quartet_record::state::{ApproachLimit, WorkspaceCause};
pub use quartet_record::BridgeStats;
use quartet_record::{CycleRecord, Dir, EventRecord, FrameRecord, Record};

/// Samples (1 ms apart) of a start-up approach checked per cycle before it begins: 8 ms of
/// approach per 1 ms cycle, so the robot holds an eighth of the approach's duration first.
pub const PREFLIGHT_SAMPLES: usize = 8;

/// What a run's Running cycles add up to: the results' tracking error and motor load.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunTotals {
    /// Running cycles.
    pub running_cycles: u64,
    /// Σ|observed position error|² over them (m²), for the RMS.
    pub err_sq_sum: f64,
    /// The largest observed position error (m).
    pub err_max: f64,
    /// ∫ Σ uᵢ² dt (N² m² s).
    pub motor_load: f64,
}

impl RunTotals {
    /// One Running cycle of period `dt` (s): position error `e` (m), torques `u` (N m).
    fn add(&mut self, e: f64, u: &Vector4<f64>, dt: f64) {
        self.running_cycles += 1;
        self.err_sq_sum += e * e;
        self.err_max = self.err_max.max(e);
        self.motor_load += u.norm_squared() * dt;
    }
}

/// The bridge.
pub struct Bridge {
    cfg: DaemonConfig,
    nominal: Robot,
    /// Estimate, reference, controller, limit, path clock (quartet-control's one step).
    control: ControlStep,
    traj: Trajectory,
    /// The drives' wire protocol.
    profile: Box<dyn DriveProfile>,
    /// Drive views.
    pub drives: [DriveView; 4],
    state: SafetyState,
    reason: Reason,
    k: u64,
    k_state: u64,
    t_state_ns: u64,
    k_run0: u64,
    /// The cycle the current trajectory's time began in (Running's first, or a swap's).
    k_traj0: u64,
    /// The cycle the motion proper began in: the first in Running past the start-up
    /// approach (and its check); None before.
    k_motion0: Option<u64>,
    /// The reference of the last cycle (where a hold or a new motion starts from).
    x_ref_last: Pose,
    /// A start-up approach still being checked: the next of its times to check (s). The
    /// reference holds the pose found until the whole approach has passed.
    preflight: Option<f64>,
    /// What trajectories are checked against (`quartet check-trajectory`'s limits).
    limits: Limits,
    u: Vector4<f64>,
    period: f64,
    torque_per_amp: f64,
    rad_per_count: f64,
    stop_requested: bool,
    overruns: BurstDetector,
    /// What was noted between two cycles that the next one turns into triggers.
    notices: Notices,
    /// When the last command left (CLOCK_MONOTONIC ns, from the loop; 0: not told).
    cmd_sent_ns: u64,
    /// Totals.
    pub stats: BridgeStats,
    /// What the Running cycles add up to.
    pub totals: RunTotals,
    /// The controllers of the run, from which cycle.
    pub controllers: ControllerLog,
    last_record: CycleRecord,
}

impl Bridge {
    /// A bridge for the nominal robot and a reference trajectory (time 0 = entering Running).
    pub fn new(cfg: &DaemonConfig, nominal: Robot, traj: Trajectory) -> Self {
        let s = &cfg.safety;
        let native = Box::new(Native::new(s.e2e_error_burst, s.e2e_window_cycles));
        Self::with_profile(cfg, nominal, traj, native)
    }

    /// A bridge whose drives speak `profile`.
    pub fn with_profile(
        cfg: &DaemonConfig,
        nominal: Robot,
        traj: Trajectory,
        profile: Box<dyn DriveProfile>,
    ) -> Self {
        let period = cfg.period_s();
        let ctl = cfg.controller(cfg.controller, &nominal);
        // The first guess of the pose estimate: where the motion starts, or for a hold
        // wherever the robot stands the middle of the base joints, ψ = 90° (the forward
        // kinematics converge from there over the workspace).
        let start = if traj.is_here() {
            let c = nominal
                .legs
                .iter()
                .map(|l| l.base)
                .sum::<nalgebra::Vector2<f64>>()
                / 4.0;
            Pose::new(c.x, c.y, std::f64::consts::FRAC_PI_2)
        } else {
            traj.sample(0.0).x
        };
        let view = DriveView::default();
        let s = &cfg.safety;
        // The attachment points lie on the platform's circle: its radius is the L of the
        // unit-consistent cond(D A).
        let limits = cfg.limits_for_platform_radius(nominal.platform_radius());
        let est = Estimator::new(cfg.estimator.alpha, period, start);
        let path = cfg
            .time_scaling
            .enabled
            .then(|| PathClock::new(&cfg.time_scaling, period));
        // Room for a GPC's horizon whatever runs first: the operator may switch to one.
        let control = ControlStep::new(ctl, est, path, period, cfg.gpc.horizon);
        Bridge {
            control,
            torque_per_amp: nominal.drive.torque_per_amp(),
            rad_per_count: nominal.drive.rad_per_count(),
            cfg: cfg.clone(),
            nominal,
            traj,
            profile,
            drives: [view; 4],
            state: SafetyState::Init,
            reason: Reason::Progress,
            k: 0,
            k_state: 0,
            t_state_ns: 0,
            k_run0: 0,
            u: Vector4::zeros(),
            period,
            stop_requested: false,
            overruns: BurstDetector::new(s.overrun_limit, s.overrun_window_cycles),
            notices: Notices::default(),
            k_traj0: 0,
            k_motion0: None,
            x_ref_last: Pose::zeros(),
            preflight: None,
            limits,
            cmd_sent_ns: 0,
            stats: BridgeStats::default(),
            totals: RunTotals::default(),
            controllers: ControllerLog::new(cfg.controller),
            last_record: CycleRecord::default(),
        }
    }

    /// Current state.
    pub fn state(&self) -> SafetyState {
        self.state
    }

    /// Why the last transition happened.
    pub fn reason(&self) -> Reason {
        self.reason
    }

    /// Asks for a graceful stop (ramp down, disable). Real-time safe.
    pub fn request_stop(&mut self) {
        self.stop_requested = true;
    }

    /// Time since entering Running (s).
    pub fn run_time(&self) -> f64 {
        if matches!(self.state, SafetyState::Running | SafetyState::Stopping) {
            (self.k - self.k_run0) as f64 * self.period
        } else {
            0.0
        }
    }

    /// Time since the motion proper began (s): Running and Stopping past the start-up
    /// approach and its check; 0 before. What `--duration` counts.
    pub fn motion_time(&self) -> f64 {
        self.k_motion0
            .map_or(0.0, |k0| (self.k - k0) as f64 * self.period)
    }

    /// The first cycle of the motion proper (after the start-up approach and its check);
    /// `None` before it began.
    pub fn motion_start_cycle(&self) -> Option<u64> {
        self.k_motion0
    }

    /// The last cycle's record.
    pub fn last(&self) -> &CycleRecord {
        &self.last_record
    }

    fn transition(
        &mut self,
        to: SafetyState,
        why: Reason,
        now_ns: u64,
        sink: &mut impl FnMut(Record),
    ) {
        if self.state == to {
            return;
        }
        sink(Record::Event(EventRecord {
            k: self.k,
            t_ns: now_ns,
            from: self.state,
            to,
            reason: why,
        }));
        self.state = to;
        self.reason = why;
        self.k_state = self.k;
        self.t_state_ns = now_ns;
        if to == SafetyState::Running {
            self.k_run0 = self.k;
            self.k_motion0 = None;
            self.restart_trajectory();
        }
    }

    /// Carries out a decision of the supervisor: the request to the drives, then the
    /// transitions (each recorded as an event).
    fn carry_out(
        &mut self,
        d: &Decision,
        bus: &mut dyn Bus,
        now_ns: u64,
        sink: &mut impl FnMut(Record),
    ) {
        if d.action != Action::None {
            let frames = self.profile.request(d.action);
            self.send_all(bus, &frames, now_ns, sink);
        }
        for (to, why) in d.transitions.into_iter().flatten() {
            if to != SafetyState::Running {
                self.transition(to, why, now_ns, sink);
                continue;
            }
            match self.plan_approach() {
                Ok(approach) => self.transition(to, approach.unwrap_or(why), now_ns, sink),
                Err(refused) => {
                    let frames = self.profile.request(Action::QuickStop);
                    self.send_all(bus, &frames, now_ns, sink);
                    self.transition(SafetyState::SafeStop, refused, now_ns, sink);
                    break;
                }
            }
        }
    }

    /// Time in the current trajectory (s): the cycles since it began, less with
    /// `[time_scaling]` the lag of its path time where the drives fell short.
    pub fn traj_time(&self) -> f64 {
        self.control
            .path_time(self.k.saturating_sub(self.k_traj0) as f64 * self.period)
    }

    /// With `[time_scaling]`: how far the path time is behind the trajectory's time (s).
    pub fn path_lag(&self) -> Option<f64> {
        self.control.path.as_ref().map(PathClock::lag)
    }

    /// The current trajectory begins (again) at this cycle.
    fn restart_trajectory(&mut self) {
        self.k_traj0 = self.k;
        if let Some(c) = &mut self.control.path {
            c.restart();
        }
    }

    /// The current trajectory.
    pub fn trajectory(&self) -> &Trajectory {
        &self.traj
    }

    /// Hands the profile's cyclic frame (CiA 402: the SYNC) to the kernel of `bus`, every
    /// period from now (`drives.sync = "kernel"`). `Ok(false)`: the profile has none. On an
    /// error the loop goes on sending it. Not real-time safe: before the loop.
    pub fn start_kernel_sync(
        &mut self,
        bus: &mut dyn Bus,
    ) -> Result<bool, quartet_can::transport::CyclicError> {
        let Some(frame) = self.profile.cyclic_frame() else {
            return Ok(false);
        };
        bus.start_cyclic(&frame, Duration::from_secs_f64(self.period))?;
        self.profile.cyclic_by_kernel();
        Ok(true)
    }

    /// Where the loop should wake with the kernel's SYNC: the last SYNC read back (ns,
    /// CLOCK_MONOTONIC) and the fraction of the period after it (`drives.sync_phase`); None
    /// while the loop sends the SYNC itself.
    pub fn sync_grid(&self) -> Option<(u64, f64)> {
        self.profile
            .sync_seen_ns()
            .map(|t| (t, self.cfg.drives.sync_phase))
    }

    /// Takes an operator's request at the start of a cycle. A move or a hold swaps the
    /// reference (the one replaced is left in `cmd`, to be freed outside the loop): in
    /// Running it starts from the last reference, a move by an approach to its start, a
    /// hold right there; before Running it replaces what Running will begin with. Returns
    /// false (nothing done) once stopping. Real-time safe: no allocation, no free.
    pub fn operate(&mut self, cmd: &mut Command) -> bool {
        let t = match cmd {
            Command::SafeStop => {
                self.notices.operator_safe_stop = true;
                return true;
            }
            Command::Projection(on) => {
                self.control.ctl.set_projection(*on);
                if let ControllerKind::Psd | ControllerKind::PsdProjection =
                    self.controllers.current()
                {
                    let kind = if *on {
                        ControllerKind::PsdProjection
                    } else {
                        ControllerKind::Psd
                    };
                    self.controllers.switch(self.k, kind);
                }
                return true;
            }
            Command::Controller(c, kind) => {
                if matches!(
                    self.state,
                    SafetyState::Stopping | SafetyState::SafeStop | SafetyState::Stopped
                ) {
                    return false;
                }
                // Bumpless: the new controller starts from what the old one commanded.
                std::mem::swap(&mut self.control.ctl, &mut **c);
                self.control.ctl.start_from(&self.control.out);
                self.controllers.switch(self.k, *kind);
                return true;
            }
            Command::Move(t) | Command::Hold(t) => t,
        };
        // Checked with its approach on the socket's side.
        self.preflight = None;
        match self.state {
            SafetyState::Init | SafetyState::Enabling => {
                std::mem::swap(&mut self.traj, &mut **t);
                true
            }
            SafetyState::Running => {
                std::mem::swap(&mut self.traj, &mut **t);
                self.restart_trajectory();
                let from = self.x_ref_last;
                if self.traj.is_here() {
                    self.traj.place_here(from);
                } else {
                    let _ = self.approach_from(from, false);
                }
                true
            }
            _ => false,
        }
    }

    /// As Running begins: a move from the pose held to the trajectory's first point when
    /// they are further apart than `[approach]`'s tolerance (Ok(Some): its reason for the
    /// event), or a refusal (`approach.mode = "refuse"`). Real-time safe.
    fn plan_approach(&mut self) -> Result<Option<Reason>, Reason> {
        let held = self.control.est.pose();
        self.x_ref_last = held;
        if self.traj.is_here() {
            self.traj.place_here(held);
            return Ok(None);
        }
        self.approach_from(held, true)
    }

    /// An approach from `from` to the trajectory's start (none within the tolerance);
    /// `refusable`: `approach.mode = "refuse"` applies.
    fn approach_from(&mut self, from: Pose, refusable: bool) -> Result<Option<Reason>, Reason> {
        let a = &self.cfg.approach;
        let Some((dist_m, turn_rad, dur)) =
            approach_plan(a, &from, &self.traj.start(), self.period)
        else {
            return Ok(None);
        };
        let (um, mdeg) = (
            (dist_m * 1e6).round() as u32,
            (turn_rad.to_degrees() * 1e3).round() as u32,
        );
        if refusable && a.mode == ApproachMode::Refuse {
            return Err(Reason::ApproachRefused { um, mdeg });
        }
        self.traj.set_approach(from, dur);
        if refusable {
            // At start-up: not checked yet (the pose was not known before the drives
            // answered); checked before it begins (`preflight_step`).
            self.preflight = Some(0.0);
        }
        Ok(Some(Reason::Approach {
            um,
            mdeg,
            ms: (dur * 1e3).round() as u32,
        }))
    }

    fn send(
        &mut self,
        bus: &mut dyn Bus,
        f: &CanFrame,
        now_ns: u64,
        sink: &mut impl FnMut(Record),
    ) {
        if bus.send(f).is_err() {
            self.stats.tx_dropped += 1;
        }
        sink(Record::Frame(FrameRecord {
            k: self.k,
            t_ns: now_ns,
            dir: Dir::Tx,
            frame: *f,
        }));
    }

    fn send_all(
        &mut self,
        bus: &mut dyn Bus,
        frames: &Frames,
        now_ns: u64,
        sink: &mut impl FnMut(Record),
    ) {
        for f in frames.as_slice() {
            self.send(bus, f, now_ns, sink);
        }
    }

    fn take(&mut self, r: Received, sink: &mut impl FnMut(Record)) {
        let rx = match r {
            Received::Frame(rx) => rx,
            Received::Event(e, _) => {
                self.stats.bus_events += 1;
                if e == BusEvent::BusOff {
                    self.notices.bus_off = true;
                }
                return;
            }
        };
        sink(Record::Frame(FrameRecord {
            k: self.k,
            t_ns: rx.timestamp.monotonic_ns,
            dir: Dir::Rx,
            frame: rx.frame,
        }));
        self.profile.take(
            &rx.frame,
            rx.timestamp.monotonic_ns,
            &mut self.drives,
            Wire {
                k: self.k,
                stats: &mut self.stats,
                e2e_burst: &mut self.notices.e2e_burst,
            },
        );
    }
}

/// The recorded reason of a kinematics error at the estimated pose.
fn workspace(e: KinematicsError) -> Reason {
    Reason::Workspace(match e {
        KinematicsError::Unreachable { leg, .. } => WorkspaceCause::Unreachable { leg: leg as u8 },
        KinematicsError::LegSingular { leg } => WorkspaceCause::LegSingular { leg: leg as u8 },
        KinematicsError::NearSingular { condition, .. } => WorkspaceCause::Condition {
            x10: (condition * 10.0).round() as u32,
        },
        KinematicsError::NoConvergence { .. } | KinematicsError::NotFinite => {
            WorkspaceCause::Estimate
        }
    })
}

/// The recorded reason of an approach's first sample beyond a limit.
fn approach_unsafe(v: &Violation) -> Reason {
    let (limit, value) = match v.exceeded {
        Exceeded::Unreachable(_) => (ApproachLimit::Unreachable, 0.0),
        // Not from check_span's samples (only the whole check's look at the trajectory
        // before sampling gives these); an approach is one segment of at least 0.2 s.
        Exceeded::TooLong { .. } | Exceeded::ShortSegment { .. } | Exceeded::Turn { .. } => {
            (ApproachLimit::Unreachable, 0.0)
        }
        Exceeded::Condition { value, .. } => (ApproachLimit::Condition, value),
        Exceeded::ScaledCondition { value, .. } => (ApproachLimit::ScaledCondition, value),
        Exceeded::Current { drive, amps, .. } => {
            (ApproachLimit::Current { drive: drive as u8 }, amps)
        }
        Exceeded::Voltage { drive, volts, .. } => {
            (ApproachLimit::Voltage { drive: drive as u8 }, volts)
        }
    };
    Reason::ApproachUnsafe {
        ms: (v.t_s * 1e3).round() as u32,
        limit,
        milli: (value * 1e3).round() as u32, // saturates (an infinite cond(A))
    }
}

impl Bridge {
    /// The runtime reports that this cycle woke `late_ns` late, more than a whole period: a
    /// stall of the host, not of the daemon. Counted; beyond `safety.stall_limit_ms` it
    /// safe-stops this cycle. Real-time safe.
    pub fn note_stall(&mut self, late_ns: u64) {
        self.stats.stalls += 1;
        self.stats.longest_stall_us = self.stats.longest_stall_us.max(late_ns / 1000);
        if late_ns as f64 > self.cfg.safety.stall_limit_ms * 1e6 {
            self.notices.stall_ms = Some((late_ns / 1_000_000) as u32);
        }
    }

    /// The recording failed and `record.on_failure` is `safe-stop`: safe-stop this cycle.
    /// Real-time safe.
    pub fn note_record_failure(&mut self) {
        self.notices.record_failure = true;
    }

    /// The runtime reports an overrun (computation beyond the period) in cycle `k`.
    /// Real-time safe.
    pub fn note_overrun(&mut self) {
        if self.overruns.event(self.k) {
            self.notices.overruns = true;
        }
    }

    /// The runtime reports when this cycle's command left (CLOCK_MONOTONIC ns), so that the
    /// next cycle can tell a drive that did not answer from a loop that left it no time to.
    /// Real-time safe.
    pub fn note_sent(&mut self, t_ns: u64) {
        self.cmd_sent_ns = t_ns;
    }

    /// One control cycle at `now_ns` (CLOCK_MONOTONIC), in stages: drain the bus, assess
    /// the drives, estimate the pose, let the supervisor decide, control (Running and
    /// Stopping), command, account. With `wait` (lockstep) it first waits up to that long
    /// for the answers to the last command; otherwise it drains what has arrived. `sink`
    /// receives frame and event records. Real-time safe.
    pub fn cycle(
        &mut self,
        now_ns: u64,
        bus: &mut dyn Bus,
        wait: Option<Duration>,
        sink: &mut impl FnMut(Record),
    ) -> CycleRecord {
        self.drain(bus, wait, sink);
        let mut rec = CycleRecord {
            k: self.k,
            t_ns: now_ns,
            ..CycleRecord::default()
        };
        let mut found = self.assess_drives(now_ns, wait.is_none(), &mut rec);
        self.notices.take_into(&mut found);
        let q1_meas =
            Vector4::from_fn(|i, _| (self.drives[i].counts as f64 + 0.5) * self.rad_per_count);
        let estimate_ok = self.estimate(&q1_meas, &mut found);
        self.record_estimate(&mut rec);
        self.decide(found, estimate_ok, now_ns, bus, sink);
        let (currents, apply) = if self.in_motion() {
            self.control(&q1_meas, &mut rec, now_ns, bus, sink)
        } else {
            (Vector4::zeros(), false)
        };
        self.command(currents, apply, now_ns, bus, sink);
        rec.state = self.state;
        rec.u = self.u.into();
        rec.i_cmd = if apply { currents.into() } else { [0.0; 4] };
        rec.h = self.control.out.h.into();
        rec.sum = self.control.out.sum.into();
        rec.unproductive = self.control.out.unproductive.into();
        rec.cost = self.control.out.cost;
        self.stats.cycles += 1;
        self.k += 1;
        self.last_record = rec;
        rec
    }

    /// Running or Stopping: the states that command currents.
    fn in_motion(&self) -> bool {
        matches!(self.state, SafetyState::Running | SafetyState::Stopping)
    }

    /// The drain: every frame that has arrived (wall clock), or (lockstep) up to `wait` for
    /// the answers to the last command; then the profile decides what it held back.
    fn drain(&mut self, bus: &mut dyn Bus, wait: Option<Duration>, sink: &mut impl FnMut(Record)) {
        for d in &mut self.drives {
            d.fresh = false;
        }
        match wait {
            Some(w) if self.k > 0 => self.wait_for_answers(bus, w, sink),
            _ => {
                while let Ok(Some(r)) = bus.recv(Duration::ZERO) {
                    self.take(r, sink);
                }
            }
        }
        self.stats.rx_dropped = bus.rx_dropped();
        self.profile.end_drain(
            &mut self.drives,
            Wire {
                k: self.k,
                stats: &mut self.stats,
                e2e_burst: &mut self.notices.e2e_burst,
            },
        );
    }

    /// Lockstep: reads until every drive answered or `w` has passed. With the kernel's SYNC
    /// the bus paces the cycles: the drives that have not answered by the second SYNC read
    /// in this wait had a whole SYNC period, and are missing; what follows that SYNC is the
    /// next cycle's. (The loop's own SYNC is never read back: `sync` stays None and nothing
    /// changes.)
    fn wait_for_answers(&mut self, bus: &mut dyn Bus, w: Duration, sink: &mut impl FnMut(Record)) {
        let deadline = quartet_rt::clock::monotonic_ns() + w.as_nanos() as u64;
        let mut sync = self.profile.sync_seen_ns();
        let mut syncs = 0;
        while !self.drives.iter().all(|d| d.fresh) && syncs < 2 {
            let now = quartet_rt::clock::monotonic_ns();
            if now >= deadline {
                break;
            }
            match bus.recv(Duration::from_nanos(deadline - now)) {
                Ok(Some(r)) => self.take(r, sink),
                Ok(None) | Err(_) => break,
            }
            let seen = self.profile.sync_seen_ns();
            if seen != sync {
                (sync, syncs) = (seen, syncs + 1);
            }
        }
        // The rest of this period: up to and with the next SYNC.
        if syncs < 2 {
            while let Ok(Some(r)) = bus.recv(Duration::ZERO) {
                self.take(r, sink);
                if self.profile.sync_seen_ns() != sync {
                    break;
                }
            }
        }
    }

    /// Freshness, faults and alarms of every drive, counted and recorded; what they trigger.
    /// While enabling nothing moves (zero current): silent or faulted drives get ClearFault
    /// and Enable again until the enable timeout, which then names them. `paced`: the loop
    /// runs on the clock (not lockstep).
    fn assess_drives(&mut self, now_ns: u64, paced: bool, rec: &mut CycleRecord) -> Found {
        let in_motion = self.in_motion();
        // An answer missing after less than half a period since the command left is the
        // loop's own lateness (a stall of the host), not the drive's silence: counted apart.
        // The safety rule counts every missing answer all the same.
        let no_time_to_answer = paced
            && self.cmd_sent_ns > 0
            && (now_ns.saturating_sub(self.cmd_sent_ns) as f64) < 0.5 * self.period * 1e9;
        let s = &self.cfg.safety;
        let mut found = Found::default();
        for (i, d) in self.drives.iter_mut().enumerate() {
            if d.fresh {
                d.missing = 0;
            } else if self.k > 0 && self.state != SafetyState::Stopped {
                d.missing += 1;
                self.stats.feedback_missing[i] += 1;
                if no_time_to_answer {
                    self.stats.feedback_missing_after_stall[i] += 1;
                }
            }
            let drive = i as u8 + 1;
            let trouble = triggers::drive_trouble(d, drive, self.state, s.feedback_missing_cycles);
            if let Some(why) = trouble {
                found.drive(why, in_motion);
            }
            if let Some(why) = triggers::overcurrent(d, drive, s.current_limit_a) {
                found.trigger(why);
            }
            rec.fb_counts_raw[i] = d.counts_raw;
            rec.fb_counts[i] = d.counts;
            rec.fb_current[i] = d.current_a;
            rec.fb_status[i] = d.flags.bits();
            rec.fb_fresh[i] = d.fresh;
            rec.fb_age_ns[i] = if d.rx_ns > 0 {
                now_ns.saturating_sub(d.rx_ns)
            } else {
                u64::MAX
            };
        }
        found
    }

    /// The pose estimate from the drive angles `q1_meas` (rad), once every drive has given
    /// a first position; a failure is a trigger. True: the estimate is valid.
    fn estimate(&mut self, q1_meas: &Vector4<f64>, found: &mut Found) -> bool {
        if !self.drives.iter().all(|d| d.started) {
            return false;
        }
        let ok = self
            .control
            .estimate(&self.nominal, q1_meas, &self.u)
            .is_ok();
        if !ok {
            found.trigger(Reason::Workspace(WorkspaceCause::Estimate));
        }
        ok
    }

    /// The estimate and the reference as they stand before the controller runs (the
    /// reference at the trajectory's start outside motion).
    fn record_estimate(&self, rec: &mut CycleRecord) {
        let t = if self.in_motion() {
            self.traj_time()
        } else {
            0.0
        };
        rec.x_ref = self.traj.sample(t).x.into();
        rec.t_run_s = if self.state == SafetyState::Running {
            self.k.saturating_sub(self.k_run0) as f64 * self.period
        } else {
            0.0
        };
        rec.x_est = self.control.est.pose().into();
        rec.xdot_est = self.control.est.velocity().into();
    }

    /// The supervisor's decision before the controller runs, carried out; while enabling,
    /// the profile's next frames towards enabled.
    fn decide(
        &mut self,
        mut found: Found,
        estimate_ok: bool,
        now_ns: u64,
        bus: &mut dyn Bus,
        sink: &mut impl FnMut(Record),
    ) {
        if self.state == SafetyState::Enabling {
            if let Some(why) = triggers::enable_timeout(&self.drives) {
                found.enabling_trouble.get_or_insert(why);
            }
        }
        let inputs = Inputs {
            trigger: found.trigger,
            enabling_trouble: found.enabling_trouble,
            drives_ready: self.drives.iter().all(triggers::ready) && estimate_ok,
            stop_requested: self.stop_requested,
            state_age_s: now_ns.saturating_sub(self.t_state_ns) as f64 * 1e-9,
            state_cycles: self.k - self.k_state,
        };
        let d = supervisor::before_control(
            self.state,
            self.reason,
            &inputs,
            self.cfg.safety.enable_timeout_s,
        );
        self.carry_out(&d, bus, now_ns, sink);
        if self.state == SafetyState::Enabling {
            let frames = self.profile.enabling();
            self.send_all(bus, &frames, now_ns, sink);
        }
    }

    /// Running or Stopping: the start-up approach's check, the reference, the control step
    /// and the path clock, the currents within their limit, and the supervisor's decision on
    /// how it went. Returns the currents (A) and whether to apply them.
    fn control(
        &mut self,
        q1_meas: &Vector4<f64>,
        rec: &mut CycleRecord,
        now_ns: u64,
        bus: &mut dyn Bus,
        sink: &mut impl FnMut(Record),
    ) -> (Vector4<f64>, bool) {
        let preflight = self.preflight_step();
        let t_traj = self.traj_time();
        if self.k_motion0.is_none()
            && self.state == SafetyState::Running
            && self.preflight.is_none()
            && t_traj >= self.traj.approach_s()
        {
            self.k_motion0 = Some(self.k);
        }
        let x_ref = self.traj.sample(t_traj).x;
        self.x_ref_last = x_ref;
        rec.x_ref = x_ref.into();
        rec.t_run_s = (self.k - self.k_run0) as f64 * self.period;
        let step = preflight.and_then(|()| self.control_step(t_traj, q1_meas, rec));
        rec.path_lag_s = self.control.advance_path();
        let (outcome, currents, apply) = match step {
            Ok(()) => self.actuate(&x_ref),
            Err(why) => (Outcome::Failed(why), Vector4::zeros(), false),
        };
        let d = supervisor::after_control(self.state, outcome);
        self.carry_out(&d, bus, now_ns, sink);
        (currents, apply)
    }

    /// The controller's torques as currents (A) within the current limit, scaled by a
    /// graceful stop's ramp; anti-windup where the limit cut them; then the motion judged
    /// (path lag, tracking error) and a Running cycle added to the totals.
    fn actuate(&mut self, x_ref: &Pose) -> (Outcome, Vector4<f64>, bool) {
        let limit_a = self.cfg.safety.current_limit_a;
        let scale = if self.state == SafetyState::Stopping {
            let r = self.cfg.safety.ramp_down_s;
            if r > 0.0 {
                (1.0 - (self.k - self.k_state) as f64 * self.period / r).max(0.0)
            } else {
                0.0
            }
        } else {
            1.0
        };
        let asked = self.control.out.u / self.torque_per_amp * scale;
        // Anti-windup where the limit cut them. A graceful stop's ramp is not a limit: it
        // leaves the controller alone (as recordings made before replay it).
        let currents = self
            .control
            .limit(&asked, limit_a, self.torque_per_amp, scale == 1.0);
        let e = (x_ref - self.control.est.pose()).fixed_rows::<2>(0).norm();
        let lag = self.control.path.as_ref().map_or(0.0, PathClock::lag);
        let s = &self.cfg.safety;
        if lag > s.max_path_lag_s {
            // Time scaling could not bring the drives within reach: the motion cannot be
            // followed even slowed (a blocked robot).
            let why = Reason::PathLag {
                ms: (lag * 1e3) as u32,
            };
            return (Outcome::Failed(why), Vector4::zeros(), false);
        }
        if e > s.max_tracking_error_mm * 1e-3 {
            return (Outcome::TrackingError, Vector4::zeros(), false);
        }
        if self.state == SafetyState::Running {
            self.totals
                .add(e, &(currents * self.torque_per_amp), self.period);
        }
        let ramped_down = self.state == SafetyState::Stopping && scale == 0.0;
        (Outcome::Applied { ramped_down }, currents, !ramped_down)
    }

    /// The command frame: never beyond the current limit, zero unless applying; none once
    /// stopped.
    fn command(
        &mut self,
        currents: Vector4<f64>,
        apply: bool,
        now_ns: u64,
        bus: &mut dyn Bus,
        sink: &mut impl FnMut(Record),
    ) {
        self.u = if apply {
            currents * self.torque_per_amp
        } else {
            Vector4::zeros()
        };
        if self.state != SafetyState::Stopped {
            let limit_a = self.cfg.safety.current_limit_a;
            let i_a = std::array::from_fn(|i| currents[i].clamp(-limit_a, limit_a));
            let frames = self.profile.command(i_a, apply);
            self.send_all(bus, &frames, now_ns, sink);
        }
    }

    /// While a start-up approach is being checked: the next `PREFLIGHT_SAMPLES` of its
    /// 1 ms samples against the limits of `quartet check-trajectory`, the reference held
    /// at its start (the pose found) meanwhile. Err: the first sample beyond a limit, and
    /// the approach never begins. Real-time safe (allocation-free, bounded work).
    fn preflight_step(&mut self) -> Result<(), Reason> {
        let Some(from) = self.preflight else {
            return Ok(());
        };
        self.restart_trajectory();
        if self.state != SafetyState::Running {
            return Ok(()); // stopping: the reference holds; the approach never begins
        }
        let end = self.traj.approach_s();
        let to = (from + (PREFLIGHT_SAMPLES - 1) as f64 * self.period).min(end);
        let mut report = Report::default();
        check_span(
            &self.nominal,
            &self.traj,
            &self.limits,
            from,
            to,
            &mut report,
        )
        .map_err(|v| approach_unsafe(&v))?;
        self.preflight = (to < end).then_some(to + self.period);
        Ok(())
    }

    /// The control step at path time `t_traj` (s): Err with the recorded reason where the
    /// estimate has no kinematic solution or is too near a singularity, the reference has
    /// no drive angles, or the controller fails.
    fn control_step(
        &mut self,
        t_traj: f64,
        q1_meas: &Vector4<f64>,
        rec: &mut CycleRecord,
    ) -> Result<(), Reason> {
        let limits = &self.limits;
        // Near a singularity: raw cond(A) (N and N m mixed: its number is the units') and the
        // unit-consistent cond(D A) of check-trajectory, D = diag(1, 1, 1/platform radius).
        let admit = |a: &nalgebra::Matrix3x4<f64>| within_conditioning(a, limits);
        let followed = self
            .control
            .step(&self.nominal, &self.traj, t_traj, q1_meas, admit)
            .map_err(|e| match e {
                // Running needs an estimate, so there is one.
                StepError::NoEstimate => Reason::Workspace(WorkspaceCause::Estimate),
                StepError::Estimate(e) => workspace(e),
                StepError::Refused(e) => conditioning(e),
                StepError::Reference(_) => Reason::Workspace(WorkspaceCause::Reference),
                StepError::Control(_) => Reason::ControllerError,
            })?;
        rec.q1_err = (followed.q1_ref - q1_meas).into();
        Ok(())
    }
}

/// The recorded reason of an input matrix beyond the conditioning bounds.
fn conditioning(e: Exceeded) -> Reason {
    Reason::Workspace(match e {
        Exceeded::ScaledCondition { value, .. } => WorkspaceCause::ScaledCondition {
            milli: (value * 1e3).round() as u32,
        },
        Exceeded::Condition { value, .. } => WorkspaceCause::Condition {
            x10: (value * 10.0).round() as u32, // saturates: an infinite cond(A)
        },
        _ => WorkspaceCause::Condition { x10: u32::MAX }, // conditioning gives no other
    })
}
