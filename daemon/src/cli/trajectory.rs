//! `quartet check-trajectory`, and the trajectory `run` and `demo` follow (`--trajectory
//! FILE`, else the configuration's `trajectory`, else Fig. 7), checked against the robot
//! before anything moves: a trajectory that breaks a limit is refused with the time, the
//! pose and the limit, exit 2.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use quartet_model::trajectory::check::{check, Limits, Report};
use quartet_model::trajectory::file::{self, Format};
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};
use quartet_runtime::config::DaemonConfig;

use super::load::{load_config, load_robot};

/// The exit code of a refused trajectory (unreadable, malformed or beyond a limit).
pub const REFUSED: u8 = 2;

/// The trajectory of a run and where it came from.
pub struct Loaded {
    /// The reference.
    pub traj: Trajectory,
    /// (format, text) of its file, for the recording; `None`: Fig. 7.
    pub file: Option<(Format, String)>,
    /// Its name in messages.
    pub name: String,
}

/// `--trajectory` if given, else the configuration's `trajectory` (already resolved beside
/// the configuration file), else Fig. 7. `Err`: the one-line reason.
pub fn load(cfg: &DaemonConfig, arg: Option<&Path>) -> std::result::Result<Loaded, String> {
    let path = match (arg, &cfg.trajectory) {
        (Some(p), _) => p.to_path_buf(),
        (None, Some(p)) => PathBuf::from(p),
        (None, None) => {
            return Ok(Loaded {
                traj: Trajectory::fig7(),
                file: None,
                name: "Fig. 7 (built-in)".into(),
            })
        }
    };
    let (traj, format, text) = file::read(&path).map_err(|e| e.to_string())?;
    Ok(Loaded {
        traj,
        file: Some((format, text)),
        name: path.display().to_string(),
    })
}

/// The limits of the configuration and the robot.
pub fn limits(cfg: &DaemonConfig, desc: &Description) -> Limits {
    cfg.trajectory_limits(desc)
}

/// Loads and checks the run's trajectory; `Err(code)` after saying why on stderr.
pub fn load_checked(
    cfg: &DaemonConfig,
    desc: &Description,
    arg: Option<&Path>,
) -> std::result::Result<(Loaded, Report), ExitCode> {
    let refuse = |why: String| {
        let _ = writeln!(std::io::stderr(), "error: trajectory {why}");
        ExitCode::from(REFUSED)
    };
    let loaded = load(cfg, arg).map_err(refuse)?;
    let report = check(&Robot::nominal(desc), &loaded.traj, &limits(cfg, desc))
        .map_err(|v| refuse(format!("{}: {v}", loaded.name)))?;
    Ok((loaded, report))
}

/// The operator socket of a session (`--socket`, else the configuration's) and the
/// trajectory it begins with: the given one, checked; else, with a socket, a hold wherever
/// the robot stands (`quartet ctl move` gives the motions); else Fig. 7.
pub fn for_session(
    cfg: &DaemonConfig,
    desc: &Description,
    traj_arg: &Option<PathBuf>,
    socket_arg: &Option<PathBuf>,
) -> std::result::Result<(Option<PathBuf>, Loaded), ExitCode> {
    let socket = socket_arg
        .clone()
        .or_else(|| cfg.operator.socket.clone().map(PathBuf::from));
    if socket.is_some() && traj_arg.is_none() && cfg.trajectory.is_none() {
        let hold = Loaded {
            traj: Trajectory::hold_here(),
            file: None,
            name: "hold".into(),
        };
        return Ok((socket, hold));
    }
    load_checked(cfg, desc, traj_arg.as_deref()).map(|(l, _)| (socket, l))
}

/// `quartet check-trajectory`.
#[derive(Args)]
pub struct CheckTrajectoryArgs {
    /// The trajectory: .toml waypoints ([[waypoint]] t_s, x_mm, y_mm, psi_deg) or .csv
    /// samples (header t_s,x_mm,y_mm,psi_deg).
    file: PathBuf,
    /// Configuration whose limits apply (safety.current_limit_a, max_condition,
    /// max_scaled_condition) and whose robot; default: built-in.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Robot description (overrides the configuration's).
    #[arg(long)]
    robot: Option<PathBuf>,
}

