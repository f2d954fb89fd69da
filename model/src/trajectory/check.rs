//! Validates a trajectory against the robot before anything moves: at every sample (1 ms)
//! the pose must be reachable (closed-form IK), away from singularities, and the nominal
//! inverse dynamics must ask for currents and voltages the drives have.
//!
//! At each sample, from the reference pose x, velocity ẋ and acceleration ẍ:
//! - the generalized forces of eq. (2), h = Rᵀ M R ẍ + Rᵀ M Ṙ ẋ − Rᵀ g, and the drive
//!   torques of the minimum-norm DEMUX, u = Aᵀ (A Aᵀ)⁻¹ h (eq. 6), i.e. motor currents
//!   i = u / (Kt · ratio · efficiency), each within the current limit;
//! - the voltage the winding needs, R |i| + Kt |ω| with ω = ratio · q̇1 the motor speed
//!   (q̇1 = ∂q1/∂x ẋ), within the supply voltage (the back-EMF limit on speed);
//! - cond(A), within the daemon's safety limit, and the **unit-consistent** condition
//!   number cond(D A) with D = diag(1, 1, 1/L): the moment row divided by a length L (the
//!   platform radius), so that all three rows are forces in N and the measure does not
//!   change with the units of ψ. Raw cond(A) mixes N and N m.
//!
//! The first sample that breaks a limit is reported with its time, pose and the limit.
//!
//! **The continuous law, not only its samples.** The loop follows the reference at its
//! period: a segment shorter than a period would be stepped over (the reference jumps from
//! one rest to the next between two cycles, and the controller answers the jump with every
//! ampere it has), so such a segment is refused before anything is sampled. A segment a
//! few periods long is sampled too sparsely for its peaks: in every segment shorter than
//! [`DENSE_SEGMENT_PERIODS`] periods the law is also checked where its acceleration and
//! velocity peak (τ = ½ ∓ √3/6 and ½ for the rest-to-rest law; the middle and the end,
//! approached from inside, for the cubic Hermite curve whose acceleration jumps at its
//! samples). A trajectory lasts at most [`Limits::max_duration_s`], and its orientation
//! stays within ±[`MAX_PSI_DEG`]: beyond it the pose is the one a turn away, which the
//! encoders cannot tell apart.

use nalgebra::{Matrix3, Matrix3x4, Vector3, Vector4};
use std::sync::atomic::{AtomicBool, Ordering};

use super::Trajectory;
use crate::kinematics::{condition_number, KinematicsError, Pose};
use crate::Robot;

/// What a trajectory is checked against.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Motor current limit (A), as the daemon enforces it.
    pub current_a: f64,
    /// cond(A) the daemon's safety check allows.
    pub max_condition: f64,
    /// The largest unit-consistent condition number cond(D A) allowed.
    pub max_scaled_condition: f64,
    /// L of D = diag(1, 1, 1/L) (m).
    pub length_m: f64,
    /// Sample spacing (s): the loop's period.
    pub dt: f64,
    /// The longest trajectory checked (s), approach included (`safety.max_trajectory_s`):
    /// the check takes time in proportion, and a motion longer than this is a mistake.
    pub max_duration_s: f64,
    /// The reference slows where the drives fall short (the constrained GPC with
    /// `[time_scaling]`): a current need beyond `current_a` is reported, not refused.
    pub slows_where_short: bool,
}

/// Segments shorter than this many periods are also checked at their law's peaks.
pub const DENSE_SEGMENT_PERIODS: f64 = 20.0;

/// The largest |ψ| a trajectory may ask (degrees): half a turn either way.
pub const MAX_PSI_DEG: f64 = 180.0;

