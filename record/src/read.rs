//! Reading a recording of `quartet run`/`demo`: one linear pass that tolerates a truncated
//! tail (a crash or SIGKILL loses the open chunk, not the file), chunks decompressed and
//! parsed on all cores. Every layout reads: one `quartet.Cycle` message a cycle (since
//! 2026-12-18), and the three per-cycle messages of the layouts before, joined by cycle
//! number.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Duration;

use mcap::read::parse_record;
use mcap::records::Record as McapRecord;
use quartet_dbc::{busload::frame_bits_exact, CanFrame, DecodeError, Protocol};
use serde::Deserialize;

use crate::messages::Topic;

use crate::state::SafetyState;
pub use crate::types::Dir;

/// The safety states as recorded ([`SafetyState::name`]), in lifecycle order.
pub const STATES: [&str; 6] = {
    let mut names = [""; 6];
    let mut i = 0;
    while i < 6 {
        names[i] = SafetyState::ALL[i].name();
        i += 1;
    }
    names
};

/// Index of the recorded state "running".
pub const RUNNING: u8 = SafetyState::Running as u8;
/// Index of "stopped".
pub const STOPPED: u8 = SafetyState::Stopped as u8;

/// One control cycle, joined from `/control/state`, `/drive/feedback` and `/loop/timing`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Cycle {
    /// Cycle number.
    pub k: u64,
    /// Log time of the state message (ns since the epoch).
    pub log_time_ns: u64,
    /// Time since Running began (s).
    pub t_run_s: f64,
    /// How far the reference's path time lags its trajectory's time (s; 0 unless
    /// `[time_scaling]` was on, and in recordings before it).
    pub path_lag_s: f64,
    /// Index into [`STATES`] (255: unknown).
    pub state: u8,
    /// Reference pose (m, m, rad).
    pub x_ref: [f64; 3],
    /// Estimated pose.
    pub x_est: [f64; 3],
    /// Drive torques (N m).
    pub u: [f64; 4],
    /// Commanded currents (A).
    pub i_cmd: [f64; 4],
    /// ‖unproductive part of the sum channels‖ (N m).
    pub unproductive_norm: f64,
    /// GPC criterion.
    pub cost: f64,
    /// Measured currents (A).
    pub fb_current: [f64; 4],
    /// Feedback answered the last command.
    pub fb_fresh: [bool; 4],
    /// Encoder counts, unwrapped (the drives' feedback as the cycle used it).
    pub fb_counts: [i64; 4],
    /// Wake-up lateness (µs).
    pub lateness_us: f64,
    /// Wake → command sent (µs).
    pub compute_us: f64,
    /// Overrun.
    pub overrun: bool,
    /// Feedback age per drive (µs; NaN before the first feedback).
    pub age_us: [f64; 4],
}

/// A recorded frame, for replay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameRow {
    /// Cycle that took or sent it.
    pub k: u64,
    /// CLOCK_MONOTONIC ns.
    pub t_ns: u64,
    /// Received (`/can/rx`) or sent (`/can/tx`).
    pub dir: Dir,
    /// Identifier and payload as on the bus.
    pub frame: CanFrame,
}

/// Per identifier and direction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IdStats {
    /// Frames.
    pub count: u64,
    /// Bit times on the bus, stuff bits counted from the content.
    pub bits: u64,
    /// Frames whose CRC byte is wrong.
    pub crc_errors: u64,
    /// Frames no message of the DBC accepts (unknown ID, wrong length, extended, remote).
    pub foreign: u64,
}

/// A state transition from `/events`.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
pub struct Event {
    /// The control cycle of the transition.
    #[serde(default)]
    pub k: u64,
    /// The state left (`SafetyState::name`).
    #[serde(default)]
    pub from: String,
    /// The state entered.
    #[serde(default)]
    pub to: String,
    /// "from -> to: reason".
    pub message: String,
    /// A fault (safe-stop).
    #[serde(default)]
    pub fault: bool,
}

pub use crate::messages::{ControllerSpan, SessionSummary};

/// How much of the file could be read.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Recovery {
    /// File size.
    pub bytes: u64,
    /// Up to where records were read intact.
    pub bytes_read: u64,
    /// The file ends with its footer and magic.
    pub complete: bool,
    /// Chunks read.
    pub chunks: u64,
    /// Messages read.
    pub messages: u64,
    /// Why reading stopped early or what was damaged (the first such cause), if anything.
    pub error: Option<String>,
    /// Chunks that could not be read to their end (the messages before the damage kept,
    /// the chunks after it read on).
    pub damaged_chunks: u64,
    /// Messages skipped because their content was malformed (the rest of their chunk read
    /// on).
    pub skipped_messages: u64,
}

impl Recovery {
    /// Something the file holds could not be read (a damaged chunk, a malformed message),
    /// as opposed to a file that merely ends early (a crash or SIGKILL).
    pub fn damaged(&self) -> bool {
        self.damaged_chunks > 0 || self.skipped_messages > 0
    }
}

/// An error of the MCAP library in one line (its parse errors come with a decorated
/// backtrace): the first line, plus the innermost `Error:` line if the first ends in ':'.
fn one_line(e: &impl std::fmt::Display) -> String {
    let text = e.to_string();
    let clean: String = {
        // Drop ANSI escape sequences (ESC [ ... letter).
        let mut out = String::new();
        let mut it = text.chars().peekable();
        while let Some(c) = it.next() {
            if c == '\u{1b}' {
                for d in it.by_ref() {
                    if d.is_ascii_alphabetic() {
                        break;
                    }
                }
            } else {
                out.push(c);
            }
        }
        out
    };
    let mut lines = clean.lines().map(str::trim).filter(|l| !l.is_empty());
    let first = lines.next().unwrap_or("").to_string();
    if first.ends_with(':') {
        if let Some(inner) = clean
            .lines()
            .find_map(|l| l.split_once("Error: ").map(|x| x.1))
        {
            return format!("{first} {}", inner.trim());
        }
    }
    first
}

