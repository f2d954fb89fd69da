//! State estimation from the encoders: least-squares forward kinematics of the nominal model
//! (four inconsistent drive angles → pose) and an α-β tracking filter for pose and velocity
//! whose prediction step uses the nominal dynamics (2) with the torques applied in the last
//! period, so that the estimate does not lag behind the accelerations a stiff controller
//! commands (a constant-velocity α-β filter does, and destabilises GPC).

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

    /// Feeds the measured drive angles (rad), the drive torques applied since the last
    /// update (N m) and any estimated disturbance in generalized forces (the incremental
    /// GPC's; zero otherwise), which the prediction must include lest a constant force bias
    /// the estimate. Real-time safe.
    pub fn update(
        &mut self,
        nominal: &Robot,
        q1_meas: &Vector4<f64>,
        u_applied: &Vector4<f64>,
        disturbance: &Vector3<f64>,
    ) -> Result<(), KinematicsError> {
        let z = nominal.forward_kinematics(q1_meas, &self.raw)?;
        self.raw = z;
        if !self.started {
            self.x = z;
            self.v = Vector3::zeros();
            self.started = true;
            return Ok(());
        }
        let red = nominal.reduced(&self.x, &self.v)?;
        let acc = red.acceleration_h(&(red.input * u_applied + disturbance));
        let t = self.period;
        let pred = self.x + self.v * t + acc * (0.5 * t * t);
        let v_pred = self.v + acc * t;
        let r = z - pred;
        self.x = pred + r * self.alpha;
        self.v = v_pred + r * (self.beta / t);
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
