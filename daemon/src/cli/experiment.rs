//! `quartet experiment fig8|fig9|offset|limits`: the paper's experiments (and the drive
//! limits one), offline.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use quartet_control::ControlConfig;
use quartet_experiments::{self as experiment, Experiment};
use quartet_model::Description;
use serde_json::Value;

#[derive(Clone, Copy, ValueEnum)]
pub enum Which {
    /// Wind-up of the PSD sum channels during a hold, compensated by the projection at 15.8 s.
    Fig8,
    /// PSD, PSD + projection, GPC and incremental GPC on the Fig. 7 trajectory.
    Fig9,
    /// Steady error of absolute vs incremental GPC under a constant unmodelled force.
    Offset,
    /// Fig. 7 at 1.5x speed under a drive current limit: GPC with clipping vs constrained GPC.
    Limits,
}

#[derive(Args)]
pub struct ExperimentArgs {
    /// The experiment.
    which: Which,
    /// Print the summary as JSON (stable keys) instead of a table.
    #[arg(long)]
    json: bool,
    /// Folder for the time series (CSV, one file per run).
    #[arg(long, default_value = "out/experiments")]
    out: PathBuf,
    /// Robot description (TOML); default: the built-in robot of model/robots/default.toml.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Controller settings (TOML with [psd], [gpc], [estimator]); default: built-in.
    #[arg(long)]
    control: Option<PathBuf>,
    /// Also write each run as an MCAP recording (next to its CSV) for `quartet analyze`.
    #[arg(long)]
    record: bool,
    /// The simulated drives: `hil` as quartet-plantsim's in the lockstep HIL loop (the
    /// encoders a period old, the current loop's lag), `ideal` torque sources read at the
    /// sample instant (the paper's simulation; results before issue 16).
    #[arg(long, value_enum, default_value = "hil")]
    actuators: ActuatorsArg,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum ActuatorsArg {
    /// As the HIL drives.
    Hil,
    /// Ideal torque sources.
    Ideal,
}

pub fn load_control(path: Option<&PathBuf>) -> Result<ControlConfig> {
    let cfg: ControlConfig = match path {
        None => ControlConfig::default(),
        Some(p) => {
            let text = quartet_model::description::read_text(p.as_ref(), "configuration")?;
            toml::from_str(&text).map_err(|e| {
                anyhow::anyhow!(
                    "{}: {}",
                    p.display(),
                    quartet_model::description::toml_error_line(&e.to_string())
                )
            })?
        }
    };
    cfg.validate().context("controller settings")?;
    Ok(cfg)
}

fn print_table(v: &Value) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(
        out,
        "experiment {} (drives: {})",
        v["experiment"].as_str().unwrap_or("?"),
        v["actuators"].as_str().unwrap_or("?")
    );
    if let Some(obj) = v.as_object() {
        for (k, val) in obj.iter().filter(|(k, _)| *k != "units") {
            rows(&mut out, 1, k, val);
        }
    }
}

/// `k` and its value at `depth` (two spaces each): a table's keys each on a line of their
/// own, a number beside its key.
fn rows(out: &mut impl Write, depth: usize, k: &str, v: &Value) {
    let pad = "  ".repeat(depth);
    match v {
        Value::Object(inner) => {
            let _ = writeln!(out, "{pad}{k}");
            for (ik, iv) in inner {
                rows(out, depth + 1, ik, iv);
            }
        }
        Value::Number(_) => {
            let w = 38usize.saturating_sub(2 * depth);
            let _ = writeln!(out, "{pad}{k:<w$} {}", fmt(v));
        }
        _ => {}
    }
}

/// A count as a count, a measure to six decimals.
fn fmt(v: &Value) -> String {
    if let Some(n) = v.as_u64() {
        return n.to_string();
    }
    v.as_f64()
        .map_or_else(|| v.to_string(), |f| format!("{f:.6}"))
}

