//! One drive's physics: brushed DC motor with an inner PI current loop (PWM voltage limited
//! by the supply, setpoint limited by the current limit), gearhead, quadrature encoder on the
//! motor shaft, 12-bit current sensor, I²t thermal protection.

use quartet_model::description::Drives;
use quartet_model::rng::SplitMix64;

/// Electrical and sensor parameters of a drive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorParams {
    /// Winding resistance (Ω).
    pub r: f64,
    /// Winding inductance (H).
    pub l: f64,
    /// Kt = Ke (N m/A, V s/rad).
    pub kt: f64,
    /// Gear ratio.
    pub gear: f64,
    /// Gear efficiency.
    pub efficiency: f64,
    /// Supply voltage (V).
    pub supply_v: f64,
    /// Setpoint limit (A).
    pub current_limit: f64,
    /// Continuous current of the I²t model (A).
    pub continuous_current: f64,
    /// Thermal time constant (s).
    pub thermal_tau: f64,
    /// Instantaneous overcurrent trip (A).
    pub overcurrent_trip: f64,
    /// Current loop bandwidth (Hz).
    pub loop_bandwidth_hz: f64,
    /// Current loop period (s).
    pub loop_period: f64,
    /// Encoder counts per motor revolution.
    pub counts_per_rev: u32,
    /// Current sensor noise σ (A).
    pub sensor_noise: f64,
}

impl MotorParams {
    /// From the robot description's `[drives]`.
    pub fn from_description(d: &Drives) -> Self {
        MotorParams {
            r: d.resistance_ohm,
            l: d.inductance_h,
            kt: d.torque_constant_nm_per_a,
            gear: d.gear_ratio,
            efficiency: d.gear_efficiency,
            supply_v: d.supply_voltage_v,
            current_limit: d.current_limit_a,
            continuous_current: d.continuous_current_a,
            thermal_tau: d.thermal_time_constant_s,
            overcurrent_trip: d.overcurrent_trip_a,
            loop_bandwidth_hz: d.current_loop_bandwidth_hz,
            loop_period: 1.0 / d.current_loop_rate_hz,
            counts_per_rev: 4 * d.encoder_lines,
            sensor_noise: d.current_sensor_noise_a,
        }
    }

    /// The closed current loop's time constant τ = 1 / (2π f_bw) (s): with the PI zero on
    /// the winding pole (Ki/Kp = R/L) the loop answers a setpoint step like 1 − e^(−t/τ).
    pub fn loop_time_constant(&self) -> f64 {
        1.0 / (2.0 * std::f64::consts::PI * self.loop_bandwidth_hz)
    }

    /// Joint torque per ampere (N m/A).
    pub fn torque_per_amp(&self) -> f64 {
        self.kt * self.gear * self.efficiency
    }
}

/// The motor winding and its PI current controller.
#[derive(Clone, Debug, PartialEq)]
pub struct CurrentLoop {
    p: MotorParams,
    kp: f64,
    ki: f64,
    decay: f64,
    /// Winding current (A), the true one.
    pub current: f64,
    integral: f64,
    /// Last applied terminal voltage (V).
    pub voltage: f64,
}

impl CurrentLoop {
    /// A loop at rest: Kp = L ω_c, Ki = R ω_c (pole-zero cancellation).
    pub fn new(p: MotorParams) -> Self {
        let wc = 2.0 * std::f64::consts::PI * p.loop_bandwidth_hz;
        CurrentLoop {
            p,
            kp: p.l * wc,
            ki: p.r * wc,
            decay: (-p.loop_period * p.r / p.l).exp(),
            current: 0.0,
            integral: 0.0,
            voltage: 0.0,
        }
    }

    /// One PWM period: the PI computes the voltage from the current error (clamped to the
    /// supply, with conditional integration), then the winding di/dt = (V − R i − Ke ω)/L is
    /// integrated exactly over the period with the motor speed `omega_motor` (rad/s) held.
    pub fn step(&mut self, setpoint: f64, omega_motor: f64) {
        let sp = setpoint.clamp(-self.p.current_limit, self.p.current_limit);
        let t = self.p.loop_period;
        let e = sp - self.current;
        let unclamped = self.kp * e + self.integral + self.ki * t * e;
        let v = unclamped.clamp(-self.p.supply_v, self.p.supply_v);
        if v == unclamped {
            self.integral += self.ki * t * e;
        }
        self.voltage = v;
        let i_inf = (v - self.p.kt * omega_motor) / self.p.r;
        self.current = i_inf + (self.current - i_inf) * self.decay;
    }

    /// One PWM period with the bridge off: the winding current decays through the
    /// freewheeling diodes with L/R and then stays zero (no braking current: the open bridge
    /// does not close the circuit for the back-EMF). The PI is reset.
    pub fn disable(&mut self) {
        self.integral = 0.0;
        self.voltage = 0.0;
        self.current *= self.decay;
        if self.current.abs() < 1e-6 {
            self.current = 0.0;
        }
    }
}

/// Encoder counts of a motor-shaft angle: floor(angle × counts/rev / 2π).
pub fn encoder_counts(motor_angle_rad: f64, counts_per_rev: u32) -> i64 {
    (motor_angle_rad * counts_per_rev as f64 / (2.0 * std::f64::consts::PI)).floor() as i64
}

/// The 12-bit current sensor: code = round((i + offset + noise) / LSB), saturated to the
/// signed 12-bit range; the code is what the feedback frame carries.
#[derive(Clone, Debug)]
pub struct CurrentSensor {
    /// LSB (A).
    pub lsb: f64,
    /// Fixed offset of this sensor (A).
    pub offset: f64,
    /// Noise σ (A).
    pub noise: f64,
}

