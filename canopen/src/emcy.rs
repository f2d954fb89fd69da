//! Emergency messages (CiA 301 §7.2.7): a node's error code, its error register 0x1001 and
//! five manufacturer bytes on COB-ID 0x080 + node. An error code 0x0000 is the error reset.
//!
//! ```
//! use quartet_canopen::emcy::{self, Emcy};
//!
//! // An RPDO timeout on node 7: a communication error (error register bits 0 and 4).
//! let e = Emcy { code: 0x8250, register: emcy::error_register_bits(0x8250) };
//! assert_eq!(e.register, 0x11);
//! let f = e.frame(7);
//! assert_eq!((f.id(), f.data()), (0x087, &[0x50u8, 0x82, 0x11, 0, 0, 0, 0, 0][..]));
//! assert_eq!(Emcy::of(f.id() as u16, f.data()), Some((7, e)));
//! ```

use quartet_can::CanFrame;

/// COB-ID base of EMCY (plus the node id); 0x080 itself is SYNC.
pub const BASE: u16 = 0x080;

/// One emergency message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Emcy {
    /// The error code (CiA 301 table 21, the device profile's codes).
    pub code: u16,
    /// The error register 0x1001 as sent.
    pub register: u8,
}

impl Emcy {
    /// The frame node `node` sends (the manufacturer bytes zero).
    pub fn frame(&self, node: u8) -> CanFrame {
        let c = self.code.to_le_bytes();
        CanFrame::from_std(
            BASE + node as u16,
            &[c[0], c[1], self.register, 0, 0, 0, 0, 0],
        )
    }

    /// The node and message of an EMCY frame: identifier 0x081..=0x0FF, 8 bytes.
    pub fn of(id: u16, data: &[u8]) -> Option<(u8, Emcy)> {
        let node = id.checked_sub(BASE).filter(|n| (1..=127).contains(n))?;
        match data {
            [lo, hi, register, _, _, _, _, _] => Some((
                node as u8,
                Emcy {
                    code: u16::from_le_bytes([*lo, *hi]),
                    register: *register,
                },
            )),
            _ => None,
        }
    }
}

/// The error register 0x1001 bits an error code sets (CiA 301 7.5.2.2): generic (bit 0)
/// always, and current (1), voltage (2), temperature (3) or communication (4, the 0x81xx
/// and 0x82xx codes: an RPDO timeout, a heartbeat lost) by the code's class.
pub fn error_register_bits(code: u16) -> u8 {
    0x01 | match code >> 12 {
        0x2 => 0x02,
        0x3 => 0x04,
        0x4 => 0x08,
        0x8 if matches!(code >> 8, 0x81 | 0x82) => 0x10,
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_error_register_follows_the_class_of_the_code() {
        assert_eq!(error_register_bits(0x2310), 0x03);
        assert_eq!(error_register_bits(0x3220), 0x05);
        assert_eq!(error_register_bits(0x4310), 0x09);
        assert_eq!(error_register_bits(0x8130), 0x11);
        assert_eq!(error_register_bits(0x8250), 0x11);
        assert_eq!(
            error_register_bits(0x8400),
            0x01,
            "velocity: no communication bit"
        );
        assert_eq!(error_register_bits(0x5441), 0x01);
    }

    #[test]
    fn only_eight_byte_frames_of_a_node_are_emcy() {
        assert_eq!(Emcy::of(0x080, &[0; 8]), None, "SYNC");
        assert_eq!(Emcy::of(0x081, &[0; 7]), None);
        assert_eq!(Emcy::of(0x100, &[0; 8]), None);
        let (node, e) = Emcy::of(0x0FF, &[0x10, 0x23, 0x03, 9, 9, 9, 9, 9]).unwrap();
        assert_eq!((node, e.code, e.register), (127, 0x2310, 0x03));
    }
}
