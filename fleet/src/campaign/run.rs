//! Running a campaign's points: `jobs` worker threads, each starting `quartet demo
//! --lockstep` for its next point, waiting for it within the grid's time limit, exporting
//! its recording, and taking the next; the calling thread draws the progress line and
//! watches for a signal (which kills the running children and leaves their points to a
//! later run).

use std::collections::{HashSet, VecDeque};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::grid::{Grid, Point};
use crate::export::{export, ExportOptions};

/// The most worker processes at once.
pub const MAX_JOBS: usize = 64;
/// How often a worker looks at its child (and the stop flag).
const POLL: Duration = Duration::from_millis(20);
/// How long a child asked to stop (SIGTERM) has before it is killed.
const TERM_GRACE: Duration = Duration::from_secs(5);
/// How long `quartet --version` may take to answer.
const VERSION_WITHIN: Duration = Duration::from_secs(10);

/// How a campaign runs.
#[derive(Clone, Debug)]
pub struct Options {
    /// The `quartet` binary that runs each point.
    pub quartet: PathBuf,
    /// The dataset each run is exported into.
    pub dataset: PathBuf,
    /// How many runs at once (1..=[`MAX_JOBS`]).
    pub jobs: usize,
    /// Export every CAN frame too.
    pub frames: bool,
}

/// What became of one point.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// Already in the dataset.
    Skipped,
    /// Run to its end and exported.
    Exported,
    /// Ended early (exit 1 of `quartet demo`: a safe-stop, a recording that failed): what
    /// was recorded is exported, the run is data and its cause is in the `runs` row.
    EndedEarly,
    /// No run in the dataset: why (the log's last line, a time-out, an export error).
    Failed(String),
    /// Stopped by a signal before it ended: left for the next run of the campaign.
    Interrupted,
}

/// A campaign's account.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    /// Each point's key, label and outcome, in the grid's order.
    pub points: Vec<(String, String, Option<Outcome>)>,
    /// Wall-clock time (s).
    pub wall_s: f64,
}

impl Summary {
    /// How many points ended with `f`.
    pub fn count(&self, f: impl Fn(&Outcome) -> bool) -> usize {
        self.points
            .iter()
            .filter(|(_, _, o)| o.as_ref().is_some_and(&f))
            .count()
    }
}

/// The version and commit of the `quartet` that runs the points (`quartet --version`:
/// `quartet 0.1.0 (commit abc…)`): what a run already in the dataset must match to be
/// skipped.
pub fn quartet_version(quartet: &Path) -> Result<(String, String), String> {
    let mut child = Command::new(quartet)
        .arg("--version")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| {
            format!(
                "{}: {e} (build it with `cargo build --release -p quartet`, or give --quartet)",
                quartet.display()
            )
        })?;
    let stdout = child.stdout.take();
    match wait(child, VERSION_WITHIN, &AtomicBool::new(false)) {
        Waited::Exited(_) => {}
        Waited::TimedOut | Waited::Stopped => {
            return Err(format!(
                "{}: no answer to --version within {} s (killed)",
                quartet.display(),
                VERSION_WITHIN.as_secs()
            ))
        }
        Waited::Error(e) => return Err(format!("{}: {e}", quartet.display())),
    }
    // A line; what is beyond 4 KiB is not quartet's --version anyway.
    let mut text = String::new();
    if let Some(out) = stdout {
        use std::io::Read;
        let _ = out.take(4096).read_to_string(&mut text);
    }
    let line = text.trim();
    let rest = line.strip_prefix("quartet ").unwrap_or("");
    let (version, commit) = rest
        .split_once(" (commit ")
        .and_then(|(v, c)| Some((v, c.strip_suffix(')')?)))
        .ok_or_else(|| format!("{}: not quartet's --version: {line:?}", quartet.display()))?;
    Ok((version.to_string(), commit.to_string()))
}