impl CurrentSensor {
    /// 12-bit signed codes.
    pub const MIN_CODE: i64 = -2048;
    /// 12-bit signed codes.
    pub const MAX_CODE: i64 = 2047;

    /// Samples the current.
    pub fn sample(&self, current: f64, rng: &mut SplitMix64) -> i64 {
        let v = current + self.offset + self.noise * rng.normal();
        ((v / self.lsb).round() as i64).clamp(Self::MIN_CODE, Self::MAX_CODE)
    }
}

/// The I²t thermal model (quartet_model::thermal), stepped with a drive's parameters.
pub use quartet_model::thermal::Thermal;

/// [`Thermal::step`] with the rating and time constant of `p`. True at the trip.
pub fn thermal_step(th: &mut Thermal, i: f64, p: &MotorParams, dt: f64) -> bool {
    th.step(i, p.continuous_current, p.thermal_tau, dt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use quartet_model::Description;

    fn params() -> MotorParams {
        MotorParams::from_description(&Description::default_robot().drives)
    }

    #[test]
    fn current_loop_step_response_is_first_order_within_5_percent() {
        let p = params();
        let tau = p.loop_time_constant();
        for step in [1.0, -2.5, 4.0] {
            let mut cl = CurrentLoop::new(p);
            let mut worst: f64 = 0.0;
            let n = (8.0 * tau / p.loop_period) as usize;
            for k in 1..=n {
                cl.step(step, 0.0);
                let t = k as f64 * p.loop_period;
                let analytic = step * (1.0 - (-t / tau).exp());
                worst = worst.max((cl.current - analytic).abs() / step.abs());
            }
            assert!(
                worst < 0.05,
                "step {step} A: worst deviation {:.2} % of the step",
                worst * 100.0
            );
            assert!((cl.current - step).abs() < 0.01 * step.abs(), "settles");
        }
    }

    #[test]
    fn voltage_saturates_at_the_supply_and_back_emf_limits_speed_current() {
        let p = params();
        let mut cl = CurrentLoop::new(p);
        // At high speed the back-EMF eats the supply: the loop cannot reach the setpoint.
        let omega = 0.9 * p.supply_v / p.kt;
        for _ in 0..2000 {
            cl.step(p.current_limit, omega);
        }
        assert_eq!(cl.voltage, p.supply_v);
        let reachable = (p.supply_v - p.kt * omega) / p.r;
        assert!(
            (cl.current - reachable).abs() < 1e-6,
            "{} vs {reachable}",
            cl.current
        );
        // Setpoints beyond the limit are clamped.
        let mut cl = CurrentLoop::new(p);
        for _ in 0..4000 {
            cl.step(100.0, 0.0);
        }
        assert!((cl.current - p.current_limit).abs() < 1e-3);
    }

    #[test]
    fn encoder_counts_are_the_floor_of_angle_times_resolution() {
        let cpr = 2000;
        let lsb = 2.0 * std::f64::consts::PI / cpr as f64;
        assert_eq!(encoder_counts(0.0, cpr), 0);
        assert_eq!(encoder_counts(lsb * 0.999, cpr), 0);
        assert_eq!(encoder_counts(lsb * 1.001, cpr), 1);
        assert_eq!(encoder_counts(-lsb * 0.001, cpr), -1);
        assert_eq!(
            encoder_counts(2.0 * std::f64::consts::PI * 20.0 + 1e-9, cpr),
            40_000
        );
        assert_eq!(encoder_counts(-3.5 * lsb, cpr), -4);
    }

    #[test]
    fn adc_quantises_to_its_lsb_with_the_given_noise_and_offset() {
        let s = CurrentSensor {
            lsb: 0.005,
            offset: 0.0125,
            noise: 0.01,
        };
        let mut rng = SplitMix64::new(7);
        let n = 100_000;
        let codes: Vec<i64> = (0..n).map(|_| s.sample(1.0, &mut rng)).collect();
        let vals: Vec<f64> = codes.iter().map(|c| *c as f64 * s.lsb).collect();
        let mean = vals.iter().sum::<f64>() / n as f64;
        let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        assert!((mean - 1.0125).abs() < 3e-4, "mean {mean}");
        // Quantisation adds LSB²/12 to the variance.
        let expect = (0.01f64.powi(2) + 0.005f64.powi(2) / 12.0).sqrt();
        assert!((sd - expect).abs() < 2e-4, "sd {sd} vs {expect}");
        // Noise-free: exact rounding; saturation at the 12-bit ends.
        let q = CurrentSensor {
            lsb: 0.005,
            offset: 0.0,
            noise: 0.0,
        };
        assert_eq!(q.sample(0.0124, &mut rng), 2);
        assert_eq!(q.sample(0.0126, &mut rng), 3);
        assert_eq!(q.sample(50.0, &mut rng), 2047);
        assert_eq!(q.sample(-50.0, &mut rng), -2048);
    }

    #[test]
    fn i2t_trips_on_sustained_overcurrent_only() {
        let p = params();
        let mut th = Thermal::default();
        // At the continuous current it approaches but never reaches 100 %.
        for _ in 0..100_000 {
            assert!(!thermal_step(
                &mut th,
                p.continuous_current * 0.99,
                &p,
                1e-3
            ));
        }
        // At twice the continuous current: θ = 4(1 − e^(−t/τ)) reaches 1 at t = τ ln(4/3).
        let mut th = Thermal::default();
        let mut t = 0.0;
        while !thermal_step(&mut th, 2.0 * p.continuous_current, &p, 1e-3) {
            t += 1e-3;
        }
        let expect = p.thermal_tau * (4.0f64 / 3.0).ln();
        assert!((t - expect).abs() < 2e-3, "{t} vs {expect}");
    }
}
