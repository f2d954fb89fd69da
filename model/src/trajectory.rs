//! Trajectory planning after the paper's Fig. 7: waypoints joined by the classical
//! rest-to-rest motion law s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (continuous, smooth velocity; continuous,
//! piecewise-smooth acceleration, zero at every waypoint), then a hold at the last waypoint.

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
}

/// Why waypoints do not make a trajectory.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// Fewer than one waypoint.
    #[error("a trajectory needs at least one waypoint")]
    Empty,
    /// Times not strictly increasing.
    #[error("waypoint {index} at {time_s} s is not after the one before it")]
    NotIncreasing {
        /// Index of the offending waypoint.
        index: usize,
        /// Its time.
        time_s: f64,
    },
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
    /// A trajectory through `waypoints` (time s, pose).
    pub fn new(waypoints: Vec<(f64, Pose)>) -> Result<Self, TrajectoryError> {
        if waypoints.is_empty() {
            return Err(TrajectoryError::Empty);
        }
        for (i, w) in waypoints.windows(2).enumerate() {
            if w[1].0 <= w[0].0 || !w[1].0.is_finite() {
                return Err(TrajectoryError::NotIncreasing {
                    index: i + 1,
                    time_s: w[1].0,
                });
            }
        }
        Ok(Trajectory { waypoints })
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

    /// The waypoints.
    pub fn waypoints(&self) -> &[(f64, Pose)] {
        &self.waypoints
    }

    /// Time of the last waypoint (the hold starts there).
    pub fn end_time(&self) -> f64 {
        self.waypoints.last().map_or(0.0, |w| w.0)
    }

    /// The reference at time `t` (s): at rest at the first waypoint before it and at the
    /// last one after it. Real-time safe.
    pub fn sample(&self, t: f64) -> Sample {
        let w = &self.waypoints;
        let rest = |x: Pose| Sample {
            x,
            xdot: Vector3::zeros(),
            xddot: Vector3::zeros(),
        };
        if t <= w[0].0 {
            return rest(w[0].1);
        }
        let Some(k) = w.iter().position(|(tk, _)| *tk > t) else {
            return rest(w[w.len() - 1].1);
        };
        let ((t0, x0), (t1, x1)) = (w[k - 1], w[k]);
        let dur = t1 - t0;
        let (s, sd, sdd) = law((t - t0) / dur);
        let d = x1 - x0;
        Sample {
            x: x0 + d * s,
            xdot: d * (sd / dur),
            xddot: d * (sdd / (dur * dur)),
        }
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
