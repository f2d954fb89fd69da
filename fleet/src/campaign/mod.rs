//! `quartet campaign GRID.toml --jobs N --dataset DIR`: every point of a grid
//! ([`grid`]) as a lockstep run of `quartet demo` in a process of its own, `N` at a time,
//! each recorded and exported into the dataset as it ends; one line of progress. Resumable:
//! a point whose run (same campaign, point, version and commit) is already in the dataset's
//! `runs` table is skipped, so a campaign stopped by a signal or a reboot goes on where it
//! stopped, and a new build runs the grid again.
//!
//! The campaign's files go under `DIR/_campaign/NAME/`: each point's configuration
//! (`POINT.toml`) and robot (`robot-POINT.toml`), its recording (`POINT-UNIXMS.mcap`, never
//! overwritten) and the run's output (`POINT-UNIXMS.log`). The dataset's readers do not see
//! them: they read `runs/`, `cycles/`, `events/`, `frames/`.

pub mod grid;
pub mod run;

pub use grid::{Grid, Point};
pub use run::{run, Options, Outcome, Summary};
