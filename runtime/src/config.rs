//! The daemon's configuration file (TOML): loop timing, controller, safety limits. Typed,
//! defaults for everything, unknown keys rejected, validated with errors naming the key.
//!
//! ```toml
//! controller = "gpc"            # psd | psd-projection | gpc | gpc-incremental | gpc-constrained
//! robot = "robot.toml"          # optional; default: the built-in robot
//! trajectory = "motion.toml"    # optional (.toml waypoints or .csv samples); default: Fig. 7
//! [operator]
//! socket = "/run/quartet/ctl.sock"   # optional: quartet ctl's socket
//! [loop]
//! period_us = 1000
//! rt_priority = 80              # SCHED_FIFO priority when permitted
//! cpu = 1                       # optional CPU pinning
//! [safety]
//! feedback_missing_cycles = 3
//! [psd] / [gpc] / [estimator]   # controller gains, see quartet check-config
//! [time_scaling]                # enabled = true: the reference slows where the drives fall short
//! ```

use serde::{Deserialize, Serialize};

use quartet_model::description::toml_error_line;

use quartet_control::config::{
    check, ConfigError, EstimatorConfig, GpcConfig, PsdConfig, TimeScalingConfig,
};
use quartet_control::{ControlConfig, Controller, ControllerKind};
use quartet_model::Robot;

/// `[loop]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    /// Control period (µs), 700..=10000: one cycle's frames take 0.60 ms of the 1 Mbit/s
    /// bus (worst case), and the drives' command watchdog (20 ms) must see two commands.
    pub period_us: u64,
    /// SCHED_FIFO priority of the control thread (1..99) when the process may use it.
    pub rt_priority: i32,
    /// Pin the control thread to this CPU.
    pub cpu: Option<usize>,
    /// Lock all memory (mlockall) when permitted.
    pub lock_memory: bool,
    /// A wake-up later than this counts as late (µs), at most one period.
    pub late_wakeup_us: u64,
    /// Wake this long before each period and busy-wait for it (µs, at most half a
    /// period; 0: sleep to the period). The CPU then never idles into the period: no wake-up
    /// from a halted (virtual) CPU, caches not handed to the host.
    pub spin_us: u64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            period_us: 1000,
            rt_priority: 80,
            cpu: None,
            lock_memory: true,
            late_wakeup_us: 200,
            spin_us: 0,
        }
    }
}

impl LoopConfig {
    /// The control thread's request to the kernel.
    pub fn rt_request(&self) -> quartet_rt::RtRequest {
        quartet_rt::RtRequest {
            priority: self.rt_priority,
            cpu: self.cpu,
            lock_memory: self.lock_memory,
        }
    }
}

/// `[safety]`: the triggers of safe-stop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Safe-stop when a drive's feedback is missing for more than this many consecutive
    /// cycles, 1..=1000 (more would turn the check off: a drive silent for a second is gone).
    pub feedback_missing_cycles: u32,
    /// Safe-stop after this many CRC or counter errors from one drive (1..=63, what the burst
    /// detector holds) …
    pub e2e_error_burst: u32,
    /// … within this many cycles.
    pub e2e_window_cycles: u32,
    /// Safe-stop after more than this many overruns (0..=63, what the burst detector
    /// holds) …
    pub overrun_limit: u32,
    /// … within this many cycles.
    pub overrun_window_cycles: u32,
    /// Safe-stop when the host stalls the loop (a wake-up late by more than a period) for
    /// longer than this (ms), (0, 100]. Shorter stalls are counted and ridden out: the
    /// drives hold the last setpoint meanwhile, and their command watchdog (20 ms) must not
    /// be the first to notice.
    pub stall_limit_ms: f64,
    /// Largest motor current ever commanded (A); setpoints are clamped to it, and a
    /// measured current beyond 1.5 × this is a fault.
    pub current_limit_a: f64,
    /// Safe-stop when the estimated pose is further than this from the reference (mm),
    /// (0, 1000]: the workspace is half a metre across.
    pub max_tracking_error_mm: f64,
    /// With `[time_scaling]`: safe-stop when the reference has fallen further than this
    /// behind its trajectory's time (s), (0, 3600]: a motion the drives cannot follow even
    /// slowed (a blocked robot) ends with its cause instead of waiting.
    pub max_path_lag_s: f64,
    /// Safe-stop when cond(A) of the estimated pose exceeds this (singularity), (1, 1e6].
    pub max_condition: f64,
    /// A trajectory is refused before it runs, and a running one safe-stops, where the
    /// unit-consistent condition number cond(D A), D = diag(1, 1, 1/platform radius),
    /// exceeds this, (1, 1e6]: about 1.5 on Fig. 7, 10 a few millimetres before a leg
    /// stretches out (out along y = 250 mm: at x = 485.5 mm, where cond(A) is 157).
    pub max_scaled_condition: f64,
    /// Time to get all drives Enabled (s), (0, 600].
    pub enable_timeout_s: f64,
    /// Graceful stop: currents ramp to zero over this time (s), [0, 10]: every stop ends
    /// within a bound.
    pub ramp_down_s: f64,
    /// The longest trajectory accepted (s), approach included, (0, 86400]: its check before
    /// it runs takes time in proportion (every period sampled), and a motion of a day is a
    /// typing mistake (`t_s = 1e12`), not a plan.
    pub max_trajectory_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            feedback_missing_cycles: 3,
            e2e_error_burst: 5,
            e2e_window_cycles: 100,
            overrun_limit: 10,
            overrun_window_cycles: 1000,
            stall_limit_ms: 10.0,
            current_limit_a: 6.0,
            max_tracking_error_mm: 10.0,
            max_path_lag_s: 1.0,
            max_condition: 200.0,
            max_scaled_condition: 10.0,
            enable_timeout_s: 0.5,
            ramp_down_s: 0.1,
            max_trajectory_s: 3600.0,
        }
    }
}

