pub mod dbc;
pub mod experiment;