/// A whole recording.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// Where it came from.
    pub path: PathBuf,
    /// The `quartet` metadata record.
    pub metadata: BTreeMap<String, String>,
    /// Control cycles in order.
    pub cycles: Vec<Cycle>,
    /// Frame statistics per direction and identifier (extended IDs with bit 31 set).
    pub ids: BTreeMap<(Dir, u32), IdStats>,
    /// Every frame, when asked for.
    pub frames: Vec<FrameRow>,
    /// State transitions.
    pub events: Vec<Event>,
    /// The daemon's totals.
    pub summary: Option<SessionSummary>,
    /// What was recovered.
    pub recovery: Recovery,
    /// Which run it is: as recorded (since 2026-12-24), else derived from the file's
    /// content hash and its metadata (`derived`).
    pub identity: crate::RunIdentity,
}

impl Recording {
    /// The control loop's period (s): metadata `loop_period_s` (since 2026-12-22); in older
    /// recordings the `[loop] period_us` of the configuration they hold (its effective
    /// configuration, else the file's text; 1000 µs where it names none, the default).
    /// None: the metadata holds neither a period nor a configuration that reads as TOML.
    pub fn period_s(&self) -> Option<f64> {
        period_of(&self.metadata)
    }
}

/// The largest motor current the run commanded (A): its configuration's
/// `safety.current_limit_a`; `None` when the recording holds no configuration that says.
pub fn current_limit_of(metadata: &BTreeMap<String, String>) -> Option<f64> {
    let text = metadata.get("effective_config")?;
    let table: toml::Table = text.parse().ok()?;
    let a = table.get("safety")?.get("current_limit_a")?;
    a.as_float()
        .or_else(|| a.as_integer().map(|i| i as f64))
        .filter(|a| a.is_finite() && *a > 0.0)
}

/// The control loop's period (s) a recording's metadata says ([`Recording::period_s`]).
pub fn period_of(metadata: &BTreeMap<String, String>) -> Option<f64> {
    if let Some(text) = metadata.get(crate::writer::PERIOD_KEY) {
        let p: f64 = text.parse().ok()?;
        return (p.is_finite() && p > 0.0).then_some(p);
    }
    let text = metadata
        .get("effective_config")
        .or_else(|| metadata.get("config"))
        .map_or("", |s| s.as_str());
    let table: toml::Table = text.parse().ok()?;
    let us = match table.get("loop").and_then(|l| l.get("period_us")) {
        None => 1000,
        Some(v) => v.as_integer().filter(|&us| us > 0)?,
    };
    Some(us as f64 * 1e-6)
}

/// Reading options.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReadOptions {
    /// Keep every frame (replay needs them).
    pub keep_frames: bool,
    /// A progress bar on stderr, when it is a terminal and the recording large, headed by
    /// this word ("reading"); `None`: none.
    pub progress: Option<&'static str>,
}

/// How a channel of ours is encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Encoding {
    /// JSON: `/events`, `/session/summary`, and every topic before 2026-12-15.
    Json,
    /// A per-topic protobuf message (2026-12-15 to 2026-12-18, and frames no cycle held).
    Protobuf,
    /// `quartet.Cycle` on `/control/state`: a whole cycle (since 2026-12-18).
    Cycle,
}

/// A channel of ours: its topic and encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Chan {
    topic: Topic,
    encoding: Encoding,
}

/// A channel record as read: id, topic, message encoding, schema id.
type ChannelRow = (u16, String, String, u16);

/// The channel, if its topic is one of ours (the names are the writer's,
/// [`crate::messages::Topic`]) in an encoding we read; `schema` is its schema's name.
fn chan_of(topic: &str, message_encoding: &str, schema: Option<&str>) -> Option<Chan> {
    let topic = Topic::ALL.into_iter().find(|t| t.name() == topic)?;
    let encoding = match message_encoding {
        "json" => Encoding::Json,
        "protobuf" if topic == Topic::State && schema == Some("quartet.Cycle") => Encoding::Cycle,
        "protobuf" => Encoding::Protobuf,
        _ => return None,
    };
    Some(Chan { topic, encoding })
}

/// The drives' torque per ampere (N m/A) the recording names (metadata
/// `torque_per_amp_nm_per_a`, since 2026-12-18): what turns the recorded torques back into
/// the commanded currents. NaN where it does not say.
fn torque_per_amp(metadata: &BTreeMap<String, String>) -> f64 {
    metadata_number(metadata, crate::writer::TORQUE_PER_AMP_KEY).unwrap_or(f64::NAN)
}

/// A number the metadata holds under `key`.
fn metadata_number<T: std::str::FromStr>(
    metadata: &BTreeMap<String, String>,
    key: &str,
) -> Option<T> {
    metadata.get(key)?.parse().ok()
}

use crate::messages::{FeedbackMsg, FrameMsg, LogMsg, StateMsg, TimingMsg};
use crate::proto;

/// The index into [`STATES`] of a recorded state name (255: unknown).
fn state_index(name: &str) -> u8 {
    STATES
        .iter()
        .position(|s| *s == name)
        .map_or(255, |i| i as u8)
}

/// A repeated field of four (one per drive) in double precision; missing entries 0.
fn four<T: Copy + Into<f64>>(v: &[T]) -> [f64; 4] {
    std::array::from_fn(|i| v.get(i).map_or(0.0, |x| (*x).into()))
}

/// `/drive/feedback` of a cycle: (k, currents, fresh, ages where this topic has them).
type FeedbackRow = (u64, [f64; 4], [bool; 4], Option<[f64; 4]>, [i64; 4]);
/// `/loop/timing` of a cycle: (k, lateness µs, compute µs, overrun, ages where this topic
/// has them: JSON recordings).
type TimingRow = (u64, f64, f64, bool, Option<[f64; 4]>);

/// What one chunk yields.
struct Partial {
    /// The wire the run spoke (its frames' decoding).
    wire: &'static Protocol,
    /// The drives' torque per ampere (N m/A; [`torque_per_amp`]).
    kt: f64,
    /// CLOCK_REALTIME − CLOCK_MONOTONIC of the run (ns; metadata `monotonic_offset_ns`).
    offset_ns: i64,
    /// Whole cycles (`quartet.Cycle`).
    cycles: Vec<Cycle>,
    state: Vec<(u64, u64, Cycle)>,
    feedback: Vec<FeedbackRow>,
    timing: Vec<TimingRow>,
    ids: BTreeMap<(Dir, u32), IdStats>,
    frames: Vec<FrameRow>,
    events: Vec<Event>,
    summary: Option<SessionSummary>,
    messages: u64,
    channels: Vec<ChannelRow>,
    /// Schema records: id, name.
    schemas: Vec<(u16, String)>,
    error: Option<String>,
    skipped: u64,
    skip_error: Option<String>,
}

