//! Controller configuration: typed, with defaults, validated, read-only at run time.

use serde::{Deserialize, Serialize};

pub use crate::time_scaling::TimeScalingConfig;

/// Which controller runs.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Decentralized PSD per drive, no projection.
    Psd,
    /// PSD with the reductive projection in the sum channels (Fig. 4).
    #[default]
    PsdProjection,
    /// Square-root GPC, absolute form (21)–(24).
    Gpc,
    /// Square-root GPC, incremental form (25)–(30), (41), with disturbance estimation.
    GpcIncremental,
    /// Square-root GPC, absolute form, with the drive current limits as constraints on its
    /// first moves and the allocation into the four drives part of the problem (not in
    /// the paper; [`crate::gpc::constrained`]).
    GpcConstrained,
}

impl ControllerKind {
    /// Every kind: the paper's four, then the constrained GPC.
    pub const ALL: [ControllerKind; 5] = [
        ControllerKind::Psd,
        ControllerKind::PsdProjection,
        ControllerKind::Gpc,
        ControllerKind::GpcIncremental,
        ControllerKind::GpcConstrained,
    ];

    /// The paper's four, in its order (Fig. 9 compares them).
    pub const PAPER: [ControllerKind; 4] = [
        ControllerKind::Psd,
        ControllerKind::PsdProjection,
        ControllerKind::Gpc,
        ControllerKind::GpcIncremental,
    ];

    /// The name used in configuration and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Psd => "psd",
            ControllerKind::PsdProjection => "psd-projection",
            ControllerKind::Gpc => "gpc",
            ControllerKind::GpcIncremental => "gpc-incremental",
            ControllerKind::GpcConstrained => "gpc-constrained",
        }
    }

    /// The kind of a [`name`](Self::name).
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// `[psd]`: one PSD controller per drive, acting on drive-angle errors (rad) and giving
/// drive-joint torques (N m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PsdConfig {
    /// Proportional gain (N m/rad).
    pub kp_nm_per_rad: f64,
    /// Integral (sum channel) gain (N m/(rad s)).
    pub ki_nm_per_rad_s: f64,
    /// Derivative gain (N m s/rad).
    pub kd_nm_s_per_rad: f64,
    /// Time constant of the derivative filter (s).
    pub derivative_filter_s: f64,
    /// Time constant with which the projection removes the unproductive part of the sum
    /// channels once switched on (s): a smooth decay instead of a jump (Fig. 4).
    pub projection_decay_s: f64,
}

impl Default for PsdConfig {
    fn default() -> Self {
        PsdConfig {
            kp_nm_per_rad: 40.0,
            ki_nm_per_rad_s: 60.0,
            kd_nm_s_per_rad: 0.8,
            derivative_filter_s: 0.002,
            projection_decay_s: 0.2,
        }
    }
}

/// How the GPC solves its least-squares problem.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum GpcSolver {
    /// Square-root Riccati recursion over the horizon: O(N).
    #[default]
    Structured,
    /// The paper's dense form: stacked (36)–(37), Householder QR, back substitution: O(N³).
    Dense,
}

/// `[gpc]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GpcConfig {
    /// Prediction horizon N (samples).
    pub horizon: usize,
    /// Penalisation λ of the root criterion (34) on h (absolute) or Δh (incremental), in
    /// m per N: the criterion weighs ‖x̂ − w‖² + λ²‖ū‖².
    pub lambda_abs: f64,
    /// λ for the incremental form (m per N), tuned on `quartet experiment fig9` with the HIL
    /// drives against motor load and hold ripple (how it was tuned: docs/measurements.md,
    /// "Tuning history").
    pub lambda_inc: f64,
    /// Length that turns the orientation ψ into a distance for the criterion (m/rad): ψ
    /// errors are weighed as the displacement they cause at this radius, and the moment
    /// h_ψ as the force at this radius. The paper's identity weights are 1 m/rad; the
    /// default is the platform radius, which balances translation and rotation. Fig. 9's
    /// ranking of the motor loads depends on it (`quartet experiment fig9`).
    pub psi_weight_m_per_rad: f64,
    /// Solver.
    pub solver: GpcSolver,
    /// Time constant of the disturbance estimate of the incremental form (s): the integrated
    /// disturbance of state-space GPC, estimated from the one-step prediction error, tuned
    /// with `lambda_inc` (shorter: more hold ripple; longer: a constant force's offset
    /// removed later).
    pub disturbance_time_constant_s: f64,
    /// Estimate that disturbance at all (not in the paper). Off: the paper's pure
    /// incremental form (41), which shrinks the offset a constant unmodelled force causes
    /// but does not remove it (`quartet experiment offset` measures both).
    pub disturbance_estimate: bool,
    /// The constrained GPC: how many of the first moves carry the drive limits (1..=8, at
    /// most N − 1 of them; the later ones are left to the unconstrained recursion).
    pub constraint_moves: usize,
    /// The constrained GPC: the weight of the null-space torque z against λ (a small
    /// one: without limits z = 0, the minimum-norm DEMUX; with them, the least
    /// fighting that meets them).
    pub null_space_weight: f64,
}