/// The drives' wire protocol.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// quartet.dbc: drives with quartet's own firmware.
    #[default]
    Quartet,
    /// CANopen CiA 402 servo drives in cyclic synchronous torque mode (cia402.dbc).
    Cia402,
}

impl Profile {
    /// As the configuration writes it.
    pub fn name(self) -> &'static str {
        match self {
            Profile::Quartet => "quartet",
            Profile::Cia402 => "cia402",
        }
    }
}

/// Who sends the CiA 402 drives' SYNC.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum SyncSource {
    /// The control loop, after each cycle's RPDO: the SYNC period carries the loop's wake-up
    /// jitter.
    #[default]
    Loop,
    /// The kernel (SocketCAN's broadcast manager) on its own timer; the loop re-phases to
    /// the SYNC it reads back. Where the interface has no broadcast manager, the loop sends
    /// it, with a warning.
    Kernel,
}

impl SyncSource {
    /// As the configuration writes it.
    pub fn name(self) -> &'static str {
        match self {
            SyncSource::Loop => "loop",
            SyncSource::Kernel => "kernel",
        }
    }
}

/// What to do when the trajectory does not start where the robot stands.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ApproachMode {
    /// Move there first, within the speeds of `[approach]`.
    #[default]
    Plan,
    /// Refuse: safe-stop as Running would begin, naming the distance.
    Refuse,
}

/// `[approach]`: the move from the pose the robot holds after enabling to the trajectory's
/// first point, planned as Running begins (rest to rest, by the waypoints' motion law).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ApproachConfig {
    /// `plan` | `refuse`.
    pub mode: ApproachMode,
    /// Peak translation speed (mm/s), (0, 500].
    pub speed_mm_s: f64,
    /// Peak rotation speed (deg/s), (0, 360].
    pub turn_deg_s: f64,
    /// Closer than this (mm) and `tolerance_deg` there is no approach: the controller takes
    /// the offset as an initial error, [0, 10].
    pub tolerance_mm: f64,
    /// See `tolerance_mm` (deg), [0, 10].
    pub tolerance_deg: f64,
}

/// The CPUs this host has (configured, online or not); 1 when it cannot be told.
fn configured_cpus() -> usize {
    // SAFETY: sysconf reads a system value.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    if n > 0 {
        n as usize
    } else {
        1
    }
}

/// Exactly four node ids: TOML arrays of another length are refused by name (serde would
/// take the first four of five).
fn four_node_ids<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[u8; 4], D::Error> {
    let v = Vec::<u8>::deserialize(d)?;
    let n = v.len();
    v.try_into().map_err(|_| {
        serde::de::Error::custom(format!(
            "drives.node_ids has {n} entries: one per drive, there are 4"
        ))
    })
}

