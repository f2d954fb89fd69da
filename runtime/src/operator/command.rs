//! What the operator side hands the loop: validated requests, through a lock-free ring
//! (`rtrb`), taken at the start of a cycle. Whatever a request carries (a trajectory) comes
//! back through a second ring to be freed outside the loop: the loop neither allocates nor
//! frees.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use quartet_control::{Controller, ControllerKind};
use quartet_model::trajectory::Trajectory;

/// One request for the loop.
#[derive(Debug)]
pub enum Command {
    /// Follow this trajectory from now on: an approach from the reference held to its start
    /// (already checked against the limits; the ring gives back the one replaced).
    Move(Box<Trajectory>),
    /// Hold where the reference is now ([`Trajectory::hold_here`], placed by the loop).
    Hold(Box<Trajectory>),
    /// Hand the loop to this controller (built here, outside the loop) of this kind,
    /// bumpless: it starts from what the one before commanded (the ring gives back the one
    /// replaced).
    Controller(Box<Controller>, ControllerKind),
    /// The PSD's reductive projection on or off (bumpless by its construction, A P = A).
    Projection(bool),
    /// Safe-stop at once.
    SafeStop,
}

/// Requests in flight at most (a full ring refuses the request: "busy").
pub const RING: usize = 16;

/// The loop's ends of the two rings.
pub struct LoopEnd {
    /// Requests in.
    pub commands: rtrb::Consumer<Command>,
    /// What the requests carried out (the replaced trajectories), to be freed outside.
    pub retired: rtrb::Producer<Command>,
    /// Safe-stop asked: read (and cleared) every cycle, before the ring; a flag, so that a
    /// full ring never refuses it.
    pub safe_stop: Arc<AtomicBool>,
}

/// The operator side's ends.
pub struct OperatorEnd {
    /// Requests out.
    pub commands: rtrb::Producer<Command>,
    /// Replaced trajectories back.
    pub retired: rtrb::Consumer<Command>,
    /// Set to safe-stop.
    pub safe_stop: Arc<AtomicBool>,
}

/// The two rings, both ends.
pub fn rings() -> (LoopEnd, OperatorEnd) {
    let (cp, cc) = rtrb::RingBuffer::new(RING);
    // Twice as deep: the operator side empties it before each request it sends, so it
    // never fills.
    let (rp, rc) = rtrb::RingBuffer::new(2 * RING);
    let safe_stop = Arc::new(AtomicBool::new(false));
    (
        LoopEnd {
            commands: cc,
            retired: rp,
            safe_stop: safe_stop.clone(),
        },
        OperatorEnd {
            commands: cp,
            retired: rc,
            safe_stop,
        },
    )
}