impl Partial {
    fn new(wire: &'static Protocol, kt: f64, offset_ns: i64) -> Self {
        Partial {
            wire,
            kt,
            offset_ns,
            cycles: Vec::new(),
            state: Vec::new(),
            feedback: Vec::new(),
            timing: Vec::new(),
            ids: BTreeMap::new(),
            frames: Vec::new(),
            events: Vec::new(),
            summary: None,
            messages: 0,
            channels: Vec::new(),
            schemas: Vec::new(),
            error: None,
            skipped: 0,
            skip_error: None,
        }
    }
}

/// The wire a recording's frames were spoken in: CiA 402 when the drives reported at
/// start-up (metadata `drives`, which only that profile writes), else quartet.dbc.
pub fn wire_of(metadata: &BTreeMap<String, String>) -> &'static Protocol {
    if metadata.contains_key("drives") {
        &quartet_dbc::cia402::PROTOCOL
    } else {
        &quartet_dbc::QUARTET
    }
}

fn hex_bytes(s: &str, out: &mut [u8; 8]) -> Option<usize> {
    let b = s.as_bytes();
    if !b.len().is_multiple_of(2) || b.len() > 16 {
        return None;
    }
    let nib = |c: u8| (c as char).to_digit(16).map(|v| v as u8);
    for (i, pair) in b.chunks(2).enumerate() {
        out[i] = nib(pair[0])? << 4 | nib(pair[1])?;
    }
    Some(b.len() / 2)
}

impl Partial {
    fn message(
        &mut self,
        topics: &BTreeMap<u16, Chan>,
        channel: u16,
        log_time: u64,
        data: &[u8],
        keep_frames: bool,
    ) -> Result<(), BadMessage> {
        self.messages += 1;
        let Some(Chan { topic, encoding }) = topics.get(&channel).copied() else {
            return Ok(()); // not a topic of ours
        };
        match encoding {
            Encoding::Cycle => return self.cycle(log_time, data, keep_frames),
            Encoding::Protobuf => return self.protobuf(topic, log_time, data, keep_frames),
            Encoding::Json => {}
        }
        match topic {
            Topic::State => {
                let m: StateMsg = serde_json::from_slice(data)?;
                let c = Cycle {
                    k: m.k,
                    log_time_ns: log_time,
                    t_run_s: m.t_run_s,
                    state: state_index(&m.state),
                    x_ref: m.reference.arr(),
                    x_est: m.estimate.arr(),
                    u: m.u_nm,
                    i_cmd: m.i_cmd_a,
                    unproductive_norm: m.unproductive_norm_nm,
                    cost: m.gpc_cost,
                    ..Cycle::default()
                };
                self.state.push((m.k, log_time, c));
            }
            Topic::Feedback => {
                let m: FeedbackMsg = serde_json::from_slice(data)?;
                self.feedback.push((
                    m.k,
                    m.drives.each_ref().map(|d| d.current_a),
                    m.drives.each_ref().map(|d| d.fresh),
                    None,
                    m.drives.each_ref().map(|d| d.counts),
                ));
            }
            Topic::Timing => {
                let m: TimingMsg = serde_json::from_slice(data)?;
                self.timing.push((
                    m.k,
                    m.lateness_us,
                    m.compute_us,
                    m.overrun,
                    Some(m.feedback_age_us.map(|a| a.unwrap_or(f64::NAN))),
                ));
            }
            Topic::Rx | Topic::Tx => {
                let m: FrameMsg = serde_json::from_slice(data)?;
                let mut bytes = [0u8; 8];
                let n = hex_bytes(&m.data, &mut bytes)
                    .ok_or_else(|| BadMessage::Hex(m.data.to_string()))?;
                let dir = topic.frame_dir().expect("a frame topic");
                self.frame(dir, m.k, m.t_ns, m.id, m.extended, &bytes[..n], keep_frames)?;
            }
            Topic::Events => {
                let m: LogMsg = serde_json::from_slice(data)?;
                self.events.push(Event {
                    k: m.k,
                    from: m.from.map(|s| s.into_owned()).unwrap_or_default(),
                    to: m.to.map(|s| s.into_owned()).unwrap_or_default(),
                    message: m.message.into_owned(),
                    fault: m.fault,
                });
            }
            Topic::Summary => self.summary = Some(serde_json::from_slice(data)?),
        }
        Ok(())
    }

    /// A `quartet.Cycle` (since 2026-12-18): the cycle, and its frames.
    fn cycle(&mut self, log_time: u64, data: &[u8], keep_frames: bool) -> Result<(), BadMessage> {
        use prost::Message as _;
        let m = proto::Cycle::decode(data)?;
        let pose = |p: Option<proto::PoseF>| {
            let p = p.unwrap_or_default();
            [p.x as f64, p.y as f64, p.psi as f64]
        };
        let d = |i: usize| m.drives.get(i).copied().unwrap_or_default();
        let u = four(&m.u_nm);
        self.cycles.push(Cycle {
            k: m.k,
            log_time_ns: log_time,
            t_run_s: m.t_run_us as f64 * 1e-6,
            path_lag_s: m.path_lag_s as f64,
            state: state_index(&m.state),
            x_ref: pose(m.reference),
            x_est: pose(m.estimate),
            u,
            i_cmd: u.map(|u| u / self.kt),
            unproductive_norm: m.unproductive_norm_nm as f64,
            cost: m.gpc_cost as f64,
            fb_current: std::array::from_fn(|i| d(i).current_ma as f64 * 1e-3),
            fb_fresh: std::array::from_fn(|i| d(i).fresh),
            fb_counts: std::array::from_fn(|i| d(i).counts),
            lateness_us: m.lateness_ns as f64 * 1e-3,
            compute_us: m.compute_ns as f64 * 1e-3,
            overrun: m.overrun,
            // Where the message has no age, a fresh drive's is its frame's.
            age_us: std::array::from_fn(|i| match d(i).age_us {
                Some(a) => a as f64,
                None if d(i).fresh => proto::age_from_frames(&m.rx, i as u32 + 1)
                    .map_or(f64::NAN, |ns| ns as f64 * 1e-3),
                None => f64::NAN,
            }),
        });
        let planned = log_time as i64 - self.offset_ns;
        for (dir, list) in [(Dir::Rx, &m.rx), (Dir::Tx, &m.tx)] {
            for f in list {
                let t = planned + f.dt_ns;
                let k = m.k.saturating_sub(f.cycles_before as u64);
                let t_ns = u64::try_from(t).map_err(|_| BadMessage::Frame {
                    id: f.id,
                    why: format!("its time {t} ns is before the clock's start"),
                })?;
                self.frame(dir, k, t_ns, f.id, f.extended, &f.data, keep_frames)?;
            }
        }
        Ok(())
    }

