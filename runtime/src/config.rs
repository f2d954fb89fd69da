//! The daemon's configuration file (TOML): loop timing, controller, safety limits. Typed,
//! defaults for everything, unknown keys rejected, validated with errors naming the key.
//!
//! ```toml
//! controller = "gpc"            # psd | psd-projection | gpc | gpc-incremental
//! robot = "robot.toml"          # optional; default: the built-in robot
//! [loop]
//! period_us = 1000
//! rt_priority = 80              # SCHED_FIFO priority when permitted
//! cpu = 1                       # optional CPU pinning
//! [safety]
//! feedback_missing_cycles = 3
//! [psd] / [gpc] / [estimator]   # controller gains, see quartet check-config
//! ```

use serde::{Deserialize, Serialize};

use quartet_model::description::toml_error_line;

use quartet_control::config::{check, ConfigError, EstimatorConfig, GpcConfig, PsdConfig};
use quartet_control::{ControlConfig, ControllerKind};

/// `[loop]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    /// Control period (µs).
    pub period_us: u64,
    /// SCHED_FIFO priority of the control thread (1..99) when the process may use it.
    pub rt_priority: i32,
    /// Pin the control thread to this CPU.
    pub cpu: Option<usize>,
    /// Lock all memory (mlockall) when permitted.
    pub lock_memory: bool,
    /// A wake-up later than this counts as late (µs).
    pub late_wakeup_us: u64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            period_us: 1000,
            rt_priority: 80,
            cpu: None,
            lock_memory: true,
            late_wakeup_us: 200,
        }
    }
}

/// `[safety]`: the triggers of safe-stop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Safe-stop when a drive's feedback is missing for more than this many consecutive
    /// cycles.
    pub feedback_missing_cycles: u32,
    /// Safe-stop after this many CRC or counter errors from one drive …
    pub e2e_error_burst: u32,
    /// … within this many cycles.
    pub e2e_window_cycles: u32,
    /// Safe-stop after more than this many overruns …
    pub overrun_limit: u32,
    /// … within this many cycles.
    pub overrun_window_cycles: u32,
    /// Largest motor current ever commanded (A); setpoints are clamped to it, and a
    /// measured current beyond 1.5 × this is a fault.
    pub current_limit_a: f64,
    /// Safe-stop when the estimated pose is further than this from the reference (mm).
    pub max_tracking_error_mm: f64,
    /// Safe-stop when cond(A) of the estimated pose exceeds this (singularity).
    pub max_condition: f64,
    /// Time to get all drives Enabled (s).
    pub enable_timeout_s: f64,
    /// Graceful stop: currents ramp to zero over this time (s).
    pub ramp_down_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            feedback_missing_cycles: 3,
            e2e_error_burst: 5,
            e2e_window_cycles: 100,
            overrun_limit: 10,
            overrun_window_cycles: 1000,
            current_limit_a: 6.0,
            max_tracking_error_mm: 10.0,
            max_condition: 200.0,
            enable_timeout_s: 0.5,
            ramp_down_s: 0.1,
        }
    }
}

/// The whole file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// The controller.
    pub controller: ControllerKind,
    /// Robot description file; `None` for the built-in robot.
    pub robot: Option<String>,
    /// `[loop]`
    #[serde(rename = "loop")]
    pub loop_: LoopConfig,
    /// `[safety]`
    pub safety: SafetyConfig,
    /// `[psd]`
    pub psd: PsdConfig,
    /// `[gpc]`
    pub gpc: GpcConfig,
    /// `[estimator]`
    pub estimator: EstimatorConfig,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig {
            controller: ControllerKind::Gpc,
            robot: None,
            loop_: LoopConfig::default(),
            safety: SafetyConfig::default(),
            psd: PsdConfig::default(),
            gpc: GpcConfig::default(),
            estimator: EstimatorConfig::default(),
        }
    }
}

/// Why a configuration file was rejected: one line naming the key.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum DaemonConfigError {
    /// Not TOML, unknown key, wrong type.
    #[error("{0}")]
    Syntax(String),
    /// A value that cannot work.
    #[error(transparent)]
    Invalid(#[from] ConfigError),
}

