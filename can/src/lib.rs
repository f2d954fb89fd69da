//! CAN frames ([`CanFrame`], with candump's `ID#HEX` notation) and the transports behind one
//! small trait ([`transport::Bus`]): SocketCAN ([`transport::socketcan`]: error frames as
//! bus events with their cause, kernel receive stamps, the broadcast manager's cyclic
//! frames) and an embedded in-process bus ([`transport::embedded`]) on which the whole
//! system runs in one process on any machine. What the frames mean is the codecs' business
//! (quartet-dbc); when they are received is taken on quartet-rt's clock.
//!
//! ```
//! use quartet_can::transport::embedded::EmbeddedBus;
//! use quartet_can::transport::Bus;
//! use quartet_can::CanFrame;
//! use std::time::Duration;
//!
//! let bus = EmbeddedBus::new(64);
//! let (mut a, mut b) = (bus.node("a"), bus.node("b"));
//! a.send(&"123#DEADBEEF".parse::<CanFrame>()?)?;
//! let got = b.recv(Duration::from_millis(10))?;
//! assert!(matches!(got, Some(quartet_can::transport::Received::Frame(rx)) if rx.frame.data() == [0xDE, 0xAD, 0xBE, 0xEF]));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod frame;
pub mod transport;

pub use frame::{CanFrame, FrameError};

// The unit tests count allocations where a path must make none (the SocketCAN transport's
// decoding of error frames).
#[cfg(test)]
#[global_allocator]
static ALLOC: quartet_testkit::alloc::Counting = quartet_testkit::alloc::Counting;
