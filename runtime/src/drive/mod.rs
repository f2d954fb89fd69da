//! The drive interface: what the bridge knows of each of the four drives ([`DriveView`]),
//! and a profile ([`DriveProfile`]) that turns received frames into those views and the
//! supervisor's requests and the controller's currents into frames. The bridge above it
//! (freshness, safety, control) is the same whatever the drives speak; a profile knows one
//! wire protocol and nothing else. Today's profile: [`native::Native`] (quartet.dbc).

pub mod cia402;
pub mod native;

use quartet_dbc::{CanFrame, FaultCode};
use quartet_record::BridgeStats;

use crate::supervisor::Action;

/// What the bridge knows of one drive.
#[derive(Clone, Copy, Debug)]
pub struct DriveView {
    /// Feedback answering the last command arrived.
    pub fresh: bool,
    /// Consecutive cycles without it.
    pub missing: u32,
    /// Unwrapped encoder counts.
    pub counts: i64,
    /// Raw encoder counts of the last feedback, as on the wire.
    pub counts_raw: u32,
    /// Measured current (A).
    pub current_a: f64,
    /// What its last feedback said of itself.
    pub flags: DriveFlags,
    /// Receive time of the last feedback (ns, CLOCK_MONOTONIC).
    pub rx_ns: u64,
    /// Fault code from the last heartbeat or emergency.
    pub fault: FaultCode,
    /// A first (absolute) position has arrived.
    pub started: bool,
    /// What the profile's own supervision of the drive saw (CiA 402: its heartbeat).
    pub alarm: Option<Alarm>,
    /// The last emergency message (CiA 301 EMCY: error code, error register); None until
    /// one arrives and after an error reset (code 0).
    pub emergency: Option<(u16, u8)>,
    /// CiA 402: the last statusword (0x6041) its TPDO carried; None for other profiles.
    pub statusword: Option<u16>,
}

/// The status bits of a drive's feedback (quartet.dbc `DriveFeedback`; CiA 402: read from
/// its statusword).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DriveFlags {
    /// It applies its setpoint (CiA 402: Operation enabled).
    pub enabled: bool,
    /// Its command watchdog expired: commands stopped arriving in time.
    pub watchdog: bool,
    /// Its current exceeded its own limit.
    pub overcurrent: bool,
    /// It is in fault.
    pub fault: bool,
}

impl DriveFlags {
    /// As recorded (`fb_status`) and on the wire: enabled bit 0, watchdog 1, overcurrent 2,
    /// fault 3.
    pub fn bits(self) -> u8 {
        self.enabled as u8
            | (self.watchdog as u8) << 1
            | (self.overcurrent as u8) << 2
            | (self.fault as u8) << 3
    }

    /// Watchdog or fault: a drive that will not follow its commands.
    pub fn in_trouble(self) -> bool {
        self.watchdog || self.fault
    }
}

/// A drive's trouble that is neither a fault it reports nor missing feedback.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Alarm {
    /// Its heartbeat has been silent for this long (ms), beyond the consumer time.
    HeartbeatLost {
        /// Silent for (ms).
        ms: u32,
    },
    /// It sent a boot-up message after start-up: it reset.
    Rebooted,
}

impl Default for DriveView {
    fn default() -> Self {
        DriveView {
            fresh: false,
            missing: 0,
            counts: 0,
            counts_raw: 0,
            current_a: 0.0,
            flags: DriveFlags::default(),
            rx_ns: 0,
            fault: FaultCode::NoFault,
            started: false,
            alarm: None,
            emergency: None,
            statusword: None,
        }
    }
}

/// Frames a profile asks the bridge to send, in order (at most [`Frames::CAPACITY`]).
#[derive(Clone, Copy, Debug)]
pub struct Frames {
    buf: [CanFrame; Frames::CAPACITY],
    n: usize,
}

impl Frames {
    /// The most frames one request or command takes.
    pub const CAPACITY: usize = 8;

    /// None yet.
    pub fn new() -> Self {
        Frames {
            buf: [CanFrame::default(); Frames::CAPACITY],
            n: 0,
        }
    }

    /// Appends `f`. Panics beyond the capacity: a profile's requests are fixed sequences.
    pub fn push(&mut self, f: CanFrame) {
        self.buf[self.n] = f;
        self.n += 1;
    }

    /// The frames, in order.
    pub fn as_slice(&self) -> &[CanFrame] {
        &self.buf[..self.n]
    }
}

impl Default for Frames {
    fn default() -> Self {
        Self::new()
    }
}

/// Where a profile counts what it rejected, and how it raises an E2E burst.
pub struct Wire<'a> {
    /// The cycle (for burst windows).
    pub k: u64,
    /// The bridge's counters (CRC and counter errors, foreign frames, feedback accepted).
    pub stats: &'a mut BridgeStats,
    /// Set to the drive (1..4) whose errors exceeded the burst limit.
    pub e2e_burst: &'a mut Option<u8>,
}

/// One wire protocol of the drives. Real-time safe: no allocation, no blocking.
pub trait DriveProfile: Send {
    /// A received frame (already recorded): updates the views, counts what it rejects.
    fn take(&mut self, frame: &CanFrame, rx_ns: u64, drives: &mut [DriveView; 4], wire: Wire);
    /// The end of a cycle's drain: frames held back until then are decided.
    fn end_drain(&mut self, drives: &mut [DriveView; 4], wire: Wire);
    /// The frames that carry out a supervisor's request to every drive.
    fn request(&mut self, action: Action) -> Frames;
    /// Called every cycle while enabling, after the supervisor's request: frames that take
    /// the drives further towards enabled (a profile whose drives need several steps).
    fn enabling(&mut self) -> Frames {
        Frames::new()
    }
    /// The cyclic command: `currents_a` applied (already saturated) or, without `apply`,
    /// zero current on every drive.
    fn command(&mut self, currents_a: [f64; 4], apply: bool) -> Frames;
    /// Receive time (ns, CLOCK_MONOTONIC) of the last SYNC that someone else (the kernel)
    /// sent and this profile read back: the start of the bus's period, to which the loop
    /// re-phases. None while the loop paces the bus itself.
    fn sync_seen_ns(&self) -> Option<u64> {
        None
    }
    /// The frame that the bus's kernel could send on its own clock in place of the loop
    /// (CiA 402: the SYNC), if this protocol has one.
    fn cyclic_frame(&self) -> Option<CanFrame> {
        None
    }
    /// The kernel sends [`Self::cyclic_frame`] from now on: the cyclic command leaves it out.
    fn cyclic_by_kernel(&mut self) {}
}