impl DaemonConfig {
    /// Parses and validates.
    pub fn parse(text: &str) -> Result<Self, DaemonConfigError> {
        let cfg: DaemonConfig = toml::from_str(text)
            .map_err(|e| DaemonConfigError::Syntax(toml_error_line(&e.to_string())))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The controller settings.
    pub fn control(&self) -> ControlConfig {
        ControlConfig {
            psd: self.psd.clone(),
            gpc: self.gpc.clone(),
            estimator: self.estimator.clone(),
        }
    }

    /// Control period (s).
    pub fn period_s(&self) -> f64 {
        self.loop_.period_us as f64 * 1e-6
    }

    /// Checks every value, naming the key of the first that cannot work.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let l = &self.loop_;
        check(
            (100..=100_000).contains(&l.period_us),
            "loop.period_us",
            "must be between 100 and 100000",
            l.period_us,
        )?;
        check(
            (1..=99).contains(&l.rt_priority),
            "loop.rt_priority",
            "must be 1..99",
            l.rt_priority,
        )?;
        let s = &self.safety;
        check(
            s.feedback_missing_cycles >= 1,
            "safety.feedback_missing_cycles",
            "must be at least 1",
            s.feedback_missing_cycles,
        )?;
        check(
            s.e2e_error_burst >= 1,
            "safety.e2e_error_burst",
            "must be at least 1",
            s.e2e_error_burst,
        )?;
        check(
            s.e2e_window_cycles >= s.e2e_error_burst,
            "safety.e2e_window_cycles",
            "must be at least safety.e2e_error_burst",
            s.e2e_window_cycles,
        )?;
        check(
            s.overrun_window_cycles >= 1,
            "safety.overrun_window_cycles",
            "must be at least 1",
            s.overrun_window_cycles,
        )?;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        check(
            pos(s.current_limit_a) && s.current_limit_a <= 10.0,
            "safety.current_limit_a",
            "must be in (0, 10] A (the command frame's range)",
            s.current_limit_a,
        )?;
        check(
            pos(s.max_tracking_error_mm),
            "safety.max_tracking_error_mm",
            "must be positive",
            s.max_tracking_error_mm,
        )?;
        check(
            s.max_condition.is_finite() && s.max_condition > 1.0,
            "safety.max_condition",
            "must be above 1",
            s.max_condition,
        )?;
        check(
            pos(s.enable_timeout_s),
            "safety.enable_timeout_s",
            "must be positive",
            s.enable_timeout_s,
        )?;
        check(
            s.ramp_down_s.is_finite() && s.ramp_down_s >= 0.0,
            "safety.ramp_down_s",
            "must be zero or positive",
            s.ramp_down_s,
        )?;
        self.control().validate()
    }

    /// The effective configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot print: {e}"))
    }
}

/// The configuration a recording was made with: its effective configuration (older
/// recordings: the configuration text with the recorded controller).
pub fn recorded_config(
    rec: &quartet_record::read::Recording,
) -> Result<DaemonConfig, DaemonConfigError> {
    match rec.metadata.get("effective_config") {
        Some(t) => DaemonConfig::parse(t),
        None => DaemonConfig::parse(rec.metadata.get("config").map_or("", |s| s.as_str())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_round_trip() {
        let d = DaemonConfig::default();
        d.validate().unwrap();
        assert_eq!(DaemonConfig::parse(&d.to_toml()).unwrap(), d);
        assert_eq!(DaemonConfig::parse("").unwrap(), d);
    }

    #[test]
    fn bad_values_name_their_key() {
        let e = |t: &str| DaemonConfig::parse(t).unwrap_err().to_string();
        assert_eq!(
            e("[gpc]\nhorizon = 0"),
            "gpc.horizon must be between 1 and 200 samples, got 0"
        );
        assert_eq!(
            e("[psd]\nkp_nm_per_rad = -3"),
            "psd.kp_nm_per_rad must be positive, got -3"
        );
        assert_eq!(
            e("[loop]\nperiod_us = 5"),
            "loop.period_us must be between 100 and 100000, got 5"
        );
        assert!(e("[safety]\nfeedback_missing = 3").contains("unknown field `feedback_missing`"));
        assert!(e("controller = \"lqr\"").contains("unknown variant `lqr`"));
        assert!(e("[gpc]\nhorizon = \"twenty\"").contains("invalid type"));
        assert!(!e("[gpc]\nhorizon = \"twenty\"").contains('\n'));
    }
}
