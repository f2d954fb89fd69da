//! Errors of the wire crate. Hot-path errors are `Copy` and hold no `String`.

/// Why a frame could not be decoded into a typed message.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// No message of quartet.dbc has this identifier.
    #[error("unknown CAN ID {id:#05x}: not in quartet.dbc")]
    UnknownId {
        /// The identifier received.
        id: u32,
    },
    /// The payload has a different length than the DBC's DLC.
    #[error("{message} ({id:#05x}) needs {expected} data bytes, got {actual}")]
    WrongLength {
        /// Message name.
        message: &'static str,
        /// Identifier.
        id: u16,
        /// DLC in the DBC.
        expected: usize,
        /// Bytes received.
        actual: usize,
    },
    /// The CRC byte does not match the CRC computed over identifier and payload.
    #[error(
        "bad CRC in {message} ({id:#05x}): computed {expected:#04x}, frame carries {actual:#04x}"
    )]
    BadCrc {
        /// Message name.
        message: &'static str,
        /// Identifier.
        id: u16,
        /// CRC computed over the frame.
        expected: u8,
        /// CRC carried by the frame.
        actual: u8,
    },
    /// A signal's raw value is outside the range the DBC declares.
    #[error("{message}.{signal}: raw value {raw} is outside the range in quartet.dbc")]
    OutOfRange {
        /// Message name.
        message: &'static str,
        /// Signal name.
        signal: &'static str,
        /// Raw value received.
        raw: i64,
    },
}

/// Why a value could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// The physical value is outside [min, max] (or not a number).
    #[error("{signal} = {value} is out of range [{min}, {max}]")]
    OutOfRange {
        /// Signal name.
        signal: &'static str,
        /// The value given.
        value: f64,
        /// Smallest valid value.
        min: f64,
        /// Largest valid value.
        max: f64,
    },
    /// An indexed accessor was called with a node that has no such signal.
    #[error("no signal {signal}{node}: nodes are 1..4")]
    NoSuchNode {
        /// Signal base name.
        signal: &'static str,
        /// Node given.
        node: u8,
    },
    /// A signal needed to build the frame was not given.
    #[error("missing signal {signal}")]
    MissingSignal {
        /// Signal name.
        signal: &'static str,
    },
}
