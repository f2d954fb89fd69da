//! The robot: a planar parallel robot with 3 degrees of freedom (x, y, ψ) and four RRR legs,
//! each driven at its base joint (redundant actuation, r = 4 > n = 3).
//!
//! Pure math, no I/O, no clocks: the robot description ([`description`]), nominal and
//! as-built robots ([`robot`]), kinematics ([`kinematics`]), dynamics per the paper's
//! eq. (1)–(6) ([`dynamics`]), a fixed-step integrator for the plant ([`integrate`]), the
//! constrained (DAE) reference integration used to verify the reduction ([`dae`]) and the
//! trajectory planner after the paper's Fig. 7 ([`trajectory`]).
#![deny(missing_docs)]

pub mod dae;
pub mod description;
pub mod dynamics;
pub mod integrate;
pub mod kinematics;
pub mod rng;
pub mod robot;
pub mod thermal;
pub mod trajectory;
pub mod workspace;

pub use description::{Description, DescriptionError};
pub use integrate::MechState;
pub use kinematics::{Configuration, Jacobian, KinematicsError, Pose};
pub use robot::Robot;