pub fn run(args: ExperimentArgs) -> Result<ExitCode> {
    let (desc, _) = super::load::robot_file(args.robot.as_deref())?;
    let cfg = load_control(args.control.as_ref())?;
    let which = match args.which {
        Which::Fig8 => Experiment::Fig8,
        Which::Fig9 => Experiment::Fig9,
        Which::Offset => Experiment::Offset,
        Which::Limits => Experiment::Limits,
    };
    let actuators = match args.actuators {
        ActuatorsArg::Hil => experiment::Actuators::Hil,
        ActuatorsArg::Ideal => experiment::Actuators::Ideal,
    };
    let outcome = experiment::run(which, &desc, &cfg, actuators).context("simulation")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let name = outcome.summary["experiment"]
        .as_str()
        .unwrap_or("experiment")
        .to_string();
    let mut files = Vec::new();
    for (run, cycles) in &outcome.runs {
        let file = if run == &name {
            format!("{name}.csv")
        } else {
            format!("{name}-{run}.csv")
        };
        let path = args.out.join(file);
        experiment::write_csv(&path, cycles)
            .with_context(|| format!("cannot write {}", path.display()))?;
        files.push(path.display().to_string());
        if args.record {
            let rec = path.with_extension("mcap");
            record(&rec, run, cycles, &desc, &cfg, args.robot.as_ref())?;
            files.push(rec.display().to_string());
        }
    }
    if args.json {
        let mut s = outcome.summary.clone();
        s["time_series"] = Value::from(files);
        writeln!(std::io::stdout(), "{s}")?;
    } else {
        print_table(&outcome.summary);
        eprintln!("time series: {}", files.join(", "));
    }
    if outcome.runs.is_empty() {
        bail!("the experiment produced no run");
    }
    Ok(ExitCode::SUCCESS)
}

/// One simulated run as a recording of the daemon's layout: a cycle record per control
/// period (reference, observed pose, torques, currents, sum channels), no bus traffic.
fn record(
    path: &std::path::Path,
    run: &str,
    cycles: &[quartet_experiments::sim::Cycle],
    desc: &Description,
    control: &ControlConfig,
    robot: Option<&PathBuf>,
) -> Result<()> {
    use quartet_control::ControllerKind;
    use quartet_record::{CycleRecord, EventRecord, Reason, Record, Recorder, RunInfo};
    use quartet_record::{SafetyState, SummaryRecord};
    use quartet_runtime::config::DaemonConfig;
    let cfg = DaemonConfig {
        controller: ControllerKind::parse(run).unwrap_or(ControllerKind::Psd),
        psd: control.psd.clone(),
        gpc: control.gpc.clone(),
        estimator: control.estimator.clone(),
        ..DaemonConfig::default()
    };
    let robot_text = match robot {
        Some(p) => quartet_model::description::read_text(p.as_ref(), "robot description")?,
        None => quartet_model::description::DEFAULT_TOML.to_string(),
    };
    let kt = quartet_model::Robot::nominal(desc).drive.torque_per_amp();
    let effective = cfg.to_toml();
    let identity = quartet_runtime::identity::new_identity(
        &cfg,
        &quartet_runtime::identity::Inputs {
            config: &effective,
            robot: &robot_text,
            trajectory: None,
            trajectory_name: "fig7",
            trajectory_file: None,
            mode: "offline",
            campaign: None,
        },
        None,
    );
    let mut w = Recorder::create(
        path,
        &RunInfo {
            controller: cfg.controller.name(),
            config_text: "",
            effective_config: &effective,
            robot_text: &robot_text,
            torque_per_amp: kt,
            period_s: quartet_experiments::PERIOD_S,
            drives: "",
            trajectory: None,
            identity: &identity,
        },
        false,
    )?;
    let t0 = quartet_rt::clock::monotonic_ns();
    let t_ns = |t: f64| t0 + (t * 1e9) as u64;
    let event = |k: u64, t: f64, from, to, reason| {
        Record::Event(EventRecord {
            k,
            t_ns: t_ns(t),
            from,
            to,
            reason,
        })
    };
    w.write(&event(
        0,
        0.0,
        SafetyState::Init,
        SafetyState::Running,
        Reason::Progress,
    ))?;
    for (k, c) in cycles.iter().enumerate() {
        let rec = CycleRecord {
            k: k as u64,
            t_ns: t_ns(c.t),
            t_run_s: c.t,
            state: SafetyState::Running,
            x_ref: c.x_ref.into(),
            x_est: c.x_est.into(),
            u: c.u.into(),
            i_cmd: (c.u / kt).into(),
            h: c.out.h.into(),
            sum: c.out.sum.into(),
            unproductive: c.out.unproductive.into(),
            cost: c.out.cost,
            fb_fresh: [true; 4],
            ..CycleRecord::default()
        };
        w.write(&Record::Cycle(rec))?;
        w.tick()?;
    }
    let n = cycles.len() as u64;
    let t_end = cycles.last().map_or(0.0, |c| c.t);
    w.write(&event(
        n,
        t_end,
        SafetyState::Running,
        SafetyState::Stopped,
        Reason::StopRequested,
    ))?;
    w.write(&Record::Summary(SummaryRecord {
        t_ns: t_ns(t_end),
        state: SafetyState::Stopped,
        reason: Reason::StopRequested,
        ..SummaryRecord::default()
    }))?;
    w.finish(0)?;
    Ok(())
}