/// The points of `campaign` at `version`/`commit` already in the dataset's runs table.
pub fn done_points(
    dataset: &Path,
    campaign: &str,
    version: &str,
    commit: &str,
) -> Result<HashSet<String>, String> {
    use arrow_array::{Array, StringArray};
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    use parquet::arrow::ProjectionMask;
    let mut done = HashSet::new();
    let mut files = Vec::new();
    collect_parquet(&dataset.join("runs"), 0, &mut files);
    for f in files {
        let open = std::fs::File::open(&f).map_err(|e| format!("{}: {e}", f.display()))?;
        let b = ParquetRecordBatchReaderBuilder::try_new(open)
            .map_err(|e| format!("{}: {e}", f.display()))?;
        let want = ["campaign_name", "campaign_point", "version", "commit"];
        let schema = b.parquet_schema();
        let idx: Vec<usize> = want
            .iter()
            .filter_map(|w| (0..schema.num_columns()).find(|&i| schema.column(i).name() == *w))
            .collect();
        if idx.len() != want.len() {
            continue; // a runs row from before campaigns
        }
        let mask = ProjectionMask::leaves(schema, idx);
        let reader = b
            .with_projection(mask)
            .build()
            .map_err(|e| format!("{}: {e}", f.display()))?;
        for batch in reader {
            let batch = batch.map_err(|e| format!("{}: {e}", f.display()))?;
            let col = |name: &str| {
                batch
                    .column_by_name(name)
                    .and_then(|c| c.as_any().downcast_ref::<StringArray>())
                    .cloned()
            };
            let (Some(n), Some(p), Some(v), Some(c)) = (
                col("campaign_name"),
                col("campaign_point"),
                col("version"),
                col("commit"),
            ) else {
                continue;
            };
            for i in 0..batch.num_rows() {
                if n.is_valid(i)
                    && p.is_valid(i)
                    && n.value(i) == campaign
                    && v.value(i) == version
                    && c.value(i) == commit
                {
                    done.insert(p.value(i).to_string());
                }
            }
        }
    }
    Ok(done)
}

/// The Parquet files under `dir` (the runs table's partitions are three deep).
fn collect_parquet(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name();
        let hidden = name.to_string_lossy().starts_with(['.', '_']);
        match e.file_type() {
            Ok(t) if t.is_dir() && depth < 4 && !hidden => collect_parquet(&p, depth + 1, out),
            Ok(t) if t.is_file() && !hidden && p.extension().is_some_and(|x| x == "parquet") => {
                out.push(p)
            }
            _ => {}
        }
    }
}

/// What the workers share.
struct Shared {
    queue: Mutex<VecDeque<usize>>,
    outcomes: Mutex<Vec<Option<Outcome>>>,
    running: Mutex<Vec<usize>>,
}

