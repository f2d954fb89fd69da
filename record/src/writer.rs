//! The MCAP recorder, on its own thread: channels plottable in Foxglove, a metadata record
//! with configuration, robot description and version, zstd chunks closed at least every
//! 250 ms so that a killed process loses at most that much (the rest stays readable by a
//! linear reader).
//!
//! One protobuf message a control cycle on `/control/state` (`quartet.Cycle`,
//! `proto/quartet.proto`, its FileDescriptorSet the schema): reference, estimate, torques,
//! h, sum channels, GPC cost, the four drives' feedback, the loop's timing and the frames
//! the cycle took and sent. The rare ones are JSON: `/events` (`foxglove.Log`) and
//! `/session/summary` (the daemon's totals, once at the end of a complete run). Frames that
//! no cycle record comes to hold (the ring dropped it) go to batches on `/can/rx` and
//! `/can/tx`, empty otherwise. Recordings of 2026-12-15 to 2026-12-18 have a
//! topic per kind and the frames in batches; before, JSON throughout; the reader reads all.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};
use mcap::{WriteOptions, Writer};

use prost::Message as _;

use crate::identity::RunIdentity;
use crate::messages::{self, Topic};
use crate::proto;
use crate::types::{Dir, FrameRecord, Record};

/// Frames waiting for their cycle's record: at most this many (the wire's own is ≈ 8 a
/// cycle at 1 Mbit/s and 1 kHz); beyond, the oldest go to a batch of their own.
const PENDING_FRAMES: usize = 256;

/// The metadata key of the offset of the log times (CLOCK_REALTIME ns) from the loop's
/// CLOCK_MONOTONIC (ns).
pub const MONOTONIC_OFFSET_KEY: &str = "monotonic_offset_ns";

/// The metadata key of [`RunInfo::torque_per_amp`].
pub const TORQUE_PER_AMP_KEY: &str = "torque_per_amp_nm_per_a";

/// The metadata key of [`RunInfo::period_s`].
pub const PERIOD_KEY: &str = "loop_period_s";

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

/// The channel id of each topic registered, in `Topic::ALL` order.
struct Channels([Option<u16>; 7]);

fn slot(t: Topic) -> usize {
    Topic::ALL
        .iter()
        .position(|x| *x == t)
        .expect("every topic")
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
    /// The drives' torque per ampere (N m/A at the joint: torque constant × gear ratio ×
    /// gear efficiency): what turns the recorded torques back into the commanded currents.
    pub torque_per_amp: f64,
    /// The control loop's period (s): what the recorded cycles are apart in the run's time.
    pub period_s: f64,
    /// What the drives reported at start-up (CiA 402: device type, identity, rated torque
    /// per drive, as TOML); empty for the native profile, which reports nothing.
    pub drives: &'a str,
    /// The trajectory file the run followed, as (format `toml` | `csv`, text); `None`: the
    /// built-in Fig. 7 trajectory.
    pub trajectory: Option<(&'a str, &'a str)>,
    /// Which run this is (into the metadata and the `/session/summary`).
    pub identity: &'a RunIdentity,
}

/// The configuration as the metadata's `config` holds it: the file's text as given, else
/// (none given) the effective configuration.
pub fn recorded_config<'a>(config_text: &'a str, effective_config: &'a str) -> &'a str {
    match config_text {
        "" => effective_config,
        text => text,
    }
}

/// A chunk is closed when its messages reach this many uncompressed bytes (or after 250 ms).
pub const CHUNK_BYTES: u64 = 256 * 1024;

/// The writer.
pub struct Recorder {
    w: Writer<BufWriter<File>>,
    /// Replacing an existing file: written to `.partial` beside it, renamed over it when
    /// complete, so that the old recording lives until the new one is whole.
    replace: Option<(std::path::PathBuf, std::path::PathBuf)>,
    ch: Channels,
    /// Schemas registered, by name.
    schemas: BTreeMap<&'static str, u16>,
    seq: u32,
    epoch_offset_ns: i128,
    last_flush: Instant,
    messages: u64,
    /// Messages in the file as of its last flush: what a failure after it leaves there.
    durable: u64,
    /// Uncompressed bytes put into the chunk under way.
    chunk_bytes: u64,
    /// The frames of the cycle under way, in the order it met them (bounded by
    /// [`PENDING_FRAMES`]).
    pending: Vec<FrameRecord>,
    /// Which run this is, for the summary.
    identity: RunIdentity,
}

