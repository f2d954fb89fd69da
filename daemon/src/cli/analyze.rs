//! `quartet analyze` and `quartet replay`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Args;
use quartet_analysis::{figures, report, streamed, truth};
use quartet_control::ControllerKind;
use quartet_model::Description;
use quartet_record::read::{read, ReadOptions, Recording};
use quartet_runtime::config::recorded_config;
use quartet_runtime::replay;

use super::outdir::OutDir;

/// `quartet analyze`.
#[derive(Args)]
pub struct AnalyzeArgs {
    /// The recording (from `quartet run` or `quartet demo`); a second one is compared
    /// against the first (Fig. 9 style).
    #[arg(required = true, num_args = 1..=2)]
    recordings: Vec<PathBuf>,
    /// Where the report, metrics.json and the figures go; default: <recording>.analysis/.
    /// A new or empty folder, or one an earlier analysis wrote: what that one listed in its
    /// manifest (.quartet-analysis) is removed first, nothing else.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The report's format (json: metrics.json only).
    #[arg(long, value_parser = ["md", "json", "html"], default_value = "md")]
    format: String,
    /// The plant simulator's ground-truth log (quartet-plantsim --record F), for the drives'
    /// state timeline and the fault-injection summary.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Skip the figures.
    #[arg(long)]
    no_figures: bool,
}

fn load(path: &Path, keep_frames: bool) -> Result<Recording> {
    let rec = read(
        path,
        ReadOptions {
            keep_frames,
            progress: Some("reading"),
        },
    )?;
    warn_recovery(path, &rec, rec.cycles.len());
    Ok(rec)
}

/// Says on stderr what of `rec` could not be read (`cycles` of it were).
fn warn_recovery(path: &Path, rec: &Recording, cycles: usize) {
    let r = &rec.recovery;
    if r.damaged() {
        let _ = writeln!(
            std::io::stderr(),
            "warning: {} is damaged: {} of {} chunks could not be read to their end, {} malformed messages skipped; recovered {} cycles, {} messages{}",
            path.display(),
            r.damaged_chunks,
            r.chunks,
            r.skipped_messages,
            cycles,
            r.messages,
            r.error.as_ref().map_or(String::new(), |e| format!("; {e}"))
        );
    } else if !r.complete {
        let _ = writeln!(
            std::io::stderr(),
            "warning: {} is truncated: recovered {} cycles, {} messages in {} chunks ({} of {} bytes){}",
            path.display(),
            cycles,
            r.messages,
            r.chunks,
            r.bytes_read,
            r.bytes,
            r.error.as_ref().map_or(String::new(), |e| format!("; {e}"))
        );
    }
}

