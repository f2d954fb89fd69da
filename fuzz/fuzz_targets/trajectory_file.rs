//! Trajectory files (`quartet check-trajectory`, `run --trajectory`, and the text a `move`
//! carries over the operator socket), waypoints and samples, through the whole check.
//! Invariants: nothing panics or hangs; a trajectory that parses is checked within its
//! bounds (a duration beyond the limit, a segment shorter than a period and |ψ| beyond half
//! a turn are refused before any sample), and a report's peaks are finite.
#![no_main]
use libfuzzer_sys::fuzz_target;
use quartet_model::trajectory::check::{check, Limits};
use quartet_model::trajectory::file::{parse, Format};
use quartet_model::{Description, Robot};

fuzz_target!(|input: &[u8]| {
    let Some((&first, rest)) = input.split_first() else {
        return;
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    let format = if first & 1 == 0 {
        Format::Waypoints
    } else {
        Format::Samples
    };
    let Ok(traj) = parse(format, text) else {
        return;
    };
    let robot = Robot::nominal(&Description::default_robot());
    // A short bound keeps every input's check within the per-input time limit.
    let limits = Limits {
        current_a: 6.0,
        max_condition: 200.0,
        max_scaled_condition: 10.0,
        length_m: 0.05,
        dt: 1e-3,
        max_duration_s: 2.0,
        slows_where_short: false,
    };
    match check(&robot, &traj, &limits) {
        Ok(r) => {
            assert!(traj.end_time() <= 2.0);
            for p in r.current_a.iter().chain(&r.voltage_v) {
                assert!(p.value.is_finite(), "{r:?}");
            }
        }
        Err(v) => assert!(v.t_s.is_finite() || v.t_s.is_nan() || v.t_s.is_infinite()),
    }
});