impl Default for GpcConfig {
    fn default() -> Self {
        GpcConfig {
            horizon: 20,
            lambda_abs: 1e-4,
            lambda_inc: 5e-4,
            psi_weight_m_per_rad: 0.05,
            solver: GpcSolver::Structured,
            disturbance_time_constant_s: 1.0,
            disturbance_estimate: true,
            constraint_moves: 4,
            null_space_weight: 0.01,
        }
    }
}

/// `[estimator]`: pose from the encoders by least-squares forward kinematics, velocity by an
/// α-β tracking filter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// α of the α-β filter (0, 1]; β = α² / (2 − α) (critically damped). Smaller: less
    /// hold ripple from the encoders' quantisation, more lag of the estimate under a
    /// constant force.
    pub alpha: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig { alpha: 0.16 }
    }
}

/// Everything the controllers need.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// PSD gains.
    pub psd: PsdConfig,
    /// GPC settings.
    pub gpc: GpcConfig,
    /// State estimation.
    pub estimator: EstimatorConfig,
    /// Time scaling of the reference where the drives fall short.
    pub time_scaling: TimeScalingConfig,
}

/// A configuration value that cannot work.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{key} {why}, got {value}")]
pub struct ConfigError {
    /// Dotted key, e.g. `gpc.horizon`.
    pub key: &'static str,
    /// What is required.
    pub why: std::borrow::Cow<'static, str>,
    /// What was given.
    pub value: String,
}

/// A value as an error message shows it: numbers as written in TOML (`1e308`, not three
/// hundred digits).
pub trait Shown {
    /// The text.
    fn shown(&self) -> String;
}

impl Shown for f64 {
    fn shown(&self) -> String {
        // Debug writes 1e-9 and 1e308 as such (Display: every digit); -3, not -3.0.
        let t = format!("{self:?}");
        t.strip_suffix(".0").map_or(t.clone(), str::to_string)
    }
}

macro_rules! shown_by_display {
    ($($t:ty),*) => {$(
        impl Shown for $t {
            fn shown(&self) -> String {
                self.to_string()
            }
        }
    )*};
}
shown_by_display!(u8, u16, u32, u64, usize, i32, i64, String, &str);

/// `Ok` when `ok`, else the error for `key`.
pub fn check(
    ok: bool,
    key: &'static str,
    why: impl Into<std::borrow::Cow<'static, str>>,
    value: impl Shown,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError {
            key,
            why: why.into(),
            value: value.shown(),
        })
    }
}

impl ControlConfig {
    /// Rejects values no controller can work with, naming the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let p = &self.psd;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        check(
            pos(p.kp_nm_per_rad),
            "psd.kp_nm_per_rad",
            "must be positive",
            p.kp_nm_per_rad,
        )?;
        check(
            nonneg(p.ki_nm_per_rad_s),
            "psd.ki_nm_per_rad_s",
            "must be zero or positive",
            p.ki_nm_per_rad_s,
        )?;
        check(
            nonneg(p.kd_nm_s_per_rad),
            "psd.kd_nm_s_per_rad",
            "must be zero or positive",
            p.kd_nm_s_per_rad,
        )?;
        check(
            nonneg(p.derivative_filter_s),
            "psd.derivative_filter_s",
            "must be zero or positive",
            p.derivative_filter_s,
        )?;
        check(
            pos(p.projection_decay_s),
            "psd.projection_decay_s",
            "must be positive",
            p.projection_decay_s,
        )?;
        let g = &self.gpc;
        check(
            (1..=200).contains(&g.horizon),
            "gpc.horizon",
            "must be between 1 and 200 samples",
            g.horizon,
        )?;
        check(
            pos(g.lambda_abs),
            "gpc.lambda_abs",
            "must be positive",
            g.lambda_abs,
        )?;
        check(
            pos(g.lambda_inc),
            "gpc.lambda_inc",
            "must be positive",
            g.lambda_inc,
        )?;
        check(
            pos(g.psi_weight_m_per_rad),
            "gpc.psi_weight_m_per_rad",
            "must be positive",
            g.psi_weight_m_per_rad,
        )?;
        check(
            pos(g.disturbance_time_constant_s),
            "gpc.disturbance_time_constant_s",
            "must be positive",
            g.disturbance_time_constant_s,
        )?;
        check(
            (1..=crate::gpc::constrained::MAX_MOVES).contains(&g.constraint_moves),
            "gpc.constraint_moves",
            "must be between 1 and 8",
            g.constraint_moves,
        )?;
        check(
            pos(g.null_space_weight),
            "gpc.null_space_weight",
            "must be positive",
            g.null_space_weight,
        )?;
        let a = self.estimator.alpha;
        check(
            a > 0.0 && a <= 1.0,
            "estimator.alpha",
            "must be in (0, 1]",
            a,
        )?;
        let t = &self.time_scaling;
        check(
            (0.0..1.0).contains(&t.min_rate),
            "time_scaling.min_rate",
            "must be in [0, 1)",
            t.min_rate,
        )?;
        check(
            pos(t.rate_slew_per_s) && t.rate_slew_per_s <= 1000.0,
            "time_scaling.rate_slew_per_s",
            "must be in (0, 1000] per second",
            t.rate_slew_per_s,
        )?;
        Ok(())
    }
}

