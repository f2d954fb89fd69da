//! The paper's experiments reproduced offline: the acceptance conditions of each.

use quartet_control::ControlConfig;
use quartet_experiments::{run, Actuators, Experiment};
use quartet_model::Description;
use serde_json::Value;

/// The experiment as `quartet experiment` runs it: with the drives as in the HIL loop.
fn summary(which: Experiment) -> Value {
    summary_with(which, Actuators::Hil)
}

fn summary_with(which: Experiment, actuators: Actuators) -> Value {
    run(
        which,
        &Description::default_robot(),
        &ControlConfig::default(),
        actuators,
    )
    .unwrap()
    .summary
}

fn f(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path:?} missing in {v}"))
}

#[test]
fn fig8_unproductive_sum_grows_then_the_projection_removes_it_without_a_bump() {
    let s = summary(Experiment::Fig8);
    eprintln!("{s}");
    let (u10, u158, u178) = (
        f(&s, &["unproductive_norm_at_10s"]),
        f(&s, &["unproductive_norm_at_15_8s"]),
        f(&s, &["unproductive_norm_at_17_8s"]),
    );
    assert!(
        u158 > u10,
        "the unproductive part grows during the hold: {u10} -> {u158}"
    );
    assert!(u10 > 0.1, "and it is substantial: {u10} N m at 10 s");
    assert!(
        u178 < 0.01 * u158,
        "the projection removes it: {u158} -> {u178}"
    );
    assert!(f(&s, &["torque_norm_at_17_8s"]) < f(&s, &["torque_norm_at_15_8s"]));
    assert!(f(&s, &["max_position_error_after_switch_mm"]) < 0.1);
}

#[test]
fn fig9_gpc_loads_the_motors_less_than_psd_and_tracks_as_well() {
    // Fig. 9's claims hold with the HIL drives (the encoders a period old, the current
    // loop's lag) as with the ideal ones the tuning was chosen on.
    for actuators in [Actuators::Hil, Actuators::Ideal] {
        fig9_claims(&summary_with(Experiment::Fig9, actuators), actuators);
    }
}

fn fig9_claims(s: &Value, actuators: Actuators) {
    eprintln!("{s}");
    let psd_load = f(s, &["psd", "motor_load"]);
    let psd_rms = f(s, &["psd", "rms_error_mm"]);
    // Fig. 9's claim for both GPC forms: less motor load than even PSD + projection.
    let projection_load = f(s, &["psd-projection", "motor_load"]);
    for gpc in ["gpc", "gpc-incremental"] {
        assert!(
            f(s, &[gpc, "motor_load"]) < 0.5 * projection_load,
            "{gpc} motor load"
        );
        assert!(
            f(s, &[gpc, "rms_error_mm"]) <= 1.5 * psd_rms,
            "{gpc} RMS error"
        );
    }
    // The incremental form at λ_inc = 5e-4, τ = 1 s, α = 0.16. HIL drives (the default):
    // 0.052 N² m² s at 0.0166 mm RMS, where the tuning before (2e-4, 0.1 s, 0.25) gave
    // 0.071 at 0.0170 mm; its torque ripple above 20 Hz in the hold 0.015 N m (0.056
    // before; absolute GPC 0.020, PSD + projection 0.018). Ideal drives: 0.052 at 0.0159
    // mm (the tuning before: 0.064 at 0.0141), ripple 0.026.
    let inc = |k| f(s, &["gpc-incremental", k]);
    let (load, rms, ripple) = match actuators {
        Actuators::Hil => (0.055, 0.0170, 0.02),
        Actuators::Ideal => (0.055, 0.0165, 0.03),
    };
    assert!(
        inc("motor_load") < load && inc("rms_error_mm") < rms && inc("hold_ripple_nm") < ripple,
        "{actuators:?}: {s}"
    );
    // The projection also removes PSD's fighting during the motion.
    assert!(f(s, &["psd-projection", "motor_load"]) < psd_load);
    for k in ["psd", "psd-projection", "gpc", "gpc-incremental"] {
        assert!(
            f(s, &[k, "true_rms_error_mm"]) >= f(s, &[k, "rms_error_mm"]),
            "{k}: the calibration bias is not observable"
        );
    }
}

