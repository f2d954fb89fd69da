//! Centralized square-root Generalized Predictive Control (section 4): the prediction model
//! (20) from the reduced dynamics linearised at the current state, the root criterion
//! (32)–(36) solved by QR (dense, paper-faithful) or by the square-root Riccati recursion
//! (structured, same first move), the first move only, (41) for the incremental form, then
//! the DEMUX h → u by the minimum-norm pseudo-inverse (eq. 6), damped near singular poses
//! ([`crate::projection::Inverse`]).
//!
//! The incremental form is made offset-free under constant unmodelled forces by the
//! integrated disturbance of state-space GPC (Ordys & Clarke 1993): a constant generalized
//! force δ enters the prediction, X(k+1) = A X + B (h + δ) + d, and is estimated from the
//! one-step prediction error ε(k) = X(k) − X̂(k|k−1) as δ ← δ + (T/τ) B⁺ ε.

pub mod constrained;
pub mod dense;
pub mod model;
pub mod riccati;

use nalgebra::{Vector3, Vector4};
use quartet_model::Robot;

use self::constrained::ConstrainedSolver;
use self::dense::DenseSolver;
use self::model::{discretise_reduced, state, Discrete, Vec6, Weights};
use self::riccati::RiccatiSolver;
use super::config::{GpcConfig, GpcSolver};
use super::projection::Inverse;
use super::{ControlError, ControlInput, ControlOutput};

/// The GPC controller.
#[derive(Clone, Debug)]
pub struct Gpc {
    cfg: GpcConfig,
    incremental: bool,
    period: f64,
    model: Robot,
    inverse: Inverse,
    dense: Option<DenseSolver>,
    /// The constrained form's solver and the drives' torque limit (N m).
    constrained: Option<(ConstrainedSolver, f64)>,
    h_prev: Vector3<f64>,
    disturbance: Vector3<f64>,
    last: Option<(Vec6, Discrete)>,
}

impl Gpc {
    /// A GPC on the nominal robot model for sample time `period` (s).
    pub fn new(cfg: &GpcConfig, nominal: &Robot, period: f64, incremental: bool) -> Self {
        let mut model = nominal.clone();
        model.friction.drive_coulomb = 0.0; // left to feedback and disturbance estimate
        Gpc {
            cfg: cfg.clone(),
            incremental,
            period,
            inverse: Inverse::new(nominal.platform_radius()),
            model,
            dense: (cfg.solver == GpcSolver::Dense).then(|| DenseSolver::new(cfg.horizon)),
            constrained: None,
            h_prev: Vector3::zeros(),
            disturbance: Vector3::zeros(),
            last: None,
        }
    }

    /// The constrained absolute form ([`constrained`]): the drive torque limit `u_max`
    /// (N m) on the first `cfg.constraint_moves` moves, the null space part of them.
    pub fn constrained(cfg: &GpcConfig, nominal: &Robot, period: f64, u_max: f64) -> Self {
        let mut g = Self::new(cfg, nominal, period, false);
        g.constrained = Some((
            ConstrainedSolver::new(cfg.constraint_moves, cfg.null_space_weight, g.inverse),
            u_max,
        ));
        g
    }

    /// The horizon N: how many reference samples `step` needs.
    pub fn horizon(&self) -> usize {
        self.cfg.horizon
    }

    /// Takes over from another controller: the incremental form continues from the
    /// generalized forces `h` it commanded (its Δh starts there, no bump); the absolute form
    /// has no state to carry, so its first move is its own law's (the step is the difference
    /// of the two laws).
    pub fn start_from(&mut self, h: &Vector3<f64>) {
        self.h_prev = *h;
    }

    /// Anti-windup: the drives were given `u` (N m), not the last step's output (a limit
    /// clipped it). The incremental form continues from the generalized forces A u they
    /// deliver, not from those it asked for, and its disturbance estimate predicts with
    /// them, so a saturation is neither remembered in h nor mistaken for a disturbance. The
    /// absolute form keeps nothing of its output.
    pub fn applied(&mut self, u: &Vector4<f64>) {
        // The incremental form keeps the last step's model, and with it A.
        if let (true, Some((_, m))) = (self.incremental, &self.last) {
            self.h_prev = m.input * u;
        }
    }

    /// The estimated constant disturbance (generalized forces, N and N m).
    pub fn disturbance(&self) -> Vector3<f64> {
        self.disturbance
    }

    fn lambda(&self) -> f64 {
        if self.incremental {
            self.cfg.lambda_inc
        } else {
            self.cfg.lambda_abs
        }
    }

    /// One control step. Real-time safe: no allocation.
    pub fn step(
        &mut self,
        inp: &ControlInput,
        out: &mut ControlOutput,
    ) -> Result<(), ControlError> {
        let n = self.cfg.horizon;
        if inp.preview.len() < n {
            return Err(ControlError::ShortPreview {
                needed: n,
                given: inp.preview.len(),
            });
        }
        let x0 = state(&inp.x_est, &inp.xdot_est);
        // The nominal dynamics at the estimate with the model's own forces (Coulomb
        // friction left out): what `self.model.reduced(x̂, ẋ̂)` gives, bit for bit.
        let red = self
            .model
            .reduced_with_own_forces(inp.dynamics, &inp.xdot_est);
        let mut m = discretise_reduced(&self.model, &red, &inp.xdot_est, self.period)
            .map_err(ControlError::Kinematics)?;
        if self.incremental {
            if let (true, Some((x_last, m_last))) = (self.cfg.disturbance_estimate, &self.last) {
                let pred =
                    m_last.a * x_last + m_last.b * (self.h_prev + self.disturbance) + m_last.d;
                let eps = x0 - pred;
                let bt = m_last.b.transpose();
                if let Some(bb) = (bt * m_last.b).try_inverse() {
                    let gain = (self.period / self.cfg.disturbance_time_constant_s).min(1.0);
                    self.disturbance += bb * (bt * eps) * gain;
                }
            }
            self.last = Some((x0, m));
            m.d += m.b * self.disturbance;
        }
        let w = &inp.preview[..n];
        let h_prev = self.incremental.then_some(&self.h_prev);
        let wt = Weights::new(self.lambda(), self.cfg.psi_weight_m_per_rad);
        if let Some((solver, u_max)) = &mut self.constrained {
            let c = solver
                .solve(&m, &x0, w, &wt, *u_max)
                .ok_or(ControlError::Singular)?;
            self.h_prev = c.h;
            out.h = c.h;
            out.u = c.u;
            out.cost = c.cost;
            out.request = c.request;
            out.limits_active = c.active as u32;
            out.shortfall = c.shortfall;
            out.sum = nalgebra::Vector4::zeros();
            out.unproductive = nalgebra::Vector4::zeros();
            out.disturbance = self.disturbance;
            return Ok(());
        }
        let (first, cost) = match &mut self.dense {
            Some(d) => d.solve(&m, &x0, w, h_prev, &wt),
            None => RiccatiSolver.solve(&m, &x0, w, h_prev, &wt),
        }
        .ok_or(ControlError::Singular)?;
        let h = if self.incremental {
            self.h_prev + first
        } else {
            first
        }; // (41)
        self.h_prev = h;
        out.h = h;
        out.u = self
            .inverse
            .demux(&m.input, &h)
            .ok_or(ControlError::Singular)?;
        out.cost = cost;
        out.request = h;
        out.limits_active = 0;
        out.shortfall = 0.0;
        out.sum = nalgebra::Vector4::zeros();
        out.unproductive = nalgebra::Vector4::zeros();
        out.disturbance = self.disturbance;
        Ok(())
    }
}
