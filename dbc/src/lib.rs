//! The quartet wire protocol.
//!
//! `quartet.dbc` is the single source of truth; `build.rs` turns it into the typed codec in
//! this crate ([`CurrentCommand`], [`DriveFeedback`], [`DriveHeartbeat`], [`DriveEmergency`],
//! [`DriveControl`], [`decode`]) and the metadata table [`MESSAGES`]. Around it: end-to-end
//! protection ([`e2e`]), bus-load arithmetic ([`busload`]) and encoder-count unwrapping
//! ([`unwrap`]); the frames and their transports are quartet-can's. The CiA 402 profile's frames are
//! generated from `cia402.dbc` into [`cia402`], and quartet's fault codes as CiA 402 emergency
//! codes ([`emcy`]); CANopen itself (SDO, the drive state machine, the master's start-up) is
//! quartet-canopen's.
//!
//! ```
//! use quartet_dbc::{decode, CurrentCommand, Message};
//! let mut cmd = CurrentCommand::new();
//! cmd.set_current_setpoint1_a(1.25)?.set_current_setpoint4_a(-0.5)?;
//! let frame = cmd.seal(3);
//! match decode(frame.id() as u16, frame.data())? {
//!     Message::CurrentCommand(c) => assert_eq!(c.current_setpoint1_a(), 1.25),
//!     _ => unreachable!(),
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod busload;
pub mod e2e;
pub mod emcy;
mod error;
pub mod meta;
pub mod unwrap;

pub use error::{DecodeError, EncodeError};
pub use meta::{message_by_id, message_by_name, MessageDef, Protocol, SignalDef};
/// The frame the codecs read and write (quartet-can's).
pub use quartet_can::{CanFrame, FrameError};

/// The native protocol, quartet.dbc.
pub const QUARTET: Protocol = Protocol {
    dbc: "quartet.dbc",
    messages: &MESSAGES,
    bitrate: BITRATE,
};

/// The width (bits) of the drives' wrapping encoder counter on the native wire: the
/// `EncoderCounts` signal of `DriveFeedback1..4`.
pub fn encoder_counts_bits() -> u32 {
    message_by_name("DriveFeedback1")
        .and_then(|m| m.signal("EncoderCounts"))
        .map_or(20, |s| s.size)
}

/// The text of quartet.dbc this crate was generated from.
pub const DBC_TEXT: &str = include_str!("../quartet.dbc");

#[allow(clippy::all, missing_docs)]
mod generated {
    use crate::meta::{MessageDef, SignalDef};
    use crate::{CanFrame, DecodeError, EncodeError};
    include!(concat!(env!("OUT_DIR"), "/quartet_codec.rs"));
}
pub use generated::*;

/// The CiA 402 profile's frames, generated from `cia402.dbc` (NMT, SYNC, the shared RPDO
/// `TargetTorques`, per drive its TPDO, EMCY, heartbeat and expedited SDO frames); the
/// CANopen protocol written by hand (SDO, the drive state machine) is quartet-canopen's.
pub mod cia402 {
    /// The text of cia402.dbc this module was generated from.
    pub const DBC_TEXT: &str = include_str!("../cia402.dbc");

    #[allow(clippy::all, missing_docs)]
    mod generated {
        use crate::meta::{MessageDef, SignalDef};
        use crate::{CanFrame, DecodeError, EncodeError};
        include!(concat!(env!("OUT_DIR"), "/cia402_codec.rs"));
    }
    pub use generated::*;

    /// The CiA 402 profile, cia402.dbc.
    pub const PROTOCOL: crate::Protocol = crate::Protocol {
        dbc: "cia402.dbc",
        messages: &MESSAGES,
        bitrate: BITRATE,
    };
}
