//! CANopen SDO, expedited transfers (CiA 301 §7.2.4.3): the client's requests on COB-ID
//! 0x600 + node, the server's responses on 0x580 + node, and the abort codes with their
//! meanings (CiA 301 table 22). Expedited transfers carry up to 4 bytes, which is every
//! object the CiA 402 profile configures; segmented and block transfers are refused with
//! an error that says so. Real-time safe (no allocation), though SDO is for start-up.

/// COB-ID base of client → server frames (plus the node id).
pub const REQUEST_BASE: u16 = 0x600;
/// COB-ID base of server → client frames (plus the node id).
pub const RESPONSE_BASE: u16 = 0x580;

/// An object dictionary address.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Address {
    /// Index (e.g. 0x6060).
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
}

impl std::fmt::Display for Address {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "0x{:04X}:{:02X}", self.index, self.sub)
    }
}

/// An expedited value: 1 to 4 bytes, little-endian as on the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Value {
    bytes: [u8; 4],
    len: u8,
}

impl Value {
    /// The low `len` (1..=4) bytes of `v`.
    pub fn new(v: u32, len: u8) -> Self {
        assert!((1..=4).contains(&len), "expedited values are 1..4 bytes");
        Value {
            bytes: v.to_le_bytes(),
            len,
        }
        .masked()
    }

    fn masked(mut self) -> Self {
        for b in &mut self.bytes[self.len as usize..] {
            *b = 0;
        }
        self
    }

    /// UNSIGNED8 / INTEGER8.
    pub fn u8(v: u8) -> Self {
        Self::new(v as u32, 1)
    }
    /// UNSIGNED16 / INTEGER16.
    pub fn u16(v: u16) -> Self {
        Self::new(v as u32, 2)
    }
    /// UNSIGNED32 / INTEGER32.
    pub fn u32(v: u32) -> Self {
        Self::new(v, 4)
    }
    /// INTEGER8.
    pub fn i8(v: i8) -> Self {
        Self::new(v as u8 as u32, 1)
    }
    /// INTEGER16.
    pub fn i16(v: i16) -> Self {
        Self::new(v as u16 as u32, 2)
    }

    /// Length in bytes.
    pub fn len(&self) -> u8 {
        self.len
    }

    /// Never empty (kept for the clippy convention).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The value zero-extended.
    pub fn as_u32(&self) -> u32 {
        u32::from_le_bytes(self.bytes)
    }

    /// The value sign-extended from its length.
    pub fn as_i32(&self) -> i32 {
        let shift = 32 - 8 * self.len as u32;
        ((self.as_u32() << shift) as i32) >> shift
    }
}

/// A client → server frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// Initiate download, expedited, size indicated: write `value` at `at`.
    Download {
        /// Where.
        at: Address,
        /// What.
        value: Value,
    },
    /// Initiate upload: read `at`.
    Upload {
        /// Where.
        at: Address,
    },
    /// The client aborts the transfer.
    Abort {
        /// Where.
        at: Address,
        /// Why.
        code: AbortCode,
    },
}

/// A server → client frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Response {
    /// Initiate download response: the value was written.
    Downloaded {
        /// Where.
        at: Address,
    },
    /// Initiate upload response, expedited: the value read.
    Uploaded {
        /// Where.
        at: Address,
        /// What.
        value: Value,
    },
    /// The server refused (or gave up on) the transfer.
    Abort {
        /// Where.
        at: Address,
        /// Why.
        code: AbortCode,
    },
}

/// A frame that is not an expedited transfer this module speaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SdoError {
    /// SDO frames are always 8 bytes.
    #[error("an SDO frame has 8 bytes, this one {0}")]
    Length(usize),
    /// A command specifier this side does not send or expect.
    #[error("SDO command byte 0x{0:02X}: not an expedited request/response or abort")]
    Command(u8),
    /// A segmented (or block) transfer, for values over 4 bytes.
    #[error(
        "SDO command byte 0x{0:02X}: segmented transfer (values over 4 bytes) not implemented"
    )]
    Segmented(u8),
}

fn address(d: &[u8]) -> Address {
    Address {
        index: u16::from_le_bytes([d[1], d[2]]),
        sub: d[3],
    }
}

impl Address {
    /// The index and sub-index an 8-byte SDO frame names (bytes 1–3), whatever its command.
    pub fn of(frame: &[u8; 8]) -> Address {
        address(frame)
    }
}

