//! Message and signal metadata generated from the DBC, and the generic bit-level codec that
//! both the typed messages and the metadata-driven encoder/decoder use.
//!
//! Signals are Intel (little-endian) bit fields: bit `start_bit` of the payload, read as a
//! little-endian integer, is the signal's least significant bit. The generator rejects other
//! layouts, so this is the whole of the bit arithmetic.

use crate::error::{DecodeError, EncodeError};
use crate::CanFrame;

/// One signal of a message, as written in the DBC.
#[derive(Debug, PartialEq)]
pub struct SignalDef {
    /// Signal name.
    pub name: &'static str,
    /// Position of the least significant bit in the payload.
    pub start_bit: u32,
    /// Width in bits.
    pub size: u32,
    /// Two's complement raw value?
    pub signed: bool,
    /// physical = raw × factor + offset.
    pub factor: f64,
    /// physical = raw × factor + offset.
    pub offset: f64,
    /// Smallest valid physical value.
    pub min: f64,
    /// Largest valid physical value.
    pub max: f64,
    /// Physical unit.
    pub unit: &'static str,
    /// `CM_` comment.
    pub comment: &'static str,
    /// Value table (`VAL_`), sorted by raw value.
    pub values: &'static [(i64, &'static str)],
    /// Receiving nodes.
    pub receivers: &'static [&'static str],
}

/// One message of the DBC.
#[derive(Debug, PartialEq)]
pub struct MessageDef {
    /// Message name.
    pub name: &'static str,
    /// 11-bit identifier.
    pub id: u16,
    /// Data length in bytes.
    pub dlc: usize,
    /// `GenMsgCycleTime` (ms) of a cyclic message.
    pub cycle_time_ms: Option<u32>,
    /// Sending node.
    pub transmitter: &'static str,
    /// `CM_` comment.
    pub comment: &'static str,
    /// Signals in DBC order.
    pub signals: &'static [SignalDef],
    /// Byte that carries the CRC-8.
    pub crc_byte: Option<usize>,
    /// Index in `signals` of the alive counter.
    pub counter: Option<usize>,
}

/// The payload as a little-endian word (bytes beyond 8 ignored, missing ones zero).
#[inline]
fn load(data: &[u8]) -> u64 {
    if let Some(b) = data.first_chunk::<8>() {
        return u64::from_le_bytes(*b);
    }
    let mut b = [0u8; 8];
    b[..data.len()].copy_from_slice(data);
    u64::from_le_bytes(b)
}

fn store(data: &mut [u8], word: u64) {
    let b = word.to_le_bytes();
    let n = data.len().min(8);
    data[..n].copy_from_slice(&b[..n]);
}

impl SignalDef {
    fn mask(&self) -> u64 {
        if self.size >= 64 {
            u64::MAX
        } else {
            (1u64 << self.size) - 1
        }
    }

    /// Smallest and largest raw value the bit field can hold.
    pub fn raw_limits(&self) -> (i64, i64) {
        if self.signed {
            (-(1i64 << (self.size - 1)), (1i64 << (self.size - 1)) - 1)
        } else if self.size >= 63 {
            (0, i64::MAX)
        } else {
            (0, (1i64 << self.size) - 1)
        }
    }

    /// The bit field as stored, without sign extension.
    #[inline]
    pub fn raw_bits(&self, data: &[u8]) -> u64 {
        (load(data) >> self.start_bit) & self.mask()
    }

    /// The raw value, sign-extended for signed signals.
    #[inline]
    pub fn raw(&self, data: &[u8]) -> i64 {
        self.raw_of_word(load(data))
    }

    /// [`raw`](Self::raw) from the payload already loaded as a little-endian word.
    #[inline]
    fn raw_of_word(&self, word: u64) -> i64 {
        let bits = (word >> self.start_bit) & self.mask();
        if self.signed && self.size < 64 && bits >> (self.size - 1) & 1 == 1 {
            (bits | !self.mask()) as i64
        } else {
            bits as i64
        }
    }

    /// Physical value: raw × factor + offset.
    #[inline]
    pub fn phys(&self, data: &[u8]) -> f64 {
        self.raw(data) as f64 * self.factor + self.offset
    }

    /// Physical value of a raw value.
    #[inline]
    pub fn raw_to_phys(&self, raw: i64) -> f64 {
        raw as f64 * self.factor + self.offset
    }

    /// Is a raw value inside [min, max] (with a tolerance of a millionth of a step for
    /// the decimal factors that binary floating point cannot represent exactly)?
    pub fn raw_in_range(&self, raw: i64) -> bool {
        let (lo, hi) = self.raw_limits();
        if raw < lo || raw > hi {
            return false;
        }
        if self.min == 0.0 && self.max == 0.0 {
            return true; // DBC convention: [0|0] means "no range given"
        }
        let phys = self.raw_to_phys(raw);
        let tol = self.factor.abs() * 1e-6;
        phys >= self.min - tol && phys <= self.max + tol
    }

    /// Writes a raw value into the bit field (truncated to the field width).
    #[inline]
    pub fn write_raw(&self, data: &mut [u8], raw: i64) {
        let word = load(data);
        let mask = self.mask() << self.start_bit;
        let word = (word & !mask) | (((raw as u64) & self.mask()) << self.start_bit);
        store(data, word);
    }

