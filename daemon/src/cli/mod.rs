pub mod analyze;
pub mod daemon;
pub mod dbc;
pub mod experiment;