/// Runs `grid`'s points not yet in the dataset, `opts.jobs` at a time; `stop` (a signal)
/// ends it early. `progress` gets the progress line as it changes.
pub fn run(
    grid: &Grid,
    opts: &Options,
    stop: &'static AtomicBool,
    progress: &mut dyn FnMut(&str, bool),
) -> Result<Summary, String> {
    if !(1..=MAX_JOBS).contains(&opts.jobs) {
        return Err(format!(
            "--jobs must be in 1..={MAX_JOBS}, got {}",
            opts.jobs
        ));
    }
    let (version, commit) = quartet_version(&opts.quartet)?;
    let dir = opts.dataset.join("_campaign").join(&grid.name);
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let done = done_points(&opts.dataset, &grid.name, &version, &commit)?;
    let mut outcomes = vec![None; grid.points.len()];
    let mut queue = VecDeque::new();
    for (i, p) in grid.points.iter().enumerate() {
        match done.contains(&p.key) {
            true => outcomes[i] = Some(Outcome::Skipped),
            false => queue.push_back(i),
        }
    }
    let shared = Arc::new(Shared {
        queue: Mutex::new(queue),
        outcomes: Mutex::new(outcomes),
        running: Mutex::new(Vec::new()),
    });
    let t0 = Instant::now();
    let to_run = shared.queue.lock().map_or(0, |q| q.len());
    let workers: Vec<_> = (0..opts.jobs.min(to_run.max(1)))
        .map(|_| {
            let (shared, grid, opts, dir) =
                (shared.clone(), grid.clone(), opts.clone(), dir.clone());
            std::thread::spawn(move || worker(&grid, &opts, &dir, &shared, stop))
        })
        .collect();
    let line = |final_: bool| {
        let outcomes = shared
            .outcomes
            .lock()
            .map(|o| o.clone())
            .unwrap_or_default();
        let running = shared.running.lock().map_or(0, |r| r.len());
        progress_line(&grid.name, &outcomes, running, to_run, t0.elapsed(), final_)
    };
    let mut last = String::new();
    let mut last_at = Instant::now();
    while workers.iter().any(|w| !w.is_finished()) {
        std::thread::sleep(Duration::from_millis(100));
        let l = line(false);
        // Redrawn when a count changes, else once a second (the clock moves).
        if l != last && (last_at.elapsed() >= Duration::from_secs(1) || counts_changed(&l, &last)) {
            progress(&l, false);
            last_at = Instant::now();
            last = l;
        }
    }
    for w in workers {
        w.join()
            .map_err(|_| "a campaign worker panicked".to_string())?;
    }
    progress(&line(true), true);
    let outcomes = shared
        .outcomes
        .lock()
        .map(|o| o.clone())
        .unwrap_or_default();
    Ok(Summary {
        points: grid
            .points
            .iter()
            .zip(outcomes)
            .map(|(p, o)| (p.key.clone(), p.label.clone(), o))
            .collect(),
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// The line's counts (all but the times) differ.
fn counts_changed(a: &str, b: &str) -> bool {
    let head = |s: &str| s.split(", ").take(2).collect::<Vec<_>>().join(", ");
    head(a) != head(b)
}

/// `campaign nightly: 12/60 runs (3 skipped, 1 ended early, 0 failed), 2 running, 1m05s, about 4m left`.
fn progress_line(
    name: &str,
    outcomes: &[Option<Outcome>],
    running: usize,
    to_run: usize,
    elapsed: Duration,
    final_: bool,
) -> String {
    let n = |f: fn(&Outcome) -> bool| outcomes.iter().flatten().filter(|o| f(o)).count();
    let skipped = n(|o| *o == Outcome::Skipped);
    let safe = n(|o| *o == Outcome::EndedEarly);
    let failed = n(|o| matches!(o, Outcome::Failed(_)));
    let interrupted = n(|o| *o == Outcome::Interrupted);
    let ran = n(|o| !matches!(o, Outcome::Skipped | Outcome::Interrupted));
    let ended = skipped + ran;
    let mut l = format!(
        "campaign {name}: {ended}/{} runs ({skipped} skipped, {safe} ended early, {failed} failed{}), {running} running, {}",
        outcomes.len(),
        if interrupted > 0 {
            format!(", {interrupted} interrupted")
        } else {
            String::new()
        },
        clock(elapsed.as_secs_f64())
    );
    if !final_ && ran > 0 && ran < to_run {
        let left = elapsed.as_secs_f64() / ran as f64 * (to_run - ran) as f64;
        l += &format!(", about {} left", clock(left));
    }
    l
}

fn clock(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match s {
        0..=59 => format!("{s}s"),
        60..=3599 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, s / 60 % 60),
    }
}

fn worker(grid: &Grid, opts: &Options, dir: &Path, shared: &Shared, stop: &AtomicBool) {
    loop {
        if stop.load(Ordering::Relaxed) {
            return;
        }
        let Some(i) = shared.queue.lock().ok().and_then(|mut q| q.pop_front()) else {
            return;
        };
        if let Ok(mut r) = shared.running.lock() {
            r.push(i);
        }
        let o = run_point(grid, &grid.points[i], opts, dir, stop);
        if let Ok(mut r) = shared.running.lock() {
            r.retain(|&j| j != i);
        }
        if let Ok(mut out) = shared.outcomes.lock() {
            out[i] = Some(o);
        }
    }
}

/// One point: its files written, its run, its export.
fn run_point(grid: &Grid, p: &Point, opts: &Options, dir: &Path, stop: &AtomicBool) -> Outcome {
    // Absolute: the daemon reads a configuration's robot beside the configuration.
    let robot_file = match std::path::absolute(dir.join(format!("robot-{}.toml", p.key))) {
        Ok(f) => f,
        Err(e) => return Outcome::Failed(format!("{}: {e}", dir.display())),
    };
    let config_file = dir.join(format!("{}.toml", p.key));
    let files = (|| {
        if let Some(r) = &p.robot {
            quartet_files::replace(&robot_file, r.as_bytes(), "point's robot")?;
        }
        let text = p.config_text(p.robot.as_ref().map(|_| robot_file.as_path()));
        quartet_files::replace(&config_file, text.as_bytes(), "point's configuration")
    })();
    if let Err(e) = files {
        return Outcome::Failed(e.to_string());
    }
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    let rec = dir.join(format!("{}-{stamp}.mcap", p.key));
    let log = dir.join(format!("{}-{stamp}.log", p.key));
    let log_file = match quartet_files::create_new(&log, "run's log") {
        Ok(f) => f,
        Err(e) => return Outcome::Failed(e.to_string()),
    };
    let mut cmd = Command::new(&opts.quartet);
    cmd.args(["demo", "--lockstep", "--config"])
        .arg(&config_file)
        .arg("--seed")
        .arg(p.seed.to_string())
        .arg("--record")
        .arg(&rec)
        .args(["--campaign", &grid.name, "--campaign-point", &p.key]);
    if let Some(d) = grid.duration_s {
        cmd.arg("--duration").arg(d.to_string());
    }
    let err_file = match log_file.try_clone() {
        Ok(f) => f,
        Err(e) => return Outcome::Failed(format!("{}: {e}", log.display())),
    };
    cmd.stdin(Stdio::null())
        .stdout(Stdio::from(log_file))
        .stderr(Stdio::from(err_file));
    let child = match cmd.spawn() {
        Ok(c) => c,
        Err(e) => return Outcome::Failed(format!("{}: {e}", opts.quartet.display())),
    };
    let code = match wait(child, Duration::from_secs_f64(grid.timeout_s), stop) {
        Waited::Exited(c) => c,
        Waited::Stopped => return Outcome::Interrupted,
        Waited::TimedOut => {
            return Outcome::Failed(format!(
                "no end within the grid's timeout_s = {} s (killed; {})",
                grid.timeout_s,
                log.display()
            ))
        }
        Waited::Error(e) => return Outcome::Failed(e),
    };
    // 0: ran to its end; 1: a safe-stop, recorded with its cause; else nothing to export.
    if !matches!(code, Some(0) | Some(1)) || !rec.exists() {
        return Outcome::Failed(format!(
            "quartet demo exited {}: {} ({})",
            code.map_or("on a signal".into(), |c| c.to_string()),
            last_line(&log),
            log.display()
        ));
    }
    match export(
        &rec,
        &opts.dataset,
        ExportOptions {
            frames: opts.frames,
        },
    ) {
        Ok(_) if code == Some(1) => Outcome::EndedEarly,
        Ok(_) => Outcome::Exported,
        Err(e) => Outcome::Failed(format!("export of {}: {e}", rec.display())),
    }
}

enum Waited {
    Exited(Option<i32>),
    Stopped,
    TimedOut,
    Error(String),
}

/// Waits for `child` at most `limit`; on `stop` or past the limit: SIGTERM, then after
/// [`TERM_GRACE`] SIGKILL.
fn wait(mut child: Child, limit: Duration, stop: &AtomicBool) -> Waited {
    let t0 = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(s)) => return Waited::Exited(s.code()),
            Ok(None) => {}
            Err(e) => return Waited::Error(format!("waiting for quartet: {e}")),
        }
        let stopping = stop.load(Ordering::Relaxed);
        if stopping || t0.elapsed() > limit {
            end(&mut child);
            return match stopping {
                true => Waited::Stopped,
                false => Waited::TimedOut,
            };
        }
        std::thread::sleep(POLL);
    }
}

