//! The daemon's lifecycle: Init → Enabling (handshake with every drive) → Running →
//! Stopping (graceful ramp-down) or SafeStop (zero current at once) → Stopped. Only Running
//! and Stopping command currents. The states and reasons are recorded types
//! (quartet-record); the triggers' helpers live here.

pub use quartet_record::state::{Reason, SafetyState};

/// Counts events in a sliding window of cycles (fixed storage, up to 64 events).
#[derive(Clone, Copy, Debug)]
pub struct BurstDetector {
    times: [u64; 64],
    n: usize,
    next: usize,
    limit: usize,
    window: u64,
}

impl BurstDetector {
    /// Trips when more than `limit` events (at most 63) fall within `window` cycles.
    pub fn new(limit: u32, window: u32) -> Self {
        BurstDetector {
            times: [0; 64],
            n: 0,
            next: 0,
            limit: (limit as usize).min(63),
            window: window as u64,
        }
    }

    /// Records an event at cycle `k`; true when the burst limit is exceeded.
    pub fn event(&mut self, k: u64) -> bool {
        self.times[self.next] = k;
        self.next = (self.next + 1) % 64;
        self.n = (self.n + 1).min(64);
        let recent = (0..self.n)
            .filter(|&i| k - self.times[i] < self.window)
            .count();
        recent > self.limit
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn burst_detector_counts_within_the_window() {
        let mut b = BurstDetector::new(3, 10);
        assert!(!b.event(0) && !b.event(5) && !b.event(9));
        assert!(b.event(9), "a fourth event within 10 cycles");
        let mut b = BurstDetector::new(3, 10);
        assert!(
            !b.event(0) && !b.event(10) && !b.event(20) && !b.event(30),
            "spread out"
        );
    }
}
