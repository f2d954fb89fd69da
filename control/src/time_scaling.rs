//! Time scaling of the reference: where the drives cannot deliver what the criterion asks
//! (the constrained GPC's `shortfall` > 0: the request lies beyond A·box), the reference
//! slows along its own path instead of running away in time, and speeds up again once the
//! requests are within reach. The path is kept; time along it is given up.
//!
//! The reference is sampled at the path time τ, which advances at the rate σ ∈ [σ_min, 1]
//! (1: the trajectory's own speed), and σ changes at a bounded slew σ̇_max:
//!
//! ```text
//!   τ(k+1) = τ(k) + σ(k) T
//!   σ(k+1) = max(σ_min, σ(k) − σ̇_max T)     shortfall(k) > 0
//!          = min(1,     σ(k) + σ̇_max T)     otherwise
//! ```
//!
//! The GPC previews w(k+j) = r(τ(k) + j σ(k) T), j = 1 … N: the reference as it will be if
//! the rate stays. Why the slew bound: slowing is itself an acceleration along the path,
//! r′(τ) σ̇, which the same drives must deliver. Without it (σ̇_max = 1000/s: the rate
//! drops within a cycle) the reference brakes harder than the drives can and tracks worse
//! than clipping (docs/measurements.md, "Tuning history"). At σ̇_max = 1/s that added
//! acceleration is at most the trajectory's speed per second (docs/experiments.md gives
//! what it tracks to now). Knows no clock: the period is given.

use serde::{Deserialize, Serialize};

/// `[time_scaling]`: slow the reference along its path where the constrained GPC reports
/// a shortfall. Only the constrained GPC reports one; with the other controllers the rate
/// stays 1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TimeScalingConfig {
    /// Scale the reference's time at all (off: the reference runs on the loop's time, as
    /// before 2026-12-15).
    pub enabled: bool,
    /// Lowest rate σ_min in [0, 1): 0 lets the reference wait for the robot.
    pub min_rate: f64,
    /// Largest change of the rate, slowing or recovering (1/s): 1 goes from standstill
    /// to full speed in one second. Slowing is itself an acceleration along the path that
    /// the drives must deliver: too fast a change tracks worse than clipping
    /// (`quartet experiment limits`).
    pub rate_slew_per_s: f64,
}

impl Default for TimeScalingConfig {
    fn default() -> Self {
        TimeScalingConfig {
            enabled: false,
            min_rate: 0.0,
            rate_slew_per_s: 1.0,
        }
    }
}

/// The path time's lag behind the trajectory's own time, and its rate. The caller knows
/// the time t since the trajectory began; the path time is τ = t − lag, the lag growing by
/// (1 − σ) T a cycle (so it is exactly 0, and τ exactly t, for as long as σ stays 1). Real-time
/// safe: no allocation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathClock {
    min_rate: f64,
    /// σ̇_max T.
    step: f64,
    period: f64,
    lag: f64,
    rate: f64,
}

impl PathClock {
    /// No lag, full rate, for the loop period `period` (s).
    pub fn new(cfg: &TimeScalingConfig, period: f64) -> Self {
        PathClock {
            min_rate: cfg.min_rate,
            step: cfg.rate_slew_per_s * period,
            period,
            lag: 0.0,
            rate: 1.0,
        }
    }

    /// How far the path time is behind the trajectory's time (s).
    pub fn lag(&self) -> f64 {
        self.lag
    }

    /// Rate σ (1: the trajectory's own speed).
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// A (new) trajectory begins: no lag, at the rate reached (a new motion does not jump
    /// to full speed where the last one could not go at it).
    pub fn restart(&mut self) {
        self.lag = 0.0;
    }

    /// The path time between this cycle and the next (s), σ T: the spacing of the GPC's
    /// preview, `Trajectory::preview(τ, step, …)`.
    pub fn step(&self) -> f64 {
        self.rate * self.period
    }

    /// One cycle on: the path advances at this cycle's rate, then the rate follows this
    /// cycle's `shortfall` (0 when the request was within reach).
    pub fn advance(&mut self, shortfall: f64) {
        self.lag += (1.0 - self.rate) * self.period;
        self.rate = if shortfall > 0.0 {
            (self.rate - self.step).max(self.min_rate)
        } else {
            (self.rate + self.step).min(1.0)
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quartet_model::kinematics::Pose;
    use quartet_model::trajectory::Trajectory;

    fn clock(min_rate: f64) -> PathClock {
        let cfg = TimeScalingConfig {
            enabled: true,
            min_rate,
            rate_slew_per_s: 2.0,
        };
        PathClock::new(&cfg, 1e-3)
    }

    #[test]
    fn the_rate_slows_at_the_slew_while_short_and_recovers_at_it() {
        let mut c = clock(0.9);
        assert_eq!((c.lag(), c.rate()), (0.0, 1.0));
        c.advance(0.3);
        // The path advanced at the old rate (no lag), then σ fell by 2/s × 1 ms.
        assert_eq!(c.lag(), 0.0);
        assert!((c.rate() - 0.998).abs() < 1e-12, "{}", c.rate());
        for _ in 0..99 {
            c.advance(0.01);
        }
        // 100 ms short: 2/s would take it to 0.8; σ_min holds it at 0.9.
        assert_eq!(c.rate(), 0.9);
        let lag = c.lag();
        c.advance(0.0);
        assert!((c.lag() - lag - 0.1e-3).abs() < 1e-15);
        for _ in 0..49 {
            c.advance(0.0);
        }
        // 50 ms within reach recover 0.1 at 2/s, and never beyond 1.
        assert!((c.rate() - 1.0).abs() < 1e-12, "{}", c.rate());
        c.advance(0.0);
        assert_eq!(c.rate(), 1.0);
        let lag = c.lag();
        c.advance(0.0);
        assert_eq!(c.lag(), lag, "at full rate the lag stays");
    }

    #[test]
    fn at_full_rate_the_path_time_is_the_trajectory_time_exactly() {
        let mut c = clock(0.0);
        for _ in 0..10_000 {
            c.advance(0.0);
        }
        assert_eq!((c.lag(), c.rate()), (0.0, 1.0));
    }

    #[test]
    fn a_min_rate_of_zero_lets_the_reference_wait() {
        let mut c = clock(0.0);
        for _ in 0..600 {
            c.advance(1.0);
        }
        assert_eq!(c.rate(), 0.0);
        // σ fell 1 → 0 in 500 cycles: the path went T Σ (1 − 0.002 j), j = 0 … 499 =
        // 0.2505 s of the 0.6 s.
        assert!((0.6 - c.lag() - 0.2505).abs() < 1e-9, "{}", c.lag());
        let lag = c.lag();
        c.advance(1.0);
        assert!(
            (c.lag() - lag - 1e-3).abs() < 1e-15,
            "the path stands while σ = 0"
        );
    }

    #[test]
    fn the_preview_is_spaced_by_the_rate_and_restart_keeps_it() {
        let traj = Trajectory::fig7();
        let mut c = clock(0.0);
        for _ in 0..250 {
            c.advance(1.0);
        }
        let rate = c.rate();
        assert!((rate - 0.5).abs() < 1e-9);
        let tau = 0.25 - c.lag();
        assert_eq!(c.step(), rate * 1e-3);
        let mut w = [Pose::zeros(); 3];
        traj.preview(tau, c.step(), &mut w);
        for (j, p) in w.iter().enumerate() {
            assert_eq!(*p, traj.sample(tau + (j + 1) as f64 * rate * 1e-3).x);
        }
        c.restart();
        assert_eq!((c.lag(), c.rate()), (0.0, rate));
    }
}
