//! The real-time loop: a dedicated thread paced by absolute-time sleeps on CLOCK_MONOTONIC
//! (`clock_nanosleep` TIMER_ABSTIME), SCHED_FIFO and `mlockall` when permitted, optional CPU
//! pinning; deadline monitoring per cycle (wake-up lateness, compute time, feedback age)
//! into histograms; overruns skip the missed periods instead of bursting to catch up. No
//! allocation, locks, logging or blocking I/O inside the loop.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use quartet_can::transport::Bus;
use quartet_rt::clock::monotonic_ns;
use quartet_rt::{wait_until, Histogram};

use super::bridge::Bridge;
use super::config::LoopConfig;
use super::operator::command::{Command, LoopEnd};
use super::safety::SafetyState;
use super::spsc::Producer;
use quartet_record::{Record, SummaryRecord};

/// How cycles are paced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pacing {
    /// On the wall clock, one cycle per period.
    Realtime,
    /// As fast as the drives answer: each cycle waits up to `wait` for the answers to the
    /// last command (against a lockstep plant).
    Lockstep {
        /// Longest wait for the four answers.
        wait: Duration,
    },
}

/// Deadline statistics of a run.
pub struct LoopStats {
    /// Wake-up lateness (ns).
    pub lateness: Histogram,
    /// Wake-up to command sent (ns).
    pub compute: Histogram,
    /// Feedback age at wake-up, all drives (ns).
    pub feedback_age: Histogram,
    /// Wake-ups later than the configured threshold.
    pub late_wakeups: u64,
    /// Cycles that missed their deadline (late wake-up beyond a period or compute beyond
    /// the period); only the latter count towards `safety.overrun_limit`.
    pub overruns: u64,
    /// Periods skipped after overruns.
    pub skipped_periods: u64,
    /// Records the recorder ring dropped.
    pub records_dropped: u64,
    /// With the kernel's SYNC: how far each wake-up's target was from where the SYNC
    /// read back puts it, before the correction (ns, absolute).
    pub sync_phase_error: Histogram,
    /// Wall time of the run (s).
    pub wall_s: f64,
}

impl LoopStats {
    /// A cycle's lateness, compute time and the feedback ages of the drives that answered.
    fn account(&mut self, rec: &quartet_record::CycleRecord) {
        self.lateness.record(rec.lateness_ns.max(0) as u64);
        self.compute.record(rec.compute_ns);
        for (age, fresh) in rec.fb_age_ns.iter().zip(&rec.fb_fresh) {
            if *fresh {
                self.feedback_age.record(*age);
            }
        }
    }

    /// Empty statistics (allocates the histograms once).
    pub fn new() -> Self {
        LoopStats {
            lateness: Histogram::new(),
            compute: Histogram::new(),
            feedback_age: Histogram::new(),
            late_wakeups: 0,
            overruns: 0,
            skipped_periods: 0,
            records_dropped: 0,
            sync_phase_error: Histogram::new(),
            wall_s: 0.0,
        }
    }
}

impl Default for LoopStats {
    fn default() -> Self {
        Self::new()
    }
}

/// What the loop shares with the outside while it runs (for a progress line).
#[derive(Default)]
pub struct Progress {
    /// Cycles done.
    pub cycles: AtomicU64,
    /// Safety state as its index.
    pub state: AtomicU64,
    /// Time in Running (µs).
    pub run_time_us: AtomicU64,
    /// Last observed position error (µm).
    pub error_um: AtomicU64,
    /// Overruns so far.
    pub overruns: AtomicU64,
    /// Time in the current trajectory (µs) …
    pub traj_time_us: AtomicU64,
    /// … and its end, approach included (µs): moving while below it.
    pub traj_end_us: AtomicU64,
    /// The last reference pose (x m, y m, ψ rad as f64 bits): where a new motion starts.
    pub x_ref: [AtomicU64; 3],
    /// The recording failed and the run is to safe-stop (`record.on_failure`): set by the
    /// recorder thread, read by the loop every cycle.
    pub record_failed: AtomicBool,
}