    /// A message of a per-cycle topic as recorded from 2026-12-15 to 2026-12-18
    /// (`proto/quartet.proto`).
    fn protobuf(
        &mut self,
        topic: Topic,
        log_time: u64,
        data: &[u8],
        keep_frames: bool,
    ) -> Result<(), BadMessage> {
        use prost::Message as _;
        match topic {
            Topic::State => {
                let m = proto::ControlState::decode(data)?;
                let pose = |p: Option<proto::Pose>| p.unwrap_or_default().arr();
                let c = Cycle {
                    k: m.k,
                    log_time_ns: log_time,
                    t_run_s: m.t_run_s,
                    path_lag_s: m.path_lag_s as f64,
                    state: state_index(&m.state),
                    x_ref: pose(m.reference),
                    x_est: pose(m.estimate),
                    u: four(&m.u_nm),
                    i_cmd: four(&m.i_cmd_a),
                    unproductive_norm: m.unproductive_norm_nm as f64,
                    cost: m.gpc_cost as f64,
                    ..Cycle::default()
                };
                self.state.push((m.k, log_time, c));
            }
            Topic::Feedback => {
                let m = proto::DriveFeedback::decode(data)?;
                let d = |i: usize| m.drives.get(i).copied().unwrap_or_default();
                self.feedback.push((
                    m.k,
                    std::array::from_fn(|i| d(i).current_a as f64),
                    std::array::from_fn(|i| d(i).fresh),
                    Some(std::array::from_fn(|i| {
                        d(i).age_us.map_or(f64::NAN, |a| a as f64)
                    })),
                    std::array::from_fn(|i| d(i).counts),
                ));
            }
            Topic::Timing => {
                let m = proto::LoopTiming::decode(data)?;
                self.timing.push((
                    m.k,
                    m.lateness_ns as f64 * 1e-3,
                    m.compute_ns as f64 * 1e-3,
                    m.overrun,
                    None,
                ));
            }
            Topic::Rx | Topic::Tx => {
                let m = proto::CanFrames::decode(data)?;
                let dir = topic.frame_dir().expect("a frame topic");
                for f in &m.frames {
                    self.frame(dir, f.k, f.t_ns, f.id, f.extended, &f.data, keep_frames)?;
                }
            }
            // Always JSON: the writer records them so.
            Topic::Events | Topic::Summary => {}
        }
        Ok(())
    }

    /// One recorded frame: counted per identifier and checked against the run's wire.
    #[allow(clippy::too_many_arguments)]
    fn frame(
        &mut self,
        dir: Dir,
        k: u64,
        t_ns: u64,
        id: u32,
        extended: bool,
        data: &[u8],
        keep_frames: bool,
    ) -> Result<(), BadMessage> {
        let frame = if extended {
            CanFrame::new_extended(id, data)
        } else {
            CanFrame::new(id, data)
        }
        .map_err(|e| BadMessage::Frame {
            id,
            why: e.to_string(),
        })?;
        let key = (dir, id | (extended as u32) << 31);
        let s = self.ids.entry(key).or_default();
        s.count += 1;
        s.bits += frame_bits_exact(&frame) as u64;
        // Against the wire the run spoke: a CiA 402 TPDO has a native feedback frame's
        // identifier, and no CRC.
        let known = frame
            .std_id()
            .and_then(|id| self.wire.by_id(id))
            .filter(|def| def.dlc == frame.len());
        match known.map(|def| def.validate(frame.data())) {
            Some(Ok(())) => {}
            Some(Err(DecodeError::BadCrc { .. })) => s.crc_errors += 1,
            _ => s.foreign += 1,
        }
        if keep_frames {
            self.frames.push(FrameRow {
                k,
                t_ns,
                dir,
                frame,
            });
        }
        Ok(())
    }

    fn record(
        &mut self,
        r: McapRecord,
        topics: &BTreeMap<u16, Chan>,
        keep_frames: bool,
    ) -> Result<(), BadMessage> {
        match r {
            McapRecord::Channel(c) => {
                self.channels
                    .push((c.id, c.topic, c.message_encoding, c.schema_id))
            }
            McapRecord::Schema { header, .. } => self.schemas.push((header.id, header.name)),
            McapRecord::Message { header, data } => self.message(
                topics,
                header.channel_id,
                header.log_time,
                &data,
                keep_frames,
            )?,
            _ => {}
        }
        Ok(())
    }

    fn chunk(
        &mut self,
        header: mcap::records::ChunkHeader,
        data: &[u8],
        topics: &BTreeMap<u16, Chan>,
        keep_frames: bool,
    ) {
        let (records, damage) = crate::bounds::decompress(&header, data);
        // What decompressed is read even when the chunk is damaged; the damage is its error.
        self.error = damage.map(|e| format!("chunk: {e}"));
        for r in (TopLevel {
            buf: &records,
            pos: 0,
        }) {
            match r {
                // A malformed message: skipped and counted, the chunk reads on.
                Ok((r, _)) => {
                    if let Err(e) = self.record(r, topics, keep_frames) {
                        self.skipped += 1;
                        self.skip_error.get_or_insert_with(|| e.to_string());
                    }
                }
                Err(e) if e.resumable => {
                    self.skipped += 1;
                    self.skip_error.get_or_insert(e.why);
                }
                // The records' framing is lost: nothing after this point of the chunk reads.
                Err(e) => {
                    self.error
                        .get_or_insert(e.why.replace("the file ends", "the chunk ends"));
                    return;
                }
            }
        }
    }
}