/// Which limit a sample breaks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Exceeded {
    /// Longer than [`Limits::max_duration_s`].
    TooLong {
        /// Its duration (s).
        duration_s: f64,
        /// The limit (s).
        limit_s: f64,
    },
    /// A segment shorter than the loop's period: the loop would step over it.
    ShortSegment {
        /// The segment's duration (s).
        duration_s: f64,
        /// The loop's period (s).
        period_s: f64,
    },
    /// |ψ| beyond [`MAX_PSI_DEG`].
    Turn {
        /// ψ (degrees).
        psi_deg: f64,
    },
    /// No inverse kinematics (outside the workspace) or no Jacobian.
    Unreachable(KinematicsError),
    /// cond(A) beyond the safety limit.
    Condition {
        /// cond(A).
        value: f64,
        /// The limit.
        limit: f64,
    },
    /// cond(D A) beyond its limit.
    ScaledCondition {
        /// cond(D A).
        value: f64,
        /// The limit.
        limit: f64,
    },
    /// A drive's current beyond the limit.
    Current {
        /// Drive 1..4.
        drive: usize,
        /// Needed (A).
        amps: f64,
        /// The limit (A).
        limit: f64,
    },
    /// A drive's winding needs more than the supply.
    Voltage {
        /// Drive 1..4.
        drive: usize,
        /// Needed (V).
        volts: f64,
        /// Supply (V).
        supply: f64,
        /// Its motor speed (rpm).
        rpm: f64,
    },
}

impl std::fmt::Display for Exceeded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Exceeded::TooLong { duration_s, limit_s } => write!(
                f,
                "the trajectory lasts {duration_s:.3} s, longer than safety.max_trajectory_s = {limit_s} s"
            ),
            Exceeded::ShortSegment {
                duration_s,
                period_s,
            } => write!(
                f,
                "a segment of {:.4} ms, shorter than the loop's period of {:.3} ms: the loop would step over it (the reference would jump)",
                duration_s * 1e3,
                period_s * 1e3
            ),
            Exceeded::Turn { psi_deg } => write!(
                f,
                "ψ = {psi_deg}° is beyond ±{MAX_PSI_DEG}°: the same pose as a turn nearer, which the encoders cannot tell apart"
            ),
            Exceeded::Unreachable(why) => write!(f, "unreachable: {why}"),
            Exceeded::Condition { value, limit } => write!(
                f,
                "too close to a singularity: cond(A) = {value:.1} beyond the safety limit {limit:.1} (safety.max_condition)"
            ),
            Exceeded::ScaledCondition { value, limit } => write!(
                f,
                "too close to a singularity: unit-consistent cond(D A) = {value:.1} beyond {limit:.1}"
            ),
            Exceeded::Current { drive, amps, limit } => write!(
                f,
                "drive {drive} needs {amps:.2} A, beyond the current limit {limit:.2} A (nominal inverse dynamics)"
            ),
            Exceeded::Voltage {
                drive,
                volts,
                supply,
                rpm,
            } => write!(
                f,
                "drive {drive} needs {volts:.1} V at {rpm:.0} rpm, beyond the supply {supply:.1} V (too fast for its current)"
            ),
        }
    }
}

/// The first sample that breaks a limit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Violation {
    /// Its time (s).
    pub t_s: f64,
    /// Its pose.
    pub pose: Pose,
    /// What it breaks.
    pub exceeded: Exceeded,
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "at t = {:.3} s, pose (x {:.1} mm, y {:.1} mm, ψ {:.2}°): {}",
            self.t_s,
            self.pose.x * 1e3,
            self.pose.y * 1e3,
            self.pose.z.to_degrees(),
            self.exceeded
        )
    }
}

/// The largest value of a quantity over the trajectory, and where.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Peak {
    /// The value.
    pub value: f64,
    /// When (s).
    pub t_s: f64,
}

impl Peak {
    fn see(&mut self, value: f64, t_s: f64) {
        if value > self.value {
            *self = Peak { value, t_s };
        }
    }
}

