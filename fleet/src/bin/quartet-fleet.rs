//! `quartet-fleet`: recordings as one Parquet dataset (`quartet export` runs it).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use quartet_fleet::export::{export, ExportOptions};

/// quartet-fleet: every run as rows of one dataset.
#[derive(Parser)]
#[command(name = "quartet-fleet", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Export recordings into a Parquet dataset (runs, cycles, events; frames with --frames),
    /// partitioned by rig, date and run; a run exported again replaces only its own files.
    Export {
        /// The recordings (.mcap).
        #[arg(required = true)]
        recordings: Vec<PathBuf>,
        /// The dataset's folder (created if absent).
        #[arg(long)]
        dataset: PathBuf,
        /// Every CAN frame too (the frames table).
        #[arg(long)]
        frames: bool,
    },
    /// Run every point of a grid (controller × trajectory × robot seed × any configuration
    /// key with a list of values) as a lockstep `quartet demo`, N at a time, each recorded
    /// and exported into the dataset; resumable: points already in it are skipped.
    Campaign {
        /// The grid (TOML: name, duration_s, config, timeout_s, seed, robot_seed, [grid];
        /// docs/dataset.md, "Campaigns").
        grid: PathBuf,
        /// The dataset's folder (created if absent); the runs' files go under
        /// DIR/_campaign/NAME/.
        #[arg(long, required_unless_present = "list")]
        dataset: Option<PathBuf>,
        /// Runs at once, each a process of its own [default: the CPUs].
        #[arg(long)]
        jobs: Option<usize>,
        /// Every CAN frame too (the frames table).
        #[arg(long)]
        frames: bool,
        /// The quartet binary that runs each point [default: beside this one, else on PATH].
        #[arg(long)]
        quartet: Option<PathBuf>,
        /// Print the grid's points (key and values) and exit.
        #[arg(long)]
        list: bool,
        /// Run only these points (keys as --list prints them, comma-separated): how a
        /// cluster's job spreads a grid over its executors.
        #[arg(long, value_delimiter = ',')]
        points: Vec<String>,
    },
    /// Reports over a dataset on the embedded engine (DataFusion): runs, kpi, trend,
    /// regress, lateness, errors; or --sql "SELECT …" over its tables.
    Fleet(FleetArgs),
    /// The dataset's tables and columns.
    Schema {
        /// As docs/dataset.md holds them.
        #[arg(long)]
        markdown: bool,
    },
}

/// `quartet fleet DIR [REPORT] [--sql Q] [filters] [--csv|--json]`.
#[derive(clap::Args)]
struct FleetArgs {
    /// The dataset (made by `quartet export` or `quartet campaign`).
    dataset: PathBuf,
    #[command(subcommand)]
    report: Option<ReportCmd>,
    /// A read-only SQL query over the tables runs, cycles, events, frames and the views
    /// kpi_runs, drive_runs (docs/fleet.md) instead of a report.
    #[arg(long)]
    sql: Option<String>,
    /// Only this rig's runs.
    #[arg(long, global = true)]
    rig: Option<String>,
    /// Only this controller's runs.
    #[arg(long, global = true)]
    controller: Option<String>,
    /// Only runs started on or after this day (YYYY-MM-DD, UTC).
    #[arg(long, global = true)]
    since: Option<String>,
    /// Only runs of this version, or of a commit starting so.
    #[arg(long, global = true)]
    version: Option<String>,
    /// Only this campaign's runs.
    #[arg(long, global = true)]
    campaign: Option<String>,
    /// Rows as CSV.
    #[arg(long, global = true, conflicts_with = "json")]
    csv: bool,
    /// Rows as JSON, an object a line.
    #[arg(long, global = true)]
    json: bool,
    /// Rows a table shows at most (0: all; CSV and JSON write all).
    #[arg(long, global = true, default_value_t = 200)]
    limit: usize,
    /// The engine's threads [default: the CPUs].
    #[arg(long, global = true)]
    threads: Option<usize>,
    /// The longest a report or query may take (s, at most a week); beyond it, stopped with
    /// an error.
    #[arg(long, global = true, default_value_t = 3600.0)]
    time_limit: f64,
    /// The most memory the engine's operators (hash tables, sorts, aggregates) may hold
    /// (MiB); sorts and aggregates spill to the temporary folder first (bounded too, see
    /// docs/fleet.md), a query that still needs more is stopped with an error.
    #[arg(long, global = true, default_value_t = quartet_fleet::query::DEFAULT_MEMORY_LIMIT_MIB, value_name = "MIB")]
    memory_limit: usize,
}

