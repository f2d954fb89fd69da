//! The emulator's fault plan (`quartet-plantsim --faults`, `demo --faults`).
//! Invariant: nothing panics.
#![no_main]
use libfuzzer_sys::fuzz_target;
use quartet_plantsim::FaultPlan;

fuzz_target!(|input: &[u8]| {
    if let Ok(text) = std::str::from_utf8(input) {
        let _ = FaultPlan::parse(text);
    }
});
