//! The daemon's runtime: the per-cycle bridge between the drives and the controller
//! ([`bridge`]), the lifecycle as a pure state machine ([`supervisor`]), where a cycle's
//! safe-stop triggers are decided ([`triggers`]) and their helpers ([`safety`]), the real-time loop with
//! deadline monitoring ([`rt`]), the session that runs it beside the recorder thread
//! ([`session`]), the configuration ([`config`]) and deterministic replay of a recording
//! ([`replay`]).
#![deny(missing_docs)]

/// One line on stderr, never a panic: a closed stderr (`quartet demo 2>&1 | head -1`) must not
/// take the recorder thread, and with it the recording, down.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

pub mod bridge;
pub mod config;
pub mod config_reference;
pub mod controllers;
pub mod drive;
pub mod identity;
pub mod live;
pub mod operator;
pub mod recorder;
pub mod replay;
pub mod rt;
pub mod safety;
pub mod session;
pub mod spsc;
pub mod supervisor;
pub mod triggers;