    /// Raw value for a physical value: rounded to the nearest step (half away from zero),
    /// rejected when outside [min, max] or the bit field.
    pub fn phys_to_raw(&self, value: f64) -> Result<i64, EncodeError> {
        let err = EncodeError::OutOfRange {
            signal: self.name,
            value,
            min: self.min,
            max: self.max,
        };
        if !value.is_finite() {
            return Err(err);
        }
        let raw = ((value - self.offset) / self.factor).round();
        if raw < i64::MIN as f64 || raw > i64::MAX as f64 || !self.raw_in_range(raw as i64) {
            return Err(err);
        }
        Ok(raw as i64)
    }

    /// Encodes a physical value into the payload; on error the payload is unchanged.
    pub fn encode(&self, data: &mut [u8], value: f64) -> Result<(), EncodeError> {
        let raw = self.phys_to_raw(value)?;
        self.write_raw(data, raw);
        Ok(())
    }

    /// Label of a raw value in the signal's value table.
    pub fn label(&self, raw: i64) -> Option<&'static str> {
        self.values.iter().find(|(k, _)| *k == raw).map(|(_, v)| *v)
    }

    /// Is this the E2E CRC or alive-counter signal?
    pub fn is_e2e(&self) -> bool {
        self.name == "Crc" || self.name == "AliveCounter"
    }
}

impl MessageDef {
    /// Checks the CRC (when the message has one) and that every signal is in range.
    /// `data` must already have the right length. Real-time safe.
    pub fn validate(&self, data: &[u8]) -> Result<(), DecodeError> {
        if let Some(cb) = self.crc_byte {
            let expected = crate::e2e::frame_crc(self.id, data, cb);
            if data[cb] != expected {
                return Err(DecodeError::BadCrc {
                    message: self.name,
                    id: self.id,
                    expected,
                    actual: data[cb],
                });
            }
        }
        let word = load(data);
        for s in self.signals {
            let raw = s.raw_of_word(word);
            if !s.raw_in_range(raw) {
                return Err(DecodeError::OutOfRange {
                    message: self.name,
                    signal: s.name,
                    raw,
                });
            }
        }
        Ok(())
    }

    /// Does the carried CRC match? `None` for a message without CRC or a payload of the
    /// wrong length.
    pub fn crc_ok(&self, data: &[u8]) -> Option<bool> {
        let cb = self.crc_byte?;
        (data.len() == self.dlc).then(|| data[cb] == crate::e2e::frame_crc(self.id, data, cb))
    }

    /// The signal called `name`.
    pub fn signal(&self, name: &str) -> Option<&'static SignalDef> {
        self.signals.iter().find(|s| s.name == name)
    }

    /// The alive counter signal.
    pub fn counter_signal(&self) -> Option<&'static SignalDef> {
        self.counter.map(|i| &self.signals[i])
    }

    /// Builds a frame from physical values. `value_of` gives each signal's physical value;
    /// the alive counter may be left out (then `counter` is used) and the CRC is always
    /// computed unless `value_of` gives one, which is then written as it is (to build frames
    /// with a deliberately wrong CRC).
    pub fn encode_with(
        &self,
        mut value_of: impl FnMut(&SignalDef) -> Option<f64>,
        counter: u8,
    ) -> Result<CanFrame, EncodeError> {
        let mut data = [0u8; 8];
        let payload = &mut data[..self.dlc];
        let mut explicit_crc = None;
        for s in self.signals {
            match (value_of(s), s.name) {
                (Some(v), "Crc") => explicit_crc = Some(s.phys_to_raw(v)? as u8),
                (Some(v), _) => s.encode(payload, v)?,
                (None, "AliveCounter") => s.write_raw(payload, (counter & 0x0F) as i64),
                (None, "Crc") => {}
                (None, _) => return Err(EncodeError::MissingSignal { signal: s.name }),
            }
        }
        if let Some(cb) = self.crc_byte {
            payload[cb] =
                explicit_crc.unwrap_or_else(|| crate::e2e::frame_crc(self.id, payload, cb));
        }
        Ok(CanFrame::from_std(self.id, payload))
    }
}

/// A wire protocol as its DBC describes it.
#[derive(Clone, Copy, Debug)]
pub struct Protocol {
    /// The DBC's file name (`quartet.dbc`, `cia402.dbc`).
    pub dbc: &'static str,
    /// Every message of the DBC.
    pub messages: &'static [MessageDef],
    /// The DBC's Baudrate attribute (bit/s).
    pub bitrate: u32,
}

impl Protocol {
    /// The message with identifier `id`.
    pub fn by_id(&self, id: u16) -> Option<&'static MessageDef> {
        self.messages.iter().find(|m| m.id == id)
    }

    /// The message called `name` (exact DBC name).
    pub fn by_name(&self, name: &str) -> Option<&'static MessageDef> {
        self.messages.iter().find(|m| m.name == name)
    }
}

/// The message with identifier `id`.
pub fn message_by_id(id: u16) -> Option<&'static MessageDef> {
    crate::MESSAGES.iter().find(|m| m.id == id)
}

/// The message called `name` (exact DBC name).
pub fn message_by_name(name: &str) -> Option<&'static MessageDef> {
    crate::MESSAGES.iter().find(|m| m.name == name)
}