/// Why a recording cannot be read at all (a damaged one that still reads is no error: its
/// [`Recovery`] says what was lost).
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file cannot be opened or read.
    #[error("cannot read {}: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        cause: std::io::Error,
    },
    /// The file cannot be memory-mapped.
    #[error("cannot map {}: {cause}", path.display())]
    Map {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        cause: std::io::Error,
    },
    /// A FIFO, a device, a socket.
    #[error("{} is {kind}, not a recording (a regular file)", path.display())]
    NotRegular {
        /// The path.
        path: PathBuf,
        /// What it is.
        kind: &'static str,
    },
    /// A directory was given.
    #[error("{} is a directory, not a recording", path.display())]
    Directory {
        /// The directory.
        path: PathBuf,
    },
    /// No MCAP magic at the start.
    #[error("{} is not an MCAP file (no MCAP magic)", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// The damage is where the metadata record is, so nothing says what the run was.
    #[error("{} is damaged where its quartet metadata should be: {why}", path.display())]
    MetadataDamaged {
        /// The file.
        path: PathBuf,
        /// The first damage found.
        why: String,
    },
    /// An MCAP file, but not one of ours.
    #[error("{} has no quartet metadata record: not a recording of quartet run/demo", path.display())]
    NotQuartet {
        /// The file.
        path: PathBuf,
    },
}

/// Why one message was skipped (the chunk reads on; the first is kept in [`Recovery`]).
#[derive(Debug, thiserror::Error)]
enum BadMessage {
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    #[error("protobuf: {0}")]
    Protobuf(#[from] prost::DecodeError),
    #[error("frame payload {0:?} is not hex")]
    Hex(String),
    #[error("recorded frame {id:#X}: {why}")]
    Frame { id: u32, why: String },
}

/// Reads a recording, memory-mapped: the file's pages stay in the page cache instead of a
/// copy on the heap (an hour at 1 kHz is 2.3 GB).
pub fn read(path: &Path, opts: ReadOptions) -> Result<Recording, ReadError> {
    let map = map(path)?;
    read_bytes(path, map.as_deref().unwrap_or(&[]), opts)
}

/// The recording at `path` mapped read-only; `None` for an empty file (which cannot be
/// mapped; the reader says what is wrong with it).
fn map(path: &Path) -> Result<Option<memmap2::Mmap>, ReadError> {
    let io = |cause| ReadError::Io {
        path: path.to_path_buf(),
        cause,
    };
    // Opened without blocking (a FIFO never waits for a writer) and kept only if regular:
    // a pipe, a device (/dev/zero) or a directory is refused by kind, never read into memory.
    let (file, len) = match quartet_files::open_regular(path, true, "recording") {
        Ok(f) => f,
        Err(quartet_files::FileError::NotRegular {
            kind: quartet_files::Kind::Directory,
            ..
        }) => {
            return Err(ReadError::Directory {
                path: path.to_path_buf(),
            })
        }
        Err(quartet_files::FileError::NotRegular { kind, .. }) => {
            return Err(ReadError::NotRegular {
                path: path.to_path_buf(),
                kind: kind.name(),
            })
        }
        Err(quartet_files::FileError::Io { cause, .. }) => return Err(io(cause)),
        Err(e) => return Err(io(std::io::Error::other(e.to_string()))),
    };
    if len == 0 {
        return Ok(None);
    }
    // SAFETY: the map is read-only and lives as long as the caller's read. Recordings are
    // never modified in place (the recorder only appends, replay and analyze write new
    // files); a file still being appended to is read up to the length it had when mapped.
    // Truncating it from another process while it is read would fault this process
    // (SIGBUS), which no quartet tool does.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|cause| ReadError::Map {
        path: path.to_path_buf(),
        cause,
    })?;
    Ok(Some(map))
}

/// A recording's file after its first pass: the metadata, the channels, the chunks still
/// compressed (borrowed from the file), and what the top level says of the file's state.
struct Prepared<'a> {
    rec: Recording,
    chunks: Vec<(mcap::records::ChunkHeader, &'a [u8])>,
    topics: BTreeMap<u16, Chan>,
    wire: &'static Protocol,
    kt: f64,
    offset: i64,
    /// The first chunk, parsed with its own channels known.
    first: Option<Partial>,
    end: FileEnd,
}

/// What the top level says of the file's state.
struct FileEnd {
    /// The first damaged top-level record's cause.
    top_damage: Option<String>,
    /// Why the top level ended early, if it did.
    error: Option<String>,
    /// Up to where records were read intact.
    read_to: u64,
    /// The file ends with its footer and magic.
    complete: bool,
}

/// How much a first pass reads before it gives the pages back (bytes).
const PASS_GIVE_BACK: u64 = 4 << 20;

/// How far around a read page the kernel maps the file's cached pages too (its
/// fault-around, 64 KiB by default; bytes): what a streamed read gives back behind each range
/// besides the range.
const FAULT_AROUND: u64 = 64 << 10;

