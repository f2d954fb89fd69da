//! State estimation from the encoders: least-squares forward kinematics of the nominal model
//! (four inconsistent drive angles → pose) and an α-β tracking filter for pose and velocity.

use nalgebra::{Vector3, Vector4};
use quartet_model::kinematics::{KinematicsError, Pose};
use quartet_model::Robot;

/// Pose and velocity estimate X = [x, ẋ].
#[derive(Clone, Debug)]
pub struct Estimator {
    alpha: f64,
    beta: f64,
    period: f64,
    x: Pose,
    v: Vector3<f64>,
    raw: Pose,
    started: bool,
}

impl Estimator {
    /// An estimator for sample time `period` starting from `guess` (the pose at start-up,
    /// used as the first Gauss–Newton guess).
    pub fn new(alpha: f64, period: f64, guess: Pose) -> Self {
        Estimator {
            alpha,
            beta: alpha * alpha / (2.0 - alpha),
            period,
            x: guess,
            v: Vector3::zeros(),
            raw: guess,
            started: false,
        }
    }

    /// Feeds the measured drive angles (rad). Real-time safe.
    pub fn update(&mut self, nominal: &Robot, q1_meas: &Vector4<f64>) -> Result<(), KinematicsError> {
        let z = nominal.forward_kinematics(q1_meas, &self.raw)?;
        self.raw = z;
        if !self.started {
            self.x = z;
            self.v = Vector3::zeros();
            self.started = true;
            return Ok(());
        }
        let pred = self.x + self.v * self.period;
        let r = z - pred;
        self.x = pred + r * self.alpha;
        self.v += r * (self.beta / self.period);
        Ok(())
    }

    /// Filtered pose.
    pub fn pose(&self) -> Pose {
        self.x
    }

    /// Filtered velocity.
    pub fn velocity(&self) -> Vector3<f64> {
        self.v
    }

    /// The unfiltered least-squares pose of the last measurement.
    pub fn raw_pose(&self) -> Pose {
        self.raw
    }
}