/// An approach from `from` to `to`: its length (m), rotation (rad) and duration (s, whole
/// periods of `period_s`, so that the motion's own time starts on a cycle); `None` within
/// the tolerance (no approach).
pub fn approach_plan(
    a: &ApproachConfig,
    from: &quartet_model::kinematics::Pose,
    to: &quartet_model::kinematics::Pose,
    period_s: f64,
) -> Option<(f64, f64, f64)> {
    let d = to - from;
    let (dist_m, turn_rad) = (d.fixed_rows::<2>(0).norm(), d.z.abs());
    if dist_m * 1e3 <= a.tolerance_mm && turn_rad.to_degrees() <= a.tolerance_deg {
        return None;
    }
    let dur = quartet_model::trajectory::Trajectory::approach_duration(
        dist_m,
        turn_rad,
        a.speed_mm_s * 1e-3,
        a.turn_deg_s.to_radians(),
    );
    Some((dist_m, turn_rad, (dur / period_s).ceil() * period_s))
}

impl Default for ApproachConfig {
    fn default() -> Self {
        ApproachConfig {
            mode: ApproachMode::Plan,
            speed_mm_s: 20.0,
            turn_deg_s: 20.0,
            tolerance_mm: 1.0,
            tolerance_deg: 0.5,
        }
    }
}

/// `[drives]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DrivesConfig {
    /// `profile = "quartet" | "cia402"`.
    pub profile: Profile,
    /// CiA 402: node ids of drives u1..u4 (1..=127, distinct), exactly four.
    #[serde(deserialize_with = "four_node_ids")]
    #[schemars(with = "[u8; 4]")]
    pub node_ids: [u8; 4],
    /// CiA 402: RPDO event timer, the drives' command watchdog (ms), 2..=1000.
    pub event_timer_ms: u16,
    /// CiA 402: producer heartbeat of each drive (ms), 10..=10000.
    pub heartbeat_ms: u16,
    /// CiA 402: longest wait for one SDO answer at start-up (ms), 1..=10000.
    pub sdo_timeout_ms: u64,
    /// CiA 402: longest wait for the boot-up messages after NMT reset (ms), 1..=60000.
    pub boot_timeout_ms: u64,
    /// CiA 402: `sync = "loop" | "kernel"`, who sends the SYNC.
    pub sync: SyncSource,
    /// CiA 402 with `sync = "kernel"`: where in the SYNC period the loop wakes, as a
    /// fraction of the period after the SYNC, 0.2..=0.9. The drives' TPDOs have that much of
    /// the period to arrive, the loop's RPDO the rest to leave before the next SYNC.
    pub sync_phase: f64,
    /// CiA 402: the drives' electronic data sheet (CiA 306), beside the configuration when
    /// relative. With it, `run`, `demo` and `check-config` refuse a drive whose EDS lacks an
    /// object the start-up uses, before the bus is touched; `None`: not checked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eds: Option<String>,
}

impl Default for DrivesConfig {
    fn default() -> Self {
        DrivesConfig {
            profile: Profile::Quartet,
            node_ids: [1, 2, 3, 4],
            event_timer_ms: 20,
            heartbeat_ms: 100,
            sdo_timeout_ms: 500,
            boot_timeout_ms: 3000,
            sync: SyncSource::Loop,
            sync_phase: 0.75,
            eds: None,
        }
    }
}

/// The whole file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// The controller.
    pub controller: ControllerKind,
    /// Robot description file; `None` for the built-in robot.
    pub robot: Option<String>,
    /// Trajectory file (`.toml` waypoints or `.csv` samples); `None` for Fig. 7.
    pub trajectory: Option<String>,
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
    /// `[time_scaling]`
    pub time_scaling: TimeScalingConfig,
    /// `[drives]`
    pub drives: DrivesConfig,
    /// `[approach]`
    pub approach: ApproachConfig,
    /// `[operator]`
    pub operator: OperatorConfig,
    /// `[record]`
    pub record: RecordConfig,
    /// `[rig]`
    #[serde(skip_serializing_if = "RigConfig::is_default")]
    pub rig: RigConfig,
}

/// `[rig]`: which rig this is, in every recording's identity.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RigConfig {
    /// The rig's name: 1 to 64 of `A-Z a-z 0-9 . _ -` (it names a dataset's partition);
    /// `None`: the host name.
    pub name: Option<String>,
}