#[derive(Subcommand)]
enum ReportCmd {
    /// The runs, oldest first [the default].
    Runs,
    /// Every KPI (tracking RMS and max, motor load, unproductive torque, lateness p99 and
    /// p99.9, missing answers) by controller × rig × version: n, median, p90.
    Kpi,
    /// A KPI by rig and day (median, p90), or with --drives each drive's health (hold
    /// current, I²t peak, current offset, missing feedback) by rig and day.
    Trend {
        /// The KPI.
        #[arg(long, default_value = "rms_mm")]
        kpi: String,
        /// The drives' health instead of a KPI.
        #[arg(long)]
        drives: bool,
        /// Also draw it: FILE.png and FILE.svg.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// The candidate's KPI against the baseline's per (controller, trajectory): exit 1 when
    /// a ratio of the medians exceeds --max-ratio.
    Regress {
        /// The baseline's runs: a version, a commit's prefix, or a campaign's name.
        #[arg(long)]
        baseline: String,
        /// The candidate's runs, the same way.
        #[arg(long)]
        candidate: String,
        /// The KPI.
        #[arg(long, default_value = "rms_mm")]
        kpi: String,
        /// The largest ratio candidate / baseline of the medians that passes.
        #[arg(long, default_value_t = 1.1)]
        max_ratio: f64,
    },
    /// Wake-up lateness and compute time of every cycle by host, kernel and timing mode.
    Lateness,
    /// Position error of every running cycle by controller and trajectory.
    Errors,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.command {
        Command::Export {
            recordings,
            dataset,
            frames,
        } => run_export(&recordings, &dataset, frames),
        Command::Campaign {
            grid,
            dataset,
            jobs,
            frames,
            quartet,
            list,
            points,
        } => run_campaign(&grid, dataset, jobs, frames, quartet, (list, points)),
        Command::Fleet(a) => run_fleet(a),
        Command::Schema { markdown } => {
            let text = match markdown {
                true => quartet_fleet::docs::dataset_md(),
                false => schema_text(),
            };
            let _ = std::io::stdout().write_all(text.as_bytes());
            Ok(ExitCode::SUCCESS)
        }
    };
    match r {
        Ok(c) => c,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn schema_text() -> String {
    use quartet_record::columns::{CYCLES, EVENTS, FRAMES};
    let mut o = String::new();
    let names = |cols: Vec<&str>| cols.join(", ");
    o += &format!(
        "cycles: {}\n",
        names(CYCLES.iter().map(|c| c.name).collect())
    );
    o += &format!(
        "events: {}\n",
        names(EVENTS.iter().map(|c| c.name).collect())
    );
    o += &format!(
        "frames: {}\n",
        names(FRAMES.iter().map(|c| c.name).collect())
    );
    let runs = quartet_fleet::runs::columns();
    o += &format!(
        "runs: {}\n",
        names(runs.iter().map(|c| c.name.as_str()).collect())
    );
    o
}

fn run_export(
    recordings: &[PathBuf],
    dataset: &std::path::Path,
    frames: bool,
) -> anyhow::Result<ExitCode> {
    let n = recordings.len();
    let t0 = std::time::Instant::now();
    for (i, rec) in recordings.iter().enumerate() {
        let t = std::time::Instant::now();
        let e = export(rec, dataset, ExportOptions { frames })?;
        let (c, ev, f) = e.rows;
        let _ = writeln!(
            std::io::stderr(),
            "[{}/{n}] {}: {} {} ({c} cycles, {ev} events{}) in {:.1} s{}{}",
            i + 1,
            rec.display(),
            if e.replaced {
                "replaced"
            } else {
                "exported to"
            },
            e.partition,
            if frames {
                format!(", {f} frames")
            } else {
                String::new()
            },
            t.elapsed().as_secs_f64(),
            if e.identity.derived {
                "; identity derived (a recording from before identities)"
            } else {
                ""
            },
            e.damage
                .map_or(String::new(), |d| format!("; cut short or damaged: {d}")),
        );
    }
    let _ = writeln!(
        std::io::stderr(),
        "{n} recording(s) into {} in {:.1} s",
        dataset.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}

/// The `quartet` beside this binary, else on PATH.
fn quartet_binary() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|me| Some(me.parent()?.join("quartet")))
        .filter(|p| p.is_file())
        .unwrap_or_else(|| PathBuf::from("quartet"))
}

fn run_campaign(
    grid_file: &std::path::Path,
    dataset: Option<PathBuf>,
    jobs: Option<usize>,
    frames: bool,
    quartet: Option<PathBuf>,
    (list, only): (bool, Vec<String>),
) -> anyhow::Result<ExitCode> {
    use quartet_fleet::campaign::{self, Outcome};
    let mut grid = campaign::grid::read(grid_file)?;
    if !only.is_empty() {
        if let Some(k) = only
            .iter()
            .find(|k| !grid.points.iter().any(|p| &p.key == *k))
        {
            anyhow::bail!(
                "--points: {k} is not a point of {} (see --list)",
                grid_file.display()
            );
        }
        grid.points.retain(|p| only.contains(&p.key));
    }
    if list {
        let mut out = std::io::stdout();
        for p in &grid.points {
            writeln!(out, "{} {}", p.key, p.label)?;
        }
        return Ok(ExitCode::SUCCESS);
    }
    let Some(dataset) = dataset else {
        anyhow::bail!("--dataset: missing (where the runs go)");
    };
    let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let opts = campaign::Options {
        quartet: quartet.unwrap_or_else(quartet_binary),
        dataset,
        jobs,
        frames,
    };
    campaign::run::quartet_version(&opts.quartet).map_err(anyhow::Error::msg)?;
    let stop = quartet_rt::signal::stop_on_signals()?;
    let _ = writeln!(
        std::io::stderr(),
        "campaign {}: {} points, {jobs} at a time, into {}",
        grid.name,
        grid.points.len(),
        opts.dataset.display()
    );
    let mut progress = campaign::run::stderr_progress();
    let summary = campaign::run(&grid, &opts, stop, &mut progress).map_err(anyhow::Error::msg)?;
    let mut err = std::io::stderr();
    for (key, label, o) in &summary.points {
        if let Some(Outcome::Failed(why)) = o {
            let _ = writeln!(err, "  failed {key} ({label}): {why}");
        }
    }
    let failed = summary.count(|o| matches!(o, Outcome::Failed(_)));
    let left = summary.count(|o| *o == Outcome::Interrupted)
        + summary.points.iter().filter(|p| p.2.is_none()).count();
    if left > 0 {
        let _ = writeln!(
            err,
            "campaign {}: stopped with {left} points left; the same command goes on where it stopped",
            grid.name
        );
        return Ok(ExitCode::from(130));
    }
    Ok(if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn run_fleet(a: FleetArgs) -> anyhow::Result<ExitCode> {
    use quartet_fleet::query::{self, output::Format, Report};
    let report = match (a.sql, a.report) {
        (Some(_), Some(_)) => anyhow::bail!("--sql: a query or a report, not both"),
        (Some(q), None) => Report::Sql(q),
        (None, None | Some(ReportCmd::Runs)) => Report::Runs,
        (None, Some(ReportCmd::Kpi)) => Report::Kpi,
        (None, Some(ReportCmd::Trend { kpi, drives, plot })) => Report::Trend { kpi, drives, plot },
        (
            None,
            Some(ReportCmd::Regress {
                baseline,
                candidate,
                kpi,
                max_ratio,
            }),
        ) => {
            if !(max_ratio.is_finite() && max_ratio > 0.0) {
                anyhow::bail!("--max-ratio must be a positive number, got {max_ratio}");
            }
            Report::Regress {
                baseline,
                candidate,
                kpi,
                max_ratio,
            }
        }
        (None, Some(ReportCmd::Lateness)) => Report::Lateness,
        (None, Some(ReportCmd::Errors)) => Report::Errors,
    };
    if !(a.time_limit > 0.0 && a.time_limit <= query::MAX_TIME_LIMIT_S) {
        anyhow::bail!(
            "--time-limit must be in (0, {}] s, got {}",
            query::MAX_TIME_LIMIT_S,
            a.time_limit
        );
    }
    if !(1..=query::MAX_MEMORY_LIMIT_MIB).contains(&a.memory_limit) {
        anyhow::bail!(
            "--memory-limit must be in [1, {}] MiB, got {}",
            query::MAX_MEMORY_LIMIT_MIB,
            a.memory_limit
        );
    }
    let opts = query::Options {
        dataset: a.dataset,
        filter: query::RunsFilter {
            rig: a.rig,
            controller: a.controller,
            since: a.since,
            version: a.version,
            campaign: a.campaign,
        },
        format: match (a.csv, a.json) {
            (true, _) => Format::Csv,
            (_, true) => Format::Json,
            _ => Format::Table,
        },
        limit: a.limit,
        threads: a
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        time_limit: std::time::Duration::from_secs_f64(a.time_limit),
        memory_limit_mib: a.memory_limit,
    };
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let outcome = query::run(&report, &opts, &mut out)?;
    out.flush()?;
    drop(out);
    let mut err = std::io::stderr();
    for f in &outcome.figures {
        let _ = writeln!(err, "wrote {}", f.display());
    }
    if let Report::Regress {
        kpi,
        max_ratio,
        baseline,
        candidate,
    } = &report
    {
        if outcome.pairs == 0 {
            let _ = writeln!(err, "regress: no (controller, trajectory) pair has runs of both {baseline} and {candidate}");
            return Ok(ExitCode::from(2));
        }
        if !outcome.regressions.is_empty() {
            for (c, t, r) in &outcome.regressions {
                let _ = writeln!(err, "regression: {kpi} of {candidate} is {r:.4} × {baseline}'s for {c} on {t} (bound {max_ratio})");
            }
            let _ = writeln!(
                err,
                "regress: {} of {} pairs beyond {max_ratio} in {kpi}",
                outcome.regressions.len(),
                outcome.pairs
            );
            return Ok(ExitCode::from(1));
        }
        let _ = writeln!(
            err,
            "regress: {} pairs within {max_ratio} in {kpi}",
            outcome.pairs
        );
    }
    Ok(ExitCode::SUCCESS)
}