impl Recorder {
    /// CLOCK_REALTIME − CLOCK_MONOTONIC of this recording (ns; its metadata
    /// `monotonic_offset_ns`): what its log times add to the loop's times.
    pub fn epoch_offset_ns(&self) -> i128 {
        self.epoch_offset_ns
    }

    /// Creates the file and registers schemas, channels and the metadata record. The file
    /// is created exclusively (`O_EXCL`): a file or a link already at `path` is refused,
    /// never overwritten or followed, so two runs given one name cannot both write it.
    /// With `replace` (the caller's choice to replace an existing recording) the new one is
    /// written to `path.partial`, itself created exclusively, and renamed over `path` at
    /// [`finish`]: the old recording lives until the new one is whole.
    ///
    /// [`finish`]: Recorder::finish
    pub fn create(path: &Path, run: &RunInfo, replace: bool) -> Result<Self, WriteError> {
        let replace =
            replace.then(|| (quartet_files::sibling(path, ".partial"), path.to_path_buf()));
        let target = replace.as_ref().map_or(path, |(part, _)| part.as_path());
        let f = quartet_files::create_new(target, "recording").map_err(WriteError::Create)?;
        let opts = WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // Chunks closed here (`flush_if_due`), never by the writer on its own: every
            // message before the last flush is in the file (`durable_messages`).
            .chunk_size(None)
            // Compressed in the recorder's thread: zstd's own workers (one per CPU unless
            // told) would be threads beside the control loop that nobody placed, for chunks
            // too small to gain from them.
            .compression_threads(0)
            // zstd's fastest level: less of the recorder's CPU beside the loop than its
            // default (3), for slightly larger files (docs/measurements.md).
            .compression_level(1)
            .profile("");
        let w = opts.create(BufWriter::new(f))?;
        let mut r = Recorder {
            w,
            replace,
            ch: Channels([None; 7]),
            schemas: BTreeMap::new(),
            seq: 0,
            epoch_offset_ns: 0,
            last_flush: Instant::now(),
            messages: 0,
            durable: 0,
            chunk_bytes: 0,
            pending: Vec::with_capacity(PENDING_FRAMES),
            identity: run.identity.clone(),
        };
        // Every channel first (ids 1..=5; a reader of a file cut short knows the channels of
        // its first chunk).
        for topic in Topic::RECORDED {
            r.channel(topic)?;
        }
        let mut meta = BTreeMap::new();
        meta.insert("version".to_string(), env!("CARGO_PKG_VERSION").to_string());
        meta.insert("controller".to_string(), run.controller.to_string());
        meta.insert(
            "config".to_string(),
            recorded_config(run.config_text, run.effective_config).to_string(),
        );
        meta.insert(
            "effective_config".to_string(),
            run.effective_config.to_string(),
        );
        meta.insert("robot".to_string(), run.robot_text.to_string());
        // Log times are CLOCK_REALTIME: this much after the loop's CLOCK_MONOTONIC.
        r.epoch_offset_ns = realtime_offset_ns();
        meta.insert(
            MONOTONIC_OFFSET_KEY.to_string(),
            r.epoch_offset_ns.to_string(),
        );
        // Shortest text that parses back to the same double.
        meta.insert(
            TORQUE_PER_AMP_KEY.to_string(),
            run.torque_per_amp.to_string(),
        );
        meta.insert(PERIOD_KEY.to_string(), run.period_s.to_string());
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
        run.identity.write_metadata(&mut meta);
        r.w.write_metadata(&Metadata {
            name: "quartet".into(),
            metadata: meta,
        })?;
        r.w.flush()?;
        Ok(r)
    }