/// The bounds on the gains that keep the loop stable on a robot at a period: what
/// [`ControlConfig::validate_for`] enforces, derived here once.
///
/// **PSD** (eq. 7–16). Near a pose the four drives' PD terms act on the platform as the
/// stiffness kp·A·J_q and damping kd·A·J_q (A the input matrix, J_q = ∂q/∂x): every mode of
/// M⁻¹·A·J_q, with eigenvalue μ (1/(kg m²), the inverse of the inertia one drive joint
/// feels in that mode), is a double integrator under PD. Sampled with a zero-order hold at
/// period T, with a = kp·T²·μ and b = kd·T·μ, its characteristic polynomial
/// z² − (2 − a/2 − b) z + (1 − b + a/2) has its roots inside the unit circle iff
/// 0 < a, a/2 < b and b < 2 (Jury). Halved for the period of delay between a measurement
/// and the current it sets, and taken at the largest μ: kd ≤ 1/(T·μ_max) and
/// kp ≤ 2·kd/T (b > a/2: without damping no kp is stable in discrete time, so kd > 0).
/// The integral channel: s³/μ + kd·s² + kp·s + ki is stable iff ki < kd·kp·μ (Routh),
/// taken at the smallest μ and halved.
///
/// **GPC** (eq. 33–40). The first moves solve min ‖Ψ ū − e‖² + λ²‖ū‖²: ū = (ΨᵀΨ +
/// λ²I)⁻¹Ψᵀ e, whose gain is at most max σ/(σ² + λ²) = 1/(2λ) over Ψ's singular values σ.
/// The error stacked over a horizon of N samples of one encoder count δ each (at the end of
/// a proximal link) is √N·δ, so one count of noise asks at most √N·δ/(2λ) of force: it must
/// not be more than one drive's current limit (the drives' own, the robot description's)
/// gives at the end of its link, F. So λ ≥ √N·δ/(2F): below it the GPC answers the
/// encoders' quantisation with more than the drives can give at all. The incremental
/// form's λ weighs Δh the same way.
///
/// **Disturbance estimate** (incremental GPC). Its update d ← d + (T/τ)·ε, with the
/// measurement a period late, has the characteristic z² − z + T/τ: stable for T/τ < 1; with
/// the loop around it a tenth of that: τ ≥ 10·T.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StabilityBounds {
    /// The largest and smallest μ of M⁻¹·A·J_q over the poses looked at (1/(kg m²)).
    pub mu_max: f64,
    /// See `mu_max`.
    pub mu_min: f64,
    /// kd ≤ this (N m s/rad).
    pub kd_max: f64,
    /// One encoder count at the end of a proximal link (m).
    pub count_m: f64,
    /// One drive's current limit as a force at the end of its proximal link (N).
    pub force_n: f64,
    /// The period (s).
    pub period_s: f64,
}

impl StabilityBounds {
    /// The bounds on `robot` (the nominal one, with the drives' own current limit) at `period_s`,
    /// μ over a 5 × 5 grid of the central workspace (x, y ∈ [0.2, 0.3] m, ψ = 90°).
    pub fn new(robot: &quartet_model::Robot, period_s: f64) -> Self {
        let (mut mu_max, mut mu_min) = (0.0_f64, f64::INFINITY);
        for i in 0..5 {
            for j in 0..5 {
                let x = quartet_model::kinematics::Pose::new(
                    0.2 + 0.025 * i as f64,
                    0.2 + 0.025 * j as f64,
                    std::f64::consts::FRAC_PI_2,
                );
                let Ok(red) = robot.reduced(&x, &nalgebra::Vector3::zeros()) else {
                    continue;
                };
                let Some(minv) = red.mass.try_inverse() else {
                    continue;
                };
                let k = minv * (red.input * red.jacobian.dq1);
                for e in k.complex_eigenvalues().iter() {
                    mu_max = mu_max.max(e.re);
                    mu_min = mu_min.min(e.re);
                }
            }
        }
        let l1 = robot
            .legs
            .iter()
            .map(|l| l.l1)
            .fold(f64::INFINITY, f64::min);
        StabilityBounds {
            mu_max,
            mu_min,
            kd_max: 1.0 / (period_s * mu_max),
            count_m: l1 * robot.drive.rad_per_count(),
            force_n: robot.drive.torque_limit() / l1,
            period_s,
        }
    }

