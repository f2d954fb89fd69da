//! Deterministic replay: the recorded received frames fed, cycle by cycle, through a fresh
//! bridge. With the recorded configuration the commands must come out bit for bit as
//! recorded (a determinism check for field logs); with another controller or gains the
//! result is a what-if recording. The what-if is open loop: the feedback is the recorded
//! one, answering the original commands, so it shows what the other controller would have
//! commanded from the same measurements.

use std::path::{Path, PathBuf};

use quartet_can::transport::replay::ReplayBus;
use quartet_can::transport::{Received, RxFrame, Timestamp, TimestampSource};
use quartet_dbc::CanFrame;
use quartet_model::trajectory::file::Format;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};

use crate::bridge::Bridge;
use crate::config::DaemonConfig;
use crate::safety::SafetyState;
use quartet_record::read::{Dir, FrameRow, Recording};
use quartet_record::writer::WriteError;
use quartet_record::{Record, Recorder, RunInfo};

/// Where replayed and recorded commands first differ.
#[derive(Clone, Debug, PartialEq)]
pub struct Difference {
    /// Cycle.
    pub k: u64,
    /// Index of the frame among those the cycle sent.
    pub index: usize,
    /// As recorded (None: the recording has fewer frames in that cycle).
    pub recorded: Option<CanFrame>,
    /// As replayed.
    pub replayed: Option<CanFrame>,
}

impl std::fmt::Display for Difference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let show = |c: &Option<CanFrame>| {
            c.map_or("nothing".to_string(), |c| {
                format!(
                    "{:03X}#{}",
                    c.id(),
                    c.data()
                        .iter()
                        .map(|b| format!("{b:02X}"))
                        .collect::<String>()
                )
            })
        };
        write!(
            f,
            "cycle {}, frame {}: recorded {}, replayed {}",
            self.k,
            self.index,
            show(&self.recorded),
            show(&self.replayed)
        )
    }
}

/// The outcome.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayReport {
    /// Cycles replayed.
    pub cycles: u64,
    /// Cycles the recording holds.
    pub recorded_cycles: u64,
    /// Frames the recorded cycles sent (their commands: what a replay is compared with).
    pub recorded_tx_frames: u64,
    /// Frames the replay sent.
    pub frames_sent: u64,
    /// Frames equal to the recorded ones at the same place.
    pub frames_equal: u64,
    /// The first difference, if any.
    pub first_difference: Option<Difference>,
    /// RMS over cycles of the difference between replayed and recorded commanded currents
    /// (A), per drive.
    pub current_rms_diff_a: [f64; 4],
    /// State the replay ended in.
    pub final_state: SafetyState,
}

impl ReplayReport {
    /// Whether the replay covered the whole recording and reproduced every recorded
    /// command: every cycle replayed (or the replay stopped in the cycle the recording
    /// ends), every recorded frame compared and equal, no frame more.
    pub fn identical(&self) -> bool {
        self.first_difference.is_none()
            && self.cycles == self.recorded_cycles
            && self.frames_equal == self.recorded_tx_frames
            && self.frames_sent == self.recorded_tx_frames
    }
}

/// Why a recording cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Nothing to feed the bridge.
    #[error("{} has no recorded frames to replay", path.display())]
    NoFrames {
        /// The recording.
        path: PathBuf,
    },
    /// Recorded before frames carried their cycle.
    #[error("{}: the frames carry no cycle numbers (recorded by a quartet before 0.1 replay support)", path.display())]
    NoCycleNumbers {
        /// The recording.
        path: PathBuf,
    },
    /// Cycle records out of order.
    #[error("{}: cycle numbers do not increase (cycle {before} is followed by cycle {after}): it cannot be replayed", path.display())]
    CyclesNotIncreasing {
        /// The recording.
        path: PathBuf,
        /// The earlier record's cycle.
        before: u64,
        /// The one after it.
        after: u64,
    },
    /// Frame records out of order.
    #[error("{}: frame cycle numbers go backwards (a frame of cycle {later} follows one of cycle {earlier}): it cannot be replayed", path.display())]
    FramesBackwards {
        /// The recording.
        path: PathBuf,
        /// The frame's cycle.
        later: u64,
        /// The cycle of the frame before it.
        earlier: u64,
    },
    /// A frame of a cycle that has no record.
    #[error("{}: a frame of cycle {k} belongs to no recorded cycle: it cannot be replayed", path.display())]
    OrphanFrame {
        /// The recording.
        path: PathBuf,
        /// The frame's cycle.
        k: u64,
    },
    /// Operator requests changed the run's course ([`ReplayError::is_not_implemented`]).
    #[error("{}: an operated run ({count} operator request{} changed its course, the first \"{first}\"): replaying operator requests is not implemented", path.display(), if *count == 1 { "" } else { "s" })]
    Operated {
        /// The recording.
        path: PathBuf,
        /// Requests accepted that changed the course.
        count: usize,
        /// The first of them, as noted.
        first: String,
    },
    /// A CiA 402 recording without the drives' start-up report.
    #[error("{}: a CiA 402 recording needs what the drives reported at start-up (metadata \"drives\"): {why}", path.display())]
    DriveInfo {
        /// The recording.
        path: PathBuf,
        /// What is wrong with the metadata.
        why: String,
    },
    /// The recorded trajectory's format is unknown.
    #[error("{}: unknown trajectory format \"{format}\"", path.display())]
    TrajectoryFormat {
        /// The recording.
        path: PathBuf,
        /// The format named.
        format: String,
    },
    /// The recorded trajectory does not parse.
    #[error("{}: its recorded trajectory: {why}", path.display())]
    Trajectory {
        /// The recording.
        path: PathBuf,
        /// The parser's error.
        why: String,
    },
    /// Writing the replay's own recording failed (its cause in the message).
    #[error("writing the replay recording: {0}")]
    Write(WriteError),
}