pub fn check_trajectory(a: CheckTrajectoryArgs) -> Result<ExitCode> {
    let (mut cfg, _) = load_config(a.config.as_ref())?;
    if let Some(r) = &a.robot {
        cfg.robot = Some(r.display().to_string());
    }
    let (desc, _) = load_robot(&cfg)?;
    let (loaded, r) = match load_checked(&cfg, &desc, Some(&a.file)) {
        Ok(x) => x,
        Err(code) => return Ok(code),
    };
    let l = limits(&cfg, &desc);
    let row = |name: &str, v: [f64; 4], prec: usize, limit: String| {
        format!(
            "  {name:<24} {:>8.prec$} {:>8.prec$} {:>8.prec$} {:>8.prec$}   {limit}\n",
            v[0], v[1], v[2], v[3]
        )
    };
    let peaks = |p: &[quartet_model::trajectory::check::Peak; 4]| p.map(|x| x.value);
    let mut out = format!(
        "trajectory {}: {} samples over {:.3} s, every limit held\n  {:<24} {:>8} {:>8} {:>8} {:>8}   limit\n",
        loaded.name, r.samples, r.duration_s, "per drive", 1, 2, 3, 4
    );
    let beyond = peaks(&r.current_a).iter().any(|&a| a > l.current_a);
    out += &row(
        "peak current (A)",
        peaks(&r.current_a),
        2,
        if beyond {
            format!(
                "{:.2}: beyond it the reference slows ([time_scaling], gpc-constrained)",
                l.current_a
            )
        } else {
            format!("{:.2}", l.current_a)
        },
    );
    out += &row(
        "peak voltage (V)",
        peaks(&r.voltage_v),
        2,
        format!("{:.2} (supply)", Robot::nominal(&desc).drive.supply_voltage),
    );
    out += &row(
        "peak motor speed (rpm)",
        peaks(&r.speed_rpm),
        0,
        String::new(),
    );
    out += &format!(
        "  cond(A) worst {:.1} at {:.3} s (limit {:.1}); unit-consistent cond(D A), D = diag(1, 1, 1/{} m), worst {:.2} at {:.3} s (limit {:.1})\n",
        r.condition.value,
        r.condition.t_s,
        l.max_condition,
        l.length_m,
        r.scaled_condition.value,
        r.scaled_condition.t_s,
        l.max_scaled_condition
    );
    out += &start_line(&cfg, &loaded.traj);
    std::io::stdout()
        .write_all(out.as_bytes())
        .and_then(|()| std::io::stdout().flush())
        .context("writing standard output")?;
    Ok(ExitCode::SUCCESS)
}

/// Where the trajectory starts, and what comes before it from where the emulated drives'
/// robot stands at power-up (`quartet demo`; real drives: wherever the robot is): the
/// approach `[approach]` plans, or none within its tolerance.
fn start_line(cfg: &DaemonConfig, traj: &Trajectory) -> String {
    let pose = |x: &quartet_model::kinematics::Pose| {
        format!(
            "({:.1} mm, {:.1} mm, {:.1}°)",
            x.x * 1e3,
            x.y * 1e3,
            x.z.to_degrees()
        )
    };
    let (start, stands) = (traj.start(), quartet_plantsim::PlantConfig::default().start);
    let before = match quartet_runtime::config::approach_plan(
        &cfg.approach,
        &stands,
        &start,
        cfg.period_s(),
    ) {
        None => "no approach (within [approach]'s tolerance)".to_string(),
        Some((dist_m, turn_rad, dur_s)) => format!(
            "an approach of {:.1} mm and {:.1}° over {dur_s:.3} s comes first",
            dist_m * 1e3,
            turn_rad.to_degrees()
        ),
    };
    format!(
        "  starts at {}; from where the emulated robot of quartet demo stands at power-up, {}, {before}\n",
        pose(&start),
        pose(&stands)
    )
}