impl RigConfig {
    fn is_default(&self) -> bool {
        self.name.is_none()
    }
}

/// What a run does when its recording fails (a full disk, an I/O error).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum OnRecordFailure {
    /// Safe-stop: a rig without its record is a rig without its evidence.
    #[default]
    SafeStop,
    /// Go on unrecorded, the failure reported with its cause (a demo, a test rig).
    Continue,
}

impl OnRecordFailure {
    /// As the configuration writes it.
    pub fn name(self) -> &'static str {
        match self {
            OnRecordFailure::SafeStop => "safe-stop",
            OnRecordFailure::Continue => "continue",
        }
    }
}

/// `[record]`: the recording of a run (`--record`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// `on_failure = "safe-stop" | "continue"`: what a failing recording does to the run.
    pub on_failure: OnRecordFailure,
}

/// `[operator]`: the operator socket of `quartet ctl`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorConfig {
    /// Unix socket path (mode 0660: the daemon's owner and group); `--socket` overrides it.
    pub socket: Option<String>,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig {
            controller: ControllerKind::Gpc,
            robot: None,
            trajectory: None,
            loop_: LoopConfig::default(),
            safety: SafetyConfig::default(),
            psd: PsdConfig::default(),
            gpc: GpcConfig::default(),
            estimator: EstimatorConfig::default(),
            time_scaling: TimeScalingConfig::default(),
            drives: DrivesConfig::default(),
            approach: ApproachConfig::default(),
            operator: OperatorConfig::default(),
            record: RecordConfig::default(),
            rig: RigConfig::default(),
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
            time_scaling: self.time_scaling,
        }
    }

    /// The controller `kind` for this configuration on the nominal robot, knowing the
    /// current limit the loop enforces (`safety.current_limit_a`, if below the drives'
    /// own): the constrained GPC plans within it, PSD stops integrating at it.
    pub fn controller(&self, kind: ControllerKind, nominal: &Robot) -> Controller {
        let mut model = nominal.clone();
        model.drive.current_limit = model.drive.current_limit.min(self.safety.current_limit_a);
        Controller::new(kind, &self.control(), &model, self.period_s())
    }

    /// Control period (s).
    pub fn period_s(&self) -> f64 {
        self.loop_.period_us as f64 * 1e-6
    }

    /// [`Self::validate`], then what depends on the robot: the controller gains within what
    /// keeps the loop stable on its nominal model at this period ([`quartet_control::config::StabilityBounds`]). What `run`, `demo` and
    /// `check-config` check before anything reaches the drives.
    pub fn validate_for(&self, desc: &quartet_model::Description) -> Result<(), ConfigError> {
        self.validate()?;
        // The drives' own current limit (the robot description's), not the loop's
        // `safety.current_limit_a`: a loop limited below the drives (the constrained GPC's
        // runs) clips or plans within it, and the bounds are about what the drives can do.
        self.control()
            .validate_for(&Robot::nominal(desc), self.period_s())
    }

    /// Checks every value, naming the key of the first that cannot work.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_operator()?;
        self.validate_rig()?;
        self.validate_approach()?;
        self.validate_drives()?;
        self.validate_loop()?;
        self.validate_safety_counts()?;
        self.validate_safety_bounds()?;
        self.control().validate()
    }

    /// `[operator]`: the socket's path fits a Unix socket's address.
    fn validate_operator(&self) -> Result<(), ConfigError> {
        if let Some(sock) = &self.operator.socket {
            check(
                !sock.is_empty() && sock.len() <= 107,
                "operator.socket",
                "must be a path of 1 to 107 bytes (what a Unix socket's address holds)",
                format!("{sock:?}"),
            )?;
        }
        Ok(())
    }

    /// `[rig]`: a name that can stand in a path and a partition (`rig=NAME`).
    fn validate_rig(&self) -> Result<(), ConfigError> {
        if let Some(name) = &self.rig.name {
            check(
                (1..=64).contains(&name.len())
                    && name
                        .bytes()
                        .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b))
                    && !name.starts_with('.'),
                "rig.name",
                "must be 1 to 64 of A-Z a-z 0-9 . _ - (not starting with a dot)",
                format!("{name:?}"),
            )?;
        }
        Ok(())
    }

    /// `[approach]`: speeds and tolerances.
    fn validate_approach(&self) -> Result<(), ConfigError> {
        let a = &self.approach;
        for (key, v, hi, why) in [
            (
                "approach.speed_mm_s",
                a.speed_mm_s,
                500.0,
                "must be in (0, 500] mm/s",
            ),
            (
                "approach.turn_deg_s",
                a.turn_deg_s,
                360.0,
                "must be in (0, 360] deg/s",
            ),
        ] {
            check(v > 0.0 && v <= hi, key, why, v)?;
        }
        for (key, v) in [
            ("approach.tolerance_mm", a.tolerance_mm),
            ("approach.tolerance_deg", a.tolerance_deg),
        ] {
            check((0.0..=10.0).contains(&v), key, "must be in [0, 10]", v)?;
        }
        Ok(())
    }

    /// `[drives]`: node ids, timers, timeouts, the SYNC's source and phase.
    fn validate_drives(&self) -> Result<(), ConfigError> {
        let d = &self.drives;
        check(
            quartet_canopen::master::check_node_ids(&d.node_ids).is_ok(),
            "drives.node_ids",
            "must be four different node ids 1..=127",
            format!("{:?}", d.node_ids),
        )?;
        check(
            (2..=1000).contains(&d.event_timer_ms),
            "drives.event_timer_ms",
            "must be 2..=1000 (two periods at least; a second without commands is a dead master)",
            d.event_timer_ms,
        )?;
        check(
            (10..=10_000).contains(&d.heartbeat_ms),
            "drives.heartbeat_ms",
            "must be 10..=10000",
            d.heartbeat_ms,
        )?;
        check(
            (1..=10_000).contains(&d.sdo_timeout_ms),
            "drives.sdo_timeout_ms",
            "must be 1..=10000",
            d.sdo_timeout_ms,
        )?;
        check(
            (1..=60_000).contains(&d.boot_timeout_ms),
            "drives.boot_timeout_ms",
            "must be 1..=60000",
            d.boot_timeout_ms,
        )?;
        check(
            d.sync == SyncSource::Loop || d.profile == Profile::Cia402,
            "drives.sync",
            "must be \"loop\" unless drives.profile = \"cia402\" (quartet's own drives have no SYNC)",
            format!("{:?}", d.sync.name()),
        )?;
        check(
            d.eds.is_none() || d.profile == Profile::Cia402,
            "drives.eds",
            "is the CiA 402 drives' data sheet: only with drives.profile = \"cia402\"",
            format!("{:?}", d.eds.as_deref().unwrap_or("")),
        )?;
        check(
            (0.2..=0.9).contains(&d.sync_phase),
            "drives.sync_phase",
            "must be 0.2..=0.9 (of the period after the SYNC: the TPDOs' time to arrive, the rest the RPDO's to leave)",
            d.sync_phase,
        )?;
        Ok(())
    }

    /// `[loop]`: the period, the lateness threshold, the spin, the CPU and priority.
    fn validate_loop(&self) -> Result<(), ConfigError> {
        let l = &self.loop_;
        check(
            (700..=10_000).contains(&l.period_us),
            "loop.period_us",
            "must be 700..=10000 (a cycle's frames take 0.60 ms of the 1 Mbit/s bus; the drives' 20 ms watchdog must see two commands)",
            l.period_us,
        )?;
        check(
            l.late_wakeup_us <= l.period_us,
            "loop.late_wakeup_us",
            "must be at most loop.period_us",
            l.late_wakeup_us,
        )?;
        check(
            2 * l.spin_us <= l.period_us,
            "loop.spin_us",
            "must be at most half of loop.period_us",
            l.spin_us,
        )?;
        if let Some(cpu) = l.cpu {
            let cpus = configured_cpus();
            check(
                cpu < cpus,
                "loop.cpu",
                format!("must be a CPU of this host, 0..={}", cpus.saturating_sub(1)),
                cpu,
            )?;
        }
        check(
            (1..=99).contains(&l.rt_priority),
            "loop.rt_priority",
            "must be 1..99",
            l.rt_priority,
        )?;
        Ok(())
    }

    /// `[safety]`: the cycle counts and burst detectors.
    fn validate_safety_counts(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
        check(
            (1..=1000).contains(&s.feedback_missing_cycles),
            "safety.feedback_missing_cycles",
            "must be 1..=1000 (more would turn the check off)",
            s.feedback_missing_cycles,
        )?;
        check(
            (1..=63).contains(&s.e2e_error_burst),
            "safety.e2e_error_burst",
            "must be 1..=63 (what the burst detector holds)",
            s.e2e_error_burst,
        )?;
        check(
            s.overrun_limit <= 63,
            "safety.overrun_limit",
            "must be 0..=63 (what the burst detector holds)",
            s.overrun_limit,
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
        Ok(())
    }

    /// `[safety]`: the time, current, error and conditioning bounds.
    fn validate_safety_bounds(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        check(
            pos(s.stall_limit_ms) && s.stall_limit_ms <= 100.0,
            "safety.stall_limit_ms",
            "must be in (0, 100] ms (the drives' command watchdog trips at 20 ms)",
            s.stall_limit_ms,
        )?;
        check(
            pos(s.current_limit_a) && s.current_limit_a <= 10.0,
            "safety.current_limit_a",
            "must be in (0, 10] A (the command frame's range)",
            s.current_limit_a,
        )?;
        check(
            pos(s.max_tracking_error_mm) && s.max_tracking_error_mm <= 1000.0,
            "safety.max_tracking_error_mm",
            "must be in (0, 1000] mm",
            s.max_tracking_error_mm,
        )?;
        check(
            pos(s.max_path_lag_s) && s.max_path_lag_s <= 3600.0,
            "safety.max_path_lag_s",
            "must be in (0, 3600] s",
            s.max_path_lag_s,
        )?;
        check(
            s.max_condition > 1.0 && s.max_condition <= 1e6,
            "safety.max_condition",
            "must be in (1, 1e6]",
            s.max_condition,
        )?;
        check(
            s.max_scaled_condition > 1.0 && s.max_scaled_condition <= 1e6,
            "safety.max_scaled_condition",
            "must be in (1, 1e6]",
            s.max_scaled_condition,
        )?;
        check(
            pos(s.enable_timeout_s) && s.enable_timeout_s <= 600.0,
            "safety.enable_timeout_s",
            "must be in (0, 600] s",
            s.enable_timeout_s,
        )?;
        check(
            pos(s.max_trajectory_s) && s.max_trajectory_s <= 86_400.0,
            "safety.max_trajectory_s",
            "must be in (0, 86400] s",
            s.max_trajectory_s,
        )?;
        check(
            (0.0..=10.0).contains(&s.ramp_down_s),
            "safety.ramp_down_s",
            "must be in [0, 10] s (every stop ends within a bound)",
            s.ramp_down_s,
        )?;
        Ok(())
    }

    /// The limits a trajectory is checked against before it runs: this configuration's
    /// safety limits, the robot's platform radius as the length of cond(D A), one sample per
    /// period.
    pub fn trajectory_limits(
        &self,
        desc: &quartet_model::Description,
    ) -> quartet_model::trajectory::check::Limits {
        self.limits_for_platform_radius(desc.geometry.platform_radius_m)
    }

    /// The same, for a platform of radius `length_m` (m): the L of cond(D A).
    pub fn limits_for_platform_radius(
        &self,
        length_m: f64,
    ) -> quartet_model::trajectory::check::Limits {
        quartet_model::trajectory::check::Limits {
            current_a: self.safety.current_limit_a,
            max_condition: self.safety.max_condition,
            max_scaled_condition: self.safety.max_scaled_condition,
            length_m,
            dt: self.period_s(),
            max_duration_s: self.safety.max_trajectory_s,
            slows_where_short: self.time_scaling.enabled
                && self.controller == ControllerKind::GpcConstrained,
        }
    }

    /// The effective configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot print: {e}"))
    }
}

