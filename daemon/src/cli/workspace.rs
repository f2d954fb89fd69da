//! `quartet workspace`: where the platform can stand at an orientation, as a map and its
//! extent, under the limits of the configuration (cond(A), the unit-consistent cond(D A)),
//! with the pose the emulated robot of `quartet demo` stands at power-up marked.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Args;
use quartet_model::workspace::{workspace, MAX_POINTS};
use quartet_model::Robot;

use super::load::{load_config, load_robot};

/// `quartet workspace`.
#[derive(Args)]
pub struct WorkspaceArgs {
    /// The platform's orientation ψ (degrees).
    #[arg(long, default_value_t = 90.0)]
    psi_deg: f64,
    /// Grid spacing (mm).
    #[arg(long, default_value_t = 10.0)]
    step_mm: f64,
    /// Configuration whose limits apply (safety.max_condition, max_scaled_condition) and
    /// whose robot; default: built-in.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Robot description (overrides the configuration's).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Print the extent only, not the map.
    #[arg(long)]
    no_map: bool,
}

pub fn workspace_cmd(a: WorkspaceArgs) -> Result<ExitCode> {
    if !(a.psi_deg.is_finite() && a.psi_deg.abs() <= 180.0) {
        bail!("--psi-deg must be within ±180, got {}", a.psi_deg);
    }
    let (mut cfg, _) = load_config(a.config.as_ref())?;
    if let Some(r) = &a.robot {
        cfg.robot = Some(r.display().to_string());
    }
    let (desc, _) = load_robot(&cfg)?;
    let robot = Robot::nominal(&desc);
    let limits = cfg.trajectory_limits(&desc);
    let Some(w) = workspace(&robot, &limits, a.psi_deg.to_radians(), a.step_mm * 1e-3) else {
        bail!(
            "--step-mm {} gives no grid of at most {MAX_POINTS} points over the base joints' box",
            a.step_mm
        );
    };
    let stands = quartet_plantsim::PlantConfig::default().start;
    let mut out = format!(
        "workspace at ψ = {:.1}°, a {:.1} mm grid over the base joints' box: {} of {} poses within cond(A) ≤ {:.1} and cond(D A) ≤ {:.1}\n",
        a.psi_deg,
        a.step_mm,
        w.count(),
        w.ok.len(),
        limits.max_condition,
        limits.max_scaled_condition,
    );
    out += &match w.extent() {
        Some((x0, x1, y0, y1)) => format!(
            "  extent: x {:.1} to {:.1} mm, y {:.1} to {:.1} mm (not every pose inside the box: see the map)\n",
            x0 * 1e3,
            x1 * 1e3,
            y0 * 1e3,
            y1 * 1e3
        ),
        None => "  extent: none at this orientation\n".into(),
    };
    out += &format!(
        "  the emulated robot of quartet demo stands at ({:.1} mm, {:.1} mm, {:.1}°) at power-up{}\n",
        stands.x * 1e3,
        stands.y * 1e3,
        stands.z.to_degrees(),
        if (stands.z.to_degrees() - a.psi_deg).abs() < 0.05 {
            " (o on the map)"
        } else {
            ""
        }
    );
    if !a.no_map {
        let mark =
            ((stands.z.to_degrees() - a.psi_deg).abs() < 0.05).then_some((stands.x, stands.y));
        out += &format!(
            "  map: # within, . not; y up, x to the right, from ({:.0} mm, {:.0} mm)\n",
            w.origin.0 * 1e3,
            w.origin.1 * 1e3
        );
        out += &w.map(mark);
    }
    std::io::stdout()
        .write_all(out.as_bytes())
        .and_then(|()| std::io::stdout().flush())
        .context("writing standard output")?;
    Ok(ExitCode::SUCCESS)
}