/// Pass 1: the top-level records; chunks stay compressed (borrowed slices). Channels are
/// registered first: they are top-level records or in the first chunk (the writer registers
/// every channel before the first message), which is parsed here. `passed` is told of the
/// bytes the pass has read, a few MiB at a time (a streamed read gives their pages back).
fn prepare<'a>(
    path: &Path,
    buf: &'a [u8],
    opts: ReadOptions,
    passed: &mut dyn FnMut(&[u8]),
) -> Result<Prepared<'a>, ReadError> {
    if buf.len() < 8 || &buf[..8] != b"\x89MCAP0\r\n" {
        return Err(ReadError::NotMcap {
            path: path.to_path_buf(),
        });
    }
    let mut rec = Recording {
        path: path.to_path_buf(),
        ..Recording::default()
    };
    rec.recovery.bytes = buf.len() as u64;
    let complete = buf.len() >= 16 && &buf[buf.len() - 8..] == b"\x89MCAP0\r\n";
    let mut chunks: Vec<(mcap::records::ChunkHeader, &[u8])> = Vec::new();
    let mut head = Partial::new(&quartet_dbc::QUARTET, f64::NAN, 0);
    let mut error = None;
    let mut top_damage: Option<String> = None;
    let mut read_to = 8u64;
    let mut given_back = 8u64;
    for r in (TopLevel { buf, pos: 8 }) {
        // What the pass has read, given back every few MiB (the chunks' records and the
        // indexes after them: reading a record maps the pages around it too).
        if read_to - given_back >= PASS_GIVE_BACK {
            // From a little before where the last one ended: reading maps the pages around
            // a record, behind it too (the kernel's fault-around), which that one gave back.
            let from = given_back.saturating_sub(FAULT_AROUND) as usize;
            passed(&buf[from..read_to as usize]);
            given_back = read_to;
        }
        match r {
            Ok((McapRecord::Chunk { header, data }, end)) => {
                read_to = end;
                // TopLevel borrows every chunk from `buf`.
                if let std::borrow::Cow::Borrowed(d) = data {
                    chunks.push((header, d));
                }
            }
            Ok((McapRecord::Metadata(m), end)) => {
                read_to = end;
                if m.name == "quartet" {
                    rec.metadata = m.metadata;
                }
            }
            Ok((r, end)) => {
                read_to = end;
                // Top level: channels (a message outside a chunk is no topic of ours yet).
                let topics = BTreeMap::new();
                if let Err(e) = head.record(r, &topics, false) {
                    rec.recovery.skipped_messages += 1;
                    top_damage.get_or_insert(e.to_string());
                }
            }
            // A top-level record whose content is bad but whose length is intact: counted,
            // and the file reads on after it.
            Err(e) if e.resumable => {
                if e.op == mcap::records::op::CHUNK {
                    rec.recovery.damaged_chunks += 1;
                } else {
                    rec.recovery.skipped_messages += 1;
                }
                top_damage.get_or_insert(e.why);
            }
            Err(e) => {
                error = Some(e.why);
                break;
            }
        }
    }
    rec.recovery.chunks = chunks.len() as u64;
    let mut topics = channels(&head.channels, &head.schemas);
    // The metadata (a top-level record) is known now: the frames' wire, the drives' torque
    // per ampere.
    let wire = wire_of(&rec.metadata);
    let kt = torque_per_amp(&rec.metadata);
    let offset = metadata_number(&rec.metadata, crate::writer::MONOTONIC_OFFSET_KEY).unwrap_or(0);
    let mut first = None;
    if let Some((h, d)) = chunks.first() {
        let mut p = Partial::new(wire, kt, offset);
        p.chunk(h.clone(), d, &topics, opts.keep_frames);
        if !p.channels.is_empty() {
            let schemas: Vec<_> = head.schemas.iter().chain(&p.schemas).cloned().collect();
            topics.extend(channels(&p.channels, &schemas));
            // Parse the first chunk again now that its own channels are known.
            p = Partial::new(wire, kt, offset);
            p.chunk(h.clone(), d, &topics, opts.keep_frames);
        }
        first = Some(p);
    }
    Ok(Prepared {
        rec,
        chunks,
        topics,
        wire,
        kt,
        offset,
        first,
        end: FileEnd {
            top_damage,
            error,
            read_to,
            complete,
        },
    })
}

/// What the merge of the chunks gathers beside the cycles.
#[derive(Default)]
struct Merge {
    st: Vec<(u64, u64, Cycle)>,
    fb: Vec<FeedbackRow>,
    tm: Vec<TimingRow>,
    damage: Option<String>,
}

impl Merge {
    /// Chunk `i`'s counts, identifiers, events, summary and damage into `rec`; its
    /// per-topic rows (recordings before 2026-12-18) kept for the join; its whole cycles and
    /// frames left in `p` for the caller.
    fn take(&mut self, rec: &mut Recording, i: usize, p: &mut Partial) {
        rec.recovery.messages += p.messages;
        rec.recovery.skipped_messages += p.skipped;
        if let Some(e) = &p.skip_error {
            self.damage
                .get_or_insert_with(|| format!("chunk {i}: a malformed message skipped: {e}"));
        }
        self.st.append(&mut p.state);
        self.fb.append(&mut p.feedback);
        self.tm.append(&mut p.timing);
        for (key, s) in std::mem::take(&mut p.ids) {
            let e = rec.ids.entry(key).or_default();
            e.count += s.count;
            e.bits += s.bits;
            e.crc_errors += s.crc_errors;
            e.foreign += s.foreign;
        }
        rec.events.append(&mut p.events);
        if p.summary.is_some() {
            rec.summary = p.summary.take();
        }
        if let Some(e) = p.error.take() {
            rec.recovery.damaged_chunks += 1;
            self.damage.get_or_insert_with(|| format!("chunk {i}: {e}"));
        }
    }
}

/// The end of a read: the file's state, the refusal of a file with no metadata, the
/// identity (recorded, or derived from `buf`'s hash and the first cycle's time).
fn finish(
    path: &Path,
    buf: &[u8],
    mut rec: Recording,
    end: FileEnd,
    damage: Option<String>,
    first_log_time_ns: Option<u64>,
) -> Result<Recording, ReadError> {
    // The file's own end comes first: a truncated tail is the usual story (a crash).
    let error = end.error.or(damage);
    rec.recovery.bytes_read = end.read_to.min(buf.len() as u64);
    rec.recovery.complete = end.complete && error.is_none();
    rec.recovery.error = error;
    if rec.metadata.is_empty() {
        match end.top_damage.as_ref().or(rec.recovery.error.as_ref()) {
            Some(e) if rec.recovery.damaged() => {
                return Err(ReadError::MetadataDamaged {
                    path: path.to_path_buf(),
                    why: e.clone(),
                })
            }
            _ => {
                return Err(ReadError::NotQuartet {
                    path: path.to_path_buf(),
                })
            }
        }
    }
    rec.identity = crate::RunIdentity::from_metadata(&rec.metadata).unwrap_or_else(|| {
        let sha = crate::identity::sha256_hex(buf);
        crate::RunIdentity::derive(&rec.metadata, &sha, first_log_time_ns)
    });
    Ok(rec)
}

