//! quartet-plantsim: four emulated current-controlled DC motor drives attached to the
//! as-built robot, speaking the quartet.dbc protocol on a CAN bus, with realistic sensors and
//! seeded fault injection.
//!
//! - [`drive`]: motor, PI current loop, encoder, current sensor, I²t;
//! - `node`: one drive as a bus node: its state machine, status, E2E checkers and frames;
//! - `mechanism`: the robot the drives move, with their current loops inside each step;
//! - [`faults`]: the fault plan, its injector in the course of a run, what was injected;
//! - [`core`]: the four nodes, the mechanism and the injector in simulated time: frames in,
//!   physics advanced, frames out in bus order;
//! - [`runner`]: lockstep and real-time operation on any [`quartet_can::transport::Bus`],
//!   so that the daemon's demo can run the plant in-process on the embedded bus.
#![deny(missing_docs)]

pub mod cia402;
pub mod core;
pub mod drive;
pub mod faults;
mod mechanism;
mod node;
pub mod runner;
pub mod summary;
pub mod thread;

pub use crate::core::{PlantConfig, PlantCore, PlantError};
pub use faults::FaultPlan;
pub use runner::{run, Mode, RunError, Stop, Timing, TruthLog};
