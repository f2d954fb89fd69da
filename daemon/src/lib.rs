//! quartet: the hardware-in-the-loop bridge for a redundantly actuated planar parallel robot.
//!
//! Library part of the daemon: the controllers ([`control`]) and the offline experiments
//! that reproduce the paper's figures ([`experiment`]), the runtime ([`runtime`]) and the
//! post-analysis of its recordings ([`analysis`]).
#![deny(missing_docs)]

pub mod analysis;
pub mod control;
pub mod experiment;
pub mod runtime;