/// Reads a recording from memory.
pub fn read_bytes(path: &Path, buf: &[u8], opts: ReadOptions) -> Result<Recording, ReadError> {
    let Prepared {
        mut rec,
        chunks,
        topics,
        wire,
        kt,
        offset,
        first,
        end,
    } = prepare(path, buf, opts, &mut |_| {})?;
    let total: u64 = chunks.iter().map(|(_, d)| d.len() as u64).sum();
    let done_bytes = AtomicU64::new(chunks.first().map_or(0, |c| c.1.len() as u64));
    let next = AtomicUsize::new(1);
    let workers = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .min(8);
    let bar = progress_of(opts, total);
    let mut parts: Vec<(usize, Partial)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                s.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some((h, d)) = chunks.get(i) else { break };
                        let mut p = Partial::new(wire, kt, offset);
                        p.chunk(h.clone(), d, &topics, opts.keep_frames);
                        done_bytes.fetch_add(d.len() as u64, Ordering::Relaxed);
                        out.push((i, p));
                    }
                    out
                })
            })
            .collect();
        while let Some(label) = bar.filter(|_| !handles.iter().all(|h| h.is_finished())) {
            progress_bar(label, done_bytes.load(Ordering::Relaxed), total);
            std::thread::sleep(Duration::from_millis(100));
        }
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("reader thread"))
            .collect()
    });
    if let Some(label) = bar {
        progress_bar(label, total, total);
        eprintln!();
    }
    parts.extend(first.map(|p| (0, p)));
    parts.sort_by_key(|(i, _)| *i);
    // Merge in file order; a damaged chunk keeps what it held before the damage, and the
    // chunks after it are read on.
    let mut m = Merge {
        damage: end.top_damage.clone(),
        ..Merge::default()
    };
    let mut whole = Vec::new();
    for (i, mut p) in parts {
        m.take(&mut rec, i, &mut p);
        whole.append(&mut p.cycles);
        rec.frames.append(&mut p.frames);
    }
    rec.cycles = join(m.st, m.fb, m.tm);
    if rec.cycles.is_empty() {
        rec.cycles = whole;
    } else {
        // Not written by quartet (one layout a recording), but read as it comes.
        rec.cycles.extend(whole);
        rec.cycles.sort_by_key(|c| c.k);
    }
    // In cycle order, received before sent within a cycle: the writer batches each
    // direction's frames apart (a stable sort; older recordings are in this order already).
    rec.frames.sort_by_key(|f| (f.k, f.dir));
    let first_time = rec.cycles.first().map(|c| c.log_time_ns);
    finish(path, buf, rec, end, m.damage, first_time)
}

/// What [`stream`] hands its caller chunk by chunk, in file order.
pub struct Batch<'a> {
    /// The recording's metadata (the same in every batch).
    pub metadata: &'a BTreeMap<String, String>,
    /// The cycles of the chunk, in order.
    pub cycles: &'a [Cycle],
    /// Its frames (with `keep_frames`), in cycle order, received before sent.
    pub frames: &'a [FrameRow],
}

/// Reads a recording chunk by chunk, memory-mapped, handing each chunk's cycles and frames
/// to `on` as they are decoded, so that memory stays that of one chunk whatever the
/// recording's length (a recording of the per-topic layouts of before 2026-12-18 is joined
/// whole and handed over at the end, as one batch). `on` may stop the read with an error of
/// its own (`Err(text)`: [`StreamError::Stopped`]). Returns the rest of the recording:
/// metadata, identity, events, summary, identifiers' statistics, what was recovered; its
/// `cycles` and `frames` are empty.
pub fn stream(
    path: &Path,
    opts: ReadOptions,
    on: &mut dyn FnMut(Batch) -> Result<(), String>,
) -> Result<Recording, StreamError> {
    let map = map(path)?;
    let buf: &[u8] = map.as_deref().unwrap_or(&[]);
    let Prepared {
        mut rec,
        chunks,
        topics,
        wire,
        kt,
        offset,
        first,
        end,
    } = prepare(path, buf, opts, &mut |chunk| {
        if let Some(map) = &map {
            forget_pages(map, buf, chunk);
        }
    })?;
    let mut m = Merge {
        damage: end.top_damage.clone(),
        ..Merge::default()
    };
    let mut first_time = None;
    let mut hand = |mut p: Partial, i: usize, m: &mut Merge, rec: &mut Recording| {
        m.take(rec, i, &mut p);
        p.frames.sort_by_key(|f| (f.k, f.dir));
        first_time = first_time.or(p.cycles.first().map(|c| c.log_time_ns));
        on(Batch {
            metadata: &rec.metadata,
            cycles: &p.cycles,
            frames: &p.frames,
        })
    };
    if let Some(p) = first {
        hand(p, 0, &mut m, &mut rec).map_err(StreamError::Stopped)?;
    }
    if let Some(map) = &map {
        let _ = map.advise(memmap2::Advice::Sequential);
    }
    // The chunks decoded by a few threads, chunk i by thread i mod n, each at most one chunk
    // ahead (a channel of one): memory stays that of a few chunks, and the caller takes them
    // in order.
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, 4);
    let total: u64 = chunks.iter().map(|(_, d)| d.len() as u64).sum();
    let bar = progress_of(opts, total);
    let mut done = chunks.first().map_or(0, |c| c.1.len() as u64);
    let stopped = std::thread::scope(|s| -> Result<(), String> {
        let mut rx = Vec::new();
        for w in 0..workers {
            let (tx, r) = std::sync::mpsc::sync_channel::<Partial>(1);
            rx.push(r);
            let (chunks, topics) = (&chunks, &topics);
            s.spawn(move || {
                for (h, d) in chunks.iter().skip(1 + w).step_by(workers) {
                    let mut p = Partial::new(wire, kt, offset);
                    p.chunk(h.clone(), d, topics, opts.keep_frames);
                    if tx.send(p).is_err() {
                        return; // the caller stopped
                    }
                }
            });
        }
        for i in 1..chunks.len() {
            let Ok(p) = rx[(i - 1) % workers].recv() else {
                break; // a decoding thread ended early: it panicked, which the scope reports
            };
            let r = hand(p, i, &mut m, &mut rec);
            done += chunks[i].1.len() as u64;
            if let Some(label) = bar.filter(|_| i % 16 == 0) {
                progress_bar(label, done, total);
            }
            if let Some(map) = &map {
                // The chunk and what follows it up to the next one (its message indexes,
                // which the first pass read), from a little before it: the pages reading it
                // mapped around its start, behind it too (the kernel's fault-around).
                let start = chunks[i].1.as_ptr() as usize - buf.as_ptr() as usize;
                let from = start.saturating_sub(FAULT_AROUND as usize);
                let to = chunks.get(i + 1).map_or(buf.len(), |(_, n)| {
                    n.as_ptr() as usize - buf.as_ptr() as usize
                });
                forget_pages(map, buf, &buf[from..to]);
            }
            r?;
        }
        Ok(())
    });
    if let Some(label) = bar {
        progress_bar(label, done, total);
        eprintln!();
    }
    stopped.map_err(StreamError::Stopped)?;
    let old = join(
        std::mem::take(&mut m.st),
        std::mem::take(&mut m.fb),
        std::mem::take(&mut m.tm),
    );
    if !old.is_empty() {
        first_time = first_time.or(old.first().map(|c| c.log_time_ns));
        on(Batch {
            metadata: &rec.metadata,
            cycles: &old,
            frames: &[],
        })
        .map_err(StreamError::Stopped)?;
    }
    Ok(finish(path, buf, rec, end, m.damage, first_time)?)
}