fn frame(cmd: u8, at: Address, data: [u8; 4]) -> [u8; 8] {
    let i = at.index.to_le_bytes();
    [cmd, i[0], i[1], at.sub, data[0], data[1], data[2], data[3]]
}

/// The command byte of an expedited transfer with size indicated: `base` | n << 2 | e | s,
/// n the number of bytes that do not carry data.
fn expedited(base: u8, len: u8) -> u8 {
    base | ((4 - len) << 2) | 0b11
}

/// The value of an expedited frame (e = 1; s = 1 gives its size, else all 4 bytes).
fn expedited_value(d: &[u8]) -> Value {
    let len = if d[0] & 1 == 1 {
        4 - ((d[0] >> 2) & 0b11)
    } else {
        4
    };
    Value {
        bytes: [d[4], d[5], d[6], d[7]],
        len,
    }
    .masked()
}

impl Request {
    /// The 8 data bytes.
    pub fn encode(&self) -> [u8; 8] {
        match *self {
            Request::Download { at, value } => frame(expedited(0x20, value.len), at, value.bytes),
            Request::Upload { at } => frame(0x40, at, [0; 4]),
            Request::Abort { at, code } => frame(0x80, at, code.0.to_le_bytes()),
        }
    }

    /// Reads a request (the server's side).
    pub fn decode(d: &[u8]) -> Result<Self, SdoError> {
        if d.len() != 8 {
            return Err(SdoError::Length(d.len()));
        }
        let at = address(d);
        match d[0] >> 5 {
            1 if d[0] & 0b10 != 0 => Ok(Request::Download {
                at,
                value: expedited_value(d),
            }),
            1 => Err(SdoError::Segmented(d[0])),
            2 => Ok(Request::Upload { at }),
            4 => Ok(Request::Abort {
                at,
                code: AbortCode(u32::from_le_bytes([d[4], d[5], d[6], d[7]])),
            }),
            _ => Err(SdoError::Command(d[0])),
        }
    }
}

impl Response {
    /// Is this the answer to `req`? The command specifier must be the one that answers it
    /// (a download's is "downloaded", an upload's "uploaded"; an abort answers either) and
    /// the index and sub-index its own. An expedited transfer has no toggle bit (only a
    /// segmented one does, which this module does not speak): an answer of a transfer
    /// before, or a frame of another client, does not pass as this one's.
    pub fn answers(&self, req: &Request) -> bool {
        match (req, self) {
            (Request::Download { at, .. }, Response::Downloaded { at: a })
            | (Request::Upload { at }, Response::Uploaded { at: a, .. })
            | (Request::Download { at, .. }, Response::Abort { at: a, .. })
            | (Request::Upload { at }, Response::Abort { at: a, .. }) => a == at,
            _ => false,
        }
    }

    /// The 8 data bytes.
    pub fn encode(&self) -> [u8; 8] {
        match *self {
            Response::Downloaded { at } => frame(0x60, at, [0; 4]),
            Response::Uploaded { at, value } => frame(expedited(0x40, value.len), at, value.bytes),
            Response::Abort { at, code } => frame(0x80, at, code.0.to_le_bytes()),
        }
    }

    /// Reads a response (the client's side).
    pub fn decode(d: &[u8]) -> Result<Self, SdoError> {
        if d.len() != 8 {
            return Err(SdoError::Length(d.len()));
        }
        let at = address(d);
        match d[0] >> 5 {
            3 => Ok(Response::Downloaded { at }),
            2 if d[0] & 0b10 != 0 => Ok(Response::Uploaded {
                at,
                value: expedited_value(d),
            }),
            2 => Err(SdoError::Segmented(d[0])),
            4 => Ok(Response::Abort {
                at,
                code: AbortCode(u32::from_le_bytes([d[4], d[5], d[6], d[7]])),
            }),
            _ => Err(SdoError::Command(d[0])),
        }
    }
}

/// A device's objects as the SDO server ([`serve`]) reaches them: an upload reads one, a
/// download writes one, each answered with the value or the abort code that says why not.
pub trait ObjectServer {
    /// Reads the object at `at`.
    fn upload(&mut self, at: Address) -> Result<Value, AbortCode>;
    /// Writes `value` to the object at `at`.
    fn download(&mut self, at: Address, value: Value) -> Result<(), AbortCode>;
}

