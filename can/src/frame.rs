//! The CAN frame value type shared by codec and transports, and candump's `ID#HEX` notation.

use std::fmt;
use std::str::FromStr;

/// A classical CAN data or remote frame: small, `Copy`, checked at construction.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug, Default)]
pub struct CanFrame {
    id: u32,
    extended: bool,
    remote: bool,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A data frame with an 11-bit identifier.
    pub fn new(id: u32, data: &[u8]) -> Result<Self, FrameError> {
        if id > 0x7FF {
            return Err(FrameError::IdTooLarge { id, bits: 11 });
        }
        Self::build(id, false, false, data)
    }

    /// A data frame with a 29-bit identifier.
    pub fn new_extended(id: u32, data: &[u8]) -> Result<Self, FrameError> {
        if id > 0x1FFF_FFFF {
            return Err(FrameError::IdTooLarge { id, bits: 29 });
        }
        Self::build(id, true, false, data)
    }

    /// A remote (RTR) frame requesting `len` bytes.
    pub fn new_remote(id: u32, extended: bool, len: u8) -> Result<Self, FrameError> {
        let max = if extended { 0x1FFF_FFFF } else { 0x7FF };
        if id > max {
            return Err(FrameError::IdTooLarge {
                id,
                bits: if extended { 29 } else { 11 },
            });
        }
        if len > 8 {
            return Err(FrameError::TooLong { len: len as usize });
        }
        Ok(Self {
            id,
            extended,
            remote: true,
            len,
            data: [0; 8],
        })
    }

    fn build(id: u32, extended: bool, remote: bool, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > 8 {
            return Err(FrameError::TooLong { len: data.len() });
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            extended,
            remote,
            len: data.len() as u8,
            data: d,
        })
    }

    /// A standard data frame from parts known to be valid: for the codecs quartet-dbc
    /// generates, not for frames from outside ([`CanFrame::new`] checks those). Panics on an
    /// identifier above 0x7FF or more than 8 bytes, which the generator rules out.
    #[doc(hidden)]
    pub fn from_std(id: u16, data: &[u8]) -> Self {
        Self::new(id as u32, data).expect("generated messages have 11-bit IDs and <= 8 bytes")
    }

    /// The identifier (11 or 29 bits).
    pub fn id(&self) -> u32 {
        self.id
    }

    /// The identifier if this is a standard (11-bit) data frame.
    pub fn std_id(&self) -> Option<u16> {
        (!self.extended && !self.remote).then_some(self.id as u16)
    }

    /// 29-bit identifier?
    pub fn is_extended(&self) -> bool {
        self.extended
    }

    /// Remote transmission request?
    pub fn is_remote(&self) -> bool {
        self.remote
    }

    /// The data bytes (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..self.len as usize]
        }
    }

    /// Data length code.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// No data bytes?
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// candump/cansend notation: `123#DEADBEEF`, `1234ABCD#00` (extended), `123#R` (remote).
impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.extended {
            write!(f, "{:08X}#", self.id)?;
        } else {
            write!(f, "{:03X}#", self.id)?;
        }
        if self.remote {
            write!(f, "R")?;
            if self.len > 0 {
                write!(f, "{}", self.len)?;
            }
            return Ok(());
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl FromStr for CanFrame {
    type Err = FrameError;

    fn from_str(s: &str) -> Result<Self, FrameError> {
        let malformed = |why| FrameError::Malformed { why };
        let s = s.trim();
        let (id_txt, data_txt) = s
            .split_once('#')
            .ok_or(malformed("no '#' between ID and data"))?;
        if id_txt.is_empty() || !id_txt.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(malformed("the ID is not hexadecimal"));
        }
        let extended = match id_txt.len() {
            1..=3 => false,
            8 => true,
            _ => {
                return Err(malformed(
                    "the ID has 3 hex digits (standard) or 8 (extended)",
                ))
            }
        };
        let id =
            u32::from_str_radix(id_txt, 16).map_err(|_| malformed("the ID is not hexadecimal"))?;
        if let Some(rest) = data_txt.strip_prefix(['R', 'r']) {
            let len = match rest {
                "" => 0,
                d if d.len() == 1 && d.as_bytes()[0].is_ascii_digit() => d.parse().unwrap_or(0),
                _ => return Err(malformed("a remote frame is ID#R or ID#R<len>")),
            };
            return CanFrame::new_remote(id, extended, len);
        }
        if data_txt.starts_with('#') {
            return Err(malformed("CAN FD frames (ID##...) are not supported"));
        }
        let hex: Vec<u8> = data_txt.bytes().filter(|&b| b != b'.').collect();
        if !hex.len().is_multiple_of(2) {
            return Err(malformed("odd number of hex digits in the data"));
        }
        if hex.len() > 16 {
            return Err(FrameError::TooLong { len: hex.len() / 2 });
        }
        let mut data = [0u8; 8];
        for (i, pair) in hex.chunks(2).enumerate() {
            let txt =
                std::str::from_utf8(pair).map_err(|_| malformed("the data is not hexadecimal"))?;
            data[i] = u8::from_str_radix(txt, 16)
                .map_err(|_| malformed("the data is not hexadecimal"))?;
        }
        let data = &data[..hex.len() / 2];
        if extended {
            CanFrame::new_extended(id, data)
        } else {
            CanFrame::new(id, data)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candump_notation_round_trips() {
        for txt in [
            "100#0011223344556677",
            "7FF#",
            "1ABCDEF0#01",
            "123#R",
            "123#R4",
            "010#A1B2C3",
        ] {
            let f: CanFrame = txt.parse().unwrap();
            assert_eq!(f.to_string(), txt);
        }
        let f: CanFrame = "181#11.22.33".parse().unwrap();
        assert_eq!(f.data(), &[0x11, 0x22, 0x33]);
        assert_eq!(f.id(), 0x181);
        assert!(!f.is_extended());
    }

    #[test]
    fn malformed_notation_is_rejected_with_a_reason() {
        for (txt, why) in [
            ("100", "no '#'"),
            ("10G#00", "not hexadecimal"),
            ("100#0", "odd number"),
            ("100#zz", "not hexadecimal"),
            ("12345#00", "3 hex digits"),
            ("100##0011", "CAN FD"),
        ] {
            let e = txt.parse::<CanFrame>().unwrap_err();
            assert!(e.to_string().contains(why), "{txt}: {e}");
        }
        assert_eq!(
            "100#000102030405060708".parse::<CanFrame>(),
            Err(FrameError::TooLong { len: 9 })
        );
        assert_eq!(
            "800#00".parse::<CanFrame>(),
            Err(FrameError::IdTooLarge {
                id: 0x800,
                bits: 11
            })
        );
    }
}

/// Why a frame could not be built or parsed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// More than 8 data bytes for a classical CAN frame.
    #[error("{len} data bytes: a classical CAN frame carries at most 8")]
    TooLong {
        /// Bytes given.
        len: usize,
    },
    /// Identifier beyond 11 (standard) or 29 (extended) bits.
    #[error("CAN ID {id:#x} does not fit in {bits} bits")]
    IdTooLarge {
        /// Identifier given.
        id: u32,
        /// 11 or 29.
        bits: u8,
    },
    /// Text that is not candump's `ID#HEX` notation.
    #[error(
        "malformed frame: {why} (expected candump notation ID#HEX, e.g. 100#0011223344556677)"
    )]
    Malformed {
        /// What is wrong.
        why: &'static str,
    },
}
