//! The daemon's TOML configuration (`quartet check-config`, `run`, `demo --config`).
//! Invariants: nothing panics; a configuration that parses yields its controller settings.
#![no_main]
use libfuzzer_sys::fuzz_target;
use quartet_runtime::config::DaemonConfig;

fuzz_target!(|input: &[u8]| {
    if let Ok(text) = std::str::from_utf8(input) {
        if let Ok(cfg) = DaemonConfig::parse(text) {
            let _ = cfg.control();
            let _ = cfg.period_s();
        }
    }
});
