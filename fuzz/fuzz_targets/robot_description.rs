//! The robot description (`robot = "..."` of a configuration, `--robot`).
//! Invariant: nothing panics; a description that parses builds its mechanism.
#![no_main]
use libfuzzer_sys::fuzz_target;
use quartet_model::description::Description;

fuzz_target!(|input: &[u8]| {
    if let Ok(text) = std::str::from_utf8(input) {
        if let Ok(d) = Description::parse(text) {
            let r = quartet_model::robot::Robot::as_built(&d);
            let _ = (r.drive.rad_per_count(), r.drive.torque_limit());
        }
    }
});
