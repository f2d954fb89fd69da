//! quartet: the hardware-in-the-loop bridge for a redundantly actuated planar parallel robot.
//!
//! The binary crate's library: the offline experiments that reproduce the paper's figures
//! ([`experiment`]). The layers it wires together are crates of their own:
//! quartet-model, quartet-dbc, quartet-control, quartet-record, quartet-analysis,
//! quartet-runtime and quartet-plantsim.
#![deny(missing_docs)]

pub mod experiment;