/// SIGTERM (the run ends its recording), SIGKILL after [`TERM_GRACE`]; reaped.
fn end(child: &mut Child) {
    if let Ok(pid) = i32::try_from(child.id()) {
        // SAFETY: kill(2) on our own child's pid, which is not reaped yet (try_wait saw it
        // running), so the pid cannot have been reused.
        unsafe {
            libc::kill(pid, libc::SIGTERM);
        }
    }
    let t0 = Instant::now();
    while t0.elapsed() < TERM_GRACE {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(POLL);
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// The last non-empty line of a run's log (its error line).
fn last_line(log: &Path) -> String {
    let text = quartet_files::read_text(log, 1 << 20, "run's log").unwrap_or_default();
    text.lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("no output")
        .trim()
        .to_string()
}

/// Writes the line to stderr: in place on a terminal, a line of its own otherwise.
pub fn stderr_progress() -> impl FnMut(&str, bool) {
    use std::io::IsTerminal;
    let tty = std::io::stderr().is_terminal();
    let mut last_print: Option<Instant> = None;
    let mut printed = String::new();
    move |line: &str, final_: bool| {
        let mut e = std::io::stderr();
        if line == printed && !(tty && final_) {
            return;
        }
        if tty {
            let _ = write!(e, "\r\x1b[2K{line}");
            if final_ {
                let _ = writeln!(e);
            }
        } else if final_ || last_print.is_none_or(|t| t.elapsed() >= Duration::from_secs(10)) {
            let _ = writeln!(e, "{line}");
            last_print = Some(Instant::now());
        } else {
            return;
        }
        printed = line.to_string();
    }
}
