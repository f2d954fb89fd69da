//! What a quartet recording holds, in one place: the fixed-size records the control thread
//! hands to the recorder ([`types`]), the lifecycle states and reasons they carry
//! ([`state`]), the MCAP writer with its topics and schemas ([`writer`]), and the tolerant
//! reader that `quartet analyze`, `quartet replay` and the tests use ([`read`]), and which
//! run a recording is ([`identity`]).
//!
//! Topics: `/control/state`, one `quartet.Cycle` a cycle with its drives, timing and frames
//! (protobuf, `proto/quartet.proto`, [`proto`]); `/events` (`foxglove.Log`) and
//! `/session/summary` (JSON, [`messages`]); `/can/rx`, `/can/tx` for frames no cycle record
//! came to hold. Recordings of 2026-12-15 to 2026-12-18 have a protobuf topic per kind (the
//! live view's layout still), those before JSON throughout; the reader reads all three.
#![deny(missing_docs)]

mod bounds;
pub mod columns;
pub mod identity;
pub mod messages;
pub mod proto;
pub mod read;
pub mod state;
pub mod types;
pub mod writer;

pub use identity::{CampaignTag, RunIdentity};
pub use state::{Reason, SafetyState};
pub use types::{
    BridgeStats, ControllerSpans, CycleRecord, Dir, EventRecord, FrameRecord, Record, SummaryRecord,
};
pub use writer::{realtime_offset_ns, Recorder, RecorderStats, RunInfo};