/// What a trajectory that passed asks of the robot.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Report {
    /// Samples checked.
    pub samples: usize,
    /// Up to (s).
    pub duration_s: f64,
    /// Largest |current| per drive (A).
    pub current_a: [Peak; 4],
    /// Largest needed voltage per drive (V).
    pub voltage_v: [Peak; 4],
    /// Largest motor speed per drive (rpm).
    pub speed_rpm: [Peak; 4],
    /// Largest cond(A).
    pub condition: Peak,
    /// Largest cond(D A).
    pub scaled_condition: Peak,
}

/// cond(D A), D = diag(1, 1, 1/L): the moment row in N.
pub fn scaled_condition(a: &nalgebra::Matrix3x4<f64>, length_m: f64) -> f64 {
    condition_number(&unit_consistent(a, length_m))
}

/// D A, D = diag(1, 1, 1/L): the moment row divided by the length L.
fn unit_consistent(a: &Matrix3x4<f64>, length_m: f64) -> Matrix3x4<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0 / length_m)) * a
}

/// cond(A) within `limits.max_condition` and the unit-consistent cond(D A) within
/// `limits.max_scaled_condition` (NaN, a degenerate A, counts as beyond): both values, or
/// the first beyond. What check-trajectory checks at every sample and the daemon's safety
/// at every cycle. Real-time safe.
pub fn conditioning(a: &Matrix3x4<f64>, limits: &Limits) -> Result<(f64, f64), Exceeded> {
    let cond = condition_number(a);
    if cond.is_nan() || cond > limits.max_condition {
        return Err(Exceeded::Condition {
            value: cond,
            limit: limits.max_condition,
        });
    }
    let scaled = scaled_condition(a, limits.length_m);
    if scaled.is_nan() || scaled > limits.max_scaled_condition {
        return Err(Exceeded::ScaledCondition {
            value: scaled,
            limit: limits.max_scaled_condition,
        });
    }
    Ok((cond, scaled))
}

/// An upper bound on cond(A) from two invariants of the Gram matrix G = A Aᵀ (3 × 3,
/// symmetric positive definite, eigenvalues λ₁ ≥ λ₂ ≥ λ₃ > 0): λ₃ = det G / (λ₁ λ₂) and
/// λ₁ + λ₂ < tr G give cond(A)² = λ₁² λ₂ / det G ≤ 4 (tr G)³ / (27 det G), the largest
/// λ₁² λ₂ under λ₁ + λ₂ ≤ tr G. Twice cond(A) for a perfectly conditioned A, looser
/// where the two smaller singular values are both small; infinite (or NaN) where det G is
/// not positive. No eigenvalues: a few products.
pub fn condition_bound(a: &Matrix3x4<f64>) -> f64 {
    let g = a * a.transpose();
    let (t, det) = (g.trace(), g.determinant());
    if det > 0.0 {
        (4.0 * t * t * t / (27.0 * det)).sqrt()
    } else {
        f64::INFINITY
    }
}

/// [`conditioning`]'s decision, with its errors, without its eigenvalues where
/// [`condition_bound`] already keeps both measures within their limits (with a margin of
/// 1e-9 for the bound's rounding): the daemon's check at every cycle, which needs no value
/// unless it fails. Real-time safe.
pub fn within_conditioning(a: &Matrix3x4<f64>, limits: &Limits) -> Result<(), Exceeded> {
    let margin = 1.0 - 1e-9;
    if condition_bound(a) <= limits.max_condition * margin
        && condition_bound(&unit_consistent(a, limits.length_m))
            <= limits.max_scaled_condition * margin
    {
        return Ok(());
    }
    conditioning(a, limits).map(|_| ())
}

/// Checks the whole trajectory from t = 0 to its end: its duration, every segment's length
/// and orientation, every sample (one per period), and the peaks of short segments.
pub fn check(robot: &Robot, traj: &Trajectory, limits: &Limits) -> Result<Report, Violation> {
    check_cancellable(robot, traj, limits, &AtomicBool::new(false)).map_err(|e| match e {
        CheckError::Violation(v) => v,
        CheckError::Cancelled { .. } => unreachable!("a flag nobody else holds is never set"),
    })
}

