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
