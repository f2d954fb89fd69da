//! The MCAP recorder, on its own thread: channels plottable in Foxglove, a metadata record
//! with configuration, robot description and version, zstd chunks closed at least every
//! 250 ms so that a killed process loses at most that much (the rest stays readable by a
//! linear reader).
//!
//! The per-cycle topics are protobuf (`proto/quartet.proto`, its FileDescriptorSet the
//! schema): `/can/rx`, `/can/tx` (every frame, batched by [`BATCH_CYCLES`] cycles),
//! `/drive/feedback` (per cycle, four drives), `/control/state` (reference, estimate,
//! errors, u, h, sum channels, GPC cost), `/loop/timing` (lateness, compute time). The rare
//! ones are JSON: `/events` (`foxglove.Log`) and `/session/summary` (the daemon's totals,
//! once at the end of a complete run). Recordings before 2026-12-15 are JSON throughout;
//! the reader reads both.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};
use mcap::{WriteOptions, Writer};

use prost::Message as _;

use crate::messages::{self, Topic};
use crate::proto::{self, BATCH_CYCLES};
use crate::types::{Dir, Record};

/// A frame batch is written at the latest when it holds this many frames (its bound; the
/// wire's own is ≈ 8 frames a cycle at 1 Mbit/s and 1 kHz).
const BATCH_FRAMES: usize = 256;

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

/// The channel id of each topic, in `Topic::ALL` order.
struct Channels([u16; 7]);

impl Channels {
    fn of(&self, t: Topic) -> u16 {
        self.0[Topic::ALL
            .iter()
            .position(|x| *x == t)
            .expect("every topic")]
    }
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
    /// The frames of the batch being gathered, received and sent.
    batch: [Vec<proto::CanFrame>; 2],
}

impl Recorder {
    /// Creates the file and registers schemas, channels and the metadata record. An existing
    /// file at `path` (the caller's choice to replace it) stays untouched until the new
    /// recording is finished: it is written to `path.partial` and renamed at [`finish`].
    ///
    /// [`finish`]: Recorder::finish
    pub fn create(path: &Path, run: &RunInfo) -> Result<Self, WriteError> {
        let replace = path.exists().then(|| {
            let mut part = path.as_os_str().to_owned();
            part.push(".partial");
            (std::path::PathBuf::from(part), path.to_path_buf())
        });
        let target = replace.as_ref().map_or(path, |(part, _)| part.as_path());
        let f = File::create(target).map_err(|cause| WriteError::Create {
            path: target.to_path_buf(),
            cause,
        })?;
        let opts = WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(256 * 1024))
            .profile("");
        let mut w = opts.create(BufWriter::new(f))?;
        // The topics and their schemas as `messages` lays them out (channel ids 1..=7 in
        // `Topic::ALL` order; the two frame topics share a schema).
        let none = BTreeMap::new();
        let mut schema_ids: BTreeMap<&str, u16> = BTreeMap::new();
        let mut ids = [0u16; 7];
        for (slot, topic) in ids.iter_mut().zip(Topic::ALL) {
            let s = proto::channel_schema(topic);
            let sid = match schema_ids.get(s.name) {
                Some(id) => *id,
                None => {
                    let id = w.add_schema(s.name, s.encoding, &s.data)?;
                    schema_ids.insert(s.name, id);
                    id
                }
            };
            *slot = w.add_channel(sid, topic.name(), s.message_encoding, &none)?;
        }
        let ch = Channels(ids);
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
            batch: [Vec::new(), Vec::new()],
        })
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
        Ok(())
    }

    /// Writes one record (a frame joins its direction's batch, written when the batch
    /// spans [`BATCH_CYCLES`] cycles, at [`Recorder::tick`]'s chunk close and at the end).
    pub fn write(&mut self, r: &Record) -> Result<(), WriteError> {
        match r {
            Record::Frame(f) => {
                let d = f.dir as usize;
                let full = self.batch[d].len() >= BATCH_FRAMES
                    || self.batch[d]
                        .first()
                        .is_some_and(|first| f.k >= first.k + BATCH_CYCLES);
                if full {
                    self.write_batch(f.dir)?;
                }
                self.batch[d].push(proto::CanFrame::from(f));
                Ok(())
            }
            Record::Cycle(c) => {
                for (topic, data) in proto::encoded_cycle(c) {
                    self.put_bytes(self.ch.of(topic), c.t_ns, &data)?;
                }
                Ok(())
            }
            // The summary ends the run: the last batches before it.
            Record::Summary(_) => {
                self.write_batches()?;
                self.put_json(r)
            }
            Record::Event(_) => self.put_json(r),
        }
    }

    /// The JSON messages of a record (events and the summary).
    fn put_json(&mut self, r: &Record) -> Result<(), WriteError> {
        let mut result = Ok(());
        let epoch = self.epoch_offset_ns;
        messages::messages(r, epoch, &mut |topic, t_ns, v| {
            if result.is_ok() {
                result = self.put(self.ch.of(topic), t_ns, &v);
            }
        });
        result
    }

    /// Writes the batch of one direction, if any; its log time is its first frame's.
    fn write_batch(&mut self, dir: Dir) -> Result<(), WriteError> {
        let frames = std::mem::take(&mut self.batch[dir as usize]);
        let Some(t_ns) = frames.first().map(|f| f.t_ns) else {
            return Ok(());
        };
        let data = proto::CanFrames { frames }.encode_to_vec();
        self.put_bytes(self.ch.of(Topic::of_frames(dir)), t_ns, &data)
    }

    fn write_batches(&mut self) -> Result<(), WriteError> {
        self.write_batch(Dir::Rx)?;
        self.write_batch(Dir::Tx)
    }

    /// A note on `/events` that is no transition (no `from`/`to`): an operator's request
    /// and its outcome, in cycle `k`.
    pub fn note(&mut self, t_ns: u64, k: u64, name: &str, text: &str) -> Result<(), WriteError> {
        let v = messages::note(t_ns, k, name, text, self.epoch_offset_ns);
        self.put(self.ch.of(Topic::Events), t_ns, &v)
    }

    /// Closes the current chunk when 250 ms have passed since the last: a SIGKILL loses at
    /// most that much.
    pub fn tick(&mut self) -> Result<(), WriteError> {
        if self.last_flush.elapsed() >= Duration::from_millis(250) {
            self.write_batches()?;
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
    pub fn finish(mut self, dropped: u64) -> Result<RecorderStats, WriteError> {
        self.write_batches()?;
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
    /// The file cannot be created.
    #[error("cannot create recording {}: {cause}", path.display())]
    Create {
        /// The file (`….partial` when it is to replace one).
        path: std::path::PathBuf,
        /// What the OS said.
        cause: std::io::Error,
    },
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

fn now_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