/// Why a cancellable check ended without a report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CheckError {
    /// A limit broken.
    Violation(Violation),
    /// The flag was set (a stop, a shutdown, a deadline) after checking up to `t_s`.
    Cancelled {
        /// Checked up to (s).
        t_s: f64,
    },
}

/// [`check`], ending early (within [`CANCEL_EVERY`] samples) once `cancel` is set: the
/// operator socket checks a motion on a thread of its own and a stop cancels it.
pub fn check_cancellable(
    robot: &Robot,
    traj: &Trajectory,
    limits: &Limits,
    cancel: &AtomicBool,
) -> Result<Report, CheckError> {
    let end = traj.end_time();
    let violation = |t_s: f64, exceeded| {
        CheckError::Violation(Violation {
            t_s,
            pose: traj.sample(t_s).x,
            exceeded,
        })
    };
    if end.is_nan() || end > limits.max_duration_s {
        return Err(violation(
            0.0,
            Exceeded::TooLong {
                duration_s: end,
                limit_s: limits.max_duration_s,
            },
        ));
    }
    for (t, x) in traj.waypoints() {
        let psi_deg = x.z.to_degrees();
        if psi_deg.abs() > MAX_PSI_DEG {
            return Err(violation(
                *t + traj.approach_s(),
                Exceeded::Turn { psi_deg },
            ));
        }
    }
    for (t0, t1, _) in traj.segments() {
        if t1 - t0 < limits.dt * (1.0 - 1e-9) {
            return Err(violation(
                t0,
                Exceeded::ShortSegment {
                    duration_s: t1 - t0,
                    period_s: limits.dt,
                },
            ));
        }
    }
    let mut report = Report {
        duration_s: end,
        ..Report::default()
    };
    // The samples, a block at a time between looks at the flag.
    let block = CANCEL_EVERY as f64 * limits.dt;
    let mut from = 0.0;
    loop {
        if cancel.load(Ordering::Relaxed) {
            return Err(CheckError::Cancelled { t_s: from });
        }
        let to = (from + block).min(end);
        check_span(robot, traj, limits, from, to, &mut report).map_err(CheckError::Violation)?;
        if to >= end {
            break;
        }
        from = to + limits.dt;
        if from > end {
            break;
        }
    }
    // The peaks of the short segments, which the samples may miss.
    const R2R: [f64; 3] = [
        0.5 - 0.288_675_134_594_812_9,
        0.5,
        0.5 + 0.288_675_134_594_812_9,
    ];
    const HERMITE: [f64; 2] = [0.5, 1.0 - 1e-9];
    for (i, (t0, t1, hermite)) in traj.segments().enumerate() {
        if i % CANCEL_EVERY == 0 && cancel.load(Ordering::Relaxed) {
            return Err(CheckError::Cancelled { t_s: t0 });
        }
        let d = t1 - t0;
        if d >= DENSE_SEGMENT_PERIODS * limits.dt {
            continue;
        }
        let taus: &[f64] = if hermite { &HERMITE } else { &R2R };
        for tau in taus {
            check_at(robot, traj, limits, t0 + tau * d, &mut report)
                .map_err(CheckError::Violation)?;
        }
    }
    Ok(report)
}

/// How many samples a cancellable check takes between looks at its flag.
pub const CANCEL_EVERY: usize = 4096;

/// Checks the samples of `[from_s, to_s]` (every `limits.dt` from `from_s`, and `to_s`),
/// adding what they ask to `report`. Allocation-free: the daemon's loop checks a start-up
/// approach with it, a few samples per cycle.
pub fn check_span(
    robot: &Robot,
    traj: &Trajectory,
    limits: &Limits,
    from_s: f64,
    to_s: f64,
    report: &mut Report,
) -> Result<(), Violation> {
    let n = ((to_s - from_s) / limits.dt - 1e-9).ceil().max(0.0) as usize;
    for k in 0..=n {
        check_at(
            robot,
            traj,
            limits,
            (from_s + k as f64 * limits.dt).min(to_s),
            report,
        )?;
    }
    Ok(())
}

