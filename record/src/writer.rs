//! The MCAP recorder, on its own thread: JSON-schema channels plottable in Foxglove,
//! a metadata record with configuration, robot description and version, zstd chunks closed
//! at least every 250 ms so that a killed process loses at most that much (the rest stays
//! readable by a linear reader).
//!
//! Topics: `/can/rx`, `/can/tx` (every frame), `/drive/feedback` (per cycle, four drives),
//! `/control/state` (reference, estimate, errors, u, h, sum channels, GPC cost),
//! `/loop/timing` (lateness, compute time, feedback ages), `/events` (`foxglove.Log`),
//! `/session/summary` (the daemon's totals, once at the end of a complete run).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context;
use mcap::records::{MessageHeader, Metadata};
use mcap::{WriteOptions, Writer};
use serde_json::{json, Value};

use crate::state::SafetyState;
use crate::types::{CycleRecord, Dir, Record};

/// How much was written.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecorderStats {
    /// Messages written.
    pub messages: u64,
    /// Records the ring dropped before they reached the recorder.
    pub dropped: u64,
    /// Why the recording stopped before the run did (the file, the last cycle recorded, the
    /// cause); `None` when it is complete.
    pub failure: Option<String>,
}

struct Channels {
    rx: u16,
    tx: u16,
    feedback: u16,
    state: u16,
    timing: u16,
    events: u16,
    summary: u16,
}

/// What the metadata record of a recording says about the run.
#[derive(Clone, Copy, Debug)]
pub struct RunInfo<'a> {
    /// The controller's name (`ControllerKind::name`).
    pub controller: &'a str,
    /// The configuration file's text as given (empty: none given).
    pub config_text: &'a str,
    /// The effective configuration as TOML: what replay rebuilds the bridge from (the
    /// file's text may name another controller than the command line chose).
    pub effective_config: &'a str,
    /// The robot description's text.
    pub robot_text: &'a str,
    /// What the drives reported at start-up (CiA 402: device type, identity, rated torque
    /// per drive, as TOML); empty for the native profile, which reports nothing.
    pub drives: &'a str,
    /// The trajectory file the run followed, as (format `toml` | `csv`, text); `None`: the
    /// built-in Fig. 7 trajectory.
    pub trajectory: Option<(&'a str, &'a str)>,
}

/// The writer.
pub struct Recorder {
    w: Writer<BufWriter<File>>,
    /// Replacing an existing file: written to `.partial` beside it, renamed over it when
    /// complete, so that the old recording lives until the new one is whole.
    replace: Option<(std::path::PathBuf, std::path::PathBuf)>,
    ch: Channels,
    seq: u32,
    epoch_offset_ns: i128,
    last_flush: Instant,
    messages: u64,
}

fn schema(props: Value) -> Vec<u8> {
    serde_json::to_vec(&json!({"type": "object", "properties": props})).expect("static schema")
}

fn num() -> Value {
    json!({"type": "number"})
}

