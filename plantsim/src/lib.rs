//! quartet-plantsim: four emulated current-controlled DC motor drives attached to the
//! as-built robot, speaking the quartet.dbc protocol on a CAN bus, with realistic sensors and
//! seeded fault injection.
//!
//! - [`drive`]: motor, PI current loop, encoder, current sensor, I²t;
//! - [`core`]: the drives' protocol behaviour and the mechanism in simulated time;
//! - [`faults`]: the fault plan and what was injected;
//! - [`runner`]: lockstep and real-time operation on any [`quartet_dbc::transport::Bus`],
//!   so that the daemon's demo can run the plant in-process on the embedded bus.
#![deny(missing_docs)]

pub mod cia402;
pub mod core;
pub mod drive;
pub mod faults;
pub mod runner;
pub mod summary;

pub use crate::core::{PlantConfig, PlantCore, PlantError};
pub use faults::FaultPlan;
pub use runner::{run, Mode, RunError, Stop, Timing, TruthLog};
