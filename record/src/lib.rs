//! What a quartet recording holds, in one place: the fixed-size records the control thread
//! hands to the recorder ([`types`]), the lifecycle states and reasons they carry
//! ([`state`]), the MCAP writer with its topics and schemas ([`writer`]), and the tolerant
//! reader that `quartet analyze`, `quartet replay` and the tests use ([`read`]).
//!
//! Topics: `/can/rx`, `/can/tx` (every frame), `/drive/feedback` (per cycle, four drives),
//! `/control/state`, `/loop/timing`, `/events` (`foxglove.Log`), `/session/summary`.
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