fn nums(n: usize) -> Value {
    json!({"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n})
}

fn pose() -> Value {
    json!({"type": "object", "properties": {"x": num(), "y": num(), "psi": num()}})
}

impl Recorder {
    /// Creates the file and registers schemas, channels and the metadata record. An existing
    /// file at `path` (the caller's choice to replace it) stays untouched until the new
    /// recording is finished: it is written to `path.partial` and renamed at [`finish`].
    ///
    /// [`finish`]: Recorder::finish
    pub fn create(path: &Path, run: &RunInfo) -> anyhow::Result<Self> {
        let replace = path.exists().then(|| {
            let mut part = path.as_os_str().to_owned();
            part.push(".partial");
            (std::path::PathBuf::from(part), path.to_path_buf())
        });
        let target = replace.as_ref().map_or(path, |(part, _)| part.as_path());
        let f = File::create(target)
            .with_context(|| format!("cannot create recording {}", target.display()))?;
        let opts = WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(256 * 1024))
            .profile("");
        let mut w = opts.create(BufWriter::new(f))?;
        let frame = w.add_schema(
            "quartet.CanFrame",
            "jsonschema",
            &schema(json!({"k": num(), "t_ns": num(), "id": num(), "extended": {"type": "boolean"}, "dlc": num(), "data": {"type": "string", "description": "payload, hex"}})),
        )?;
        let fb = w.add_schema(
            "quartet.DriveFeedback",
            "jsonschema",
            &schema(json!({"k": num(), "drives": {"type": "array", "items": {"type": "object", "properties": {
                "node": num(), "counts": num(), "counts_raw": num(), "current_a": num(), "enabled": {"type": "boolean"},
                "watchdog": {"type": "boolean"}, "overcurrent": {"type": "boolean"}, "fault": {"type": "boolean"},
                "fresh": {"type": "boolean"}, "age_us": num()}}}})),
        )?;
        let st = w.add_schema(
            "quartet.ControlState",
            "jsonschema",
            &schema(json!({"k": num(), "t_run_s": num(), "state": {"type": "string"}, "reference": pose(), "estimate": pose(),
                "velocity": pose(), "error": pose(), "error_mm": num(), "q1_error_rad": nums(4), "u_nm": nums(4), "i_cmd_a": nums(4),
                "h": nums(3), "sum_nm": nums(4), "unproductive_nm": nums(4), "unproductive_norm_nm": num(), "gpc_cost": num()})),
        )?;
        let tm = w.add_schema(
            "quartet.LoopTiming",
            "jsonschema",
            &schema(json!({"k": num(), "lateness_us": num(), "compute_us": num(), "overrun": {"type": "boolean"}, "feedback_age_us": nums(4)})),
        )?;
        let log = w.add_schema(
            "foxglove.Log",
            "jsonschema",
            &schema(json!({"timestamp": {"type": "object", "properties": {"sec": num(), "nsec": num()}}, "level": num(),
                "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"}, "line": num(),
                "k": num(), "from": {"type": "string"}, "to": {"type": "string"}, "fault": {"type": "boolean"}})),
        )?;
        let sm = w.add_schema(
            "quartet.SessionSummary",
            "jsonschema",
            &schema(json!({"state": {"type": "string"}, "reason": {"type": "string"}, "fault": {"type": "boolean"},
                "cycles": num(), "feedback_ok": num(), "feedback_missing": nums(4),
                "feedback_missing_after_stall": nums(4), "crc_errors": nums(4),
                "counter_errors": nums(4), "foreign": num(), "bus_events": num(), "tx_dropped": num(),
                "stalls": num(), "longest_stall_us": num(),
                "late_wakeups": num(), "overruns": num(), "skipped_periods": num(), "records_dropped": num()})),
        )?;
        let none = BTreeMap::new();
        let ch = Channels {
            rx: w.add_channel(frame, "/can/rx", "json", &none)?,
            tx: w.add_channel(frame, "/can/tx", "json", &none)?,
            feedback: w.add_channel(fb, "/drive/feedback", "json", &none)?,
            state: w.add_channel(st, "/control/state", "json", &none)?,
            timing: w.add_channel(tm, "/loop/timing", "json", &none)?,
            events: w.add_channel(log, "/events", "json", &none)?,
            summary: w.add_channel(sm, "/session/summary", "json", &none)?,
        };
        let mut meta = BTreeMap::new();
        meta.insert("version".to_string(), env!("CARGO_PKG_VERSION").to_string());
        meta.insert("controller".to_string(), run.controller.to_string());
        meta.insert(
            "config".to_string(),
            if run.config_text.is_empty() {
                run.effective_config.to_string()
            } else {
                run.config_text.to_string()
            },
        );
        meta.insert(
            "effective_config".to_string(),
            run.effective_config.to_string(),
        );
        meta.insert("robot".to_string(), run.robot_text.to_string());
        // The wire as this run spoke it.
        let cia402 = !run.drives.is_empty();
        meta.insert(
            "dbc".to_string(),
            if cia402 {
                quartet_dbc::cia402::DBC_TEXT
            } else {
                quartet_dbc::DBC_TEXT
            }
            .to_string(),
        );
        if cia402 {
            meta.insert("drives".to_string(), run.drives.to_string());
        }
        if let Some((format, text)) = run.trajectory {
            meta.insert("trajectory_format".to_string(), format.to_string());
            meta.insert("trajectory".to_string(), text.to_string());
        }
        w.write_metadata(&Metadata {
            name: "quartet".into(),
            metadata: meta,
        })?;
        w.flush()?;
        let real = now_ns(libc::CLOCK_REALTIME) as i128;
        let mono = quartet_dbc::transport::monotonic_ns() as i128;
        Ok(Recorder {
            w,
            replace,
            ch,
            seq: 0,
            epoch_offset_ns: real - mono,
            last_flush: Instant::now(),
            messages: 0,
        })
    }

    fn put(&mut self, channel: u16, t_mono_ns: u64, v: &Value) -> anyhow::Result<()> {
        let t = (t_mono_ns as i128 + self.epoch_offset_ns).max(0) as u64;
        self.seq = self.seq.wrapping_add(1);
        let data = serde_json::to_vec(v)?;
        self.w.write_to_known_channel(
            &MessageHeader {
                channel_id: channel,
                sequence: self.seq,
                log_time: t,
                publish_time: t,
            },
            &data,
        )?;
        self.messages += 1;
        Ok(())
    }

    /// Writes one record.
    pub fn write(&mut self, r: &Record) -> anyhow::Result<()> {
        match r {
            Record::Frame(f) => {
                let hex: String = f.frame.data().iter().map(|b| format!("{b:02X}")).collect();
                let v = json!({"k": f.k, "t_ns": f.t_ns, "id": f.frame.id(), "extended": f.frame.is_extended(), "dlc": f.frame.len(), "data": hex});
                let ch = if f.dir == Dir::Rx {
                    self.ch.rx
                } else {
                    self.ch.tx
                };
                self.put(ch, f.t_ns, &v)
            }
            Record::Event(e) => {
                let t = (e.t_ns as i128 + self.epoch_offset_ns).max(0) as u64;
                let level = if e.to == SafetyState::SafeStop { 4 } else { 2 };
                let v = json!({"timestamp": {"sec": t / 1_000_000_000, "nsec": t % 1_000_000_000}, "level": level,
                    "message": format!("{} -> {}: {}", e.from.name(), e.to.name(), e.reason.describe()),
                    "name": "quartet.safety", "file": "", "line": 0, "k": e.k, "from": e.from.name(), "to": e.to.name(),
                    "fault": e.reason.is_fault()});
                self.put(self.ch.events, e.t_ns, &v)
            }
            Record::Cycle(c) => self.cycle(c),
            Record::Summary(m) => {
                let b = &m.bridge;
                let v = json!({"state": m.state.name(), "reason": m.reason.describe(), "fault": m.reason.is_fault(),
                    "cycles": b.cycles, "feedback_ok": b.feedback_ok, "feedback_missing": b.feedback_missing,
                    "feedback_missing_after_stall": b.feedback_missing_after_stall,
                    "crc_errors": b.crc_errors, "counter_errors": b.counter_errors, "foreign": b.foreign,
                    "bus_events": b.bus_events, "tx_dropped": b.tx_dropped,
                    "stalls": b.stalls, "longest_stall_us": b.longest_stall_us, "late_wakeups": m.late_wakeups,
                    "overruns": m.overruns, "skipped_periods": m.skipped_periods, "records_dropped": m.records_dropped});
                self.put(self.ch.summary, m.t_ns, &v)
            }
        }
    }

    fn cycle(&mut self, c: &CycleRecord) -> anyhow::Result<()> {
        let drives: Vec<Value> = (0..4)
            .map(|i| {
                let s = c.fb_status[i];
                json!({"node": i + 1, "counts": c.fb_counts[i], "counts_raw": c.fb_counts_raw[i], "current_a": c.fb_current[i],
                    "enabled": s & 1 != 0, "watchdog": s & 2 != 0, "overcurrent": s & 4 != 0, "fault": s & 8 != 0,
                    "fresh": c.fb_fresh[i], "age_us": if c.fb_age_ns[i] == u64::MAX { Value::Null } else { json!(c.fb_age_ns[i] as f64 * 1e-3) }})
            })
            .collect();
        self.put(
            self.ch.feedback,
            c.t_ns,
            &json!({"k": c.k, "drives": drives}),
        )?;
        let p = |v: &[f64; 3]| json!({"x": v[0], "y": v[1], "psi": v[2]});
        let err = [
            c.x_ref[0] - c.x_est[0],
            c.x_ref[1] - c.x_est[1],
            c.x_ref[2] - c.x_est[2],
        ];
        let un: f64 = c.unproductive.iter().map(|v| v * v).sum::<f64>().sqrt();
        let v = json!({"k": c.k, "t_run_s": c.t_run_s, "state": c.state.name(), "reference": p(&c.x_ref), "estimate": p(&c.x_est),
            "velocity": p(&c.xdot_est), "error": p(&err), "error_mm": (err[0] * err[0] + err[1] * err[1]).sqrt() * 1e3,
            "q1_error_rad": c.q1_err, "u_nm": c.u, "i_cmd_a": c.i_cmd, "h": c.h, "sum_nm": c.sum, "unproductive_nm": c.unproductive,
            "unproductive_norm_nm": un, "gpc_cost": c.cost});
        self.put(self.ch.state, c.t_ns, &v)?;
        let ages: Vec<Value> = c
            .fb_age_ns
            .iter()
            .map(|a| {
                if *a == u64::MAX {
                    Value::Null
                } else {
                    json!(*a as f64 * 1e-3)
                }
            })
            .collect();
        let v = json!({"k": c.k, "lateness_us": c.lateness_ns as f64 * 1e-3, "compute_us": c.compute_ns as f64 * 1e-3, "overrun": c.overrun, "feedback_age_us": ages});
        self.put(self.ch.timing, c.t_ns, &v)
    }

    /// A note on `/events` that is no transition (no `from`/`to`): an operator's request
    /// and its outcome, in cycle `k`.
    pub fn note(&mut self, t_ns: u64, k: u64, name: &str, text: &str) -> anyhow::Result<()> {
        let t = (t_ns as i128 + self.epoch_offset_ns).max(0) as u64;
        let v = json!({"timestamp": {"sec": t / 1_000_000_000, "nsec": t % 1_000_000_000}, "level": 2,
            "message": text, "name": name, "file": "", "line": 0, "k": k, "fault": false});
        self.put(self.ch.events, t_ns, &v)
    }

    /// Closes the current chunk when 250 ms have passed since the last: a SIGKILL loses at
    /// most that much.
    pub fn tick(&mut self) -> anyhow::Result<()> {
        if self.last_flush.elapsed() >= Duration::from_millis(250) {
            self.w.flush()?;
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Closes the file: the last chunk, the MCAP summary section (indexes, statistics) and
    /// the footer. `dropped` (records the ring dropped) is passed through to the stats.
    pub fn finish(mut self, dropped: u64) -> anyhow::Result<RecorderStats> {
        self.w.finish()?;
        if let Some((part, path)) = &self.replace {
            std::fs::rename(part, path).with_context(|| {
                format!("cannot move {} over {}", part.display(), path.display())
            })?;
        }
        Ok(RecorderStats {
            messages: self.messages,
            dropped,
            failure: None,
        })
    }
}

fn now_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
