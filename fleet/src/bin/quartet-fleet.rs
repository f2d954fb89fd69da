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
        /// Print the grid's points and exit.
        #[arg(long)]
        list: bool,
    },
    /// The dataset's tables and columns.
    Schema {
        /// As docs/dataset.md holds them.
        #[arg(long)]
        markdown: bool,
    },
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
        } => run_campaign(&grid, dataset, jobs, frames, quartet, list),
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
    list: bool,
) -> anyhow::Result<ExitCode> {
    use quartet_fleet::campaign::{self, Outcome};
    let grid = campaign::grid::read(grid_file)?;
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