/// The server's side of one SDO request (the data of a frame on [`REQUEST_BASE`] + node):
/// the response to send on [`RESPONSE_BASE`] + node, or `None` for a client's abort (which
/// has no answer). A request this module does not speak (a segmented download, an unknown
/// command, a frame of another length) is aborted with 0x05040001 at the address its bytes
/// name, as far as it has them.
pub fn serve(server: &mut (impl ObjectServer + ?Sized), data: &[u8]) -> Option<Response> {
    Some(match Request::decode(data) {
        Ok(Request::Upload { at }) => match server.upload(at) {
            Ok(value) => Response::Uploaded { at, value },
            Err(code) => Response::Abort { at, code },
        },
        Ok(Request::Download { at, value }) => match server.download(at, value) {
            Ok(()) => Response::Downloaded { at },
            Err(code) => Response::Abort { at, code },
        },
        Ok(Request::Abort { .. }) => return None,
        Err(_) => {
            let byte = |i: usize| data.get(i).copied().unwrap_or(0);
            Response::Abort {
                at: Address {
                    index: u16::from_le_bytes([byte(1), byte(2)]),
                    sub: byte(3),
                },
                code: AbortCode::COMMAND,
            }
        }
    })
}

/// An SDO abort code (CiA 301 table 22).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct AbortCode(pub u32);

impl AbortCode {
    /// SDO protocol timed out.
    pub const TIMEOUT: Self = Self(0x0504_0000);
    /// Client/server command specifier not valid or unknown.
    pub const COMMAND: Self = Self(0x0504_0001);
    /// Attempt to read a write only object.
    pub const WRITE_ONLY: Self = Self(0x0601_0001);
    /// Attempt to write a read only object.
    pub const READ_ONLY: Self = Self(0x0601_0002);
    /// Object does not exist in the object dictionary.
    pub const NO_OBJECT: Self = Self(0x0602_0000);
    /// Object cannot be mapped to the PDO.
    pub const NOT_MAPPABLE: Self = Self(0x0604_0041);
    /// The number and length of the objects to be mapped would exceed the PDO length.
    pub const PDO_TOO_LONG: Self = Self(0x0604_0042);
    /// General parameter incompatibility.
    pub const INCOMPATIBLE: Self = Self(0x0604_0043);
    /// Data type does not match, length of service parameter does not match.
    pub const LENGTH: Self = Self(0x0607_0010);
    /// Sub-index does not exist.
    pub const NO_SUB: Self = Self(0x0609_0011);
    /// Invalid value for parameter (download only).
    pub const INVALID_VALUE: Self = Self(0x0609_0030);
    /// Value of parameter written too high.
    pub const TOO_HIGH: Self = Self(0x0609_0031);
    /// Value of parameter written too low.
    pub const TOO_LOW: Self = Self(0x0609_0032);
    /// General error.
    pub const GENERAL: Self = Self(0x0800_0000);
    /// Data cannot be transferred or stored because of the present device state.
    pub const DEVICE_STATE: Self = Self(0x0800_0022);

    /// What the code means, as CiA 301 words it.
    pub fn meaning(self) -> &'static str {
        match self.0 {
            0x0503_0000 => "toggle bit not alternated",
            0x0504_0000 => "SDO protocol timed out",
            0x0504_0001 => "client/server command specifier not valid or unknown",
            0x0504_0002 => "invalid block size",
            0x0504_0003 => "invalid sequence number",
            0x0504_0004 => "CRC error (block mode)",
            0x0504_0005 => "out of memory",
            0x0601_0000 => "unsupported access to an object",
            0x0601_0001 => "attempt to read a write only object",
            0x0601_0002 => "attempt to write a read only object",
            0x0602_0000 => "object does not exist in the object dictionary",
            0x0604_0041 => "object cannot be mapped to the PDO",
            0x0604_0042 => {
                "the number and length of the objects to be mapped would exceed the PDO length"
            }
            0x0604_0043 => "general parameter incompatibility",
            0x0604_0047 => "general internal incompatibility in the device",
            0x0606_0000 => "access failed due to a hardware error",
            0x0607_0010 => "data type does not match, length of service parameter does not match",
            0x0607_0012 => "data type does not match, length of service parameter too high",
            0x0607_0013 => "data type does not match, length of service parameter too low",
            0x0609_0011 => "sub-index does not exist",
            0x0609_0030 => "invalid value for parameter",
            0x0609_0031 => "value of parameter written too high",
            0x0609_0032 => "value of parameter written too low",
            0x0609_0036 => "maximum value is less than minimum value",
            0x060A_0023 => "resource not available: SDO connection",
            0x0800_0000 => "general error",
            0x0800_0020 => "data cannot be transferred or stored to the application",
            0x0800_0021 => "data cannot be transferred or stored because of local control",
            0x0800_0022 => {
                "data cannot be transferred or stored because of the present device state"
            }
            0x0800_0023 => {
                "object dictionary dynamic generation failed or no object dictionary present"
            }
            0x0800_0024 => "no data available",
            _ => "unknown abort code",
        }
    }
}

