//! CAN transports behind one small trait: SocketCAN ([`socketcan`]), an embedded
//! in-process bus ([`embedded`]) on which the whole system runs in one process on any
//! machine, and the playback of a recording's frames ([`replay`]).

pub mod embedded;
pub mod replay;
pub mod socketcan;

use std::time::Duration;

use crate::frame::CanFrame;

/// Where a receive timestamp was taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TimestampSource {
    /// By the kernel when the frame arrived at the socket (SO_TIMESTAMPNS).
    Kernel,
    /// By the transport itself (the embedded bus stamps a frame when it is sent, since it
    /// delivers instantly).
    Local,
}

/// A receive timestamp, always on `CLOCK_MONOTONIC` so that it can be compared with the
/// control loop's clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Timestamp {
    /// Nanoseconds on CLOCK_MONOTONIC.
    pub monotonic_ns: u64,
    /// Who took it.
    pub source: TimestampSource,
}

/// A received frame with its timestamp.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct RxFrame {
    /// The frame as it came off the bus.
    pub frame: CanFrame,
    /// When it arrived.
    pub timestamp: Timestamp,
}

/// Bus-state events, from SocketCAN error frames (or injected on the embedded bus).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BusEvent {
    /// The controller went bus-off: it no longer takes part in traffic.
    BusOff,
    /// The controller was restarted after bus-off.
    Restarted,
    /// Error counters reached the warning level.
    ErrorWarning,
    /// Error counters reached error-passive.
    ErrorPassive,
    /// Back to error-active.
    ErrorActive,
    /// A receive or transmit buffer of the controller overflowed.
    BufferOverflow,
    /// Nobody acknowledged a frame we sent (no other node on the bus, or wiring).
    NoAck,
    /// Arbitration lost (informational).
    LostArbitration,
    /// A protocol violation (stuff, form, CRC, bit error) was seen on the bus.
    ProtocolViolation,
    /// The transceiver reported a wiring problem.
    TransceiverError,
    /// Transmission timed out.
    TxTimeout,
    /// Any other error frame.
    Other,
}

/// What `recv` delivers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Received {
    /// A data or remote frame.
    Frame(RxFrame),
    /// A bus-state event (error frame).
    Event(BusEvent, Timestamp),
}

/// An acceptance filter: a frame passes when `frame_id & mask == id & mask` (and, when
/// `extended` is given, the frame's format matches).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Filter {
    /// Identifier to compare.
    pub id: u32,
    /// Bits that must match.
    pub mask: u32,
}

impl Filter {
    /// Exactly one standard identifier.
    pub const fn exact(id: u16) -> Self {
        Filter {
            id: id as u32,
            mask: 0x7FF,
        }
    }

    /// Does `frame` pass?
    pub fn matches(&self, frame: &CanFrame) -> bool {
        frame.id() & self.mask == self.id & self.mask
    }
}

/// Errors on the hot path: `Copy`, no allocation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TransportError {
    /// The transmit queue is full; the frame was not sent (never blocks to wait).
    #[error("transmit queue full: frame dropped")]
    TxQueueFull,
    /// The interface went down.
    #[error("the CAN interface is down")]
    InterfaceDown,
    /// More filters than the transport supports.
    #[error("at most {max} receive filters are supported")]
    TooManyFilters {
        /// The limit.
        max: usize,
    },
    /// Any other OS error.
    #[error("CAN socket error: {}", std::io::Error::from_raw_os_error(*errno))]
    Os {
        /// errno.
        errno: i32,
    },
}

/// The one seam to the bus: SocketCAN, the embedded bus and replay all implement it.
pub trait Bus: Send {
    /// Sends one frame without blocking.
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError>;

    /// Receives the next frame or event, waiting at most `timeout`; `Duration::ZERO` makes
    /// it non-blocking. `Ok(None)` means nothing arrived in time.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, TransportError>;

    /// Accepts only frames that pass one of `filters` (all frames when empty). Bus events
    /// are always delivered.
    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), TransportError>;

    /// A human-readable name (`vcan0`, `embedded:plant`).
    fn name(&self) -> &str;

    /// Frames that reached this end but were dropped unread because its receive queue was
    /// full, since it was opened: the kernel's socket queue for SocketCAN (`SO_RXQ_OVFL`,
    /// known when the next frame is read), the lapped ring for the embedded bus. What a
    /// reader too slow for its bus loses, and would otherwise see only as a gap (a drive's
    /// missing answer, a command's counter jump). 0 where nothing can be dropped.
    fn rx_dropped(&self) -> u64 {
        0
    }

    /// Sends `frame` now and every `period` from the kernel's clock (SocketCAN's broadcast
    /// manager) until [`Bus::stop_cyclic`] or the bus is dropped; one such frame at a time
    /// (a second call replaces the first). Not real-time safe: called before a loop starts.
    fn start_cyclic(&mut self, frame: &CanFrame, period: Duration) -> Result<(), CyclicError> {
        let _ = (frame, period);
        Err(CyclicError::NotSupported {
            bus: self.name().to_string(),
        })
    }

    /// Stops what [`Bus::start_cyclic`] started (nothing when nothing runs).
    fn stop_cyclic(&mut self) {}
}

/// Why a bus cannot send a frame on the kernel's clock.
#[derive(Debug, thiserror::Error)]
pub enum CyclicError {
    /// The transport has no kernel behind it (the embedded bus, a replay).
    #[error("{bus} has no kernel to send frames on its clock")]
    NotSupported {
        /// The bus's name.
        bus: String,
    },
    /// The kernel has no broadcast manager (module `can-bcm`).
    #[error("this kernel has no SocketCAN broadcast manager (CAN_BCM: {cause}); load it with: modprobe can-bcm")]
    NoBroadcastManager {
        /// The OS error (said once, in the message).
        cause: std::io::Error,
    },
    /// The broadcast manager refused the job.
    #[error("SocketCAN's broadcast manager refused the cyclic frame on {bus}: {cause}")]
    Refused {
        /// The bus's name.
        bus: String,
        /// The OS error.
        cause: std::io::Error,
    },
}