/// Whether the wire can carry this robot's encoders: the drives send their counts in the
/// `EncoderCounts` signal of quartet.dbc (20 bits, wrapping), and the receiver sign-extends
/// the first sample, so one drive-joint revolution (4 counts per line × gear) must fit in
/// its range, or the first pose read is wrong by a revolution.
pub fn check_robot_fits_wire(desc: &quartet_model::Description) -> Result<(), ConfigError> {
    let bits = quartet_dbc::encoder_counts_bits();
    let fits = quartet_dbc::unwrap::check_revolution(desc.drives.counts_per_joint_rev(), bits);
    check(
        fits.is_ok(),
        "drives.encoder_lines",
        "× 4 × drives.gear_ratio must fit in the EncoderCounts signal of quartet.dbc (the counts of one drive-joint revolution)",
        format!("{} ({})", desc.drives.encoder_lines, fits.err().unwrap_or_default()),
    )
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
    fn keys_that_reach_the_drives_are_ranged_by_what_keeps_the_loop_stable() {
        let robot = quartet_model::Description::default_robot();
        DaemonConfig::default().validate_for(&robot).unwrap();
        let e = |t: &str| match DaemonConfig::parse(t) {
            Err(e) => e.to_string(),
            Ok(c) => c.validate_for(&robot).unwrap_err().to_string(),
        };
        // Each accepted before and reached the drives (issue 29, finding 7).
        for (text, key) in [
            ("[gpc]\nlambda_abs = 1e-9", "gpc.lambda_abs"),
            ("[gpc]\nlambda_abs = 1e-320", "gpc.lambda_abs"),
            ("[gpc]\nlambda_inc = 1e-9", "gpc.lambda_inc"),
            (
                "[gpc]\ndisturbance_time_constant_s = 1e-320",
                "gpc.disturbance_time_constant_s",
            ),
            ("[psd]\nkp_nm_per_rad = 1e308", "psd.kp_nm_per_rad"),
            ("[psd]\nki_nm_per_rad_s = 1e308", "psd.ki_nm_per_rad_s"),
            ("[psd]\nkd_nm_s_per_rad = 1e308", "psd.kd_nm_s_per_rad"),
            ("[psd]\nkd_nm_s_per_rad = 0", "psd.kd_nm_s_per_rad"),
            ("[drives]\nnode_ids = [1, 2, 3, 4, 5]", "drives.node_ids"),
            ("[drives]\nnode_ids = [1, 2, 3]", "drives.node_ids"),
            ("[loop]\ncpu = 100000", "loop.cpu"),
            ("[operator]\nsocket = \"\"", "operator.socket"),
            (
                "[safety]\nmax_trajectory_s = 1e12",
                "safety.max_trajectory_s",
            ),
        ] {
            assert!(e(text).starts_with(key), "{text}: {}", e(text));
        }
        assert_eq!(
            e("[gpc]\nlambda_abs = 1e-9"),
            "gpc.lambda_abs must be in [8.687e-6, 1] m/N: below √N δ/(2F) for gpc.horizon = 20 one encoder count of noise asks more than a drive's current limit, got 1e-9"
        );
        // The bounds themselves: the default gains well inside them.
        let b = quartet_control::config::StabilityBounds::new(&Robot::nominal(&robot), 1e-3);
        assert!(b.mu_min > 10.0 && b.mu_max < 100.0, "{b:?}");
        let psd = DaemonConfig::default().psd;
        assert!(psd.kd_nm_s_per_rad < 0.1 * b.kd_max, "{b:?}");
        assert!(psd.kp_nm_per_rad < 0.1 * b.kp_max(psd.kd_nm_s_per_rad));
        assert!(psd.ki_nm_per_rad_s < 0.25 * b.ki_max(psd.kp_nm_per_rad, psd.kd_nm_s_per_rad));
        assert!(DaemonConfig::default().gpc.lambda_abs > 10.0 * b.lambda_min(20));
    }

    #[test]
    fn bad_values_name_their_key() {
        let e = |t: &str| DaemonConfig::parse(t).unwrap_err().to_string();
        assert_eq!(
            e("[gpc]\nhorizon = 0"),
            "gpc.horizon must be between 1 and 200 samples, got 0"
        );
        assert_eq!(
            e("[gpc]\nconstraint_moves = 9"),
            "gpc.constraint_moves must be between 1 and 8, got 9"
        );
        assert_eq!(
            e("[psd]\nkp_nm_per_rad = -3"),
            "psd.kp_nm_per_rad must be positive, got -3"
        );
        assert_eq!(
            e("[loop]\nperiod_us = 5"),
            "loop.period_us must be 700..=10000 (a cycle's frames take 0.60 ms of the 1 Mbit/s bus; the drives' 20 ms watchdog must see two commands), got 5"
        );
        // Values that pass the type check but cannot work (issue: "nonsense accepted").
        for (text, key) in [
            ("[loop]\nperiod_us = 100000", "loop.period_us"),
            ("[loop]\nperiod_us = 200", "loop.period_us"),
            ("[loop]\nspin_us = 501", "loop.spin_us"),
            (
                "[loop]\nlate_wakeup_us = 18446744073709551615",
                "loop.late_wakeup_us",
            ),
            (
                "[safety]\nfeedback_missing_cycles = 4294967295",
                "safety.feedback_missing_cycles",
            ),
            ("[safety]\ne2e_error_burst = 64", "safety.e2e_error_burst"),
            ("[safety]\noverrun_limit = 64", "safety.overrun_limit"),
            ("[safety]\nstall_limit_ms = 0", "safety.stall_limit_ms"),
            ("[drives]\nnode_ids = [1, 2, 2, 4]", "drives.node_ids"),
            ("[drives]\nnode_ids = [1, 2, 3, 128]", "drives.node_ids"),
            ("[drives]\nevent_timer_ms = 1", "drives.event_timer_ms"),
            ("[drives]\nsync = \"kernel\"", "drives.sync"),
            (
                "[drives]\nprofile = \"cia402\"\nsync_phase = 0.95",
                "drives.sync_phase",
            ),
            ("[drives]\nsync_phase = nan", "drives.sync_phase"),
            ("[safety]\nstall_limit_ms = 500", "safety.stall_limit_ms"),
            ("[safety]\nramp_down_s = 1e9", "safety.ramp_down_s"),
            ("[safety]\nramp_down_s = 1e300", "safety.ramp_down_s"),
            ("[safety]\nramp_down_s = nan", "safety.ramp_down_s"),
            ("[safety]\nmax_path_lag_s = 0", "safety.max_path_lag_s"),
            ("[time_scaling]\nmin_rate = 1", "time_scaling.min_rate"),
            ("[time_scaling]\nmin_rate = -0.1", "time_scaling.min_rate"),
            (
                "[time_scaling]\nrate_slew_per_s = 0",
                "time_scaling.rate_slew_per_s",
            ),
            (
                "[time_scaling]\nrate_slew_per_s = inf",
                "time_scaling.rate_slew_per_s",
            ),
            (
                "[safety]\nenable_timeout_s = 1e9",
                "safety.enable_timeout_s",
            ),
            (
                "[safety]\nmax_tracking_error_mm = 1e9",
                "safety.max_tracking_error_mm",
            ),
            ("[safety]\nmax_condition = inf", "safety.max_condition"),
            (
                "[safety]\nmax_scaled_condition = 1.0",
                "safety.max_scaled_condition",
            ),
            ("[approach]\nspeed_mm_s = 0", "approach.speed_mm_s"),
            ("[approach]\ntolerance_deg = 11", "approach.tolerance_deg"),
        ] {
            assert!(e(text).starts_with(key), "{text}: {}", e(text));
        }
    }

    #[test]
    fn the_robots_encoders_must_fit_the_wire() {
        // 20-bit EncoderCounts.
        let mut desc = quartet_model::Description::default_robot();
        check_robot_fits_wire(&desc).unwrap();
        desc.drives.encoder_lines = 16_000;
        let wire = check_robot_fits_wire(&desc).unwrap_err().to_string();
        assert!(
            wire.starts_with("drives.encoder_lines × 4 × drives.gear_ratio must fit")
                && wire.contains("1280000 counts per revolution; the 20-bit signal holds 1048576"),
            "{wire}"
        );
    }

    #[test]
    fn the_edges_of_the_ranges_are_accepted_and_a_bad_key_or_type_is_named_on_one_line() {
        let e = |t: &str| DaemonConfig::parse(t).unwrap_err().to_string();
        for ok in [
            "[loop]\nperiod_us = 700",
            "[loop]\nperiod_us = 10000",
            "[safety]\nramp_down_s = 10.0",
            "[safety]\nfeedback_missing_cycles = 1000",
            "[safety]\noverrun_limit = 63",
            "[drives]\nprofile = \"cia402\"\nsync = \"kernel\"\nsync_phase = 0.2",
        ] {
            DaemonConfig::parse(ok).unwrap_or_else(|err| panic!("{ok}: {err}"));
        }
        assert!(e("[safety]\nfeedback_missing = 3").contains("unknown field `feedback_missing`"));
        assert!(e("controller = \"lqr\"").contains("unknown variant `lqr`"));
        assert!(e("[gpc]\nhorizon = \"twenty\"").contains("invalid type"));
        assert!(!e("[gpc]\nhorizon = \"twenty\"").contains('\n'));
    }
}
