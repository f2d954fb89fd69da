//! Post-analysis of recordings (`quartet analyze`): the metrics with stable JSON keys, the
//! figures of the paper's Fig. 8 and Fig. 9 for one's own runs, the report, and the drives'
//! ground truth. Reading (also a truncated recording) is quartet-record's.
#![deny(missing_docs)]

pub mod figures;
pub mod metrics;
pub mod report;
pub mod streamed;
pub mod truth;

pub use quartet_record::read;
