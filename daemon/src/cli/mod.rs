pub mod daemon;
pub mod dbc;
pub mod experiment;