impl std::error::Error for AbortCode {}

impl std::fmt::Display for AbortCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "0x{:08X} ({})", self.0, self.meaning())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODES: Address = Address {
        index: 0x6060,
        sub: 0,
    };

    /// Frames as CiA 301 lays them out, written down by hand.
    #[test]
    fn frames_as_cia_301_lays_them_out() {
        // Write 0x6060:00 (modes of operation, INTEGER8) = 10 (CST): ccs 1, n 3, e 1, s 1.
        let w = Request::Download {
            at: MODES,
            value: Value::i8(10),
        };
        assert_eq!(w.encode(), [0x2F, 0x60, 0x60, 0x00, 0x0A, 0, 0, 0]);
        // 0x1017:00 (producer heartbeat, UNSIGNED16) = 100 ms: n 2.
        let hb = Request::Download {
            at: Address {
                index: 0x1017,
                sub: 0,
            },
            value: Value::u16(100),
        };
        assert_eq!(hb.encode(), [0x2B, 0x17, 0x10, 0x00, 0x64, 0x00, 0, 0]);
        // 0x1400:01 (RPDO1 COB-ID, UNSIGNED32) = 0x200: n 0.
        let cob = Request::Download {
            at: Address {
                index: 0x1400,
                sub: 1,
            },
            value: Value::u32(0x200),
        };
        assert_eq!(
            cob.encode(),
            [0x23, 0x00, 0x14, 0x01, 0x00, 0x02, 0x00, 0x00]
        );
        // Read 0x1000:00 (device type) and its answer: 0x00020192, a CiA 402 servo drive.
        let r = Request::Upload {
            at: Address {
                index: 0x1000,
                sub: 0,
            },
        };
        assert_eq!(r.encode(), [0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0]);
        let a = Response::decode(&[0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00]).unwrap();
        assert_eq!(
            a,
            Response::Uploaded {
                at: Address {
                    index: 0x1000,
                    sub: 0
                },
                value: Value::u32(0x0002_0192)
            }
        );
        assert_eq!(
            Response::decode(&[0x60, 0x60, 0x60, 0x00, 0, 0, 0, 0]).unwrap(),
            Response::Downloaded { at: MODES }
        );
        // Abort "object does not exist" for 0x2000:00.
        let ab = Response::decode(&[0x80, 0x00, 0x20, 0x00, 0x00, 0x00, 0x02, 0x06]).unwrap();
        let Response::Abort { at, code } = ab else {
            panic!("{ab:?}")
        };
        assert_eq!(
            (at.to_string(), code),
            ("0x2000:00".into(), AbortCode::NO_OBJECT)
        );
        assert_eq!(
            code.to_string(),
            "0x06020000 (object does not exist in the object dictionary)"
        );
    }

    #[test]
    fn every_request_and_response_round_trips() {
        let at = Address {
            index: 0x60C2,
            sub: 1,
        };
        for value in [
            Value::u8(1),
            Value::i16(-2),
            Value::new(0x00AB_CDEF, 3),
            Value::u32(u32::MAX),
        ] {
            for r in [Request::Download { at, value }, Request::Upload { at }] {
                assert_eq!(Request::decode(&r.encode()), Ok(r));
            }
            let r = Response::Uploaded { at, value };
            assert_eq!(Response::decode(&r.encode()), Ok(r));
        }
        let r = Request::Abort {
            at,
            code: AbortCode::TIMEOUT,
        };
        assert_eq!(Request::decode(&r.encode()), Ok(r));
        assert_eq!(Value::i16(-2).as_i32(), -2);
        assert_eq!(Value::i16(-2).as_u32(), 0xFFFE);
        assert_eq!(
            Value::new(0x1234_5678, 2).as_u32(),
            0x5678,
            "only the low bytes"
        );
    }

    #[test]
    fn what_this_module_does_not_speak_is_named() {
        assert_eq!(Request::decode(&[0x2F, 0, 0]), Err(SdoError::Length(3)));
        // Initiate download without e (segmented), initiate upload response without e.
        assert_eq!(
            Request::decode(&[0x21, 0x08, 0x10, 0, 20, 0, 0, 0]),
            Err(SdoError::Segmented(0x21))
        );
        assert_eq!(
            Response::decode(&[0x41, 0x08, 0x10, 0, 20, 0, 0, 0])
                .unwrap_err()
                .to_string(),
            "SDO command byte 0x41: segmented transfer (values over 4 bytes) not implemented"
        );
        assert_eq!(
            Request::decode(&[0xC0, 0, 0, 0, 0, 0, 0, 0]),
            Err(SdoError::Command(0xC0)),
            "block upload"
        );
        assert_eq!(AbortCode(0x1234).meaning(), "unknown abort code");
    }

    #[test]
    fn an_answer_is_matched_to_its_request_by_specifier_index_and_sub_index() {
        let at = Address {
            index: 0x6060,
            sub: 0,
        };
        let other = Address {
            index: 0x6061,
            sub: 0,
        };
        let write = Request::Download {
            at,
            value: Value::i8(10),
        };
        let read = Request::Upload { at };
        let abort = |at| Response::Abort {
            at,
            code: AbortCode::NO_OBJECT,
        };
        assert!(Response::Downloaded { at }.answers(&write));
        assert!(abort(at).answers(&write) && abort(at).answers(&read));
        assert!(Response::Uploaded {
            at,
            value: Value::i8(10)
        }
        .answers(&read));
        // The right address, the wrong specifier: an upload's answer is not a write's.
        assert!(!Response::Uploaded {
            at,
            value: Value::i8(10)
        }
        .answers(&write));
        assert!(!Response::Downloaded { at }.answers(&read));
        // The right specifier, another object or sub-index.
        assert!(!Response::Downloaded { at: other }.answers(&write));
        assert!(!abort(other).answers(&read));
        let sub1 = Address {
            index: 0x6060,
            sub: 1,
        };
        assert!(!Response::Uploaded {
            at: sub1,
            value: Value::i8(10)
        }
        .answers(&read));
    }

    /// A one-object server: 0x6060 (INTEGER8, rw) holding what was last written.
    struct Modes(i8);

    impl ObjectServer for Modes {
        fn upload(&mut self, at: Address) -> Result<Value, AbortCode> {
            match at == MODES {
                true => Ok(Value::i8(self.0)),
                false => Err(AbortCode::NO_OBJECT),
            }
        }
        fn download(&mut self, at: Address, value: Value) -> Result<(), AbortCode> {
            if at != MODES {
                return Err(AbortCode::NO_OBJECT);
            }
            self.0 = value.as_i32() as i8;
            Ok(())
        }
    }

    #[test]
    fn the_server_answers_each_request_with_its_own_response() {
        let mut s = Modes(0);
        let w = Request::Download {
            at: MODES,
            value: Value::i8(10),
        };
        assert_eq!(
            serve(&mut s, &w.encode()),
            Some(Response::Downloaded { at: MODES })
        );
        assert_eq!(s.0, 10);
        let r = Request::Upload { at: MODES };
        assert_eq!(
            serve(&mut s, &r.encode()),
            Some(Response::Uploaded {
                at: MODES,
                value: Value::i8(10)
            })
        );
        let other = Address {
            index: 0x6061,
            sub: 0,
        };
        assert_eq!(
            serve(&mut s, &Request::Upload { at: other }.encode()),
            Some(Response::Abort {
                at: other,
                code: AbortCode::NO_OBJECT
            })
        );
        // A client's abort has no answer; a segmented download and a short frame are
        // aborted with "command specifier not valid" at the address they name.
        let abort = Request::Abort {
            at: MODES,
            code: AbortCode::GENERAL,
        };
        assert_eq!(serve(&mut s, &abort.encode()), None);
        assert_eq!(
            serve(&mut s, &[0x21, 0x60, 0x60, 0x00, 8, 0, 0, 0]),
            Some(Response::Abort {
                at: MODES,
                code: AbortCode::COMMAND
            })
        );
        assert_eq!(
            serve(&mut s, &[0x40, 0x60]),
            Some(Response::Abort {
                at: Address {
                    index: 0x0060,
                    sub: 0
                },
                code: AbortCode::COMMAND
            })
        );
    }
}