/// The whole pages of `chunk` (a slice of `map`, which `buf` is) out of this process's
/// memory once read: a streamed read's resident memory stays that of a chunk, not of the
/// file (the pages stay in the page cache, and come back from the file if read again).
fn forget_pages(map: &memmap2::Mmap, buf: &[u8], chunk: &[u8]) {
    const PAGE: usize = 4096;
    let start = chunk.as_ptr() as usize - buf.as_ptr() as usize;
    let first = start.div_ceil(PAGE) * PAGE;
    let end = (start + chunk.len()) / PAGE * PAGE;
    if end > first {
        // SAFETY: `map` is a read-only shared mapping of a file nobody modifies while it is
        // read (see `map`): MADV_DONTNEED only drops these pages from this process, and a
        // later read of them faults the same bytes back in from the file. No other advice
        // (which could zero a private mapping) is given.
        let _ = unsafe {
            map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, first, end - first)
        };
    }
}

/// Why a [`stream`] ended early.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The recording does not read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The caller stopped it.
    #[error("{0}")]
    Stopped(String),
}

/// Our channels among `rows`, their schemas' names looked up in `schemas`.
fn channels(rows: &[ChannelRow], schemas: &[(u16, String)]) -> BTreeMap<u16, Chan> {
    rows.iter()
        .filter_map(|(id, topic, encoding, schema)| {
            let name = schemas
                .iter()
                .find(|(sid, _)| sid == schema)
                .map(|(_, n)| n.as_str());
            Some((*id, chan_of(topic, encoding, name)?))
        })
        .collect()
}

/// The top-level records of the file with the offset after each, borrowing from it; a
/// record cut off by the end of the file ends the iteration with an error.
struct TopLevel<'a> {
    buf: &'a [u8],
    pos: usize,
}

/// A record that could not be read: where, why, and whether the records after it can be
/// (its length was intact, only its content was not).
#[derive(Debug)]
struct BadRecord {
    op: u8,
    why: String,
    resumable: bool,
}

impl<'a> Iterator for TopLevel<'a> {
    type Item = Result<(McapRecord<'a>, u64), BadRecord>;

    fn next(&mut self) -> Option<Self::Item> {
        let rest = &self.buf[self.pos..];
        if rest.is_empty() || rest == b"\x89MCAP0\r\n" {
            return None;
        }
        let cut = |why: String, op| {
            Some(Err(BadRecord {
                op,
                why,
                resumable: false,
            }))
        };
        if rest.len() < 9 {
            self.pos = self.buf.len();
            return cut(
                format!(
                    "the file ends inside a record header at byte {}",
                    self.buf.len()
                ),
                0,
            );
        }
        let op = rest[0];
        let len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes"));
        if rest.len() as u64 - 9 < len {
            let at = self.pos;
            self.pos = self.buf.len();
            let present = rest.len() - 9;
            // A length beyond the whole file is no record's: the header itself is garbage.
            let why = if len > self.buf.len() as u64 {
                format!(
                    "the file ends inside a record, or is damaged there (opcode {op:#04x} at byte {at} gives a length beyond the file, {present} bytes present)"
                )
            } else {
                format!(
                    "the file ends inside a record (opcode {op:#04x} at byte {at}, {len} bytes long, {present} present)"
                )
            };
            return cut(why, op);
        }
        let body = &rest[9..9 + len as usize];
        let at = self.pos;
        self.pos += 9 + len as usize;
        let parsed = crate::bounds::check(op, body)
            .and_then(|()| parse_record(op, body).map_err(|e| one_line(&e)));
        Some(parsed.map(|r| (r, self.pos as u64)).map_err(|e| BadRecord {
            op,
            why: format!("bad record at byte {at}: {e}"),
            resumable: true,
        }))
    }
}

/// Joins the three per-cycle streams by cycle number; a cycle missing a part (the tail of
/// a truncated file) is dropped.
fn join(st: Vec<(u64, u64, Cycle)>, fb: Vec<FeedbackRow>, tm: Vec<TimingRow>) -> Vec<Cycle> {
    let mut out = Vec::with_capacity(st.len());
    let (mut j, mut l) = (0, 0);
    for (k, _, mut c) in st {
        while j < fb.len() && fb[j].0 < k {
            j += 1;
        }
        while l < tm.len() && tm[l].0 < k {
            l += 1;
        }
        if j < fb.len() && fb[j].0 == k && l < tm.len() && tm[l].0 == k {
            c.fb_current = fb[j].1;
            c.fb_fresh = fb[j].2;
            c.fb_counts = fb[j].4;
            let t = tm[l];
            c.lateness_us = t.1;
            c.compute_us = t.2;
            c.overrun = t.3;
            // The feedback's ages: on `/drive/feedback` since 2026-12-15, on `/loop/timing`
            // before.
            c.age_us = fb[j].3.or(t.4).unwrap_or([f64::NAN; 4]);
            out.push(c);
        }
    }
    out
}

/// The progress bar's word, where one is asked for, stderr is a terminal and the recording
/// (`total` bytes of chunks) large enough to wait for.
fn progress_of(opts: ReadOptions, total: u64) -> Option<&'static str> {
    opts.progress
        .filter(|_| std::io::stderr().is_terminal() && total > 32 << 20)
}

fn progress_bar(label: &str, done: u64, total: u64) {
    let f = if total == 0 {
        1.0
    } else {
        done as f64 / total as f64
    };
    let w = 40;
    let n = (f * w as f64).round() as usize;
    eprint!(
        "\r{label} [{}{}] {:5.1} %  {:.0} of {:.0} MB",
        "#".repeat(n.min(w)),
        " ".repeat(w - n.min(w)),
        f * 100.0,
        done as f64 / 1e6,
        total as f64 / 1e6
    );
}
