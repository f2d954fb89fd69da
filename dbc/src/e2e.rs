//! End-to-end protection: CRC-8/SAE-J1850 over identifier and payload, 4-bit alive counters.
//!
//! Placement (documented in quartet.dbc's comments): the CRC is computed over the 11-bit
//! identifier as two bytes, little-endian (`id & 0xFF`, `id >> 8`), followed by every payload
//! byte in order except the CRC byte itself; the CRC occupies one whole byte of the payload.
//! The alive counter increments by one (mod 16) per frame of an identifier.
//!
//! Why our own CRC: 20 lines for one fixed polynomial, table-free and allocation-free, checked
//! against an independent Python implementation (tests/python/e2e_ref.py) and the CRC
//! catalogue's check value; a CRC crate would add a dependency for less.

/// CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected.
const POLY: u8 = 0x1D;

const fn table() -> [u8; 256] {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut b = 0;
        while b < 8 {
            c = if c & 0x80 != 0 {
                (c << 1) ^ POLY
            } else {
                c << 1
            };
            b += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}

static TABLE: [u8; 256] = table();

/// Incremental CRC-8/SAE-J1850.
#[derive(Clone, Copy, Debug)]
pub struct Crc8(u8);

impl Default for Crc8 {
    fn default() -> Self {
        Self::new()
    }
}

impl Crc8 {
    /// Starts a CRC (register = init 0xFF).
    pub const fn new() -> Self {
        Crc8(0xFF)
    }

    /// Feeds bytes.
    pub fn update(mut self, bytes: &[u8]) -> Self {
        for &b in bytes {
            self.0 = TABLE[(self.0 ^ b) as usize];
        }
        self
    }

    /// The CRC value (register xor 0xFF).
    pub const fn finish(self) -> u8 {
        self.0 ^ 0xFF
    }
}

/// CRC-8/SAE-J1850 of a byte string.
pub fn crc8_sae_j1850(bytes: &[u8]) -> u8 {
    Crc8::new().update(bytes).finish()
}

/// The CRC of a frame: over `[id & 0xFF, id >> 8]` then `data` without byte `crc_byte`.
/// Real-time safe.
pub fn frame_crc(id: u16, data: &[u8], crc_byte: usize) -> u8 {
    let (before, after) = data.split_at(crc_byte.min(data.len()));
    let after = after.get(1..).unwrap_or(&[]);
    Crc8::new()
        .update(&id.to_le_bytes())
        .update(before)
        .update(after)
        .finish()
}

/// The sending side of an alive counter: 0, 1, …, 15, 0, …
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AliveCounter(u8);

impl AliveCounter {
    /// A counter whose first value is `start` (mod 16).
    pub const fn starting_at(start: u8) -> Self {
        AliveCounter(start & 0x0F)
    }

    /// The value for the next frame, then advances.
    pub fn next_value(&mut self) -> u8 {
        let v = self.0;
        self.0 = (self.0 + 1) & 0x0F;
        v
    }

    /// The value the next frame will carry.
    pub const fn peek(&self) -> u8 {
        self.0
    }
}

/// What the receiver concludes from a frame's alive counter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CounterStatus {
    /// First frame seen (or first after `reset`): accepted, sets the reference.
    First,
    /// Exactly the next counter value: accepted.
    Ok,
    /// Accepted, but this many frames in between were lost.
    Lost(u8),
    /// Same counter as the last accepted frame: a repeated frame, rejected.
    Repeated,
    /// Counter behind the last accepted one or too far ahead: stale or out of order, rejected.
    OutOfOrder,
    /// Accepted after a run of consecutive, in-sequence frames that were rejected: the
    /// sender restarted or jumped; the reference is reset to this frame.
    Resynced,
}

impl CounterStatus {
    /// Is the frame to be used?
    pub const fn accepted(self) -> bool {
        matches!(
            self,
            CounterStatus::First
                | CounterStatus::Ok
                | CounterStatus::Lost(_)
                | CounterStatus::Resynced
        )
    }
}

/// The receiving side: classifies each frame's counter against the last accepted one.
///
/// A forward step of 1 is `Ok`; 2..=`max_delta` is `Lost(step - 1)`; 0 is `Repeated`; anything
/// else (behind, or further ahead than `max_delta`) is `OutOfOrder`. After `RESYNC_RUN`
/// rejected frames that follow each other in sequence (and no accepted frame in between) the
/// checker takes the last of them as the new reference (`Resynced`), so a restarted sender
/// is followed again. A 4-bit counter detects repetition, loss and reordering within its
/// window; it cannot tell a copy from exactly 16·k frames ago from a fresh frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CounterChecker {
    last: Option<u8>,
    max_delta: u8,
    run: Option<(u8, u8)>,
}

impl CounterChecker {
    /// Consecutive in-sequence rejected frames after which the checker resynchronises.
    pub const RESYNC_RUN: u8 = 3;

    /// A checker that accepts forward steps up to `max_delta` (clamped to 1..=14).
    pub const fn new(max_delta: u8) -> Self {
        let max_delta = if max_delta < 1 {
            1
        } else if max_delta > 14 {
            14
        } else {
            max_delta
        };
        CounterChecker {
            last: None,
            max_delta,
            run: None,
        }
    }

    /// Forgets the reference: the next frame is `First`.
    pub fn reset(&mut self) {
        self.last = None;
        self.run = None;
    }