impl Progress {
    /// What cycle `k` leaves for the other threads: its count, state, times, the observed
    /// position error of its record `rec`, the overruns so far, the reference.
    fn publish(&self, k: u64, bridge: &Bridge, rec: &quartet_record::CycleRecord, overruns: u64) {
        self.cycles.store(k + 1, Ordering::Relaxed);
        self.state
            .store(state_index(bridge.state()), Ordering::Relaxed);
        self.run_time_us
            .store((bridge.run_time() * 1e6) as u64, Ordering::Relaxed);
        let e =
            ((rec.x_ref[0] - rec.x_est[0]).powi(2) + (rec.x_ref[1] - rec.x_est[1]).powi(2)).sqrt();
        self.error_um.store((e * 1e6) as u64, Ordering::Relaxed);
        self.overruns.store(overruns, Ordering::Relaxed);
        self.traj_time_us
            .store((bridge.traj_time() * 1e6) as u64, Ordering::Relaxed);
        self.traj_end_us.store(
            (bridge.trajectory().end_time() * 1e6) as u64,
            Ordering::Relaxed,
        );
        for (a, v) in self.x_ref.iter().zip(rec.x_ref) {
            a.store(v.to_bits(), Ordering::Relaxed);
        }
    }

    /// The last reference pose.
    pub fn x_ref(&self) -> quartet_model::kinematics::Pose {
        let v = |i: usize| f64::from_bits(self.x_ref[i].load(Ordering::Relaxed));
        quartet_model::kinematics::Pose::new(v(0), v(1), v(2))
    }
}

fn state_index(s: SafetyState) -> u64 {
    s as u64 // the index of SafetyState::ALL
}

/// The state for a progress index.
pub fn state_of(i: u64) -> SafetyState {
    SafetyState::ALL[(i as usize).min(SafetyState::ALL.len() - 1)]
}

/// Free ring slots a lockstep cycle waits for: more than one cycle ever records.
const LOCKSTEP_RECORD_MARGIN: usize = 1024;

/// How long a lockstep loop waits for a recorder that makes no progress.
pub const RECORDER_STALL: Duration = Duration::from_secs(5);

/// The loop's clock follows the kernel's SYNC by at most this much per cycle (a slew, not
/// a jump: one bad receive stamp moves a wake-up by no more, and the deadline statistics
/// keep their meaning), as a fraction of the period: from the worst phase (half a period)
/// to the SYNC's in 8 cycles.
pub const REPHASE_MAX_STEP: u64 = 16;

/// How far (ns) a wake-up at `next` is from its place `phase_ns` after a SYNC on the grid
/// `sync_ns + m · period`, wrapped to ± half a period. Positive: the loop is late on the
/// grid.
pub fn sync_phase_error(next: u64, sync_ns: u64, phase_ns: u64, period: u64) -> i64 {
    let p = period.max(1) as i128;
    let e = (next as i128 - (sync_ns as i128 + phase_ns as i128)).rem_euclid(p);
    (if e > p / 2 { e - p } else { e }) as i64
}

/// The step (ns) by which the loop's clock moves towards the SYNC's grid: the phase error,
/// at most `period / REPHASE_MAX_STEP` either way.
pub fn rephase_step(error_ns: i64, period: u64) -> i64 {
    let max = (period / REPHASE_MAX_STEP) as i64;
    error_ns.clamp(-max, max)
}

/// Drives stepped in the loop's own thread (lockstep only): after each cycle's commands one
/// call lets them take what the bus brought and answer, so that a lockstep run uses one core,
/// not two handing each cycle to each other. The frames still cross the bus and its codec.
pub trait InLoopDrives: Send {
    /// Take the frames on the bus, answer them, and let a period pass at a SYNC.
    fn step(&mut self);
    /// Back to what they are (the caller's type), once the run has ended.
    fn into_any(self: Box<Self>) -> Box<dyn std::any::Any + Send>;
}

