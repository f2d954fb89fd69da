//! The controllers of the paper, as plain structs with preallocated state and a `step` that
//! knows nothing of CAN, clocks or files: decentralized PSD with the reductive projection
//! ([`psd`], [`projection`]) and centralized square-root GPC in absolute and incremental
//! form ([`gpc`]; the absolute one also with the drive limits as constraints,
//! [`gpc::constrained`]), plus the state estimator they share ([`estimator`]) and the one
//! control step around them that the runtime and the offline experiments both take
//! ([`step`]).
//!
//! This crate knows no CAN, clock, thread or file: the runtime (quartet-runtime) hosts the
//! controllers, the offline experiments run them against the simulated plant.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod config;
pub mod estimator;
pub mod gpc;
pub mod ldp;
pub mod linalg;
pub mod projection;
pub mod psd;
pub mod step;
pub mod time_scaling;

use nalgebra::{Vector3, Vector4};
use quartet_model::dynamics::Reduced;
use quartet_model::kinematics::{KinematicsError, Pose};
use quartet_model::Robot;

pub use config::{ControlConfig, ControllerKind};

/// What a controller sees each cycle.
#[derive(Clone, Copy, Debug)]
pub struct ControlInput<'a> {
    /// Measured drive angles q1 (rad).
    pub q1_meas: Vector4<f64>,
    /// Reference drive angles: nominal inverse kinematics of the reference pose (rad).
    pub q1_ref: Vector4<f64>,
    /// Estimated pose.
    pub x_est: Pose,
    /// Estimated velocity.
    pub xdot_est: Vector3<f64>,
    /// The nominal model's reduced dynamics (17)–(19) at the estimate (x̂, ẋ̂), as the
    /// estimator found them for its next prediction: their input matrix A = Rᵀ T is the
    /// DEMUX's and the projection's, the GPC linearises them.
    pub dynamics: &'a Reduced,
    /// Reference poses x(k+1), …, x(k+N).
    pub preview: &'a [Pose],
}

/// What a controller computes each cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControlOutput {
    /// Drive-joint torques u (N m), before saturation.
    pub u: Vector4<f64>,
    /// Generalized forces h = A u (N, N, N m).
    pub h: Vector3<f64>,
    /// PSD sum channels S (N m); zero for GPC.
    pub sum: Vector4<f64>,
    /// Their unproductive part (I − P) S (N m).
    pub unproductive: Vector4<f64>,
    /// GPC criterion value ‖c_z‖²; zero for PSD.
    pub cost: f64,
    /// GPC disturbance estimate (incremental form).
    pub disturbance: Vector3<f64>,
    /// The generalized forces the unconstrained law asks for (N, N, N m): h itself for
    /// every controller but the constrained GPC, whose h is what the limits let it plan.
    pub request: Vector3<f64>,
    /// Drive limits active in the constrained GPC's plan (0 for the others).
    pub limits_active: u32,
    /// The constrained GPC: the part of the request beyond the drives' reach (0..1; the
    /// force delivered keeps the request's direction); 0 for the others.
    pub shortfall: f64,
}

/// Why a step failed: `Copy`, no allocation.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// The pose is singular: A has lost rank.
    #[error("singular configuration: the input matrix A lost rank")]
    Singular,
    /// The nominal kinematics failed at the estimate.
    #[error("kinematics: {0}")]
    Kinematics(KinematicsError),
    /// Fewer reference samples than the horizon.
    #[error("the reference preview has {given} samples, the horizon needs {needed}")]
    ShortPreview {
        /// Horizon.
        needed: usize,
        /// Given.
        given: usize,
    },
}

/// One of the four controllers.
#[derive(Clone, Debug)]
pub enum Controller {
    /// PSD, with or without projection.
    Psd(Box<psd::Psd>),
    /// GPC, absolute or incremental.
    Gpc(Box<gpc::Gpc>),
}