    /// The last accepted counter value.
    pub const fn last(&self) -> Option<u8> {
        self.last
    }

    /// Classifies `counter` (low 4 bits) and updates the reference when accepted.
    /// Real-time safe.
    pub fn check(&mut self, counter: u8) -> CounterStatus {
        let c = counter & 0x0F;
        let Some(last) = self.last else {
            self.last = Some(c);
            self.run = None;
            return CounterStatus::First;
        };
        let delta = c.wrapping_sub(last) & 0x0F;
        let status = match delta {
            0 => CounterStatus::Repeated,
            1 => CounterStatus::Ok,
            d if d <= self.max_delta => CounterStatus::Lost(d - 1),
            _ => CounterStatus::OutOfOrder,
        };
        if status.accepted() {
            self.last = Some(c);
            self.run = None;
            return status;
        }
        let run = match self.run {
            Some((prev, n)) if c == (prev + 1) & 0x0F => n + 1,
            _ => 1,
        };
        if run >= Self::RESYNC_RUN {
            self.last = Some(c);
            self.run = None;
            return CounterStatus::Resynced;
        }
        self.run = Some((c, run));
        status
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_sae_j1850_check_value() {
        // The catalogue check value of CRC-8/SAE-J1850 over "123456789".
        assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
        // AUTOSAR E2E library test vectors for the SAE J1850 CRC (Crc_CalculateCRC8).
        assert_eq!(crc8_sae_j1850(&[0x00, 0x00, 0x00, 0x00]), 0x59);
        assert_eq!(crc8_sae_j1850(&[0xF2, 0x01, 0x83]), 0x37);
        assert_eq!(crc8_sae_j1850(&[0x0F, 0xAA, 0x00, 0x55]), 0x79);
        assert_eq!(crc8_sae_j1850(&[0x00, 0xFF, 0x55, 0x11]), 0xB8);
        assert_eq!(
            crc8_sae_j1850(&[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF]),
            0xCB
        );
        assert_eq!(crc8_sae_j1850(&[0x92, 0x6B, 0x55]), 0x8C);
        assert_eq!(crc8_sae_j1850(&[0xFF, 0xFF, 0xFF, 0xFF]), 0x74);
        assert_eq!(crc8_sae_j1850(&[]), 0x00);
    }

    #[test]
    fn frame_crc_skips_the_crc_byte_and_covers_the_id() {
        let data = [1, 2, 3, 0xEE, 5];
        let expect = crc8_sae_j1850(&[0x81, 0x01, 1, 2, 3, 5]);
        assert_eq!(frame_crc(0x181, &data, 3), expect);
        // The CRC byte's own value does not matter.
        assert_eq!(frame_crc(0x181, &[1, 2, 3, 0x00, 5], 3), expect);
        // Another identifier gives another CRC.
        assert_ne!(frame_crc(0x182, &data, 3), expect);
        // CRC in the last byte.
        assert_eq!(
            frame_crc(0x100, &[9, 8, 7], 2),
            crc8_sae_j1850(&[0x00, 0x01, 9, 8])
        );
    }

    #[test]
    fn alive_counter_wraps_at_16() {
        let mut c = AliveCounter::starting_at(14);
        let seq: Vec<u8> = (0..4).map(|_| c.next_value()).collect();
        assert_eq!(seq, [14, 15, 0, 1]);
    }

    #[test]
    fn checker_classifies_loss_repetition_and_reordering() {
        let mut k = CounterChecker::new(4);
        assert_eq!(k.check(5), CounterStatus::First);
        assert_eq!(k.check(6), CounterStatus::Ok);
        assert_eq!(k.check(6), CounterStatus::Repeated);
        assert_eq!(k.check(9), CounterStatus::Lost(2));
        assert_eq!(k.check(8), CounterStatus::OutOfOrder);
        assert_eq!(k.check(13), CounterStatus::Lost(3));
        assert_eq!(k.check(2), CounterStatus::OutOfOrder); // 5 ahead > max_delta 4
        assert_eq!(k.last(), Some(13));
        assert_eq!(k.check(14), CounterStatus::Ok);
        assert_eq!(k.check(15), CounterStatus::Ok);
        assert_eq!(k.check(0), CounterStatus::Ok); // wrap
    }

    #[test]
    fn checker_resyncs_after_a_run_of_in_sequence_frames() {
        let mut k = CounterChecker::new(2);
        k.check(0);
        k.check(1);
        // Sender restarts at 9: rejected twice, then followed again.
        assert_eq!(k.check(9), CounterStatus::OutOfOrder);
        assert_eq!(k.check(10), CounterStatus::OutOfOrder);
        assert_eq!(k.check(11), CounterStatus::Resynced);
        assert_eq!(k.check(12), CounterStatus::Ok);
    }

    #[test]
    fn interleaved_stale_copies_never_resync() {
        // A node replaying old frames between genuine ones: every copy is rejected.
        let mut k = CounterChecker::new(4);
        k.check(0);
        let mut rejected = 0;
        for i in 1u8..200 {
            assert!(k.check(i).accepted(), "genuine frame {i} rejected");
            let stale = k.check(i.wrapping_sub(5));
            assert!(
                !stale.accepted(),
                "copy of frame {} accepted",
                i.wrapping_sub(5)
            );
            let repeat = k.check(i);
            assert_eq!(repeat, CounterStatus::Repeated);
            rejected += 2;
        }
        assert_eq!(rejected, 398);
    }
}