impl From<WriteError> for ReplayError {
    fn from(e: WriteError) -> Self {
        ReplayError::Write(e)
    }
}

impl ReplayError {
    /// A replay this version cannot do yet (exit 2), rather than a bad recording.
    pub fn is_not_implemented(&self) -> bool {
        matches!(self, ReplayError::Operated { .. })
    }
}

/// A replay follows the recording's cycle numbers: the cycles' must increase, and every
/// frame's must be a recorded cycle's, in order. Anything else is not a recording of this
/// daemon's loop (edited, merged, or damaged in a way the reader could not see), and a
/// replay of it would compare part of it and call that identical. Returns the number of
/// commands (sent frames) of the recorded cycles: what the replay is compared with.
fn check_cycle_numbers(rec: &Recording, reach: u64) -> Result<u64, ReplayError> {
    let path = rec.path.clone();
    if let Some(w) = rec.cycles.windows(2).find(|w| w[1].k <= w[0].k) {
        return Err(ReplayError::CyclesNotIncreasing {
            path,
            before: w[0].k,
            after: w[1].k,
        });
    }
    if let Some(w) = rec.frames.windows(2).find(|w| w[1].k < w[0].k) {
        return Err(ReplayError::FramesBackwards {
            path,
            later: w[1].k,
            earlier: w[0].k,
        });
    }
    // Frames after the last cycle are those of a cycle whose record was cut off (JSON
    // recordings hold a cycle's frames before its record); the replay ends before them.
    let last = rec.cycles.last().map_or(0, |c| c.k).min(reach);
    let (mut ci, mut sent) = (0, 0);
    for f in rec.frames.iter().take_while(|f| f.k <= last) {
        while ci < rec.cycles.len() && rec.cycles[ci].k < f.k {
            ci += 1;
        }
        if rec.cycles.get(ci).is_none_or(|c| c.k != f.k) {
            return Err(ReplayError::OrphanFrame { path, k: f.k });
        }
        sent += (f.dir == Dir::Tx) as u64;
    }
    Ok(sent)
}

/// The last cycle whose frames the recording holds for certain. A recording cut short (a
/// SIGKILL, a full disk) of the per-topic layout of 2026-12-15 may have lost, with its last
/// chunk, the frames of its last cycles while their cycle records were written (that writer
/// batched frames over up to 10 cycles; since 2026-12-18 a cycle's frames are in its own
/// message): it reaches as far as both directions' frames do. A complete one holds every
/// frame.
fn frames_reach(rec: &Recording) -> u64 {
    if rec.recovery.complete {
        return u64::MAX;
    }
    let last = |d: Dir| {
        rec.frames
            .iter()
            .rev()
            .find(|f| f.dir == d)
            .map_or(0, |f| f.k)
    };
    last(Dir::Rx).min(last(Dir::Tx))
}

/// An operated run (a `quartet ctl` move, hold, controller or projection switch, or
/// safe-stop accepted during it) cannot be replayed yet: its recording notes each request
/// and its outcome, but not the trajectory a move loaded nor the cycle the loop took it in,
/// and a replay without them would follow the start-up trajectory and call the differences
/// the controller's. A requested stop replays (its cycle is the Stopping event's).
fn refuse_operated(rec: &Recording) -> Result<(), ReplayError> {
    let changed: Vec<&str> = rec
        .events
        .iter()
        .filter(|e| e.from.is_empty() && e.to.is_empty())
        .filter_map(|e| e.message.strip_prefix("operator: "))
        .filter(|m| m.ends_with(": accepted") && !m.starts_with("stop:"))
        .collect();
    if let Some(first) = changed.first() {
        return Err(ReplayError::Operated {
            path: rec.path.clone(),
            count: changed.len(),
            first: first.to_string(),
        });
    }
    Ok(())
}

