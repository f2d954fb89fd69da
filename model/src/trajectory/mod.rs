//! Trajectory planning after the paper's Fig. 7: waypoints joined by the classical
//! rest-to-rest motion law s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (continuous, smooth velocity; continuous,
//! piecewise-smooth acceleration, zero at every waypoint), then a hold at the last waypoint.
//! Or samples at any rate (a CSV file, [`mod@file`]) joined by a cubic Hermite curve: continuous
//! velocity through every sample, at rest at the first and the last.
//! [`check`] validates one against the robot's limits before anything moves.

pub mod check;
pub mod file;

use nalgebra::Vector3;

use crate::kinematics::Pose;

/// Position, velocity and acceleration of the reference at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Pose (m, m, rad).
    pub x: Pose,
    /// Velocity.
    pub xdot: Vector3<f64>,
    /// Acceleration.
    pub xddot: Vector3<f64>,
}

/// A sequence of waypoints reached at given times.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// (time in s, pose), strictly increasing in time.
    waypoints: Vec<(f64, Pose)>,
    /// How the points are joined.
    law: Law,
    /// A move from where the robot stands to the first point, before it: (from, duration s).
    approach: Option<(Pose, f64)>,
}

/// How a trajectory joins its points.
#[derive(Clone, Debug, PartialEq)]
enum Law {
    /// Rest to rest at every waypoint by s(τ).
    RestToRest,
    /// Hold wherever the robot stands (one point, placed by [`Trajectory::place_here`]).
    Here,
    /// Through every sample by a cubic Hermite curve with these velocities at the samples:
    /// the three-point derivative inside, zero at both ends.
    Hermite(Vec<Vector3<f64>>),
}

/// Why waypoints do not make a trajectory.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// No point at all.
    #[error("a trajectory needs at least one point")]
    Empty,
    /// The first point before 0 or not finite.
    #[error("the first point is at {time_s} s: times start at 0 or later")]
    BadStart {
        /// Its time.
        time_s: f64,
    },
    /// Times not strictly increasing.
    #[error("point {index} at {time_s} s is not after the one before it")]
    NotIncreasing {
        /// Index of the offending waypoint.
        index: usize,
        /// Its time.
        time_s: f64,
    },
}

/// Times finite, from 0 on, strictly increasing; at least one point.
fn increasing(points: &[(f64, Pose)]) -> Result<(), TrajectoryError> {
    match points.first() {
        None => return Err(TrajectoryError::Empty),
        Some((t, _)) if !(t.is_finite() && *t >= 0.0) => {
            return Err(TrajectoryError::BadStart { time_s: *t })
        }
        _ => {}
    }
    for (i, w) in points.windows(2).enumerate() {
        if w[1].0 <= w[0].0 || !w[1].0.is_finite() {
            return Err(TrajectoryError::NotIncreasing {
                index: i + 1,
                time_s: w[1].0,
            });
        }
    }
    Ok(())
}

/// The cubic Hermite segment from (x0, v0) to (x1, v1) over `dur` s at τ ∈ [0, 1]: pose,
/// velocity and acceleration.
fn hermite(
    tau: f64,
    dur: f64,
    (x0, v0): (&Pose, &Vector3<f64>),
    (x1, v1): (&Pose, &Vector3<f64>),
) -> Sample {
    let t = tau.clamp(0.0, 1.0);
    let (t2, t3) = (t * t, t * t * t);
    let (m0, m1) = (v0 * dur, v1 * dur);
    Sample {
        x: x0 * (2.0 * t3 - 3.0 * t2 + 1.0)
            + m0 * (t3 - 2.0 * t2 + t)
            + x1 * (3.0 * t2 - 2.0 * t3)
            + m1 * (t3 - t2),
        xdot: (x0 * (6.0 * t2 - 6.0 * t)
            + m0 * (3.0 * t2 - 4.0 * t + 1.0)
            + x1 * (6.0 * t - 6.0 * t2)
            + m1 * (3.0 * t2 - 2.0 * t))
            / dur,
        xddot: (x0 * (12.0 * t - 6.0)
            + m0 * (6.0 * t - 4.0)
            + x1 * (6.0 - 12.0 * t)
            + m1 * (6.0 * t - 2.0))
            / (dur * dur),
    }
}

