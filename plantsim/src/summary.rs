//! The summary printed at exit: what the drives saw, rejected and suffered, and what the
//! fault plan injected.

use std::fmt;

use crate::core::PlantCore;
use crate::runner::Timing;

/// A printable summary of a run: what the drives saw and, on the wall clock, how punctual
/// they were.
pub struct Summary<'a>(pub &'a PlantCore, pub Option<&'a Timing>);

impl fmt::Display for Summary<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = self.0;
        let s = c.stats();
        let inj = c.injected();
        writeln!(
            f,
            "quartet-plantsim summary after {:.3} s simulated",
            c.time()
        )?;
        writeln!(
            f,
            "  frames received {}, sent {}, foreign (unknown ID, wrong length, extended) {}",
            s.frames_rx, s.frames_tx, s.foreign
        )?;
        writeln!(
            f,
            "  {:<28} {:>8} {:>8} {:>8} {:>8}",
            "per drive", "1", "2", "3", "4"
        )?;
        let row = |f: &mut fmt::Formatter<'_>, name: &str, v: [u64; 4]| {
            writeln!(
                f,
                "  {name:<28} {:>8} {:>8} {:>8} {:>8}",
                v[0], v[1], v[2], v[3]
            )
        };
        if let Some(t) = self.1.filter(|t| t.rx_dropped > 0) {
            writeln!(
                f,
                "  frames dropped unread by the receive queue (the drives read too late) {}",
                t.rx_dropped
            )?;
        }
        row(f, "valid commands", s.commands)?;
        row(f, "rejected: bad CRC", s.crc_rejected)?;
        row(f, "rejected: stale counter", s.counter_rejected)?;
        row(f, "injected: dropped to drive", inj.dropped_rx)?;
        row(f, "injected: dropped from drive", inj.dropped_tx)?;
        if inj.heartbeats_lost != [0; 4] {
            row(f, "injected: heartbeats lost", inj.heartbeats_lost)?;
        }
        writeln!(
            f,
            "  injected: duplicated {}, corrupted CRC {}, silenced {}, stuck-encoder samples {}, glitches {}, drive faults {}",
            inj.duplicated, inj.corrupted, inj.silenced, inj.stuck_samples, inj.glitches, inj.drive_faults
        )?;
        if let Some(t) = self.1.filter(|t| !t.emit_lateness.is_empty()) {
            writeln!(
                f,
                "  answer lateness (due → sent, µs): {}  ({} batches, {} later than a period)",
                t.emit_lateness.quantiles_us(),
                t.emit_lateness.len(),
                t.late_batches
            )?;
        }
        if s.faults.is_empty() {
            writeln!(f, "  faults: none")?;
        }
        for e in &s.faults {
            writeln!(
                f,
                "  fault: drive {} {} at {:.4} s{}",
                e.drive,
                e.code.label(),
                e.t,
                if e.injected { " (injected)" } else { "" }
            )?;
        }
        Ok(())
    }
}