/// Runs cycles until the bridge reaches Stopped. `stop` (a signal) or `duration_s` of the
/// motion (from its start, past the start-up approach) ask for a graceful stop. Real-time safe inside the loop.
#[allow(clippy::too_many_arguments)]
pub fn run_loop(
    bridge: &mut Bridge,
    bus: &mut dyn Bus,
    pacing: Pacing,
    cfg: &LoopConfig,
    stop: &AtomicBool,
    duration_s: Option<f64>,
    records: &mut Producer<Record>,
    stats: &mut LoopStats,
    progress: &Progress,
    mut operator: Option<&mut LoopEnd>,
    mut drives: Option<&mut dyn InLoopDrives>,
) {
    let period = cfg.period_us * 1000;
    let t0 = monotonic_ns();
    let mut start = t0 + period;
    let mut k: u64 = 0;
    loop {
        let (wake, lateness, mut overrun) = match pacing {
            Pacing::Realtime => wake_on_time(cfg, start, &mut k, stats, bridge),
            Pacing::Lockstep { .. } => {
                wait_for_recorder(records);
                (monotonic_ns(), 0, false)
            }
        };
        let wait = match pacing {
            Pacing::Lockstep { wait } => Some(wait),
            Pacing::Realtime => None,
        };
        take_requests(bridge, stop, duration_s, progress, operator.as_deref_mut());
        let mut rec = bridge.cycle(wake, bus, wait, &mut |r| {
            records.push(r);
        });
        let done = monotonic_ns();
        if let (Pacing::Lockstep { .. }, Some(d)) = (pacing, drives.as_deref_mut()) {
            d.step(); // after the compute is timed: the drives' time is not the loop's
        }
        bridge.note_sent(done);
        let compute = done - wake;
        if pacing == Pacing::Realtime && compute > period {
            overrun = true;
            bridge.note_overrun();
        }
        if overrun {
            stats.overruns += 1;
        }
        rec.lateness_ns = lateness;
        rec.compute_ns = compute;
        rec.overrun = overrun;
        stats.account(&rec);
        records.push(Record::Cycle(rec));
        progress.publish(k, bridge, &rec, stats.overruns);
        if bridge.state() == SafetyState::Stopped {
            break;
        }
        k += 1;
        // The kernel's SYNC paces the bus: the next wake-up moves towards its place in the
        // SYNC period (lockstep cycles are paced by the drives' answers to it already).
        if let (Pacing::Realtime, Some((sync_ns, phase))) = (pacing, bridge.sync_grid()) {
            let phase_ns = (phase * period as f64) as u64;
            let e = sync_phase_error(start + k * period, sync_ns, phase_ns, period);
            stats.sync_phase_error.record(e.unsigned_abs());
            start = start.saturating_add_signed(-rephase_step(e, period));
        }
    }
    stats.records_dropped = records.dropped();
    records.push(Record::Summary(SummaryRecord {
        t_ns: monotonic_ns(),
        bridge: bridge.stats,
        state: bridge.state(),
        reason: bridge.reason(),
        late_wakeups: stats.late_wakeups,
        overruns: stats.overruns,
        skipped_periods: stats.skipped_periods,
        records_dropped: stats.records_dropped,
        controllers: bridge.controllers.spans(),
        motion_from_cycle: bridge.motion_start_cycle(),
    }));
    stats.wall_s = (monotonic_ns() - t0) as f64 * 1e-9;
}

/// On the wall clock: sleeps until period `k` after `start` (ns); returns the wake-up (ns),
/// its lateness (ns) and whether whole periods were missed. Those are skipped (`k` moves on),
/// never burst through to catch up: a stall of the host (the bare loop sees them too),
/// counted and bounded by `safety.stall_limit_ms`, not charged to the overrun budget, which
/// is the daemon's own computation's.
fn wake_on_time(
    cfg: &LoopConfig,
    start: u64,
    k: &mut u64,
    stats: &mut LoopStats,
    bridge: &mut Bridge,
) -> (u64, i64, bool) {
    let period = cfg.period_us * 1000;
    let target = start + *k * period;
    let wake = wait_until(target, cfg.spin_us * 1000);
    let lateness = wake as i64 - target as i64;
    let mut missed = false;
    if lateness > period as i64 {
        let now_k = (wake - start) / period;
        stats.skipped_periods += now_k - *k;
        *k = now_k;
        missed = true;
        bridge.note_stall(lateness as u64);
    }
    if lateness > (cfg.late_wakeup_us * 1000) as i64 {
        stats.late_wakeups += 1;
    }
    (wake, lateness, missed)
}