/// The motion law and its first two derivatives on τ ∈ [0, 1].
fn law(tau: f64) -> (f64, f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let (t2, t3) = (t * t, t * t * t);
    (
        10.0 * t3 - 15.0 * t3 * t + 6.0 * t3 * t2,
        30.0 * t2 - 60.0 * t3 + 30.0 * t3 * t,
        60.0 * t - 180.0 * t2 + 120.0 * t3,
    )
}

impl Trajectory {
    /// A trajectory through `waypoints` (time s, pose), at rest at each.
    pub fn new(waypoints: Vec<(f64, Pose)>) -> Result<Self, TrajectoryError> {
        increasing(&waypoints)?;
        Ok(Trajectory {
            waypoints,
            law: Law::RestToRest,
            approach: None,
        })
    }

    /// A trajectory through `samples` (time s, pose) without stopping at them: a cubic
    /// Hermite curve whose velocity at sample k is the three-point derivative
    /// (h_k d_{k−1} + h_{k−1} d_k)/(h_{k−1} + h_k), d the secant slopes and h the spacings
    /// (exact for a quadratic), and zero at the first and the last.
    pub fn through_samples(samples: Vec<(f64, Pose)>) -> Result<Self, TrajectoryError> {
        increasing(&samples)?;
        let n = samples.len();
        let slope = |k: usize| {
            let ((t0, p0), (t1, p1)) = (samples[k], samples[k + 1]);
            ((p1 - p0) / (t1 - t0), t1 - t0)
        };
        let velocities = (0..n)
            .map(|k| {
                if k == 0 || k == n - 1 {
                    return Vector3::zeros();
                }
                let ((d0, h0), (d1, h1)) = (slope(k - 1), slope(k));
                (d0 * h1 + d1 * h0) / (h0 + h1)
            })
            .collect();
        Ok(Trajectory {
            waypoints: samples,
            law: Law::Hermite(velocities),
            approach: None,
        })
    }

    /// The test trajectory after Fig. 7: from rest at (0.20, 0.20, 80°) round four
    /// waypoints to x = 0.25 m, y = 0.25 m, ψ = 90°, reached at 4.5 s, then held.
    pub fn fig7() -> Self {
        let p = |x: f64, y: f64, psi_deg: f64| Pose::new(x, y, psi_deg.to_radians());
        Self::new(vec![
            (0.5, p(0.20, 0.20, 80.0)),
            (1.5, p(0.30, 0.21, 95.0)),
            (2.5, p(0.30, 0.30, 100.0)),
            (3.5, p(0.21, 0.30, 85.0)),
            (4.5, p(0.25, 0.25, 90.0)),
        ])
        .expect("fixed waypoints")
    }

    /// Fig. 7 at `speedup` × its speed (> 0): its waypoints' times divided by it (the
    /// limits experiment's 1.5×).
    pub fn fig7_faster(speedup: f64) -> Self {
        let wp = Self::fig7()
            .waypoints
            .iter()
            .map(|(t, x)| (t / speedup, *x))
            .collect();
        Self::new(wp).expect("the Fig. 7 waypoints, rescaled in time")
    }

    /// A hold wherever the robot stands when it begins: one point, which
    /// [`Self::place_here`] puts at the pose held (zero reference velocity).
    pub fn hold_here() -> Self {
        Trajectory {
            waypoints: vec![(0.0, Pose::zeros())],
            law: Law::Here,
            approach: None,
        }
    }

    /// Is this a hold wherever the robot stands?
    pub fn is_here(&self) -> bool {
        self.law == Law::Here
    }

