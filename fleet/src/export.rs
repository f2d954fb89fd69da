//! One recording into the dataset: its cycles, events (and with `frames` its CAN frames)
//! streamed into Parquet files in a staging folder of the dataset, its runs row computed,
//! then each table's folder of the run put in place by a rename, the runs row last.
//!
//! Layout (Hive partitions, which DataFusion, Spark and pyarrow read as columns):
//! `TABLE/rig=RIG/date=YYYY-MM-DD/run=RUN_ID/part-0.parquet` for TABLE in `runs`, `cycles`,
//! `events`, `frames`. Exporting a run again replaces that run's folders and nothing else:
//! its runs row is taken away first and put back last, so that a run whose export was
//! killed has no runs row and no half-written file (the staging folder, `.staging/`, is
//! hidden from readers and cleaned by the next export). Exports write their staging folders
//! side by side; one at a time puts its run in place (`.lock`, held for the renames only,
//! waited for at most [`LOCK_WAIT`]).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use quartet_analysis::metrics::Accumulator;
use quartet_record::columns::{CYCLES, EVENTS, FRAMES};
use quartet_record::read::{stream, ReadOptions, StreamError};
use quartet_record::RunIdentity;

use crate::table::{TableError, TableWriter};

/// The tables, in the order a run's folders are put in place (runs last).
pub const TABLES: [&str; 4] = ["cycles", "events", "frames", "runs"];

/// The longest wait for another export of the same dataset.
pub const LOCK_WAIT: Duration = Duration::from_secs(60);

/// The stream's stop when the recording says no loop period.
const NO_PERIOD: &str = "no loop period";

/// What an export asks for.
#[derive(Clone, Copy, Debug, Default)]
pub struct ExportOptions {
    /// Every CAN frame too (the `frames` table).
    pub frames: bool,
}

/// What one recording became.
#[derive(Clone, Debug)]
pub struct Exported {
    /// Its identity.
    pub identity: RunIdentity,
    /// The partition it went to (`rig=…/date=…/run=…`).
    pub partition: String,
    /// Rows written: cycles, events, frames.
    pub rows: (u64, u64, u64),
    /// It replaced an earlier export of the same run.
    pub replaced: bool,
    /// The recording was complete; otherwise what it said of its damage or end.
    pub damage: Option<String>,
}

/// Why a recording could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The recording does not read.
    #[error(transparent)]
    Read(#[from] quartet_record::read::ReadError),
    /// The dataset's folder or files.
    #[error("dataset {}: {why}", dir.display())]
    Dataset {
        /// The dataset.
        dir: PathBuf,
        /// What failed.
        why: String,
    },
    /// A table's file.
    #[error(transparent)]
    Table(#[from] TableError),
    /// The recording's identity cannot name a partition.
    #[error("{}: {what} {value:?} cannot name a partition of the dataset (its metadata is not quartet's, or is damaged)", path.display())]
    Partition {
        /// The recording.
        path: PathBuf,
        /// Which part: "rig", "start time", "run id".
        what: &'static str,
        /// Its value.
        value: String,
    },
    /// No loop period: no metrics.
    #[error("{}: the recording says no loop period (nor holds a configuration that does)", path.display())]
    NoPeriod {
        /// The recording.
        path: PathBuf,
    },
}

fn dataset_err(dir: &Path, why: impl std::fmt::Display) -> ExportError {
    ExportError::Dataset {
        dir: dir.to_path_buf(),
        why: why.to_string(),
    }
}

/// A partition value: 1 to 64 of `A-Z a-z 0-9 . _ - :`, not starting with a dot.
fn partition_value(v: &str) -> bool {
    (1..=64).contains(&v.len())
        && !v.starts_with('.')
        && v.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b))
}

/// `rig=…/date=…/run=…` of an identity, every part checked (a recording is not trusted).
pub fn partition(path: &Path, id: &RunIdentity) -> Result<String, ExportError> {
    let bad = |what, value: &str| ExportError::Partition {
        path: path.to_path_buf(),
        what,
        value: value.to_string(),
    };
    let date = match id.start_utc.get(..10) {
        Some(d) if d.bytes().all(|b| b.is_ascii_digit() || b == b'-') && d.len() == 10 => d,
        _ if id.start_utc == "unknown" => "unknown",
        _ => return Err(bad("start time", &id.start_utc)),
    };
    if !partition_value(&id.rig) {
        return Err(bad("rig", &id.rig));
    }
    if !(id.run_id.len() == 36
        && id
            .run_id
            .bytes()
            .all(|b| b.is_ascii_hexdigit() || b == b'-'))
    {
        return Err(bad("run id", &id.run_id));
    }
    Ok(format!("rig={}/date={date}/run={}", id.rig, id.run_id))
}

/// The dataset's lock, taken within [`LOCK_WAIT`].
fn lock(dataset: &Path) -> Result<File, ExportError> {
    let f = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(dataset.join(".lock"))
        .map_err(|e| dataset_err(dataset, format!("cannot open its .lock: {e}")))?;
    let t0 = Instant::now();
    loop {
        match f.try_lock() {
            Ok(()) => return Ok(f),
            Err(std::fs::TryLockError::WouldBlock) if t0.elapsed() < LOCK_WAIT => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(std::fs::TryLockError::WouldBlock) => {
                return Err(dataset_err(
                    dataset,
                    format!(
                        "another export holds its .lock for over {} s",
                        LOCK_WAIT.as_secs()
                    ),
                ))
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(dataset_err(dataset, format!("cannot lock its .lock: {e}")))
            }
        }
    }
}