/// Lockstep: nothing is real-time here, so the loop lets the recorder catch up rather than
/// drop records (a long lockstep run must stay replayable), but never waits on a recorder
/// that is gone or makes no progress for [`RECORDER_STALL`]: then the records drop, counted.
fn wait_for_recorder(records: &Producer<Record>) {
    let mut free = records.free();
    let mut since = std::time::Instant::now();
    while free < LOCKSTEP_RECORD_MARGIN
        && !records.is_abandoned()
        && since.elapsed() < RECORDER_STALL
    {
        std::thread::sleep(Duration::from_micros(200));
        let now_free = records.free();
        if now_free != free {
            (free, since) = (now_free, std::time::Instant::now());
        }
    }
}

/// What reaches the bridge from outside before a cycle: a stop (signal or `duration_s` of
/// the motion, the start-up approach not counted), a failed recording, and at most one operator request (wait-free pops and
/// pushes; what it replaced goes back to be freed outside the loop). The flags are read
/// with acquire: what the operator's thread sent before it set one (the request's note) is
/// in its channel by then, as the command ring's pop orders a command's.
fn take_requests(
    bridge: &mut Bridge,
    stop: &AtomicBool,
    duration_s: Option<f64>,
    progress: &Progress,
    operator: Option<&mut LoopEnd>,
) {
    if stop.load(Ordering::Acquire) || duration_s.is_some_and(|d| bridge.motion_time() >= d) {
        bridge.request_stop();
    }
    if progress.record_failed.swap(false, Ordering::Relaxed) {
        bridge.note_record_failure();
    }
    if let Some(op) = operator {
        if op.safe_stop.swap(false, Ordering::Acquire) {
            bridge.operate(&mut Command::SafeStop);
        }
        if let Ok(mut cmd) = op.commands.pop() {
            bridge.operate(&mut cmd);
            if let Err(rtrb::PushError::Full(cmd)) = op.retired.push(cmd) {
                std::mem::forget(cmd); // never freed here; the ring is sized not to fill
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 1_000_000; // 1 ms

    #[test]
    fn the_phase_error_is_the_distance_to_the_sync_grid_wrapped_to_half_a_period() {
        // SYNCs at 10 ms + m ms; the loop wants to wake 750 µs after each.
        let sync = 10 * P;
        let phase = 750_000;
        assert_eq!(sync_phase_error(sync + phase, sync, phase, P), 0);
        assert_eq!(sync_phase_error(sync + 7 * P + phase, sync, phase, P), 0);
        // 100 µs late, 100 µs early, on any SYNC of the grid, before or after the one seen.
        assert_eq!(
            sync_phase_error(sync + 3 * P + 850_000, sync, phase, P),
            100_000
        );
        assert_eq!(
            sync_phase_error(sync + 3 * P + 650_000, sync, phase, P),
            -100_000
        );
        assert_eq!(
            sync_phase_error(sync - 2 * P + 650_000, sync, phase, P),
            -100_000
        );
        // 600 µs late is 400 µs early: the nearer way round.
        assert_eq!(sync_phase_error(sync + 1_350_000, sync, phase, P), -400_000);
        assert_eq!(
            sync_phase_error(sync + phase + P / 2, sync, phase, P),
            500_000
        );
    }

    #[test]
    fn the_loop_reaches_the_sync_phase_in_eight_cycles_and_holds_it() {
        let (sync, phase) = (0u64, 750_000u64);
        // The worst start: half a period off. 62.5 µs per cycle at most.
        let mut start = 20 * P + phase + P / 2;
        let mut errors = vec![];
        for k in 0..12u64 {
            let e = sync_phase_error(start + k * P, sync, phase, P);
            errors.push(e);
            start = start.saturating_add_signed(-rephase_step(e, P));
        }
        assert_eq!(errors[0], 500_000);
        assert_eq!(errors[1], 437_500);
        assert_eq!(errors[7], 62_500);
        assert!(errors[8..].iter().all(|e| *e == 0), "{errors:?}");
        // One stamp 3 ms off (a preempted read) moves the clock by one step only.
        assert_eq!(rephase_step(3_000_000, P), 62_500);
        assert_eq!(rephase_step(-3_000_000, P), -62_500);
    }
}
