//! Fixed-size records the control thread hands to the recorder (through the SPSC ring).

use quartet_dbc::CanFrame;

use crate::state::{Reason, SafetyState};

/// Direction of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Dir {
    /// Received by the daemon.
    Rx,
    /// Sent by the daemon.
    Tx,
}

impl Dir {
    /// "rx" or "tx".
    pub fn name(self) -> &'static str {
        match self {
            Dir::Rx => "rx",
            Dir::Tx => "tx",
        }
    }
}

/// One CAN frame with its time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameRecord {
    /// The control cycle that took (received) or sent it: replay feeds each frame to the
    /// cycle it was recorded in.
    pub k: u64,
    /// CLOCK_MONOTONIC ns (receive timestamp, or send time).
    pub t_ns: u64,
    /// Received or sent by the daemon.
    pub dir: Dir,
    /// Identifier and payload as on the bus.
    pub frame: CanFrame,
}

/// A state transition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EventRecord {
    /// The cycle in which it happened.
    pub k: u64,
    /// CLOCK_MONOTONIC ns.
    pub t_ns: u64,
    /// The state left.
    pub from: SafetyState,
    /// The state entered.
    pub to: SafetyState,
    /// What caused the transition (the trigger of a safe-stop).
    pub reason: Reason,
}

/// Everything about one control cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CycleRecord {
    /// Cycle number.
    pub k: u64,
    /// Planned wake-up (ns, CLOCK_MONOTONIC).
    pub t_ns: u64,
    /// Time since Running began (s).
    pub t_run_s: f64,
    /// How far the reference's path time lags its trajectory's own time (s): 0 unless
    /// `[time_scaling]` slows it where the drives fall short.
    pub path_lag_s: f64,
    /// The lifecycle state at the end of this cycle.
    pub state: SafetyState,
    /// Reference pose.
    pub x_ref: [f64; 3],
    /// Estimated pose.
    pub x_est: [f64; 3],
    /// Estimated velocity.
    pub xdot_est: [f64; 3],
    /// Drive-angle errors q1_ref − q1_meas (rad).
    pub q1_err: [f64; 4],
    /// Drive torques (N m), after saturation.
    pub u: [f64; 4],
    /// Commanded motor currents (A).
    pub i_cmd: [f64; 4],
    /// Generalized forces.
    pub h: [f64; 3],
    /// PSD sum channels.
    pub sum: [f64; 4],
    /// Their unproductive part.
    pub unproductive: [f64; 4],
    /// GPC criterion.
    pub cost: f64,
    /// Feedback: raw counts, unwrapped counts, current, status bits, fresh.
    pub fb_counts_raw: [u32; 4],
    /// Unwrapped counts.
    pub fb_counts: [i64; 4],
    /// Measured currents (A).
    pub fb_current: [f64; 4],
    /// Status bits (enabled, watchdog, overcurrent, fault) as 4 bits.
    pub fb_status: [u8; 4],
    /// Feedback answered the last command.
    pub fb_fresh: [bool; 4],
    /// Feedback age at wake-up (ns): wake − receive time.
    pub fb_age_ns: [u64; 4],
    /// Wake-up lateness (ns).
    pub lateness_ns: i64,
    /// Wake → command sent (ns).
    pub compute_ns: u64,
    /// Overrun in this cycle.
    pub overrun: bool,
}

