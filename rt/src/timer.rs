//! The bare timer loop: a thread that only sleeps to absolute 1 kHz deadlines (or any
//! period) with the daemon's scheduling and records how late it wakes, like `cyclictest -m
//! -p 80 -i 1000`. It is the host's floor: the daemon's loop cannot be more punctual than
//! this, so its figures are reported as ratios to this loop's, measured in the same
//! invocation.

use crate::clock::monotonic_ns;

use crate::histogram::Histogram;
use crate::sched::{current_policy, make_realtime, wait_until, RtRequest};

/// What to measure.
#[derive(Clone, Copy, Debug)]
pub struct TimerConfig {
    /// The period (ns).
    pub period_ns: u64,
    /// How long (ns).
    pub duration_ns: u64,
    /// The scheduling the loop asks for (the daemon's).
    pub rt: RtRequest,
    /// Busy-wait this long before each period instead of sleeping into it (ns; the
    /// daemon's `loop.spin_us`).
    pub spin_ns: u64,
}

/// The longest measurement (s): the per-second record is allocated before the loop starts.
pub const MAX_SECONDS: u64 = 24 * 3600;

/// What the bare loop saw.
#[derive(Clone)]
pub struct TimerReport {
    /// The period (ns).
    pub period_ns: u64,
    /// Wake-up lateness (ns), one value per wake-up.
    pub lateness: Histogram,
    /// Wake-ups later than one whole period (a stall of the host).
    pub late_periods: u64,
    /// Periods skipped after those (the loop never bursts to catch up).
    pub skipped_periods: u64,
    /// The largest lateness within each second of the run (ns).
    pub worst_per_second_ns: Vec<u64>,
    /// What the loop was not permitted (it then ran with what it had).
    pub warnings: Vec<String>,
    /// The scheduling policy and priority the loop ran with.
    pub policy: (i32, i32),
    /// How long the work of [`measure_with`] took after each wake-up (ns); None without.
    pub work: Option<Histogram>,
}

impl TimerReport {
    /// The seconds of the run (from 0) in which a wake-up came more than a period late.
    pub fn stall_seconds(&self) -> Vec<usize> {
        let p = self.period_ns;
        (self.worst_per_second_ns.iter().enumerate())
            .filter(|(_, w)| **w > p)
            .map(|(s, _)| s)
            .collect()
    }

    /// Whether the loop ran with SCHED_FIFO.
    pub fn was_realtime(&self) -> bool {
        self.policy.0 == libc::SCHED_FIFO
    }
}

/// A fixed computation the loop times after each wake-up: the floor of a loop's compute
/// on this host, as the bare loop is the floor of its wake-ups.
pub type Work = Box<dyn FnMut() + Send>;

/// Runs the bare loop on a thread of its own (the caller's scheduling is untouched) and
/// returns what it saw. Takes `duration_ns` (at most [`MAX_SECONDS`]).
pub fn measure(cfg: &TimerConfig) -> std::io::Result<TimerReport> {
    measure_with(cfg, None)
}

/// As [`measure`], and after each wake-up runs `work` and records how long it took. The
/// work's own allocations, if any, are its business; the loop's are made before it starts.
pub fn measure_with(cfg: &TimerConfig, work: Option<Work>) -> std::io::Result<TimerReport> {
    let cfg = *cfg;
    let mut work = work;
    let period = cfg.period_ns.max(1);
    let duration = cfg.duration_ns.min(MAX_SECONDS * 1_000_000_000);
    std::thread::Builder::new()
        .name("quartet-timer".into())
        .spawn(move || {
            let warnings = make_realtime(&cfg.rt);
            let policy = current_policy();
            let mut lateness = Histogram::new();
            let mut took = work.as_ref().map(|_| Histogram::new());
            let seconds = duration.div_ceil(1_000_000_000) as usize;
            let mut worst = vec![0u64; seconds.max(1)];
            let (mut late_periods, mut skipped) = (0, 0);
            let start = monotonic_ns() + period;
            let periods = duration / period;
            let mut k = 0;
            while k < periods {
                let target = start + k * period;
                let now = wait_until(target, cfg.spin_ns);
                let late = now.saturating_sub(target);
                lateness.record(late);
                if let (Some(w), Some(h)) = (work.as_mut(), took.as_mut()) {
                    w();
                    h.record(monotonic_ns() - now);
                }
                let s = (((k * period) / 1_000_000_000) as usize).min(worst.len() - 1);
                worst[s] = worst[s].max(late);
                if late > period {
                    late_periods += 1;
                    let now_k = ((now - start) / period).min(periods - 1);
                    skipped += now_k - k;
                    k = now_k;
                }
                k += 1;
            }
            TimerReport {
                period_ns: period,
                lateness,
                late_periods,
                skipped_periods: skipped,
                worst_per_second_ns: worst,
                warnings,
                policy,
                work: took,
            }
        })?
        .join()
        .map_err(|_| std::io::Error::other("the timer thread panicked"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_period_is_either_measured_or_skipped() {
        let r = measure(&TimerConfig {
            period_ns: 1_000_000,
            duration_ns: 300_000_000,
            rt: RtRequest {
                priority: 80,
                cpu: None,
                lock_memory: false,
            },
            spin_ns: 0,
        })
        .unwrap();
        // 300 periods: each one woke (once) or was skipped after a late wake-up.
        assert_eq!(r.lateness.len() + r.skipped_periods, 300);
        assert!(r.late_periods <= r.lateness.len());
        assert_eq!(r.worst_per_second_ns.len(), 1);
        assert_eq!(r.worst_per_second_ns[0], r.lateness.max());
        assert_eq!(
            r.stall_seconds().is_empty(),
            r.late_periods == 0,
            "a stall second is a second with a wake-up later than a period"
        );
        // Whether SCHED_FIFO was granted or not, the report says which, with a warning.
        assert_eq!(r.was_realtime(), r.warnings.is_empty(), "{:?}", r.warnings);
        assert!(r.work.is_none());
    }

    #[test]
    fn the_work_is_timed_once_per_wake_up() {
        let spin = Box::new(|| {
            let t = monotonic_ns();
            while monotonic_ns() - t < 200_000 {}
        });
        let cfg = TimerConfig {
            period_ns: 1_000_000,
            duration_ns: 100_000_000,
            rt: RtRequest {
                priority: 80,
                cpu: None,
                lock_memory: false,
            },
            spin_ns: 100_000,
        };
        let r = measure_with(&cfg, Some(spin)).unwrap();
        let w = r.work.expect("timed");
        assert_eq!(w.len(), r.lateness.len(), "once per wake-up");
        // 200 µs of spinning takes at least that (and is reported in whole ns).
        assert!(w.quantile(0.0) >= 200_000, "{}", w.quantile(0.0));
    }
}