    /// Puts a [`Self::hold_here`] at `x`; nothing for another trajectory. Real-time safe.
    pub fn place_here(&mut self, x: Pose) {
        if self.law == Law::Here {
            self.waypoints[0].1 = x;
        }
    }

    /// The waypoints.
    pub fn waypoints(&self) -> &[(f64, Pose)] {
        &self.waypoints
    }

    /// The first point: where the motion starts.
    pub fn start(&self) -> Pose {
        self.waypoints[0].1
    }

    /// Time of the last waypoint (the hold starts there), after the approach if any.
    pub fn end_time(&self) -> f64 {
        self.approach_s() + self.waypoints.last().map_or(0.0, |w| w.0)
    }

    /// Begins with a move from `from` to the first point over `duration_s`, by the motion
    /// law of the waypoints (at rest at both ends); the trajectory's own time starts after
    /// it. Real-time safe (no allocation): the bridge sets it as it enters Running.
    pub fn set_approach(&mut self, from: Pose, duration_s: f64) {
        self.approach = Some((from, duration_s));
    }

    /// The approach's duration (s); 0 without one.
    pub fn approach_s(&self) -> f64 {
        self.approach.map_or(0.0, |a| a.1)
    }

    /// The duration of an approach of `distance_m` and `turn_rad` whose peak speeds (the
    /// motion law's 1.875 × mean) stay within `speed_m_s` and `turn_rad_s`; at least 0.2 s.
    pub fn approach_duration(
        distance_m: f64,
        turn_rad: f64,
        speed_m_s: f64,
        turn_rad_s: f64,
    ) -> f64 {
        (1.875 * distance_m / speed_m_s)
            .max(1.875 * turn_rad.abs() / turn_rad_s)
            .max(0.2)
    }

    /// The reference at time `t` (s): the approach if any, then at rest at the first
    /// waypoint before it and at the last one after it. Real-time safe.
    pub fn sample(&self, t: f64) -> Sample {
        let t = match self.approach {
            Some((from, dur)) if t < dur => {
                let (s, sd, sdd) = law(t / dur);
                let d = self.start() - from;
                return Sample {
                    x: from + d * s,
                    xdot: d * (sd / dur),
                    xddot: d * (sdd / (dur * dur)),
                };
            }
            Some((_, dur)) => t - dur,
            None => t,
        };
        let w = &self.waypoints;
        let rest = |x: Pose| Sample {
            x,
            xdot: Vector3::zeros(),
            xddot: Vector3::zeros(),
        };
        if t <= w[0].0 {
            return rest(w[0].1);
        }
        // The first waypoint after t (binary search: a CSV may hold a million samples).
        let k = w.partition_point(|(tk, _)| *tk <= t);
        if k == w.len() {
            return rest(w[w.len() - 1].1);
        }
        let ((t0, x0), (t1, x1)) = (w[k - 1], w[k]);
        let dur = t1 - t0;
        let tau = (t - t0) / dur;
        match &self.law {
            Law::RestToRest | Law::Here => {
                let (s, sd, sdd) = law(tau);
                let d = x1 - x0;
                Sample {
                    x: x0 + d * s,
                    xdot: d * (sd / dur),
                    xddot: d * (sdd / (dur * dur)),
                }
            }
            Law::Hermite(v) => hermite(tau, dur, (&x0, &v[k - 1]), (&x1, &v[k])),
        }
    }