/// Replays `rec` through a bridge built from `cfg` and `desc`; writes a recording of the
/// replay to `out` when given.
pub fn replay(
    rec: &Recording,
    cfg: &DaemonConfig,
    desc: &Description,
    out: Option<(&Path, bool)>,
) -> Result<ReplayReport, ReplayError> {
    let (reach, recorded_tx_frames) = replayable(rec)?;
    let profile = recorded_profile(rec, cfg, desc)?;
    let recorded = recorded_trajectory(rec)?;
    let traj = recorded
        .as_ref()
        .map_or_else(Trajectory::fig7, |r| r.2.clone());
    let trajectory = recorded.as_ref().map(|r| (r.0.name(), r.1));
    let mut recorder = match out {
        Some((p, replace)) => Some(replay_recorder(rec, cfg, desc, trajectory, p, replace)?),
        None => None,
    };
    let mut bridge = match profile {
        Some(p) => Bridge::with_profile(cfg, Robot::nominal(desc), traj, p),
        None => Bridge::new(cfg, Robot::nominal(desc), traj),
    };
    let mut bus = ReplayBus::with_capacity(64, 8);
    let recorded_cycles = rec.cycles.iter().take_while(|c| c.k <= reach).count() as u64;
    let mut report = ReplayReport::new(recorded_cycles, recorded_tx_frames);
    let mut fi = 0usize;
    let mut recorded_tx: Vec<CanFrame> = Vec::with_capacity(8);
    let mut sq = [0.0f64; 4];
    let mut write_err: Option<WriteError> = None;
    for c in rec.cycles.iter().take_while(|c| c.k <= reach) {
        let sent_at = load_cycle(&rec.frames, &mut fi, c.k, &mut bus, &mut recorded_tx);
        if rec.events.iter().any(|e| e.k == c.k && e.to == "stopping") {
            bridge.request_stop();
        }
        let now_ns = sent_at.unwrap_or(c.log_time_ns);
        let mut cyc = bridge.cycle(now_ns, &mut bus, None, &mut |r| {
            if let (Some(w), None) = (recorder.as_mut(), &write_err) {
                if let Err(e) = w.write(&r) {
                    write_err = Some(e);
                }
            }
        });
        if c.overrun {
            bridge.note_overrun();
        }
        cyc.lateness_ns = (c.lateness_us * 1e3) as i64;
        cyc.compute_ns = (c.compute_us * 1e3) as u64;
        cyc.overrun = c.overrun;
        if let Some(w) = recorder.as_mut() {
            w.write(&Record::Cycle(cyc))?;
        }
        if let Some(e) = write_err.take() {
            return Err(e.into());
        }
        report.cycles += 1;
        for (i, d) in sq.iter_mut().enumerate() {
            *d += (cyc.i_cmd[i] - c.i_cmd[i]).powi(2);
        }
        report.compare(c.k, &recorded_tx, bus.sent());
        if bridge.state() == SafetyState::Stopped {
            break;
        }
    }
    let n = report.cycles.max(1) as f64;
    report.current_rms_diff_a = sq.map(|s| (s / n).sqrt());
    report.final_state = bridge.state();
    if let Some(w) = recorder {
        w.finish(0)?;
    }
    Ok(report)
}

/// Whether `rec` can be replayed: frames with their cycle numbers, consistent, no operator
/// request during the run. Ok: the last cycle the frames reach and the frames it sent.
fn replayable(rec: &Recording) -> Result<(u64, u64), ReplayError> {
    if rec.frames.is_empty() {
        return Err(ReplayError::NoFrames {
            path: rec.path.clone(),
        });
    }
    if rec.frames.iter().all(|f| f.k == 0) && rec.cycles.len() > 1 {
        return Err(ReplayError::NoCycleNumbers {
            path: rec.path.clone(),
        });
    }
    let reach = frames_reach(rec);
    let recorded_tx_frames = check_cycle_numbers(rec, reach)?;
    refuse_operated(rec)?;
    Ok((reach, recorded_tx_frames))
}