    /// The channel of `topic`, registered (with its schema) on first use: every topic in
    /// [`Recorder::create`], before the first message.
    fn channel(&mut self, topic: Topic) -> Result<u16, WriteError> {
        if let Some(id) = self.ch.0[slot(topic)] {
            return Ok(id);
        }
        let s = proto::recording_schema(topic);
        let sid = match self.schemas.get(s.name) {
            Some(id) => *id,
            None => {
                let id = self.w.add_schema(s.name, s.encoding, &s.data)?;
                self.schemas.insert(s.name, id);
                id
            }
        };
        let id = self
            .w
            .add_channel(sid, topic.name(), s.message_encoding, &BTreeMap::new())?;
        self.ch.0[slot(topic)] = Some(id);
        Ok(id)
    }

    fn put(
        &mut self,
        channel: u16,
        t_mono_ns: u64,
        v: &impl serde::Serialize,
    ) -> Result<(), WriteError> {
        let data = serde_json::to_vec(v)?;
        self.put_bytes(channel, t_mono_ns, &data)
    }

    fn put_bytes(&mut self, channel: u16, t_mono_ns: u64, data: &[u8]) -> Result<(), WriteError> {
        let t = (t_mono_ns as i128 + self.epoch_offset_ns).max(0) as u64;
        self.seq = self.seq.wrapping_add(1);
        self.w.write_to_known_channel(
            &MessageHeader {
                channel_id: channel,
                sequence: self.seq,
                log_time: t,
                publish_time: t,
            },
            data,
        )?;
        self.messages += 1;
        self.chunk_bytes += data.len() as u64;
        if self.chunk_bytes >= CHUNK_BYTES {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the chunk under way and writes it to the file.
    fn flush(&mut self) -> Result<(), WriteError> {
        self.w.flush()?;
        self.last_flush = Instant::now();
        self.chunk_bytes = 0;
        self.durable = self.messages;
        Ok(())
    }

    /// Writes one record: a frame waits for its cycle's record, which is written with the
    /// frames in one message.
    pub fn write(&mut self, r: &Record) -> Result<(), WriteError> {
        match r {
            Record::Frame(f) => {
                if self.pending.len() >= PENDING_FRAMES {
                    self.write_pending()?;
                }
                self.pending.push(*f);
                Ok(())
            }
            Record::Cycle(c) => {
                // Frames of later cycles (none in the loop's order) wait on.
                let n = self.pending.partition_point(|f| f.k <= c.k);
                let data = proto::cycle_message(c, &self.pending[..n]).encode_to_vec();
                self.pending.drain(..n);
                let ch = self.channel(Topic::State)?;
                self.put_bytes(ch, c.t_ns, &data)
            }
            // The summary ends the run: frames no cycle came for before it.
            Record::Summary(_) => {
                self.write_pending()?;
                self.put_json(r)
            }
            Record::Event(_) => self.put_json(r),
        }
    }

    /// The JSON messages of a record (events and the summary).
    fn put_json(&mut self, r: &Record) -> Result<(), WriteError> {
        let mut result = Ok(());
        let epoch = self.epoch_offset_ns;
        let mut identity = matches!(r, Record::Summary(_)).then(|| Box::new(self.identity.clone()));
        messages::messages(r, epoch, &mut |topic, t_ns, mut v| {
            if let messages::Msg::Summary(s) = &mut v {
                s.identity = identity.take();
            }
            if result.is_ok() {
                result = self.channel(topic).and_then(|ch| self.put(ch, t_ns, &v));
            }
        });
        result
    }

    /// Writes the frames waiting for a cycle record as batches on `/can/rx` and `/can/tx`
    /// (the layout of 2026-12-15; each batch's log time its first frame's).
    fn write_pending(&mut self) -> Result<(), WriteError> {
        let frames = std::mem::take(&mut self.pending);
        for dir in [Dir::Rx, Dir::Tx] {
            let batch: Vec<proto::CanFrame> = frames
                .iter()
                .filter(|f| f.dir == dir)
                .map(proto::CanFrame::from)
                .collect();
            let Some(t_ns) = batch.first().map(|f| f.t_ns) else {
                continue;
            };
            let data = proto::CanFrames { frames: batch }.encode_to_vec();
            let ch = self.channel(Topic::of_frames(dir))?;
            self.put_bytes(ch, t_ns, &data)?;
        }
        self.pending = frames;
        self.pending.clear();
        Ok(())
    }

    /// A note on `/events` that is no transition (no `from`/`to`): an operator's request
    /// and its outcome, in cycle `k`.
    pub fn note(&mut self, t_ns: u64, k: u64, name: &str, text: &str) -> Result<(), WriteError> {
        let v = messages::note(t_ns, k, name, text, self.epoch_offset_ns);
        let ch = self.channel(Topic::Events)?;
        self.put(ch, t_ns, &v)
    }

    /// Closes the current chunk when 250 ms have passed since the last: a SIGKILL loses at
    /// most that much.
    pub fn tick(&mut self) -> Result<(), WriteError> {
        if self.last_flush.elapsed() >= Duration::from_millis(250) {
            self.flush()?;
        }
        Ok(())
    }

    /// Messages written so far (some may still be in the chunk under way).
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Messages the file holds for certain: those written by its last flush (a chunk cut
    /// short by a failure after it is lost, the messages before it read).
    pub fn durable_messages(&self) -> u64 {
        self.durable
    }

    /// Closes the file: the last chunk, the MCAP summary section (indexes, statistics) and
    /// the footer. `dropped` (records the ring dropped) is passed through to the stats.
    pub fn finish(mut self, dropped: u64) -> Result<RecorderStats, WriteError> {
        self.write_pending()?;
        self.w.finish()?;
        if let Some((part, path)) = &self.replace {
            std::fs::rename(part, path).map_err(|cause| WriteError::Replace {
                part: part.clone(),
                path: path.clone(),
                cause,
            })?;
        }
        Ok(RecorderStats {
            messages: self.messages,
            dropped,
            failure: None,
        })
    }
}

/// Why a recording could not be written (the cause carried, as the OS or MCAP said it).
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The file cannot be created (it exists, or the OS refused): the file
    /// (`….partial` when it is to replace one) and why.
    #[error(transparent)]
    Create(quartet_files::FileError),
    /// Writing failed (a full disk, a device gone): the MCAP writer's error and every
    /// cause under it ("…: File too large"), in the message itself.
    #[error("{}", chain(.0))]
    Mcap(mcap::McapError),
    /// A record could not be serialised.
    #[error("{0}")]
    Json(serde_json::Error),
    /// The finished `.partial` could not take the old recording's place.
    #[error("cannot move {} over {}: {cause}", part.display(), path.display())]
    Replace {
        /// The finished file.
        part: std::path::PathBuf,
        /// The recording it replaces.
        path: std::path::PathBuf,
        /// What the OS said.
        cause: std::io::Error,
    },
}

impl From<mcap::McapError> for WriteError {
    fn from(e: mcap::McapError) -> Self {
        WriteError::Mcap(e)
    }
}

impl From<serde_json::Error> for WriteError {
    fn from(e: serde_json::Error) -> Self {
        WriteError::Json(e)
    }
}

/// An error and its causes, "outer: inner: …" (the causes are in the message, not behind
/// `source()`, so that a chain printed again does not repeat them).
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

/// CLOCK_REALTIME − CLOCK_MONOTONIC (ns): a monotonic reading between two realtime ones,
/// the tightest bracket of a few (a first reading can take long: a page of the vDSO
/// faulted in, a preemption; one at its face value was 172 µs off in the VM of the vcan
/// suite against the kernel's receive timestamps).
pub fn realtime_offset_ns() -> i128 {
    let mut best = (u64::MAX, 0i128);
    for _ in 0..8 {
        let r1 = now_ns(libc::CLOCK_REALTIME);
        let m = quartet_rt::clock::monotonic_ns();
        let r2 = now_ns(libc::CLOCK_REALTIME);
        let width = r2.saturating_sub(r1);
        if width < best.0 {
            best = (width, (r1 as i128 + r2 as i128) / 2 - m as i128);
        }
    }
    best.1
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
