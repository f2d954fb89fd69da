//! One control step, as the bridge takes it every period on the drives and the offline
//! experiments take it against the simulated plant: the pose estimate from the encoders,
//! the reference at the path time with its preview, the controller, the drive limit with
//! anti-windup, and the path clock of time scaling. One implementation for both, so that an
//! experiment's figure is the loop's.
//!
//! ```text
//! q1_meas ─► estimate ─► x̂, ẋ̂, A(x̂) ─► admit ─► controller(r(τ), r(τ+T…)) ─► u
//!                                                                   │
//!            path clock τ ◄─ shortfall ◄───────────── limit, anti-windup ◄┘
//! ```

use nalgebra::{Matrix3x4, Vector4};
use quartet_model::kinematics::{KinematicsError, Pose};
use quartet_model::trajectory::Trajectory;
use quartet_model::Robot;

use crate::estimator::Estimator;
use crate::time_scaling::PathClock;
use crate::{ControlError, ControlInput, ControlOutput, Controller};

/// The controller with everything a step needs around it. Real-time safe after
/// construction: no allocation.
#[derive(Clone, Debug)]
pub struct ControlStep {
    /// The controller (the operator may swap it).
    pub ctl: Controller,
    /// The pose estimate.
    pub est: Estimator,
    /// The last step's output.
    pub out: ControlOutput,
    /// The path time where time scaling is on.
    pub path: Option<PathClock>,
    /// Room for the reference preview.
    preview: Vec<Pose>,
    /// The control period (s).
    period: f64,
}

/// The reference a step followed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Followed {
    /// The reference pose r(τ).
    pub x_ref: Pose,
    /// Its drive angles by the nominal inverse kinematics (rad).
    pub q1_ref: Vector4<f64>,
    /// The input matrix A at the estimate (the DEMUX's).
    pub a: Matrix3x4<f64>,
}

/// Why a step failed, with `E` the caller's own refusal ([`ControlStep::step`]'s `admit`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepError<E> {
    /// No estimate yet (no update has run).
    NoEstimate,
    /// The estimate lies where the nominal kinematics have no solution.
    Estimate(KinematicsError),
    /// The caller refused the input matrix at the estimate (a singularity bound).
    Refused(E),
    /// The reference pose has no drive angles.
    Reference(KinematicsError),
    /// The controller failed.
    Control(ControlError),
}

impl ControlStep {
    /// `ctl` with the estimate `est`, `path` where time scaling is on, at `period` (s), with
    /// room for a preview of `preview_capacity` poses (the longest horizon the controller
    /// may be swapped to).
    pub fn new(
        ctl: Controller,
        est: Estimator,
        path: Option<PathClock>,
        period: f64,
        preview_capacity: usize,
    ) -> Self {
        let n = preview_capacity.max(ctl.preview_len());
        ControlStep {
            ctl,
            est,
            out: ControlOutput::default(),
            path,
            preview: vec![Pose::zeros(); n],
            period,
        }
    }

    /// The estimate from the drive angles `q1_meas` (rad), with the torques `u_applied`
    /// (N m) since the last one and the last output's disturbance estimate.
    pub fn estimate(
        &mut self,
        nominal: &Robot,
        q1_meas: &Vector4<f64>,
        u_applied: &Vector4<f64>,
    ) -> Result<(), KinematicsError> {
        self.est
            .update(nominal, q1_meas, u_applied, &self.out.disturbance)
    }

    /// The path time τ at trajectory time `t` (s): `t` less the path clock's lag.
    pub fn path_time(&self, t: f64) -> f64 {
        self.path.as_ref().map_or(t, |c| t - c.lag())
    }

    /// The controller's step at path time `tau` (s) of `traj` for the measured drive angles
    /// `q1_meas` (rad): the dynamics at the estimate, `admit`ted by the caller, the
    /// reference and its preview (spaced by the path clock's step), the controller. The
    /// output is in [`ControlStep::out`].
    pub fn step<E>(
        &mut self,
        nominal: &Robot,
        traj: &Trajectory,
        tau: f64,
        q1_meas: &Vector4<f64>,
        admit: impl FnOnce(&Matrix3x4<f64>) -> Result<(), E>,
    ) -> Result<Followed, StepError<E>> {
        let dynamics = self
            .est
            .dynamics()
            .ok_or(StepError::NoEstimate)?
            .map_err(StepError::Estimate)?;
        let a = dynamics.input;
        admit(&a).map_err(StepError::Refused)?;
        let x_ref = traj.sample(tau).x;
        let q1_ref = nominal.drive_angles(&x_ref).map_err(StepError::Reference)?;
        let n = self.ctl.preview_len();
        let dt = self.path.as_ref().map_or(self.period, PathClock::step);
        traj.preview(tau, dt, &mut self.preview[..n]);
        let inp = ControlInput {
            q1_meas: *q1_meas,
            q1_ref,
            x_est: self.est.pose(),
            xdot_est: self.est.velocity(),
            dynamics,
            preview: &self.preview[..n],
        };
        self.ctl
            .step(&inp, &mut self.out)
            .map_err(StepError::Control)?;
        Ok(Followed { x_ref, q1_ref, a })
    }

    /// `asked` (any unit; `to_nm` turns it into N m) within ±`limit`; with `anti_windup`,
    /// where the limit cut it, the controller continues from what it let through.
    pub fn limit(
        &mut self,
        asked: &Vector4<f64>,
        limit: f64,
        to_nm: f64,
        anti_windup: bool,
    ) -> Vector4<f64> {
        let given = asked.map(|v| v.clamp(-limit, limit));
        if anti_windup && given != *asked {
            self.ctl.applied(&(given * to_nm));
        }
        given
    }

    /// The path clock one period on, by the last output's shortfall; returns its lag before
    /// (s; 0 without time scaling).
    pub fn advance_path(&mut self) -> f64 {
        match &mut self.path {
            Some(c) => {
                let lag = c.lag();
                c.advance(self.out.shortfall);
                lag
            }
            None => 0.0,
        }
    }
}