/// This process's staging folders are `PID-N@HOST`: exports of several machines into one
/// dataset on shared storage stage side by side, each machine cleaning only its own.
fn stage_host() -> String {
    quartet_rt::host::host_name()
        .chars()
        .map(|c| match c.is_ascii_alphanumeric() || "._-".contains(c) {
            true => c,
            false => '_',
        })
        .collect()
}

/// This machine's staging folders of exports that died (their process is gone), removed;
/// another machine's are its own to clean (its exports may be under way).
fn clean_staging(staging: &Path, host: &str) {
    let Ok(entries) = std::fs::read_dir(staging) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        // A folder without "@HOST" is of a build from before hosts were named: this one's.
        let (local, of) = name.split_once('@').unwrap_or((&name, host));
        let pid = local.split('-').next().unwrap_or("");
        if of == host && !Path::new("/proc").join(pid).exists() {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Exports `recording` into `dataset` (created if absent).
pub fn export(
    recording: &Path,
    dataset: &Path,
    opts: ExportOptions,
) -> Result<Exported, ExportError> {
    std::fs::create_dir_all(dataset).map_err(|e| dataset_err(dataset, e))?;
    let staging_root = dataset.join(".staging");
    let host = stage_host();
    clean_staging(&staging_root, &host);
    let stage = staging_root.join(format!(
        "{}-{}@{host}",
        std::process::id(),
        next_stage_number()
    ));
    for t in TABLES {
        std::fs::create_dir_all(stage.join(t)).map_err(|e| dataset_err(dataset, e))?;
    }
    let result = export_staged(recording, dataset, &stage, opts);
    let _ = std::fs::remove_dir_all(&stage);
    result
}

/// A number unique within this process (several exports of one process).
fn next_stage_number() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

fn export_staged(
    recording: &Path,
    dataset: &Path,
    stage: &Path,
    opts: ExportOptions,
) -> Result<Exported, ExportError> {
    let part = |t: &str| stage.join(t).join("part-0.parquet");
    let mut cycles = TableWriter::create(&part("cycles"), CYCLES)?;
    let mut frames = match opts.frames {
        true => Some(TableWriter::create(&part("frames"), FRAMES)?),
        false => None,
    };
    let read_opts = ReadOptions {
        keep_frames: opts.frames,
        progress: None,
    };
    // The runs row's metrics gathered in the same pass (quartet analyze's, cycle by cycle).
    let mut metrics: Option<Accumulator> = None;
    let rest = stream(recording, read_opts, &mut |b| {
        let acc = match metrics.as_mut() {
            Some(a) => a,
            None => {
                let acc =
                    Accumulator::of_metadata(b.metadata).ok_or_else(|| NO_PERIOD.to_string())?;
                metrics.insert(acc)
            }
        };
        for c in b.cycles {
            cycles.push(c).map_err(|e| e.to_string())?;
            acc.push(c);
        }
        if let Some(w) = frames.as_mut() {
            for f in b.frames {
                w.push(f).map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    })
    .map_err(|e| match e {
        StreamError::Read(e) => ExportError::Read(e),
        StreamError::Stopped(why) if why == NO_PERIOD => ExportError::NoPeriod {
            path: recording.to_path_buf(),
        },
        StreamError::Stopped(why) => dataset_err(dataset, why),
    })?;
    let partition = partition(recording, &rest.identity)?;
    let n_cycles = cycles.finish()?;
    let n_frames = frames.map(|w| w.finish()).transpose()?.unwrap_or(0);
    let mut events = TableWriter::create(&part("events"), EVENTS)?;
    for e in &rest.events {
        events.push(e)?;
    }
    let n_events = events.finish()?;
    // A recording without a chunk has metrics all the same (of nothing).
    let metrics = match metrics {
        Some(acc) => acc,
        None => Accumulator::of_metadata(&rest.metadata).ok_or_else(|| ExportError::NoPeriod {
            path: recording.to_path_buf(),
        })?,
    }
    .finish(&rest, None);
    crate::runs::write(&part("runs"), &rest.identity, &metrics)?;
    let replaced = {
        let _lock = lock(dataset)?;
        place(dataset, stage, &partition, opts.frames)?
    };
    Ok(Exported {
        identity: rest.identity,
        partition,
        rows: (n_cycles, n_events, n_frames),
        replaced,
        damage: (!rest.recovery.complete).then(|| {
            rest.recovery
                .error
                .clone()
                .unwrap_or_else(|| "the recording is not complete".into())
        }),
    })
}

/// The staged folders into place: the old runs row away first, each table's run folder
/// swapped in by a rename, the runs row last. True when an earlier export was replaced.
fn place(dataset: &Path, stage: &Path, partition: &str, frames: bool) -> Result<bool, ExportError> {
    let err = |e: std::io::Error| dataset_err(dataset, e);
    let target = |t: &str| dataset.join(t).join(partition);
    let replaced = target("runs").exists();
    if replaced {
        std::fs::rename(target("runs"), stage.join("old-runs")).map_err(err)?;
    }
    for t in TABLES {
        let to = target(t);
        if to.exists() {
            std::fs::rename(&to, stage.join(format!("old-{t}"))).map_err(err)?;
        }
        if t == "frames" && !frames {
            continue;
        }
        std::fs::create_dir_all(to.parent().expect("a partition has parents")).map_err(err)?;
        std::fs::rename(stage.join(t), &to).map_err(err)?;
    }
    // The renames reach the disk before the export says it is done.
    if let Ok(d) = File::open(target("runs").parent().expect("parent")) {
        let _ = d.sync_all();
    }
    Ok(replaced)
}