    /// kp ≤ this for a kd (N m/rad).
    pub fn kp_max(&self, kd: f64) -> f64 {
        2.0 * kd / self.period_s
    }

    /// ki < this for kp and kd (N m/(rad s)).
    pub fn ki_max(&self, kp: f64, kd: f64) -> f64 {
        0.5 * kd * kp * self.mu_min
    }

    /// λ ≥ this for a horizon (m/N).
    pub fn lambda_min(&self, horizon: usize) -> f64 {
        (horizon as f64).sqrt() * self.count_m / (2.0 * self.force_n)
    }
}

impl ControlConfig {
    /// [`Self::validate`], then the gains within what keeps the loop stable on `robot` (the
    /// nominal one) at `period_s` ([`StabilityBounds`]):
    /// what the daemon checks before anything reaches the drives.
    pub fn validate_for(
        &self,
        robot: &quartet_model::Robot,
        period_s: f64,
    ) -> Result<(), ConfigError> {
        self.validate()?;
        let b = StabilityBounds::new(robot, period_s);
        let p = &self.psd;
        let g = &self.gpc;
        check(
            p.kd_nm_s_per_rad > 0.0 && p.kd_nm_s_per_rad <= b.kd_max,
            "psd.kd_nm_s_per_rad",
            format!(
                "must be in (0, {:.3}] N m s/rad: 1/(T μ_max) on this robot at this period (without damping no PD is stable sampled; beyond, the sampled loop oscillates)",
                b.kd_max
            ),
            p.kd_nm_s_per_rad,
        )?;
        let kp_max = b.kp_max(p.kd_nm_s_per_rad);
        check(
            p.kp_nm_per_rad <= kp_max,
            "psd.kp_nm_per_rad",
            format!(
                "must be at most {kp_max:.1} N m/rad: 2 kd / T for psd.kd_nm_s_per_rad = {} (the sampled PD's stability)",
                p.kd_nm_s_per_rad
            ),
            p.kp_nm_per_rad,
        )?;
        let ki_max = b.ki_max(p.kp_nm_per_rad, p.kd_nm_s_per_rad);
        check(
            p.ki_nm_per_rad_s < ki_max,
            "psd.ki_nm_per_rad_s",
            format!(
                "must be below {ki_max:.1} N m/(rad s): kd kp μ_min / 2 for these kp and kd (Routh)"
            ),
            p.ki_nm_per_rad_s,
        )?;
        check(
            p.derivative_filter_s <= 1.0,
            "psd.derivative_filter_s",
            "must be in [0, 1] s",
            p.derivative_filter_s,
        )?;
        check(
            p.projection_decay_s >= period_s && p.projection_decay_s <= 100.0,
            "psd.projection_decay_s",
            "must be in [one period, 100] s (shorter is the jump the decay is there to avoid)",
            p.projection_decay_s,
        )?;
        let lambda_min = b.lambda_min(g.horizon);
        for (key, v) in [
            ("gpc.lambda_abs", g.lambda_abs),
            ("gpc.lambda_inc", g.lambda_inc),
        ] {
            check(
                v >= lambda_min && v <= 1.0,
                key,
                format!(
                    "must be in [{lambda_min:.3e}, 1] m/N: below √N δ/(2F) for gpc.horizon = {} one encoder count of noise asks more than a drive's current limit",
                    g.horizon
                ),
                v,
            )?;
        }
        check(
            g.disturbance_time_constant_s >= 10.0 * period_s
                && g.disturbance_time_constant_s <= 1000.0,
            "gpc.disturbance_time_constant_s",
            "must be in [10 periods, 1000] s (the estimate's update T/τ at most 0.1)",
            g.disturbance_time_constant_s,
        )?;
        check(
            g.psi_weight_m_per_rad <= 10.0,
            "gpc.psi_weight_m_per_rad",
            "must be in (0, 10] m/rad",
            g.psi_weight_m_per_rad,
        )?;
        check(
            g.null_space_weight <= 1e3,
            "gpc.null_space_weight",
            "must be in (0, 1000]",
            g.null_space_weight,
        )?;
        Ok(())
    }
}
