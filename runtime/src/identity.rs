//! A new run's identity (quartet_record::identity): a run id at the start, the rig, host and
//! kernel, the build, the hashes of what it runs with.

use std::sync::OnceLock;

use quartet_record::identity::{new_run_id, sha256_hex, trajectory_hash, utc_rfc3339};
use quartet_record::RunIdentity;

use crate::config::DaemonConfig;

static COMMIT: OnceLock<&'static str> = OnceLock::new();

/// Which git commit this program was built from (the binary's build script knows; set once
/// at start-up). Until set, and outside a checkout: "unknown".
pub fn set_build_commit(commit: &'static str) {
    let _ = COMMIT.set(commit);
}

/// The commit set by [`set_build_commit`], or "unknown".
pub fn build_commit() -> &'static str {
    COMMIT.get().copied().unwrap_or("unknown")
}

/// What a run's recording holds of its inputs, for their hashes.
pub struct Inputs<'a> {
    /// The configuration as recorded (the file's text, else the effective configuration).
    pub config: &'a str,
    /// The robot description's text.
    pub robot: &'a str,
    /// The trajectory file's text, or `None` for a built-in one …
    pub trajectory: Option<&'a str>,
    /// … of this name (`fig7`, `hold`): what `trajectory_sha256` says for it.
    pub trajectory_name: &'a str,
    /// The trajectory file's name as given (with `trajectory`).
    pub trajectory_file: Option<&'a str>,
    /// How the loop is timed (`wall-clock`, `lockstep`, `replay`, `offline`).
    pub mode: &'a str,
    /// The campaign and grid point of a run `quartet campaign` started.
    pub campaign: Option<&'a quartet_record::CampaignTag>,
}

/// The identity of a run starting now on this host with `cfg`.
pub fn new_identity(cfg: &DaemonConfig, inputs: &Inputs, replay_of: Option<String>) -> RunIdentity {
    let now_ns = quartet_rt::clock::clock_ns(libc::CLOCK_REALTIME);
    let host = quartet_rt::host::host_name();
    RunIdentity {
        run_id: new_run_id(now_ns / 1_000_000),
        derived: false,
        rig: cfg.rig.name.clone().unwrap_or_else(|| host.clone()),
        host,
        kernel: quartet_rt::host::kernel_release(),
        version: env!("CARGO_PKG_VERSION").to_string(),
        commit: build_commit().to_string(),
        config_sha256: sha256_hex(inputs.config.as_bytes()),
        robot_sha256: sha256_hex(inputs.robot.as_bytes()),
        trajectory_sha256: trajectory_hash(inputs.trajectory, inputs.trajectory_name),
        controller: cfg.controller.name().to_string(),
        profile: cfg.drives.profile.name().to_string(),
        trajectory_name: match (inputs.trajectory, inputs.trajectory_file) {
            (Some(_), Some(name)) => name.to_string(),
            (Some(_), None) => "file".to_string(),
            (None, _) => format!("builtin:{}", inputs.trajectory_name),
        },
        mode: inputs.mode.to_string(),
        start_utc: utc_rfc3339(now_ns),
        replay_of,
        campaign: inputs.campaign.cloned(),
    }
}
