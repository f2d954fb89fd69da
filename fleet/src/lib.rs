//! The fleet's dataset: every recording as rows of one Parquet dataset, Hive-partitioned by
//! rig, date and run (`docs/dataset.md`): `runs` (a row per recording: identity and every
//! key of metrics.json), `cycles` (a row per control cycle), `events` (lifecycle changes
//! and operator notes), `frames` (every CAN frame, on request). The columns of `cycles`,
//! `events` and `frames` are quartet-record's column tables
//! ([`quartet_record::columns`]); those of `runs` come from the metrics' type ([`runs`]).
#![deny(missing_docs)]

pub mod campaign;
pub mod docs;
pub mod export;
pub mod query;
pub mod runs;
pub mod table;