/// The run's controllers: the first, the switches kept (from which cycle, which controller;
/// fixed storage, so that the loop hands them over without allocating), and how many more
/// switches there were.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControllerSpans {
    /// The controller the run began with.
    pub first: &'static str,
    /// (cycle, controller from it on), the first `n` of them.
    pub switches: [(u64, &'static str); ControllerSpans::CAPACITY],
    /// Switches kept.
    pub n: usize,
    /// Switches beyond the capacity.
    pub more: u32,
}

impl ControllerSpans {
    /// Switches kept.
    pub const CAPACITY: usize = 8;
}

/// The daemon's totals at the end of a run (the last record of a complete recording).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SummaryRecord {
    /// CLOCK_MONOTONIC ns.
    pub t_ns: u64,
    /// Bridge counters.
    pub bridge: BridgeStats,
    /// Final state.
    pub state: SafetyState,
    /// Why the run ended.
    pub reason: Reason,
    /// Wake-ups later than the threshold.
    pub late_wakeups: u64,
    /// Overruns.
    pub overruns: u64,
    /// Periods skipped.
    pub skipped_periods: u64,
    /// Records the ring dropped before this one.
    pub records_dropped: u64,
    /// The controllers, in the order they ran.
    pub controllers: ControllerSpans,
    /// The first cycle of the start-up motion proper (after its approach and the approach's
    /// check); `None` when it never began.
    pub motion_from_cycle: Option<u64>,
}

/// What goes through the ring: fixed-size slots, so the cycle record is not boxed (that
/// would allocate on the real-time path).
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Record {
    /// One control cycle's numbers (`/control/state`, with the cycle's frames).
    Cycle(CycleRecord),
    /// One CAN frame received or sent (in its cycle's `/control/state` message).
    Frame(FrameRecord),
    /// A transition.
    Event(EventRecord),
    /// The totals, once at the end.
    Summary(SummaryRecord),
}

/// Totals for the summary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BridgeStats {
    /// Cycles run.
    pub cycles: u64,
    /// Feedback frames accepted.
    pub feedback_ok: u64,
    /// Cycles in which a drive's feedback was missing (summed over drives).
    pub feedback_missing: [u64; 4],
    /// Of those, cycles that began less than half a period after the previous command
    /// left: the loop's own lateness (a stall of the host) left the drive no time to answer.
    pub feedback_missing_after_stall: [u64; 4],
    /// Frames rejected for a bad CRC, per drive.
    pub crc_errors: [u64; 4],
    /// Frames rejected for a repeated/stale counter, per drive.
    pub counter_errors: [u64; 4],
    /// Frames with unknown ID, wrong length, extended or remote.
    pub foreign: u64,
    /// Bus-state events (error frames).
    pub bus_events: u64,
    /// Frames the transmit queue refused.
    pub tx_dropped: u64,
    /// Frames the receive queue dropped unread (the kernel's socket queue, `SO_RXQ_OVFL`;
    /// the embedded bus's ring): answers lost because the daemon read too late, not because
    /// a drive was silent.
    pub rx_dropped: u64,
    /// Wake-ups later than a whole period: stalls of the host, ridden out up to
    /// `safety.stall_limit_ms`.
    pub stalls: u64,
    /// The longest of them (µs).
    pub longest_stall_us: u64,
}

/// A cycle record with every field set (each distinct), for the encoders' snapshot tests.
#[cfg(test)]
pub(crate) fn sample_cycle() -> CycleRecord {
    CycleRecord {
        k: 42,
        t_ns: 5_000_000_123,
        t_run_s: 0.041,
        path_lag_s: 0.0035,
        state: SafetyState::Running,
        x_ref: [0.2, 0.2, 1.3962634015954636],
        x_est: [0.2000123, 0.1999876, 1.3962],
        xdot_est: [0.01, -0.02, 0.003],
        q1_err: [1e-4, -2e-4, 3e-4, -4e-4],
        u: [0.1, -0.2, 0.3, -0.4],
        i_cmd: [0.25, -0.5, 0.75, -1.0],
        h: [1.5, -2.5, 0.0125],
        sum: [0.01, 0.02, 0.03, 0.04],
        unproductive: [0.001, -0.001, 0.001, -0.001],
        cost: 1.25e-7,
        fb_counts_raw: [1000, 2000, 3000, 1048575],
        fb_counts: [1000, 2000, 3000, -1],
        fb_current: [0.25, -0.5, 0.75, -1.0],
        fb_status: [1, 3, 5, 9],
        fb_fresh: [true, true, false, true],
        fb_age_ns: [120_000, 230_500, u64::MAX, 1_000],
        lateness_ns: 21_500,
        compute_ns: 61_250,
        overrun: false,
    }
}
