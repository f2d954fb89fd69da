//! Which controllers a run had, and from which cycle: the first, and the operator's switches
//! (a controller, or the PSD's projection on or off) up to [`ControllerLog::CAPACITY`];
//! later ones are counted, not kept. Fixed storage: the loop notes a switch without
//! allocating.

use quartet_control::ControllerKind;

/// The run's controllers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ControllerLog {
    first: ControllerKind,
    switches: [(u64, ControllerKind); ControllerLog::CAPACITY],
    n: usize,
    /// Switches beyond the capacity.
    more: u32,
    current: ControllerKind,
}

impl ControllerLog {
    /// Switches kept: as many as the run's summary holds.
    pub const CAPACITY: usize = quartet_record::ControllerSpans::CAPACITY;

    /// A run that begins with `first`.
    pub fn new(first: ControllerKind) -> Self {
        ControllerLog {
            first,
            switches: [(0, first); Self::CAPACITY],
            n: 0,
            more: 0,
            current: first,
        }
    }

    /// From cycle `k` on, `to` runs (nothing noted when it already did). Real-time safe.
    pub fn switch(&mut self, k: u64, to: ControllerKind) {
        if to == self.current {
            return;
        }
        self.current = to;
        if self.n < Self::CAPACITY {
            self.switches[self.n] = (k, to);
            self.n += 1;
        } else {
            self.more += 1;
        }
    }

    /// The one running now.
    pub fn current(&self) -> ControllerKind {
        self.current
    }

    /// The switches kept: (cycle, controller from it on).
    pub fn switches(&self) -> &[(u64, ControllerKind)] {
        &self.switches[..self.n]
    }

    /// As the run's summary records them (no allocation: names are static).
    pub fn spans(&self) -> quartet_record::ControllerSpans {
        let mut out = quartet_record::ControllerSpans {
            first: self.first.name(),
            n: self.n,
            more: self.more,
            ..Default::default()
        };
        for (o, (k, c)) in out.switches.iter_mut().zip(self.switches()) {
            *o = (*k, c.name());
        }
        out
    }

    /// "gpc", or "gpc, then psd from cycle 3012, then psd-projection from cycle 4100" (and
    /// how many more switches were not kept).
    pub fn describe(&self) -> String {
        let mut s = self.first.name().to_string();
        for (k, c) in self.switches() {
            s += &format!(", then {} from cycle {k}", c.name());
        }
        if self.more > 0 {
            s += &format!(" (and {} more switches)", self.more);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ControllerKind::*;

    #[test]
    fn switches_are_noted_with_their_cycle_and_a_switch_to_the_same_is_none() {
        let mut log = ControllerLog::new(Gpc);
        assert_eq!(log.describe(), "gpc");
        log.switch(3012, Psd);
        log.switch(3500, Psd);
        log.switch(4100, PsdProjection);
        assert_eq!(log.current(), PsdProjection);
        assert_eq!(
            log.describe(),
            "gpc, then psd from cycle 3012, then psd-projection from cycle 4100"
        );
    }

    #[test]
    fn beyond_its_capacity_switches_are_counted_and_the_current_one_kept() {
        let mut log = ControllerLog::new(Psd);
        for k in 0..11u64 {
            log.switch(k, if k % 2 == 0 { PsdProjection } else { Psd });
        }
        assert_eq!(log.switches().len(), ControllerLog::CAPACITY);
        assert_eq!(log.current(), PsdProjection);
        assert!(
            log.describe().ends_with(" (and 3 more switches)"),
            "{}",
            log.describe()
        );
    }
}
