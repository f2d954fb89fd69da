//! Deterministic replay: the recorded received frames fed, cycle by cycle, through a fresh
//! bridge. With the recorded configuration the commands must come out bit for bit as
//! recorded (a determinism check for field logs); with another controller or gains the
//! result is a what-if recording. The what-if is open loop: the feedback is the recorded
//! one, answering the original commands, so it shows what the other controller would have
//! commanded from the same measurements.

use std::path::Path;

use anyhow::{bail, Context};
use quartet_dbc::transport::TransportError;
use quartet_dbc::transport::{Bus, Filter, Received, RxFrame, Timestamp, TimestampSource};
use quartet_dbc::CanFrame;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};

use crate::bridge::Bridge;
use crate::config::DaemonConfig;
use crate::safety::SafetyState;
use quartet_record::read::{Dir, Recording};
use quartet_record::{Record, Recorder, RunInfo};

/// A bus that hands out one cycle's recorded frames and keeps what is sent.
struct ReplayBus {
    rx: Vec<Received>,
    pos: usize,
    sent: Vec<CanFrame>,
}

impl Bus for ReplayBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.sent.push(*frame);
        Ok(())
    }

    fn recv(&mut self, _timeout: std::time::Duration) -> Result<Option<Received>, TransportError> {
        let r = self.rx.get(self.pos).copied();
        self.pos += r.is_some() as usize;
        Ok(r)
    }

    fn set_filters(&mut self, _filters: &[Filter]) -> Result<(), TransportError> {
        Ok(())
    }

    fn name(&self) -> &str {
        "replay"
    }
}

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

/// Replays `rec` through a bridge built from `cfg` and `desc`; writes a recording of the
/// replay to `out` when given.
pub fn replay(
    rec: &Recording,
    cfg: &DaemonConfig,
    desc: &Description,
    out: Option<&Path>,
) -> anyhow::Result<ReplayReport> {
    if rec.frames.is_empty() {
        bail!("{} has no recorded frames to replay", rec.path.display());
    }
    if rec.frames.iter().all(|f| f.k == 0) && rec.cycles.len() > 1 {
        bail!("{}: the frames carry no cycle numbers (recorded by a quartet before 0.1 replay support)", rec.path.display());
    }
    let drives_text = rec.metadata.get("drives").map_or("", |s| s.as_str());
    let profile: Option<Box<dyn crate::drive::DriveProfile>> = match cfg.drives.profile {
        crate::config::Profile::Quartet => None,
        crate::config::Profile::Cia402 => {
            let info = crate::drive::cia402::parse_drive_info(drives_text).map_err(|e| {
                anyhow::anyhow!(
                    "{}: a CiA 402 recording needs what the drives reported at start-up (metadata \"drives\"): {e}",
                    rec.path.display()
                )
            })?;
            Some(Box::new(crate::drive::cia402::Cia402::new(
                cfg.drives.node_ids,
                &info,
                Robot::nominal(desc).drive.torque_constant,
            )))
        }
    };
    let mut recorder = match out {
        Some(p) => Some(Recorder::create(
            p,
            &RunInfo {
                controller: cfg.controller.name(),
                config_text: "",
                effective_config: &cfg.to_toml(),
                robot_text: rec.metadata.get("robot").map_or("", |s| s.as_str()),
                drives: drives_text,
            },
        )?),
        None => None,
    };
    let mut bridge = match profile {
        Some(p) => Bridge::with_profile(cfg, Robot::nominal(desc), Trajectory::fig7(), p),
        None => Bridge::new(cfg, Robot::nominal(desc), Trajectory::fig7()),
    };
    let mut bus = ReplayBus {
        rx: Vec::with_capacity(64),
        pos: 0,
        sent: Vec::with_capacity(8),
    };
    let mut report = ReplayReport {
        cycles: 0,
        frames_sent: 0,
        frames_equal: 0,
        first_difference: None,
        current_rms_diff_a: [0.0; 4],
        final_state: SafetyState::Init,
    };
    let mut fi = 0usize;
    let frames = &rec.frames;
    let mut recorded_tx: Vec<CanFrame> = Vec::with_capacity(8);
    let mut sq = [0.0f64; 4];
    let mut write_err: Option<anyhow::Error> = None;
    for c in &rec.cycles {
        bus.rx.clear();
        bus.pos = 0;
        bus.sent.clear();
        recorded_tx.clear();
        let mut now_ns = None;
        while fi < frames.len() && frames[fi].k <= c.k {
            let f = &frames[fi];
            if f.k == c.k {
                match f.dir {
                    Dir::Rx => bus.rx.push(Received::Frame(RxFrame {
                        frame: f.frame,
                        timestamp: Timestamp {
                            monotonic_ns: f.t_ns,
                            source: TimestampSource::Kernel,
                        },
                    })),
                    Dir::Tx => {
                        now_ns.get_or_insert(f.t_ns);
                        recorded_tx.push(f.frame);
                    }
                }
            }
            fi += 1;
        }
        if rec.events.iter().any(|e| e.k == c.k && e.to == "stopping") {
            bridge.request_stop();
        }
        let now_ns = now_ns.unwrap_or(c.log_time_ns);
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
            return Err(e).context("writing the replay recording");
        }
        report.cycles += 1;
        for (i, d) in sq.iter_mut().enumerate() {
            *d += (cyc.i_cmd[i] - c.i_cmd[i]).powi(2);
        }
        for i in 0..bus.sent.len().max(recorded_tx.len()) {
            let (a, b) = (recorded_tx.get(i).copied(), bus.sent.get(i).copied());
            if b.is_some() {
                report.frames_sent += 1;
            }
            if a.is_some() && a == b {
                report.frames_equal += 1;
            } else if report.first_difference.is_none() {
                report.first_difference = Some(Difference {
                    k: c.k,
                    index: i,
                    recorded: a,
                    replayed: b,
                });
            }
        }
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
