//! Bus load from the DBC: cycle time × worst-case frame length / bit rate.

use crate::meta::MessageDef;

/// Bit times of a classical data frame with an 11-bit identifier and `n` data bytes, with
/// worst-case bit stuffing and the 3-bit interframe space:
/// `47 + 8n + floor((34 + 8n - 1) / 4)`.
pub const fn frame_bits_worst_case(n: usize) -> u32 {
    let n = n as u32;
    47 + 8 * n + (34 + 8 * n - 1) / 4
}

/// Bit times of the same frame without any stuff bits.
pub const fn frame_bits_unstuffed(n: usize) -> u32 {
    47 + 8 * frame_bytes(n)
}

const fn frame_bytes(n: usize) -> u32 {
    n as u32
}

/// CAN CRC-15 (poly 0x4599) over a bit sequence.
fn crc15(bits: &[bool]) -> u16 {
    let mut crc: u16 = 0;
    for &b in bits {
        let next = b ^ (crc >> 14 & 1 == 1);
        crc = (crc << 1) & 0x7FFF;
        if next {
            crc ^= 0x4599;
        }
    }
    crc
}

/// Bit times this exact frame occupies on the bus, its stuff bits counted from its actual
/// content (SOF to CRC), plus CRC delimiter, ACK, EOF and the 3-bit interframe space.
/// What a real bus spends on the frame; [`frame_bits_worst_case`] bounds it.
pub fn frame_bits_exact(frame: &crate::CanFrame) -> u32 {
    struct Bits {
        b: [bool; 160],
        n: usize,
    }
    impl Bits {
        fn push(&mut self, v: u32, width: u32) {
            for i in (0..width).rev() {
                self.b[self.n] = v >> i & 1 == 1;
                self.n += 1;
            }
        }
    }
    let mut w = Bits {
        b: [false; 160],
        n: 0,
    };
    w.push(0, 1); // SOF
    let rtr = frame.is_remote() as u32;
    if frame.is_extended() {
        w.push(frame.id() >> 18, 11);
        w.push(1, 1); // SRR
        w.push(1, 1); // IDE
        w.push(frame.id() & 0x3FFFF, 18);
        w.push(rtr, 1);
        w.push(0, 2); // r1, r0
    } else {
        w.push(frame.id(), 11);
        w.push(rtr, 1);
        w.push(0, 2); // IDE, r0
    }
    w.push(frame.len() as u32, 4);
    for &b in frame.data() {
        w.push(b as u32, 8);
    }
    let crc = crc15(&w.b[..w.n]);
    w.push(crc as u32, 15);
    let (bits, n) = (w.b, w.n);
    // Stuffing: after five equal bits, one complementary bit (which starts the next run).
    let mut stuffed = 0;
    let (mut last, mut run) = (bits[0], 0);
    for &b in &bits[..n] {
        if b == last {
            run += 1;
        } else {
            last = b;
            run = 1;
        }
        if run == 5 {
            stuffed += 1;
            last = !b;
            run = 1;
        }
    }
    (n + stuffed) as u32 + 13
}

/// One row of the bus-load table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadRow {
    /// The message.
    pub message: &'static MessageDef,
    /// Frames per second.
    pub frames_per_s: f64,
    /// Worst-case bit times per frame.
    pub bits_worst: u32,
    /// Bit times per frame without stuffing.
    pub bits_unstuffed: u32,
    /// Worst-case share of the bus, percent.
    pub load_worst_pct: f64,
    /// Share of the bus without stuffing, percent.
    pub load_unstuffed_pct: f64,
}

/// The load of every cyclic message at `bitrate`, and the total (worst case, unstuffed).
pub fn bus_load(messages: &'static [MessageDef], bitrate: u32) -> (Vec<LoadRow>, f64, f64) {
    let rows: Vec<LoadRow> = messages
        .iter()
        .filter_map(|m| {
            let cycle = m.cycle_time_ms?;
            let fps = 1000.0 / cycle as f64;
            let bw = frame_bits_worst_case(m.dlc);
            let bu = frame_bits_unstuffed(m.dlc);
            Some(LoadRow {
                message: m,
                frames_per_s: fps,
                bits_worst: bw,
                bits_unstuffed: bu,
                load_worst_pct: 100.0 * fps * bw as f64 / bitrate as f64,
                load_unstuffed_pct: 100.0 * fps * bu as f64 / bitrate as f64,
            })
        })
        .collect();
    let worst = rows.iter().map(|r| r.load_worst_pct).sum();
    let unstuffed = rows.iter().map(|r| r.load_unstuffed_pct).sum();
    (rows, worst, unstuffed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_lengths_match_design_formula() {
        // 47 + 8n + ⌊(34 + 8n − 1)/4⌋ bit times with the 3-bit interframe space: 8 data
        // bytes take 135 worst case.
        assert_eq!(frame_bits_worst_case(8), 135);
        assert_eq!(frame_bits_worst_case(6), 115);
        assert_eq!(frame_bits_worst_case(3), 85);
        assert_eq!(frame_bits_worst_case(0), 55);
        assert_eq!(frame_bits_unstuffed(8), 111);
        // 4 command + 4 feedback frames of 8 bytes would need 108 % of 1 Mbit/s: why the
        // protocol packs the four setpoints into one frame.
        assert_eq!(8 * 1000 * frame_bits_worst_case(8), 1_080_000);
    }

    #[test]
    fn exact_frame_length_lies_between_unstuffed_and_worst_case() {
        for len in 0..=8usize {
            for fill in [0x00u8, 0xFF, 0x55, 0x0F, 0x3C] {
                let f = crate::CanFrame::new(0x181, &vec![fill; len]).unwrap();
                let exact = frame_bits_exact(&f);
                assert!(
                    exact >= frame_bits_unstuffed(len) && exact <= frame_bits_worst_case(len),
                    "{f}: {exact}"
                );
            }
        }
        // A payload of equal bits needs stuff bits; alternating bits need none in the data.
        let zeros = frame_bits_exact(&crate::CanFrame::new(0x555, &[0; 8]).unwrap());
        let alt = frame_bits_exact(&crate::CanFrame::new(0x555, &[0x55; 8]).unwrap());
        assert!(zeros >= alt + 12, "{zeros} vs {alt}");
        // Extended frames carry 20 more bits of arbitration and control.
        let ext = frame_bits_exact(&crate::CanFrame::new_extended(0x155, &[0x55; 8]).unwrap());
        assert!(ext >= alt + 18);
    }

    #[test]
    fn crc15_detects_a_flipped_bit() {
        let a = [true, false, true, true, false, false, true];
        let mut b = a;
        b[3] = !b[3];
        assert_ne!(crc15(&a), crc15(&b));
        assert_eq!(crc15(&[]), 0);
    }

    #[test]
    fn quartet_dbc_worst_case_is_under_70_percent() {
        let (rows, worst, unstuffed) = bus_load(&crate::MESSAGES, crate::BITRATE);
        // 1 command (8 B) + 4 feedback (6 B) at 1 kHz, 4 heartbeats (8 B) at 10 Hz.
        assert_eq!(rows.len(), 9);
        let expect =
            (135.0 + 4.0 * 115.0) * 1000.0 / 1e6 * 100.0 + 4.0 * 135.0 * 10.0 / 1e6 * 100.0;
        assert!((worst - expect).abs() < 1e-9, "{worst} vs {expect}");
        assert!((worst - 60.04).abs() < 1e-9);
        assert!(worst <= 70.0);
        assert!(unstuffed < worst);
    }
}
