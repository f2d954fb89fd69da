pub mod analyze;
pub mod ctl;
pub mod daemon;
pub mod dbc;
pub mod doctor;
pub mod experiment;
mod floor;
mod outdir;
pub mod trajectory;
