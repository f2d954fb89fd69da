//! Host real time, shared by the daemon's loop, the emulated drives and `quartet doctor`:
//! the clock every time is taken on ([`clock`]), SIGINT/SIGTERM as a stop ([`signal`]), real-time scheduling when permitted ([`sched`]), absolute-time sleeps on CLOCK_MONOTONIC,
//! an allocation-free latency histogram ([`histogram`]), and the bare SCHED_FIFO timer loop
//! that measures what a host can hold at all ([`timer`]) — the floor every real-time figure
//! of quartet is reported against.
#![deny(missing_docs)]

pub mod clock;
pub mod histogram;
pub mod host;
pub mod sched;
pub mod signal;
pub mod timer;

pub use histogram::Histogram;
pub use sched::{make_realtime, sleep_until, wait_until, RtRequest};