pub fn analyze(a: AnalyzeArgs) -> Result<ExitCode> {
    let first = &a.recordings[0];
    let out = a.out.clone().unwrap_or_else(|| {
        let mut p = first.clone().into_os_string();
        p.push(".analysis");
        PathBuf::from(p)
    });
    // Two streamed passes per recording (memory that of a chunk and the figures): the first
    // gives the metrics and the figures' plans, of every recording before any figure, so that
    // a comparison bins both over one span.
    let mut firsts = Vec::new();
    for (i, p) in a.recordings.iter().enumerate() {
        let truth = match (i, &a.truth) {
            (0, Some(t)) => Some(truth::summarise(t)?),
            _ => None,
        };
        let (rec, m, plan) = streamed::first_pass(p, truth)?;
        warn_recovery(p, &rec, m.run.cycles as usize);
        firsts.push((rec, m, plan));
    }
    let figures = !a.no_figures && a.format != "json";
    let span = match &firsts[..] {
        [(_, _, x), (_, _, y)] => Some(x.span_with(y)),
        _ => None,
    };
    let mut dir = OutDir::prepare(&out)?;
    let mut all_figures = Vec::new();
    let mut reports = String::new();
    let mut html_parts = Vec::new();
    let mut datas = Vec::new();
    for (i, (rec, m, plan)) in firsts.iter().enumerate() {
        let name = if i == 0 {
            "metrics.json".to_string()
        } else {
            format!("metrics.{}.json", i + 1)
        };
        dir.write(&name, &(serde_json::to_string_pretty(m)? + "\n"))?;
        let figs = if figures {
            let fig_dir = if i == 0 {
                out.clone()
            } else {
                out.join(format!("recording{}", i + 1))
            };
            std::fs::create_dir_all(&fig_dir)?;
            let data = streamed::second_pass(&rec.path, rec, plan, span)?;
            let f = dir.claim_all(figures::draw_single(&data, rec, &fig_dir)?)?;
            datas.push(data);
            f
        } else {
            vec![]
        };
        println!(
            "{}: {} — RMS error {:.4} mm (max {:.4}), motor load {:.4} N² m² s, compute p99.9 {:.1} µs, {} overruns, bus {:.2} %",
            rec.path.display(),
            m.run.describe_controllers(m.daemon_summary.as_ref()),
            m.tracking.position_mm.rms,
            m.tracking.position_mm.max_abs,
            m.motor_load_n2m2s,
            m.timing.compute_us.p999,
            m.timing.overruns,
            m.bus.load_percent
        );
        if let Some(w) = &m.bus.implausible {
            let _ = writeln!(
                std::io::stderr(),
                "warning: {}: bus load: {w}",
                rec.path.display()
            );
        }
        let rel: Vec<PathBuf> = figs
            .iter()
            .map(|f| f.strip_prefix(&out).unwrap_or(f).to_path_buf())
            .collect();
        reports += &report::markdown(m, &rel);
        html_parts.push(report::html(m, &rel));
        all_figures.extend(figs);
    }
    if let [(_, first, _), (_, second, _)] = &firsts[..] {
        let cmp = report::comparison(first, second);
        if let Some(w) = &cmp.warning {
            let _ = writeln!(std::io::stderr(), "warning: {w}");
        }
        if let [x, y] = &datas[..] {
            let c = dir.claim_all(figures::draw_comparison(x, y, &out)?)?;
            all_figures.extend(c);
        }
        reports += &cmp.markdown(figures.then_some("comparison.png"));
        html_parts.push(cmp.html(figures.then_some("comparison.svg")));
    }
    match a.format.as_str() {
        "md" => dir.write("report.md", &reports)?,
        "html" => dir.write("report.html", &html_parts.join("\n"))?,
        _ => {}
    }
    println!("wrote {} ({} figures)", out.display(), all_figures.len());
    // What was analysed is not all the file holds: the report stands, the exit says so.
    if let Some((r, _, _)) = firsts.iter().find(|(r, _, _)| r.recovery.damaged()) {
        let _ = writeln!(
            std::io::stderr(),
            "error: {} is damaged: the analysis covers what could be read (see the warning above)",
            r.path.display()
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// `quartet replay`.
#[derive(Args)]
pub struct ReplayArgs {
    /// The recording.
    recording: PathBuf,
    /// Another controller (a what-if).
    #[arg(long, value_parser = ["psd", "psd-projection", "gpc", "gpc-incremental", "gpc-constrained"])]
    controller: Option<String>,
    /// Another configuration (a what-if); default: the recorded one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Record the replay to this MCAP file (for `quartet analyze`; a new one: an existing
    /// file is refused, and the recording being replayed always).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Replace an existing file at --record (never the recording being replayed).
    #[arg(long, requires = "record")]
    force: bool,
}

pub fn replay(a: ReplayArgs) -> Result<ExitCode> {
    super::daemon::check_record_path(a.record.as_deref(), a.force, &[&a.recording])?;
    let rec = load(&a.recording, true)?;
    if rec.recovery.damaged() {
        bail!(
            "{} is damaged ({} chunks, {} messages unreadable): the cycles around the damage cannot be replayed",
            a.recording.display(),
            rec.recovery.damaged_chunks,
            rec.recovery.skipped_messages
        );
    }
    let mut cfg = match &a.config {
        Some(p) => super::load::load_config(Some(p))?.0,
        None => recorded_config(&rec)?,
    };
    if let Some(c) = &a.controller {
        cfg.controller = ControllerKind::parse(c).context("--controller")?;
    }
    let what_if = a.config.is_some() || a.controller.is_some();
    let robot = rec
        .metadata
        .get("robot")
        .context("the recording has no robot description")?;
    let desc = Description::parse(robot).context("the recording's robot description")?;
    if let Some(s) = &rec.summary {
        if s.records_dropped > 0 && !what_if {
            bail!(
                "{} lost {} records while recording: it cannot be replayed exactly",
                a.recording.display(),
                s.records_dropped
            );
        }
    }
    let r = replay::replay(&rec, &cfg, &desc, a.record.as_deref().map(|p| (p, a.force)))?;
    println!(
        "replayed {} cycles with {}: {} frames sent, {} equal to the recording; RMS current difference per drive {:?} A; final state {}",
        r.cycles,
        cfg.controller.name(),
        r.frames_sent,
        r.frames_equal,
        r.current_rms_diff_a.map(|v| (v * 1e6).round() / 1e6),
        r.final_state.name()
    );
    if let Some(p) = &a.record {
        println!("what-if recording: {}", p.display());
    }
    if what_if {
        return Ok(ExitCode::SUCCESS);
    }
    let compared = format!(
        "{} of {} cycles, {} of {} recorded commands",
        r.cycles, r.recorded_cycles, r.frames_equal, r.recorded_tx_frames
    );
    match r.first_difference {
        None if r.identical() && rec.recovery.complete => {
            println!("identical: the recorded commands are reproduced bit for bit ({compared})");
            Ok(ExitCode::SUCCESS)
        }
        None if r.identical() => {
            println!("identical as far as the truncated recording goes ({compared})");
            Ok(ExitCode::SUCCESS)
        }
        None => {
            eprintln!(
                "error: the replay did not cover the recording: it compared {compared}, and sent {} frames",
                r.frames_sent
            );
            Ok(ExitCode::from(1))
        }
        Some(d) => {
            eprintln!("error: replay differs from the recording at {d}");
            Ok(ExitCode::from(1))
        }
    }
}
