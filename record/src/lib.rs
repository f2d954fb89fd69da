//! What a quartet recording holds, in one place: the fixed-size records the control thread
//! hands to the recorder ([`types`]), the lifecycle states and reasons they carry
//! ([`state`]), the MCAP writer with its topics and schemas ([`writer`]), and the tolerant
//! reader that `quartet analyze`, `quartet replay` and the tests use ([`read`]).
//!
//! Topics: `/can/rx`, `/can/tx` (every frame, in batches of up to 10 cycles),
//! `/drive/feedback` (per cycle, four drives), `/control/state`, `/loop/timing` — protobuf,
//! `proto/quartet.proto` ([`proto`]) — and `/events` (`foxglove.Log`), `/session/summary` —
//! JSON ([`messages`]). Recordings before 2026-12-15 are JSON throughout; the reader reads
//! both.
#![deny(missing_docs)]

mod bounds;
pub mod messages;
pub mod proto;
pub mod read;
pub mod state;
pub mod types;
pub mod writer;

pub use state::{Reason, SafetyState};
pub use types::{BridgeStats, CycleRecord, Dir, EventRecord, FrameRecord, Record, SummaryRecord};
pub use writer::{Recorder, RecorderStats, RunInfo};
