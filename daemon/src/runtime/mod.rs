//! The daemon's runtime: the per-cycle bridge, the real-time loop with deadline monitoring,
//! the safety state machine, the MCAP recorder, and the orchestration of `run` and `demo`.

pub mod bridge;
pub mod config;
pub mod histogram;
pub mod record;
pub mod recorder;
pub mod rt;
pub mod safety;
pub mod session;
pub mod spsc;