impl Controller {
    /// The controller `kind` for the nominal robot and sample time `period` (s).
    pub fn new(kind: ControllerKind, cfg: &ControlConfig, nominal: &Robot, period: f64) -> Self {
        let limit = nominal.drive.torque_limit();
        let inverse = projection::Inverse::new(nominal.platform_radius());
        match kind {
            ControllerKind::Psd => Controller::Psd(Box::new(psd::Psd::new(
                &cfg.psd, period, limit, inverse, false,
            ))),
            ControllerKind::PsdProjection => Controller::Psd(Box::new(psd::Psd::new(
                &cfg.psd, period, limit, inverse, true,
            ))),
            ControllerKind::Gpc => {
                Controller::Gpc(Box::new(gpc::Gpc::new(&cfg.gpc, nominal, period, false)))
            }
            ControllerKind::GpcIncremental => {
                Controller::Gpc(Box::new(gpc::Gpc::new(&cfg.gpc, nominal, period, true)))
            }
            ControllerKind::GpcConstrained => Controller::Gpc(Box::new(gpc::Gpc::constrained(
                &cfg.gpc, nominal, period, limit,
            ))),
        }
    }

    /// Reference samples needed per step (0 for PSD).
    pub fn preview_len(&self) -> usize {
        match self {
            Controller::Psd(_) => 0,
            Controller::Gpc(g) => g.horizon(),
        }
    }

    /// Takes over from the controller whose last output was `prev` (see
    /// [`psd::Psd::start_from`], [`gpc::Gpc::start_from`]).
    pub fn start_from(&mut self, prev: &ControlOutput) {
        match self {
            Controller::Psd(p) => p.start_from(&prev.u),
            Controller::Gpc(g) => g.start_from(&prev.h),
        }
    }

    /// The drives were given `u` (N m) instead of the last output's torques (a limit
    /// clipped them): the incremental GPC continues from what was applied (anti-windup,
    /// [`gpc::Gpc::applied`]); no effect on the others. Real-time safe.
    pub fn applied(&mut self, u: &nalgebra::Vector4<f64>) {
        if let Controller::Gpc(g) = self {
            g.applied(u);
        }
    }

    /// Switches the PSD projection (no effect on GPC).
    pub fn set_projection(&mut self, on: bool) {
        if let Controller::Psd(p) = self {
            p.set_projection(on);
        }
    }

    /// One control step. Real-time safe: no allocation.
    pub fn step(
        &mut self,
        inp: &ControlInput,
        out: &mut ControlOutput,
    ) -> Result<(), ControlError> {
        // Each step's output is its own: no field a controller does not set (PSD sets no
        // disturbance, request or limit figures) outlives a switch from another one.
        *out = ControlOutput::default();
        match self {
            Controller::Psd(p) => {
                p.step(inp, out)?;
                out.request = out.h;
                Ok(())
            }
            Controller::Gpc(g) => g.step(inp, out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quartet_model::trajectory::Trajectory;
    use quartet_model::Description;

    /// After the incremental GPC has estimated a disturbance, a switch to PSD leaves none
    /// behind in the output the loop feeds back to the estimator.
    #[test]
    fn no_output_field_outlives_a_controller_switch() {
        let d = Description::default_robot();
        let robot = Robot::nominal(&d);
        let cfg = ControlConfig::default();
        let tr = Trajectory::fig7();
        let mut out = ControlOutput::default();
        let mut gpc = Controller::new(ControllerKind::GpcIncremental, &cfg, &robot, 1e-3);
        let mut preview = vec![Pose::zeros(); gpc.preview_len()];
        let s = tr.sample(1.2);
        let x = s.x + Vector3::new(1e-4, -5e-5, 1e-3);
        let dynamics = robot.reduced(&x, &s.xdot).unwrap();
        let (q1_meas, q1_ref) = (dynamics.config.q1(), robot.drive_angles(&s.x).unwrap());
        let base = ControlInput {
            q1_meas,
            q1_ref,
            x_est: x,
            xdot_est: s.xdot,
            dynamics: &dynamics,
            preview: &[],
        };
        for k in 0..5 {
            tr.preview(1.2 + k as f64 * 1e-3, 1e-3, &mut preview);
            let inp = ControlInput {
                preview: &preview,
                ..base
            };
            gpc.step(&inp, &mut out).unwrap();
        }
        assert!(
            out.disturbance.norm() > 0.0,
            "the GPC estimated no disturbance"
        );
        let mut psd = Controller::new(ControllerKind::Psd, &cfg, &robot, 1e-3);
        psd.start_from(&out);
        let inp = ControlInput {
            preview: &preview,
            ..base
        };
        psd.step(&inp, &mut out).unwrap();
        assert_eq!(out.disturbance, Vector3::zeros());
        assert_eq!(out.request, out.h);
        assert_eq!((out.limits_active, out.shortfall, out.cost), (0, 0.0, 0.0));
    }
}