/// One sample at `t` (s): reachable, away from singularities, within the current limit
/// and the supply by the nominal inverse dynamics and the minimum-norm DEMUX (eq. 2, 6).
fn check_at(
    robot: &Robot,
    traj: &Trajectory,
    limits: &Limits,
    t: f64,
    report: &mut Report,
) -> Result<(), Violation> {
    let d = &robot.drive;
    let s = traj.sample(t);
    let fail = |exceeded| Violation {
        t_s: t,
        pose: s.x,
        exceeded,
    };
    let red = robot
        .reduced(&s.x, &s.xdot)
        .map_err(|e| fail(Exceeded::Unreachable(e)))?;
    let a = red.input;
    let (cond, scaled) = conditioning(&a, limits).map_err(fail)?;
    report.condition.see(cond, t);
    report.scaled_condition.see(scaled, t);
    let h = red.mass * s.xddot + red.bias - red.force;
    let aat = (a * a.transpose()).cholesky().ok_or_else(|| {
        fail(Exceeded::Condition {
            value: f64::INFINITY,
            limit: limits.max_condition,
        })
    })?;
    let u: Vector4<f64> = a.transpose() * aat.solve(&h);
    let qdot: Vector4<f64> = red.jacobian.dq1 * s.xdot;
    for i in 0..4 {
        let amps = u[i] / d.torque_per_amp();
        let omega = d.gear_ratio * qdot[i];
        let rpm = omega.abs() * 60.0 / (2.0 * std::f64::consts::PI);
        if amps.abs() > limits.current_a && !limits.slows_where_short {
            return Err(fail(Exceeded::Current {
                drive: i + 1,
                amps: amps.abs(),
                limit: limits.current_a,
            }));
        }
        let volts = d.resistance * amps.abs() + d.torque_constant * omega.abs();
        if volts > d.supply_voltage {
            return Err(fail(Exceeded::Voltage {
                drive: i + 1,
                volts,
                supply: d.supply_voltage,
                rpm,
            }));
        }
        report.current_a[i].see(amps.abs(), t);
        report.voltage_v[i].see(volts, t);
        report.speed_rpm[i].see(rpm, t);
    }
    report.samples += 1;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Description;

    fn limits() -> Limits {
        Limits {
            current_a: 6.0,
            max_condition: 200.0,
            max_scaled_condition: 10.0,
            slows_where_short: false,
            length_m: 0.05,
            dt: 1e-3,
            max_duration_s: 3600.0,
        }
    }

    #[test]
    fn the_fig7_trajectory_passes_with_what_it_asks_of_the_drives() {
        let robot = Robot::nominal(&Description::default_robot());
        let r = check(&robot, &Trajectory::fig7(), &limits()).unwrap();
        assert_eq!(r.samples, 4501);
        let peak = r.current_a.iter().map(|p| p.value).fold(0.0, f64::max);
        assert!(peak > 0.05 && peak < 3.0, "{r:?}");
        assert!(
            r.condition.value < 200.0 && r.scaled_condition.value < 10.0,
            "{r:?}"
        );
        // cond(D A) does not depend on the unit of ψ; cond(A) does: with ψ in degrees the
        // moment row of A shrinks by π/180, and L in m per degree compensates exactly.
        let a = robot
            .reduced(&Trajectory::fig7().sample(2.0).x, &Vector3::zeros())
            .unwrap()
            .input;
        let deg = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, std::f64::consts::PI / 180.0)) * a;
        let l_deg = 0.05 * std::f64::consts::PI / 180.0;
        assert!((scaled_condition(&deg, l_deg) - scaled_condition(&a, 0.05)).abs() < 1e-9);
        assert!((condition_number(&deg) - condition_number(&a)).abs() > 1.0);
    }

    #[test]
    fn the_condition_bound_bounds_and_the_quick_check_decides_as_the_exact_one() {
        use crate::rng::SplitMix64;
        let mut rng = SplitMix64::new(13);
        let lim = limits();
        let (mut fast, mut beyond) = (0, 0);
        for _ in 0..20_000 {
            // Rows of widely different sizes: conditions from about 1 to beyond 10⁴.
            let s = 10f64.powf(-2.5 * rng.uniform());
            let rows = Vector3::new(1.0, s, s * s);
            let a = Matrix3x4::from_fn(|i, _| (2.0 * rng.uniform() - 1.0) * rows[i]);
            let (exact, bound) = (condition_number(&a), condition_bound(&a));
            assert!(bound >= exact * (1.0 - 1e-12), "{bound} < {exact}");
            let quick = within_conditioning(&a, &lim);
            assert_eq!(quick, conditioning(&a, &lim).map(|_| ()));
            fast += (condition_bound(&a) <= lim.max_condition
                && condition_bound(&unit_consistent(&a, lim.length_m)) <= lim.max_scaled_condition)
                as usize;
            beyond += quick.is_err() as usize;
        }
        assert!(
            fast > 1000 && beyond > 1000,
            "{fast} decided by the bound, {beyond} beyond"
        );
        // Along Fig. 7 the bound alone decides at every 10 ms.
        let robot = Robot::nominal(&Description::default_robot());
        let tr = Trajectory::fig7();
        for k in 0..=450 {
            let x = tr.sample(k as f64 * 0.01).x;
            let a = robot
                .jacobian(&robot.inverse_kinematics(&x).unwrap())
                .unwrap()
                .input_matrix();
            assert!(
                condition_bound(&a) < lim.max_condition
                    && condition_bound(&unit_consistent(&a, lim.length_m))
                        < lim.max_scaled_condition,
                "at {x:?}"
            );
        }
    }

    #[test]
    fn the_first_sample_beyond_a_limit_is_named_with_its_time_and_pose() {
        let robot = Robot::nominal(&Description::default_robot());
        let p = |x: f64, y: f64, psi: f64| Pose::new(x, y, psi.to_radians());
        // Slowly out of the workspace towards (0.6 m, 0.25 m): the drives' conditioning
        // fails on the way, before the pose becomes unreachable.
        let far =
            Trajectory::new(vec![(0.0, p(0.25, 0.25, 90.0)), (20.0, p(0.6, 0.25, 90.0))]).unwrap();
        let v = check(&robot, &far, &limits()).unwrap_err();
        assert!(
            matches!(
                v.exceeded,
                Exceeded::ScaledCondition { .. } | Exceeded::Condition { .. }
            ),
            "{v}"
        );
        assert!(v.pose.x > 0.3 && v.pose.x < 0.5, "{v}");
        // Straight to a pose outside: unreachable from its first sample.
        let out = Trajectory::new(vec![(0.0, p(0.9, 0.25, 90.0))]).unwrap();
        let v = check(&robot, &out, &limits()).unwrap_err();
        assert!(matches!(v.exceeded, Exceeded::Unreachable(_)), "{v}");
        assert_eq!(v.t_s, 0.0);
        // Too fast: 100 mm in 50 ms needs more than 6 A.
        let fast = Trajectory::new(vec![
            (0.0, p(0.25, 0.25, 90.0)),
            (0.05, p(0.35, 0.25, 90.0)),
        ])
        .unwrap();
        let v = check(&robot, &fast, &limits()).unwrap_err();
        let Exceeded::Current { amps, limit, .. } = v.exceeded else {
            panic!("{v}")
        };
        assert!(amps > limit && limit == 6.0);
        assert!(v.t_s < 0.01, "the first sample beyond: {v}");
        // The same at 0.5 s passes.
        let slow =
            Trajectory::new(vec![(0.0, p(0.25, 0.25, 90.0)), (0.5, p(0.35, 0.25, 90.0))]).unwrap();
        let r = check(&robot, &slow, &limits()).unwrap();
        let peak = r.current_a.iter().map(|p| p.value).fold(0.0, f64::max);
        // At half its peak current it is refused; where the reference slows for the drives
        // (time scaling) the need is reported, not refused. The voltage still counts: the
        // 50 ms motion needs 49 V of the 24 V supply either way.
        let half = Limits {
            current_a: peak / 2.0,
            ..limits()
        };
        let v = check(&robot, &slow, &half).unwrap_err();
        assert!(matches!(v.exceeded, Exceeded::Current { .. }), "{v}");
        let scaled = Limits {
            slows_where_short: true,
            ..half
        };
        let r = check(&robot, &slow, &scaled).unwrap();
        assert_eq!(
            r.current_a.iter().map(|p| p.value).fold(0.0, f64::max),
            peak
        );
        let v = check(
            &robot,
            &fast,
            &Limits {
                slows_where_short: true,
                ..limits()
            },
        )
        .unwrap_err();
        assert!(matches!(v.exceeded, Exceeded::Voltage { .. }), "{v}");
        assert_eq!(
            Violation {
                t_s: 0.0123,
                pose: p(0.3, 0.21, 95.0),
                exceeded: Exceeded::Current {
                    drive: 2,
                    amps: 7.1234,
                    limit: 6.0
                }
            }
            .to_string(),
            "at t = 0.012 s, pose (x 300.0 mm, y 210.0 mm, ψ 95.00°): drive 2 needs 7.12 A, beyond the current limit 6.00 A (nominal inverse dynamics)"
        );
    }

    fn p(x: f64, y: f64, psi: f64) -> Pose {
        Pose::new(x, y, psi.to_radians())
    }

    #[test]
    fn a_segment_shorter_than_a_period_is_refused_before_any_sample() {
        let robot = Robot::nominal(&Description::default_robot());
        // 50 mm in 1e-300 s, and 40 mm in 0.5 ms: both passed the 1 ms samples (at rest
        // before and after), then the loop saw the jump and commanded 6 A on every drive.
        for (t0, dt, mm) in [(0.0, 1e-300, 50.0), (0.2, 0.5e-3, 40.0)] {
            let jump = Trajectory::new(vec![
                (t0, p(0.25, 0.25, 90.0)),
                (t0 + dt, p(0.25 + mm * 1e-3, 0.25, 90.0)),
            ])
            .unwrap();
            let v = check(&robot, &jump, &limits()).unwrap_err();
            let Exceeded::ShortSegment {
                duration_s,
                period_s,
            } = v.exceeded
            else {
                panic!("{v}")
            };
            assert_eq!((v.t_s, period_s), (t0, 1e-3));
            assert!((duration_s - dt).abs() < 1e-12, "{duration_s}");
            assert!(
                v.to_string()
                    .contains("shorter than the loop's period of 1.000 ms"),
                "{v}"
            );
        }
        // A CSV's samples closer than a period likewise.
        let dense = Trajectory::through_samples(
            (0..100)
                .map(|k| (k as f64 * 0.5e-3, p(0.25, 0.25, 90.0)))
                .collect(),
        )
        .unwrap();
        let v = check(&robot, &dense, &limits()).unwrap_err();
        assert!(matches!(v.exceeded, Exceeded::ShortSegment { .. }), "{v}");
        // One period exactly is a segment the loop samples.
        let one = Trajectory::new(vec![
            (0.0, p(0.25, 0.25, 90.0)),
            (1e-3, p(0.25 + 1e-6, 0.25, 90.0)),
        ])
        .unwrap();
        assert!(check(&robot, &one, &limits()).is_ok());
    }

    #[test]
    fn a_short_segment_is_checked_at_its_peaks_which_the_samples_miss() {
        let robot = Robot::nominal(&Description::default_robot());
        // 2 ms long, starting 0.1 ms after a sample: the samples see τ = 0.45 and 0.95,
        // not the acceleration's peak at τ = 0.21.
        let tr = Trajectory::new(vec![
            (0.0101, p(0.25, 0.25, 90.0)),
            (0.0121, p(0.25 + 2e-6, 0.25, 90.0)),
        ])
        .unwrap();
        let loose = Limits {
            current_a: 1e9,
            ..limits()
        };
        let peak = |r: &Report| r.current_a.iter().map(|p| p.value).fold(0.0, f64::max);
        let full = check(&robot, &tr, &loose).unwrap();
        let mut grid = Report::default();
        check_span(&robot, &tr, &loose, 0.0, tr.end_time(), &mut grid).unwrap();
        assert_eq!(full.samples, grid.samples + 3);
        assert!(
            peak(&grid) < 0.5 * peak(&full),
            "{} {}",
            peak(&grid),
            peak(&full)
        );
        let between = Limits {
            current_a: 0.5 * (peak(&grid) + peak(&full)),
            ..limits()
        };
        let v = check(&robot, &tr, &between).unwrap_err();
        assert!(matches!(v.exceeded, Exceeded::Current { .. }), "{v}");
        let t_peak = 0.0101 + (0.5 - 0.288_675_134_594_812_9) * 0.002;
        assert!((v.t_s - t_peak).abs() < 1e-12, "{v}");
        let mut r = Report::default();
        assert!(check_span(&robot, &tr, &between, 0.0, tr.end_time(), &mut r).is_ok());
    }

    #[test]
    fn a_trajectory_of_a_million_million_seconds_is_refused_at_once() {
        let robot = Robot::nominal(&Description::default_robot());
        for end in [1e12, 1e300, f64::MAX] {
            let long =
                Trajectory::new(vec![(0.0, p(0.25, 0.25, 90.0)), (end, p(0.26, 0.25, 90.0))])
                    .unwrap();
            let t = std::time::Instant::now();
            let v = check(&robot, &long, &limits()).unwrap_err();
            assert!(t.elapsed() < std::time::Duration::from_secs(1));
            assert_eq!(
                v.exceeded,
                Exceeded::TooLong {
                    duration_s: end,
                    limit_s: 3600.0
                }
            );
        }
        let hour = Trajectory::new(vec![
            (0.0, p(0.25, 0.25, 90.0)),
            (3600.5, p(0.26, 0.25, 90.0)),
        ])
        .unwrap();
        let v = check(&robot, &hour, &limits()).unwrap_err();
        assert_eq!(
            v.to_string(),
            "at t = 0.000 s, pose (x 250.0 mm, y 250.0 mm, ψ 90.00°): the trajectory lasts 3600.500 s, longer than safety.max_trajectory_s = 3600 s"
        );
    }

    #[test]
    fn an_orientation_beyond_half_a_turn_is_refused() {
        let robot = Robot::nominal(&Description::default_robot());
        let spun =
            Trajectory::new(vec![(0.0, p(0.25, 0.25, 90.0)), (1.0, p(0.25, 0.25, 1e6))]).unwrap();
        let v = check(&robot, &spun, &limits()).unwrap_err();
        assert_eq!(v.t_s, 1.0);
        let Exceeded::Turn { psi_deg } = v.exceeded else {
            panic!("{v}")
        };
        assert!((psi_deg - 1e6).abs() < 1e-6);
    }

    #[test]
    fn a_cancelled_check_ends_within_a_block_of_samples() {
        let robot = Robot::nominal(&Description::default_robot());
        let cancel = AtomicBool::new(true);
        let e = check_cancellable(&robot, &Trajectory::fig7(), &limits(), &cancel).unwrap_err();
        assert_eq!(e, CheckError::Cancelled { t_s: 0.0 });
        cancel.store(false, Ordering::Relaxed);
        let r = check_cancellable(&robot, &Trajectory::fig7(), &limits(), &cancel).unwrap();
        assert_eq!(r, check(&robot, &Trajectory::fig7(), &limits()).unwrap());
        assert_eq!(r.samples, 4501);
    }
}
