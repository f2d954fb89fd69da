//! The daemon's lifecycle: Init → Enabling (handshake with every drive) → Running →
//! Stopping (graceful ramp-down) or SafeStop (zero current at once) → Stopped. Only Running
//! and Stopping command currents.

use quartet_dbc::FaultCode;

/// Lifecycle state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum SafetyState {
    /// Before the first cycle: clear old faults.
    #[default]
    Init,
    /// Enable requested, waiting for every drive to report Enabled.
    Enabling,
    /// Controller in the loop.
    Running,
    /// Graceful stop: currents ramp to zero, then the drives are disabled.
    Stopping,
    /// A trigger fired: zero current at once, then disable.
    SafeStop,
    /// Drives disabled; the loop ends.
    Stopped,
}

impl SafetyState {
    /// Name for logs and recordings.
    pub fn name(self) -> &'static str {
        match self {
            SafetyState::Init => "init",
            SafetyState::Enabling => "enabling",
            SafetyState::Running => "running",
            SafetyState::Stopping => "stopping",
            SafetyState::SafeStop => "safe-stop",
            SafetyState::Stopped => "stopped",
        }
    }
}

/// Why the state changed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Reason {
    /// Normal progress.
    #[default]
    Progress,
    /// No feedback from a drive for more than the allowed cycles.
    FeedbackMissing {
        /// Drive 1..4.
        drive: u8,
        /// Consecutive cycles without feedback.
        cycles: u32,
    },
    /// Too many CRC or counter errors from a drive.
    E2eErrors {
        /// Drive 1..4.
        drive: u8,
    },
    /// A drive reported a fault (feedback bit, heartbeat or emergency).
    DriveFault {
        /// Drive 1..4.
        drive: u8,
        /// Its code (NoFault when only the fault bit was seen).
        code: FaultCode,
    },
    /// A drive's measured current exceeded the limit.
    Overcurrent {
        /// Drive 1..4.
        drive: u8,
    },
    /// The pose estimate is too far from the reference.
    TrackingError,
    /// The pose left the workspace or approached a singularity.
    Workspace,
    /// Too many overruns in the window.
    Overruns,
    /// Not every drive reported Enabled in time.
    EnableTimeout,
    /// The controller failed.
    ControllerError,
    /// The CAN controller went bus-off: nothing sent arrives.
    BusOff,
    /// SIGINT/SIGTERM or the end of `--duration`.
    StopRequested,
}

impl Reason {
    /// One line for logs.
    pub fn describe(self) -> String {
        match self {
            Reason::Progress => "progress".into(),
            Reason::FeedbackMissing { drive, cycles } => {
                format!("feedback missing from drive {drive} for {cycles} cycles")
            }
            Reason::E2eErrors { drive } => format!("CRC/counter error burst from drive {drive}"),
            Reason::DriveFault { drive, code } => {
                format!("drive {drive} reports fault {}", code.label())
            }
            Reason::Overcurrent { drive } => format!("drive {drive} current beyond the limit"),
            Reason::TrackingError => "tracking error beyond the limit".into(),
            Reason::Workspace => "pose outside the workspace or near a singularity".into(),
            Reason::Overruns => "too many overruns".into(),
            Reason::EnableTimeout => "not every drive enabled in time".into(),
            Reason::ControllerError => "controller failed".into(),
            Reason::BusOff => "the CAN controller is bus-off".into(),
            Reason::StopRequested => "stop requested".into(),
        }
    }

    /// Is this a fault (non-zero exit), as opposed to a requested stop?
    pub fn is_fault(self) -> bool {
        !matches!(self, Reason::Progress | Reason::StopRequested)
    }
}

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