    /// The segments between consecutive points, in the trajectory's time (after the
    /// approach, which is one more segment at the front when there is one): (start s,
    /// end s, joined by the cubic Hermite curve rather than the rest-to-rest law). What
    /// [`check`] checks between its samples.
    pub fn segments(&self) -> impl Iterator<Item = (f64, f64, bool)> + '_ {
        let a = self.approach_s();
        let hermite = matches!(self.law, Law::Hermite(_));
        self.approach
            .map(|(_, d)| (0.0, d, false))
            .into_iter()
            .chain(
                self.waypoints
                    .windows(2)
                    .map(move |w| (a + w[0].0, a + w[1].0, hermite)),
            )
    }

    /// The positions at t + dt, t + 2 dt, … (as many as `out` holds): the reference preview
    /// a predictive controller needs. Real-time safe.
    pub fn preview(&self, t: f64, dt: f64, out: &mut [Pose]) {
        for (j, o) in out.iter_mut().enumerate() {
            *o = self.sample(t + (j + 1) as f64 * dt).x;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn velocity_is_continuous_and_acceleration_continuous_at_waypoints() {
        let tr = Trajectory::fig7();
        assert_eq!(
            tr.sample(100.0).x,
            Pose::new(0.25, 0.25, 90f64.to_radians())
        );
        assert_eq!(tr.end_time(), 4.5);
        let h = 1e-7;
        for &(tw, _) in tr.waypoints() {
            let (a, b) = (tr.sample(tw - h), tr.sample(tw + h));
            assert!((a.xdot - b.xdot).norm() < 1e-5, "velocity jump at {tw}");
            assert!(
                (a.xddot - b.xddot).norm() < 1e-4,
                "acceleration jump at {tw}"
            );
            assert!(tr.sample(tw).xdot.norm() < 1e-12);
        }
        // Derivatives agree with finite differences inside segments.
        for t in [0.7, 1.1, 2.0, 3.3, 4.1] {
            let (m, p, c) = (tr.sample(t - 1e-6), tr.sample(t + 1e-6), tr.sample(t));
            assert!(((p.x - m.x) / 2e-6 - c.xdot).norm() < 1e-6);
            assert!(((p.xdot - m.xdot) / 2e-6 - c.xddot).norm() < 1e-4);
        }
    }

    #[test]
    fn an_approach_moves_from_where_the_robot_stands_to_the_start_then_the_motion_follows() {
        let mut tr = Trajectory::fig7();
        let plain = tr.clone();
        let from = Pose::new(0.23, 0.18, 70f64.to_radians());
        let d = tr.start() - from;
        let dur = Trajectory::approach_duration(d.xy().norm(), d.z, 0.02, 20f64.to_radians());
        // 36.1 mm at 20 mm/s peak, 10° at 20°/s peak: the distance decides.
        assert!((dur - 1.875 * d.xy().norm() / 0.02).abs() < 1e-12, "{dur}");
        tr.set_approach(from, dur);
        assert_eq!(tr.sample(0.0).x, from);
        assert_eq!(tr.sample(dur).x, plain.sample(0.0).x);
        assert_eq!(tr.end_time(), plain.end_time() + dur);
        for t in [0.3, 1.0, 2.7, 4.9] {
            assert_eq!(tr.sample(dur + t), plain.sample(t), "t = {t}");
        }
        // Peak speed within the bound, at rest at both ends.
        let peak = (0..=1000)
            .map(|k| tr.sample(dur * k as f64 / 1000.0).xdot.xy().norm())
            .fold(0.0, f64::max);
        assert!(peak <= 0.02 + 1e-9 && peak > 0.0199, "{peak}");
        assert!(tr.sample(dur - 1e-12).xdot.norm() < 1e-9);
    }

    #[test]
    fn preview_samples_the_future() {
        let tr = Trajectory::fig7();
        let mut out = [Pose::zeros(); 5];
        tr.preview(1.0, 0.001, &mut out);
        assert_eq!(out[0], tr.sample(1.001).x);
        assert_eq!(out[4], tr.sample(1.005).x);
    }

    #[test]
    fn waypoints_must_increase_in_time() {
        assert_eq!(Trajectory::new(vec![]), Err(TrajectoryError::Empty));
        let p = Pose::zeros();
        assert_eq!(
            Trajectory::new(vec![(0.0, p), (1.0, p), (1.0, p)]),
            Err(TrajectoryError::NotIncreasing {
                index: 2,
                time_s: 1.0
            })
        );
    }
}