/// The recording of a replay at `path` (`replace`: over a whole one): the configuration
/// replayed, the recording's robot, drives and `trajectory`.
fn replay_recorder(
    rec: &Recording,
    cfg: &DaemonConfig,
    desc: &Description,
    trajectory: Option<(&str, &str)>,
    path: &Path,
    replace: bool,
) -> Result<Recorder, ReplayError> {
    let effective = cfg.to_toml();
    let robot_text = rec.metadata.get("robot").map_or("", |s| s.as_str());
    let identity = crate::identity::new_identity(
        cfg,
        &crate::identity::Inputs {
            config: &effective,
            robot: robot_text,
            trajectory: trajectory.map(|t| t.1),
            trajectory_name: "fig7",
            trajectory_file: trajectory.map(|_| rec.identity.trajectory_name.as_str()),
            mode: "replay",
            campaign: None,
        },
        Some(rec.identity.run_id.clone()),
    );
    let info = RunInfo {
        controller: cfg.controller.name(),
        config_text: "",
        effective_config: &effective,
        robot_text,
        torque_per_amp: Robot::nominal(desc).drive.torque_per_amp(),
        period_s: cfg.period_s(),
        drives: rec.metadata.get("drives").map_or("", |s| s.as_str()),
        trajectory,
        identity: &identity,
    };
    Ok(Recorder::create(path, &info, replace)?)
}

/// The drives' profile the run spoke, from the configuration and (CiA 402) what the drives
/// reported at start-up as the recording holds it; None: the native profile.
fn recorded_profile(
    rec: &Recording,
    cfg: &DaemonConfig,
    desc: &Description,
) -> Result<Option<Box<dyn crate::drive::DriveProfile>>, ReplayError> {
    match cfg.drives.profile {
        crate::config::Profile::Quartet => Ok(None),
        crate::config::Profile::Cia402 => {
            let text = rec.metadata.get("drives").map_or("", |s| s.as_str());
            let info = crate::drive::cia402::parse_drive_info(text).map_err(|e| {
                ReplayError::DriveInfo {
                    path: rec.path.clone(),
                    why: e.to_string(),
                }
            })?;
            Ok(Some(Box::new(
                crate::drive::cia402::Cia402::new(
                    cfg.drives.node_ids,
                    &info,
                    Robot::nominal(desc).drive.torque_constant,
                )
                .supervise_heartbeat(cfg.drives.heartbeat_ms, cfg.loop_.period_us),
            )))
        }
    }
}

/// The trajectory the run followed, recorded with it when it came from a file: its format,
/// text and the trajectory; None: the built-in Fig. 7.
fn recorded_trajectory(rec: &Recording) -> Result<Option<(Format, &str, Trajectory)>, ReplayError> {
    let (Some(f), Some(text)) = (
        rec.metadata.get("trajectory_format"),
        rec.metadata.get("trajectory"),
    ) else {
        return Ok(None);
    };
    let format = Format::named(f).ok_or_else(|| ReplayError::TrajectoryFormat {
        path: rec.path.clone(),
        format: f.clone(),
    })?;
    let traj = quartet_model::trajectory::file::parse(format, text).map_err(|e| {
        ReplayError::Trajectory {
            path: rec.path.clone(),
            why: e.to_string(),
        }
    })?;
    Ok(Some((format, text.as_str(), traj)))
}

/// Cycle `k`'s recorded frames from `frames` (from index `fi` on, which moves past them):
/// what was received onto the replay bus, what was sent into `recorded_tx`. Returns when
/// the cycle's first frame was sent (its time in the run), if it sent any.
fn load_cycle(
    frames: &[FrameRow],
    fi: &mut usize,
    k: u64,
    bus: &mut ReplayBus,
    recorded_tx: &mut Vec<CanFrame>,
) -> Option<u64> {
    bus.clear();
    recorded_tx.clear();
    let mut sent_at = None;
    while *fi < frames.len() && frames[*fi].k <= k {
        let f = &frames[*fi];
        if f.k == k {
            match f.dir {
                Dir::Rx => bus.push_received(Received::Frame(RxFrame {
                    frame: f.frame,
                    timestamp: Timestamp {
                        monotonic_ns: f.t_ns,
                        source: TimestampSource::Kernel,
                    },
                })),
                Dir::Tx => {
                    sent_at.get_or_insert(f.t_ns);
                    recorded_tx.push(f.frame);
                }
            }
        }
        *fi += 1;
    }
    sent_at
}

impl ReplayReport {
    /// Nothing replayed yet of `recorded_cycles` cycles that sent `recorded_tx_frames`.
    fn new(recorded_cycles: u64, recorded_tx_frames: u64) -> Self {
        ReplayReport {
            cycles: 0,
            recorded_cycles,
            recorded_tx_frames,
            frames_sent: 0,
            frames_equal: 0,
            first_difference: None,
            current_rms_diff_a: [0.0; 4],
            final_state: SafetyState::Init,
        }
    }

