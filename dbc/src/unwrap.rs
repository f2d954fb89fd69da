//! Unwrapping of modular counters (the 20-bit encoder counts of `DriveFeedback`).

/// Whether a `bits`-wide wrapping position counter can carry a joint of `counts_per_rev`
/// counts per revolution: the receiver sign-extends the first sample ([`Unwrapper::signed`]),
/// so one revolution must fit in the counter's range, or the first pose read is off by a
/// revolution. `Err` says by how much it does not fit.
pub fn check_revolution(counts_per_rev: f64, bits: u32) -> Result<(), String> {
    let range = (1u64 << bits) as f64;
    if counts_per_rev < range {
        Ok(())
    } else {
        Err(format!(
            "{counts_per_rev:.0} counts per revolution; the {bits}-bit signal holds {range:.0}"
        ))
    }
}

/// Extends a `bits`-wide wrapping counter to a continuous `i64`, assuming it moved by less
/// than half its range between two samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Unwrapper {
    bits: u32,
    signed_start: bool,
    last_raw: Option<u64>,
    value: i64,
}

impl Unwrapper {
    /// An unwrapper for a counter of `bits` bits (1..=63).
    pub const fn new(bits: u32) -> Self {
        Unwrapper {
            bits,
            signed_start: false,
            last_raw: None,
            value: 0,
        }
    }

    /// As [`Self::new`], but the first sample is read as a signed (two's complement)
    /// `bits`-wide value: an absolute position near zero on either side (the encoder counts
    /// of a drive that powered up where the robot stands).
    pub const fn signed(bits: u32) -> Self {
        Unwrapper {
            bits,
            signed_start: true,
            last_raw: None,
            value: 0,
        }
    }

    /// Feeds a raw sample; returns the unwrapped value. The first sample is taken as it is
    /// (0 ≤ value < 2^bits; with [`Self::signed`], −2^(bits−1) ≤ value < 2^(bits−1)).
    /// Real-time safe.
    pub fn update(&mut self, raw: u64) -> i64 {
        let modulus = 1u64 << self.bits;
        let raw = raw & (modulus - 1);
        match self.last_raw {
            None if self.signed_start && raw >= modulus / 2 => {
                self.value = raw as i64 - modulus as i64
            }
            None => self.value = raw as i64,
            Some(last) => {
                let mut d = raw.wrapping_sub(last) & (modulus - 1);
                if d >= modulus / 2 {
                    d = d.wrapping_sub(modulus);
                }
                self.value += d as i64;
            }
        }
        self.last_raw = Some(raw);
        self.value
    }

    /// The last unwrapped value.
    pub const fn value(&self) -> i64 {
        self.value
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.last_raw = None;
        self.value = 0;
    }
}

/// Wraps a continuous count to `bits` bits, as a sender does.
pub const fn wrap(count: i64, bits: u32) -> u64 {
    (count as u64) & ((1u64 << bits) - 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signed_start_is_sign_extended_then_unwrapped_alike() {
        let mut u = Unwrapper::signed(20);
        assert_eq!(u.update((1 << 20) - 6), -6);
        assert_eq!(u.update(4), 4, "across the wrap");
        let mut v = Unwrapper::signed(20);
        assert_eq!(v.update(1000), 1000);
        assert_eq!(v.update((1 << 20) - 6), -6);
        let mut plain = Unwrapper::new(20);
        assert_eq!(plain.update((1 << 20) - 6), (1 << 20) - 6, "unsigned start");
    }

    #[test]
    fn unwraps_across_the_signal_width_both_ways() {
        let mut u = Unwrapper::new(20);
        let mut truth: i64 = (1 << 20) - 3;
        assert_eq!(u.update(wrap(truth, 20)), truth);
        for step in [1, 1, 1, 5000, -20000, -300000, 400000, 524287, -524287] {
            truth += step;
            assert_eq!(u.update(wrap(truth, 20)), truth, "step {step}");
        }
    }
}
