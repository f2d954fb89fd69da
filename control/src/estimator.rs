//! State estimation from the encoders: least-squares forward kinematics of the nominal model
//! (four inconsistent drive angles → pose) and an α-β tracking filter for pose and velocity
//! whose prediction step uses the nominal dynamics (2) with the torques applied in the last
//! period, so that the estimate does not lag behind the accelerations a stiff controller
//! commands (a constant-velocity α-β filter does, and destabilises GPC).

use nalgebra::{Vector3, Vector4};
use quartet_model::dynamics::Reduced;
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
    /// The nominal reduced dynamics at (x, v), for the next prediction and the controller
    /// (computed once per update); `None` before the first update.
    dynamics: Option<Result<Reduced, KinematicsError>>,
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
            dynamics: None,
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
        let Some(dynamics) = self.dynamics else {
            // The first measurement: the estimate starts there, at rest.
            self.x = z;
            self.v = Vector3::zeros();
            self.dynamics = Some(nominal.reduced(&self.x, &self.v));
            return Ok(());
        };
        let red = dynamics?;
        let acc = red.acceleration_h(&(red.input * u_applied + disturbance));
        let t = self.period;
        let pred = self.x + self.v * t + acc * (0.5 * t * t);
        let v_pred = self.v + acc * t;
        let r = z - pred;
        self.x = pred + r * self.alpha;
        self.v = v_pred + r * (self.beta / t);
        self.dynamics = Some(nominal.reduced(&self.x, &self.v));
        Ok(())
    }

    /// The nominal model's reduced dynamics (17)–(19) at the estimate ([`pose`],
    /// [`velocity`]), as the next update's prediction will use them: the controller's
    /// input matrix and the GPC's linearisation, computed once. Err: the estimate lies
    /// where the nominal kinematics have no solution (the next update fails with it too);
    /// `None` before the first update.
    ///
    /// [`pose`]: Estimator::pose
    /// [`velocity`]: Estimator::velocity
    pub fn dynamics(&self) -> Option<Result<&Reduced, KinematicsError>> {
        self.dynamics.as_ref().map(|d| d.as_ref().map_err(|e| *e))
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

#[cfg(test)]
mod tests {
    use super::*;
    use quartet_model::trajectory::Trajectory;
    use quartet_model::Description;

    #[test]
    fn the_dynamics_handed_over_are_the_nominal_models_at_the_estimate() {
        let nominal = Robot::nominal(&Description::default_robot());
        let tr = Trajectory::fig7();
        let mut est = Estimator::new(0.5, 1e-3, tr.sample(0.0).x);
        assert!(est.dynamics().is_none(), "nothing before the first update");
        let u = Vector4::new(0.02, -0.01, 0.015, 0.0);
        for k in 0..400 {
            let x = tr.sample(0.3 + k as f64 * 1e-3).x;
            let q1 = nominal.drive_angles(&x).unwrap();
            est.update(&nominal, &q1, &u, &Vector3::zeros()).unwrap();
            let got = est.dynamics().unwrap().unwrap();
            let want = nominal.reduced(&est.pose(), &est.velocity()).unwrap();
            assert_eq!(
                (got.force, got.mass, got.bias, got.input),
                (want.force, want.mass, want.bias, want.input),
                "update {k}"
            );
        }
        assert!(est.velocity().norm() > 0.0, "the estimate moved");
    }
}
