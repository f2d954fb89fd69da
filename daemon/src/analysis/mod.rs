//! Post-analysis of recordings (`quartet analyze`, `quartet replay`): reading a recording
//! (also a truncated one), the metrics with stable JSON keys, the figures of the paper's
//! Fig. 8 and Fig. 9 for one's own runs, the report, and deterministic replay.

pub mod figures;
pub mod metrics;
pub mod read;
pub mod replay;
pub mod report;
pub mod truth;