    /// Cycle `k`'s frames as sent then (`recorded`) and now (`replayed`), one by one: counted,
    /// and the first that differs kept.
    fn compare(&mut self, k: u64, recorded: &[CanFrame], replayed: &[CanFrame]) {
        for i in 0..replayed.len().max(recorded.len()) {
            let (a, b) = (recorded.get(i).copied(), replayed.get(i).copied());
            if b.is_some() {
                self.frames_sent += 1;
            }
            if a.is_some() && a == b {
                self.frames_equal += 1;
            } else if self.first_difference.is_none() {
                self.first_difference = Some(Difference {
                    k,
                    index: i,
                    recorded: a,
                    replayed: b,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quartet_record::read::{read, ReadOptions};

    /// A recording of main at f082af7 (tests/fixtures), with what it was made with.
    fn fixture() -> (Recording, DaemonConfig, Description) {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/fixtures/f082af7/demo-gpc.mcap"
        );
        let opts = ReadOptions {
            keep_frames: true,
            progress: None,
        };
        let rec = read(Path::new(path), opts).unwrap();
        let cfg = crate::config::recorded_config(&rec).unwrap();
        let desc = Description::parse(&rec.metadata["robot"]).unwrap();
        (rec, cfg, desc)
    }

    #[test]
    fn a_whole_recording_replays_identical_and_says_what_it_compared() {
        let (rec, cfg, desc) = fixture();
        let r = replay(&rec, &cfg, &desc, None).unwrap();
        assert!(r.identical(), "{r:?}");
        assert_eq!(r.cycles, rec.cycles.len() as u64);
        assert_eq!(r.recorded_cycles, r.cycles);
        let tx = rec.frames.iter().filter(|f| f.dir == Dir::Tx).count() as u64;
        assert_eq!(
            (r.recorded_tx_frames, r.frames_equal, r.frames_sent),
            (tx, tx, tx)
        );
    }

    #[test]
    fn inconsistent_cycle_numbers_are_refused_not_called_identical() {
        let (rec, cfg, desc) = fixture();
        // A cycle number repeated (an edited or merged file).
        let mut dup = rec.clone();
        dup.cycles[5].k = dup.cycles[4].k;
        let e = replay(&dup, &cfg, &desc, None).unwrap_err().to_string();
        assert!(
            e.contains("cycle numbers do not increase (cycle 4 is followed by cycle 4)"),
            "{e}"
        );
        // Frames out of cycle order.
        let mut back = rec.clone();
        let i = back.frames.iter().position(|f| f.k == 10).unwrap();
        back.frames[i].k = 3;
        let e = replay(&back, &cfg, &desc, None).unwrap_err().to_string();
        assert!(
            e.contains(
                "frame cycle numbers go backwards (a frame of cycle 3 follows one of cycle 9)"
            ),
            "{e}"
        );
        // A frame of a cycle that is not in the recording.
        let mut gap = rec.clone();
        gap.cycles.retain(|c| c.k != 20);
        let e = replay(&gap, &cfg, &desc, None).unwrap_err().to_string();
        assert!(
            e.contains("a frame of cycle 20 belongs to no recorded cycle"),
            "{e}"
        );
    }

    #[test]
    fn a_missing_command_is_a_difference_and_a_cut_off_cycle_is_not_compared() {
        let (rec, cfg, desc) = fixture();
        let mut lost = rec.clone();
        let i = lost
            .frames
            .iter()
            .position(|f| f.k == 100 && f.dir == Dir::Tx)
            .unwrap();
        lost.frames.remove(i);
        let r = replay(&lost, &cfg, &desc, None).unwrap();
        assert!(!r.identical());
        let d = r.first_difference.unwrap();
        assert_eq!((d.k, d.recorded.is_some()), (100, false), "{d}");
        // The last cycles' records cut off after their frames: the replay compares every
        // cycle that was recorded and nothing of those that were not.
        let mut cut = rec.clone();
        let gone = cut.cycles.split_off(cut.cycles.len() - 2);
        let r = replay(&cut, &cfg, &desc, None).unwrap();
        assert!(r.identical(), "{r:?}");
        let tx = |k: &dyn Fn(u64) -> bool| {
            rec.frames
                .iter()
                .filter(|f| f.dir == Dir::Tx && k(f.k))
                .count() as u64
        };
        let tx_gone = tx(&|k| k >= gone[0].k);
        assert!(tx_gone > 0);
        assert_eq!(r.recorded_tx_frames, tx(&|_| true) - tx_gone);
    }
}
