//! Offline experiments.
