//! `quartet analyze` of a recording on disk in two streamed passes, memory bounded by a chunk
//! and the figures whatever the recording's length: the first gathers the metrics
//! ([`crate::metrics::Accumulator`]) and the figures' plan, the second bins every cycle into
//! the figures ([`crate::figures::collect::Collector`]). The same numbers and figures as the
//! recording read whole (a test holds them equal).

use std::path::Path;

use quartet_record::read::{stream, ReadOptions, Recording, StreamError};

use crate::figures::collect::{Collector, Data, Plan, PlanBuilder};
use crate::metrics::{Accumulator, Metrics};
use crate::truth::TruthSummary;

/// Why a streamed analysis did not finish.
#[derive(Debug, thiserror::Error)]
pub enum AnalyseError {
    /// The recording does not read.
    #[error(transparent)]
    Read(#[from] quartet_record::read::ReadError),
    /// Its metadata says no loop period (nor holds a configuration that does).
    #[error("{}: the recording says no loop period (nor holds a configuration that does)", .0.display())]
    NoPeriod(std::path::PathBuf),
}

const NO_PERIOD: &str = "no loop period";

/// Frames are not needed (their counts per identifier come with the chunks); a progress
/// bar where stderr is a terminal and the recording large, once per pass, saying which.
fn read_opts(pass: &'static str) -> ReadOptions {
    ReadOptions {
        keep_frames: false,
        progress: Some(pass),
    }
}

fn map_err(path: &Path, e: StreamError) -> AnalyseError {
    match e {
        StreamError::Read(e) => AnalyseError::Read(e),
        StreamError::Stopped(_) => AnalyseError::NoPeriod(path.to_path_buf()),
    }
}

/// The first pass: the recording (without its cycles), its metrics and its figures' plan.
pub fn first_pass(
    path: &Path,
    truth: Option<TruthSummary>,
) -> Result<(Recording, Metrics, Plan), AnalyseError> {
    let mut acc: Option<Accumulator> = None;
    let mut plan = PlanBuilder::new();
    let rec = stream(path, read_opts("reading for the metrics"), &mut |b| {
        let a = match acc.as_mut() {
            Some(a) => a,
            None => acc
                .insert(Accumulator::of_metadata(b.metadata).ok_or_else(|| NO_PERIOD.to_string())?),
        };
        for c in b.cycles {
            a.push(c);
            plan.push(c);
        }
        Ok(())
    })
    .map_err(|e| map_err(path, e))?;
    let acc = match acc {
        Some(a) => a,
        // A recording without a chunk has metrics all the same (of nothing).
        None => Accumulator::of_metadata(&rec.metadata)
            .ok_or_else(|| AnalyseError::NoPeriod(path.to_path_buf()))?,
    };
    let metrics = acc.finish(&rec, truth);
    Ok((rec, metrics, plan.finish()))
}

/// The second pass: what the figures are drawn from, by `plan` (with `compare`, also over
/// that span for a comparison).
pub fn second_pass(
    path: &Path,
    rec: &Recording,
    plan: &Plan,
    compare: Option<(f64, f64)>,
) -> Result<Data, AnalyseError> {
    let mut c = Collector::new(rec, plan, compare);
    stream(path, read_opts("reading for the figures"), &mut |b| {
        b.cycles.iter().for_each(|cy| c.push(cy));
        Ok(())
    })
    .map_err(|e| map_err(path, e))?;
    Ok(c.finish(rec))
}