#[test]
fn offset_incremental_gpc_is_offset_free_and_absolute_is_not() {
    let s = summary(Experiment::Offset);
    eprintln!("{s}");
    let inc = f(&s, &["gpc-incremental", "steady_error_mm"]);
    let abs = f(&s, &["gpc", "steady_error_mm"]);
    assert!(inc <= 0.05, "incremental steady error {inc} mm");
    assert!(
        abs > 10.0 * inc,
        "absolute {abs} mm vs incremental {inc} mm"
    );
    // The paper's pure incremental form (no disturbance estimate) shrinks the offset but
    // does not remove it: 0.116 mm at λ_inc = 5e-4 against the absolute form's 0.141
    // (0.072 against 0.110 at λ_inc = 2e-4, α = 0.25: the smaller λ, the more it
    // integrates).
    let paper = f(&s, &["gpc-incremental-paper", "steady_error_mm"]);
    assert!(
        paper < 0.9 * abs && paper > 10.0 * inc,
        "paper form {paper} mm, absolute {abs} mm, with the estimate {inc} mm"
    );
}

#[test]
fn limits_constrained_gpc_stays_within_them_and_tracks_better_than_clipping() {
    let s = summary(Experiment::Limits);
    eprintln!("{s}");
    let limit = f(&s, &["current_limit_a"]);
    // The limit is below what the unconstrained GPC asks: the clipped baseline saturates.
    assert!(f(&s, &["unlimited_peak_current_a"]) > 1.2 * limit, "{s}");
    assert!(f(&s, &["gpc", "saturated_cycles"]) > 400.0, "{s}");
    let (clip, con) = (|k| f(&s, &["gpc", k]), |k| f(&s, &["gpc-constrained", k]));
    // The constrained GPC plans within the limits: never asks beyond them.
    assert_eq!(con("saturated_cycles"), 0.0, "{s}");
    assert!(con("max_current_a") <= limit, "{s}");
    assert!(con("cycles_limits_active") > 300.0, "{s}");
    // Where the request can be met at all it is delivered along its own direction (the
    // null space used); clipping each drive turns it by degrees.
    assert!(con("max_angle_feasible_deg") <= 1.0, "{s}");
    assert!(clip("max_angle_feasible_deg") > 2.0, "{s}");
    // Beyond reach the request keeps its direction too, scaled down, the shortfall told;
    // clipping turns it by 15°.
    assert!(con("max_angle_deg") <= 1e-3, "{s}");
    assert!(clip("max_angle_deg") > 10.0, "{s}");
    assert!(
        con("max_shortfall") > 0.1 && con("max_shortfall") < 1.0,
        "{s}"
    );
    assert_eq!(clip("max_shortfall"), 0.0);
    // Measured 0.153 against 0.173 mm RMS (0.885×), 0.94 against 1.06 mm at most: the
    // error left is where no allocation delivers what the trajectory needs (212 cycles).
    assert!(con("rms_error_mm") < 0.9 * clip("rms_error_mm"), "{s}");
    assert!(con("max_error_mm") < 0.9 * clip("max_error_mm"), "{s}");
    assert!(
        con("infeasible_request_cycles") < 0.5 * clip("saturated_cycles"),
        "{s}"
    );
    // With the reference time-scaled where the drives fall short, the constrained GPC
    // follows it at less than half the clipped GPC's error (measured 0.071 against 0.173
    // mm RMS, 0.169 against 1.06 mm at most), within the limit, for 3.6 ms of time given
    // up; against the reference on the loop's clock it is behind by those ms (0.47 mm RMS).
    let sc = |k| f(&s, &["gpc-constrained-scaled", k]);
    assert!(f(&s, &["rms_ratio_scaled_to_clipped"]) <= 0.5, "{s}");
    assert!(sc("rms_error_mm") <= 0.5 * clip("rms_error_mm"), "{s}");
    assert!(sc("max_error_mm") <= 0.5 * clip("max_error_mm"), "{s}");
    assert_eq!(sc("saturated_cycles"), 0.0, "{s}");
    assert!(sc("max_current_a") <= limit, "{s}");
    assert!(sc("max_angle_feasible_deg") <= 1.0, "{s}");
    assert!(sc("path_lag_s") > 1e-3 && sc("path_lag_s") < 0.02, "{s}");
    assert!(
        sc("min_path_rate") < 1.0 && sc("min_path_rate") > 0.9,
        "{s}"
    );
    assert!(sc("on_time_rms_error_mm") > sc("rms_error_mm"), "{s}");
    // Without time scaling the path time is the loop's.
    assert_eq!((con("path_lag_s"), con("min_path_rate")), (0.0, 1.0), "{s}");
}
