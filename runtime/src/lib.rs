//! The daemon's runtime: the per-cycle bridge between the drives and the controller
//! ([`bridge`]), the lifecycle as a pure state machine ([`supervisor`]) and its triggers'
//! helpers ([`safety`]), the real-time loop with
//! deadline monitoring ([`rt`]), the session that runs it beside the recorder thread
//! ([`session`]), the configuration ([`config`]) and deterministic replay of a recording
//! ([`replay`]).
#![deny(missing_docs)]

pub mod bridge;
pub mod config;
pub mod drive;
pub mod live;
pub mod operator;
pub mod replay;
pub mod rt;
pub mod safety;
pub mod session;
pub mod spsc;
pub mod supervisor;
