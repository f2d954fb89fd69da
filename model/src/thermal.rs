//! The drives' I²t thermal model: θ' = (i²/I_cont² − θ)/τ, θ the thermal load (1 = 100 %),
//! I_cont the continuous current rating and τ the thermal time constant (the robot
//! description's `[drives] continuous_current_a`, `thermal_time_constant_s`). A drive trips
//! when θ reaches 1. The emulated drives (quartet-plantsim) protect themselves by it; the
//! offline experiments report when a real drive would have.

/// A drive's thermal load.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Thermal {
    /// Thermal load θ (1 = 100 %).
    pub load: f64,
}

impl Thermal {
    /// Integrates over `dt` (s) at current `current_a` (A), exact for a constant current,
    /// with the rating `continuous_a` (A) and the time constant `tau_s` (s). True at the trip.
    pub fn step(&mut self, current_a: f64, continuous_a: f64, tau_s: f64, dt: f64) -> bool {
        let target = (current_a / continuous_a).powi(2);
        let a = (-dt / tau_s).exp();
        self.load = target + (self.load - target) * a;
        self.load >= 1.0
    }
}
