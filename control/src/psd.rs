//! Decentralized PSD control (section 3): one discrete PID per drive in the positional
//! algorithm, u = Kp e + S + D, with a filtered derivative and conditional-integration
//! anti-windup, and optionally the reductive projection (eq. 12, Fig. 3–4) inside the sum
//! (integral) channels.
//!
//! Sum channel with projection: the unproductive part (I − P) of the channel input is
//! removed and the unproductive part already accumulated decays with time constant τ:
//!     S(k) = S(k−1) + P·Ki·T·e(k) − (T/τ)·(I − P)·S(k−1).
//! A P = A, so neither term changes the generalized forces h = A u: the drives stop fighting
//! without a bump in the motion (Fig. 8 after 15.8 s).

use nalgebra::{Matrix4, Vector4};

use super::config::PsdConfig;
use super::projection::Inverse;
use super::{ControlError, ControlInput, ControlOutput};
use quartet_model::kinematics::wrap_angle;

/// Four PSD controllers and their sum channels.
#[derive(Clone, Debug)]
pub struct Psd {
    cfg: PsdConfig,
    period: f64,
    torque_limit: f64,
    inverse: Inverse,
    projection: bool,
    sum: Vector4<f64>,
    deriv: Vector4<f64>,
    last_error: Option<Vector4<f64>>,
    /// A bumpless start: the drive torques the controller before this one commanded.
    take_over: Option<Vector4<f64>>,
}

impl Psd {
    /// PSD controllers for sample time `period` (s) and drive torque limit (N m), the
    /// projection formed by `inverse` (damped near singular poses).
    pub fn new(
        cfg: &PsdConfig,
        period: f64,
        torque_limit: f64,
        inverse: Inverse,
        projection: bool,
    ) -> Self {
        Psd {
            cfg: cfg.clone(),
            period,
            torque_limit,
            inverse,
            projection,
            sum: Vector4::zeros(),
            deriv: Vector4::zeros(),
            last_error: None,
            take_over: None,
        }
    }

    /// Switches the reductive projection on or off (at run time: the Fig. 8 experiment).
    pub fn set_projection(&mut self, on: bool) {
        self.projection = on;
    }

    /// Takes over from another controller without a bump: at the next step the sum
    /// channels start at `u` (the torques it commanded, N m) less that step's proportional
    /// and derivative parts, so that u continues; the step adds only its own integration,
    /// Ki·T·e.
    pub fn start_from(&mut self, u: &Vector4<f64>) {
        self.take_over = Some(*u);
    }

    /// Is the projection on?
    pub fn projection(&self) -> bool {
        self.projection
    }

    /// The sum channels S (N m).
    pub fn sum(&self) -> &Vector4<f64> {
        &self.sum
    }

    /// One control step. Real-time safe: no allocation.
    pub fn step(
        &mut self,
        inp: &ControlInput,
        out: &mut ControlOutput,
    ) -> Result<(), ControlError> {
        let t = self.period;
        let e = Vector4::from_fn(|i, _| wrap_angle(inp.q1_ref[i] - inp.q1_meas[i]));
        let de = self.last_error.map_or(Vector4::zeros(), |l| e - l);
        self.last_error = Some(e);
        let tf = self.cfg.derivative_filter_s;
        self.deriv = self.deriv * (tf / (tf + t)) + de * (self.cfg.kd_nm_s_per_rad / (tf + t));
        let p = self
            .inverse
            .projection(&inp.dynamics.input)
            .ok_or(ControlError::Singular)?;
        if let Some(u) = self.take_over.take() {
            let l = self.torque_limit;
            self.sum = (u - e * self.cfg.kp_nm_per_rad - self.deriv).map(|s| s.clamp(-l, l));
        }
        let unproductive_before = (Matrix4::identity() - p) * self.sum;

        // Sum channel input with conditional integration: a channel that is saturated and
        // would integrate further into saturation holds.
        let mut input = e * (self.cfg.ki_nm_per_rad_s * t);
        let trial = e * self.cfg.kp_nm_per_rad + self.sum + self.deriv;
        for i in 0..4 {
            if trial[i].abs() >= self.torque_limit && trial[i].signum() == e[i].signum() {
                input[i] = 0.0;
            }
        }
        if self.projection {
            let decay = (t / self.cfg.projection_decay_s).min(1.0);
            input = p * input - unproductive_before * decay;
        }
        self.sum += input;
        self.sum = self
            .sum
            .map(|s| s.clamp(-self.torque_limit, self.torque_limit));

        out.u = e * self.cfg.kp_nm_per_rad + self.sum + self.deriv;
        out.h = inp.dynamics.input * out.u;
        out.sum = self.sum;
        out.unproductive = (Matrix4::identity() - p) * self.sum;
        out.cost = 0.0;
        Ok(())
    }
}
