//! The tolerant MCAP reader and the analysis behind `quartet analyze`, on arbitrary bytes
//! (which libFuzzer grows from a real recording in the corpus, see scripts/fuzz.sh).
//! Invariants: nothing panics or hangs; what was recovered is consistent with the damage
//! the reader reports; the metrics and report of whatever was recovered are computed.
#![no_main]
use libfuzzer_sys::fuzz_target;
use quartet_record::read::{read_bytes, ReadOptions};
use std::path::Path;

fuzz_target!(|input: &[u8]| {
    let opts = ReadOptions {
        keep_frames: true,
        progress: None,
    };
    if let Ok(rec) = read_bytes(Path::new("fuzz.mcap"), input, opts) {
        let r = &rec.recovery;
        assert!(
            r.bytes_read <= r.bytes,
            "read {} of {} bytes",
            r.bytes_read,
            r.bytes
        );
        let m = quartet_analysis::metrics::compute(&rec, 1e-3, None);
        let _ = quartet_analysis::report::markdown(&m, &[]);
    }
});
