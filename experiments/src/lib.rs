//! The paper's experiments reproduced offline (`quartet experiment fig8|fig9|offset`).
//!
//! - **fig8**: PSD without projection along the Fig. 7 trajectory, then a hold at the final
//!   pose: the drives fight over the imperfect model and the unproductive part of the sum
//!   channels grows; at 15.8 s the reductive projection switches on and removes it.
//! - **fig9**: the trajectory with PSD, PSD + projection, GPC absolute and GPC incremental:
//!   tracking errors and motor load ∫Σuᵢ² dt.
//! - **offset**: a hold under a constant unmodelled force (the plane tilted by 2°):
//!   steady observed error of absolute vs incremental GPC.
//! - **limits** (not in the paper): Fig. 7 at 1.5× speed with the drive current limited to
//!   [`LIMITS_CURRENT_A`], below what the unconstrained GPC asks: GPC with each drive
//!   clipped after the DEMUX against the constrained GPC, which plans within the limits and
//!   allocates into the four drives with the null space; and the constrained GPC once more
//!   with the reference time-scaled where it falls short ([`quartet_control::time_scaling`]):
//!   its errors are against the reference it follows, r(τ), and `on_time_rms_error_mm`
//!   against r(t), with the time given up (`path_lag_s`).
//!
//! Errors are reported side by side as *observed* (reference − pose estimated from the
//! encoders through the nominal model) and *true* (reference − the plant's pose).

#![deny(missing_docs)]

pub mod page;
pub mod sim;

use std::io::Write;
use std::path::Path;

use nalgebra::Vector2;
use quartet_model::kinematics::Pose;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};
use serde_json::{json, Value};

use self::sim::{
    at, mean_over, motor_load, position_error, simulate, Actuation, Cycle, Scenario, SimError,
};
use quartet_control::time_scaling::TimeScalingConfig;
use quartet_control::{ControlConfig, ControllerKind};

/// Which experiment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Experiment {
    /// Wind-up of the sum channels and its compensation.
    Fig8,
    /// Controller comparison.
    Fig9,
    /// Steady error under a constant unmodelled force.
    Offset,
    /// Drive limits: clipping against constraints.
    Limits,
}

/// Time the projection switches on in fig8 (s).
pub const FIG8_SWITCH_S: f64 = 15.8;
/// Plane tilt of the offset experiment (deg). 2° rather than the example 0.5°: the
/// absolute form's offset is then about five encoder counts instead of one: an effect to be
/// shown must be many counts, not one (one count is about 40 µm at the end of a link).
pub const OFFSET_TILT_DEG: f64 = 2.0;

/// Speed-up of Fig. 7 in the limits experiment.
pub const LIMITS_SPEEDUP: f64 = 1.5;
/// The drives' current limit in the limits experiment (A): below what the unconstrained GPC
/// asks at [`LIMITS_SPEEDUP`] (`unlimited_peak_current_a`), so that clipping saturates
/// and some requests are beyond any allocation's reach (what each run gives now:
/// docs/experiments.md, generated from this experiment).
pub const LIMITS_CURRENT_A: f64 = 0.6;

/// Result of an experiment: the JSON summary and the time series per run.
pub struct Outcome {
    /// Stable keys, see the module docs.
    pub summary: Value,
    /// (run name, cycles).
    pub runs: Vec<(String, Vec<Cycle>)>,
}

fn mm(v: f64) -> f64 {
    v * 1e3
}

/// The drives the experiments simulate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Actuators {
    /// As the HIL drives in lockstep: a period of measurement delay and the current loop
    /// ([`Actuation::hil`]). What offline bounds should mean: the same as HIL ones.
    #[default]
    Hil,
    /// Ideal torque sources read at the sample instant (the paper's simulation, and these
    /// experiments until issue 16: the fixtures of tests/fixtures/f082af7 were made so).
    Ideal,
}

/// The control period of every experiment (s), the loop's default.
pub const PERIOD_S: f64 = 1e-3;

fn scenario(
    actuation: Actuation,
    controller: ControllerKind,
    duration_s: f64,
    trajectory: Trajectory,
) -> Scenario {
    Scenario {
        controller,
        duration_s,
        period_s: PERIOD_S,
        substeps: 4,
        trajectory,
        projection_on_at_s: None,
        anti_windup: true,
        actuation,
        time_scaling: None,
        project_output: false,
    }
}

/// Runs an experiment on the robot `desc` with controller settings `cfg` and the drives
/// `actuators`.
pub fn run(
    which: Experiment,
    desc: &Description,
    cfg: &ControlConfig,
    actuators: Actuators,
) -> Result<Outcome, SimError> {
    let actuation = match actuators {
        Actuators::Hil => Actuation::hil(desc),
        Actuators::Ideal => Actuation::Ideal,
    };
    let nominal = Robot::nominal(desc);
    let plant = Robot::as_built(desc);
    let mut outcome = match which {
        Experiment::Fig8 => fig8(&plant, &nominal, cfg, actuation, &desc.drives),
        Experiment::Fig9 => fig9(&plant, &nominal, cfg, actuation),
        Experiment::Offset => offset(&plant, &nominal, cfg, actuation),
        Experiment::Limits => limits(&plant, &nominal, cfg, actuation),
    }?;
    outcome.summary["actuators"] = json!(match actuators {
        Actuators::Hil => "hil",
        Actuators::Ideal => "ideal",
    });
    Ok(outcome)
}

fn unproductive_norm(c: &Cycle) -> f64 {
    c.out.unproductive.norm()
}

fn torque_norm(c: &Cycle) -> f64 {
    c.u.norm()
}

/// What the run's currents would do to real drives by their I²t rating (the offline plant
/// does not trip): the largest thermal load, its drive, when it would have tripped, and the
/// largest current.
fn i2t(cycles: &[Cycle], robot: &Robot, drives: &quartet_model::description::Drives) -> Value {
    let mut th = [quartet_model::thermal::Thermal::default(); 4];
    let (mut peak, mut drive, mut trip, mut max_a) = (0.0f64, 1usize, None, 0.0f64);
    for c in cycles {
        for (i, t) in th.iter_mut().enumerate() {
            let a = c.u[i].abs() / robot.drive.torque_per_amp();
            max_a = max_a.max(a);
            let tripped = t.step(
                a,
                drives.continuous_current_a,
                drives.thermal_time_constant_s,
                PERIOD_S,
            );
            if tripped && trip.is_none() {
                trip = Some(c.t);
                drive = i + 1;
            }
            if t.load > peak && trip.is_none() {
                (peak, drive) = (t.load, i + 1);
            }
            peak = peak.max(t.load);
        }
    }
    json!({
        "peak_load": peak,
        "drive": drive,
        "trips_at_s": trip,
        "max_current_a": max_a,
        "continuous_current_a": drives.continuous_current_a,
    })
}

fn fig8(
    plant: &Robot,
    nominal: &Robot,
    cfg: &ControlConfig,
    act: Actuation,
    drives: &quartet_model::description::Drives,
) -> Result<Outcome, SimError> {
    let mut sc = scenario(act, ControllerKind::PsdProjection, 20.0, Trajectory::fig7());
    sc.projection_on_at_s = Some(FIG8_SWITCH_S);
    let cycles = simulate(plant, nominal, cfg, &sc)?;
    let ts = FIG8_SWITCH_S;
    // Quantities averaged over the 100 ms before each instant (encoder quantisation makes
    // single samples noisy).
    let avg = |t: f64, f: &dyn Fn(&Cycle) -> f64| mean_over(&cycles, t - 0.1, t, f);
    let x_switch = at(&cycles, ts, |c| c.x_true.x);
    let y_switch = at(&cycles, ts, |c| c.x_true.y);
    let bump = cycles
        .iter()
        .filter(|c| c.t >= ts)
        .map(|c| (Vector2::new(c.x_true.x, c.x_true.y) - Vector2::new(x_switch, y_switch)).norm())
        .fold(0.0, f64::max);
    // The projection alone (12), without the added decay of what the sum channels hold.
    let mut pure = cfg.clone();
    pure.psd.projection_decay_s = f64::INFINITY;
    let alone = simulate(plant, nominal, &pure, &sc)?;
    let avg_alone = |t: f64, f: &dyn Fn(&Cycle) -> f64| mean_over(&alone, t - 0.1, t, f);
    // How fast the unproductive part grows in the hold before the switch, and after it with
    // the projection alone (N m/s).
    let growth_before = (avg(ts, &unproductive_norm) - avg(10.0, &unproductive_norm)) / (ts - 10.0);
    let growth_alone =
        (avg_alone(20.0, &unproductive_norm) - avg_alone(ts, &unproductive_norm)) / (20.0 - ts);
    let summary = json!({
        "projection_alone": {
            "unproductive_norm_at_15_8s": avg_alone(ts, &unproductive_norm),
            "unproductive_norm_at_17_8s": avg_alone(17.8, &unproductive_norm),
            "unproductive_norm_at_20s": avg_alone(20.0, &unproductive_norm),
            "torque_norm_at_17_8s": avg_alone(17.8, &torque_norm),
            "unproductive_growth_after_switch_nm_per_s": growth_alone,
            "i2t": i2t(&alone, plant, drives),
        },
        "i2t": i2t(&cycles, plant, drives),
        "unproductive_growth_before_switch_nm_per_s": growth_before,
        "projection_decay_s": cfg.psd.projection_decay_s,
        "experiment": "fig8",
        "controller": "psd, projection switched on at 15.8 s",
        "unproductive_norm_at_10s": avg(10.0, &unproductive_norm),
        "unproductive_norm_at_15_8s": avg(ts, &unproductive_norm),
        "unproductive_norm_at_17_8s": avg(17.8, &unproductive_norm),
        "torque_norm_at_15_8s": avg(ts, &torque_norm),
        "torque_norm_at_17_8s": avg(17.8, &torque_norm),
        "max_position_error_after_switch_mm": mm(bump),
        "units": {"unproductive_norm": "N m", "torque_norm": "N m"},
    });
    Ok(Outcome {
        summary,
        runs: vec![("fig8".into(), cycles), ("projection-alone".into(), alone)],
    })
}

/// √(mean of squares).
fn rms_of(v: &[f64]) -> f64 {
    (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
}

/// Errors against each cycle's reference (r(τ) where the reference is time-scaled).
fn tracking(cycles: &[Cycle], t_end: f64) -> Value {
    let sel: Vec<&Cycle> = cycles.iter().filter(|c| c.t <= t_end).collect();
    let obs: Vec<f64> = sel
        .iter()
        .map(|c| position_error(&c.x_ref, &c.x_est))
        .collect();
    let tru: Vec<f64> = sel
        .iter()
        .map(|c| position_error(&c.x_ref, &c.x_true))
        .collect();
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let psi: Vec<f64> = sel.iter().map(|c| c.x_ref.z - c.x_est.z).collect();
    json!({
        "rms_error_mm": mm(rms_of(&obs)),
        "max_error_mm": mm(max(&obs)),
        "true_rms_error_mm": mm(rms_of(&tru)),
        "true_max_error_mm": mm(max(&tru)),
        "psi_rms_error_deg": rms_of(&psi).to_degrees(),
        "motor_load": motor_load(cycles, PERIOD_S),
        "max_torque_nm": cycles.iter().map(|c| c.u.amax()).fold(0.0, f64::max),
    })
}

/// The ψ weights (m/rad) fig9 runs both GPC forms at besides the configuration's: from the
/// platform radius (the default) to the paper's identity weights.
pub const FIG9_PSI_WEIGHTS: [f64; 5] = [0.05, 0.1, 0.2, 0.5, 1.0];

/// Where fig9's hold begins for the ripple (s): the trajectory ends at 4.5 s.
pub const HOLD_FROM_S: f64 = 4.7;

/// The standard deviation of `x` (sampled every `dt` s) above `cut_hz`: its DFT with the
/// bins up to `cut_hz` (and the mean) removed, by Parseval. A direct DFT: O(n²), offline.
pub fn ripple_above(x: &[f64], dt: f64, cut_hz: f64) -> f64 {
    let n = x.len();
    if n < 2 {
        return 0.0;
    }
    let df = 1.0 / (n as f64 * dt);
    let mut power = 0.0;
    for k in 1..=n / 2 {
        if k as f64 * df <= cut_hz {
            continue;
        }
        let w = -2.0 * std::f64::consts::PI * k as f64 / n as f64;
        let (mut re, mut im) = (0.0, 0.0);
        for (i, v) in x.iter().enumerate() {
            let (s, c) = (w * i as f64).sin_cos();
            re += v * c;
            im += v * s;
        }
        // Both halves of the spectrum but the Nyquist bin, which is its own mirror.
        let twice = if 2 * k == n { 1.0 } else { 2.0 };
        power += twice * (re * re + im * im);
    }
    (power / (n as f64 * n as f64)).sqrt()
}

/// The largest drive's torque ripple above 20 Hz in the hold (N m).
fn hold_ripple(cycles: &[Cycle]) -> f64 {
    (0..4)
        .map(|i| {
            let u: Vec<f64> = cycles
                .iter()
                .filter(|c| c.t > HOLD_FROM_S)
                .map(|c| c.u[i])
                .collect();
            ripple_above(&u, PERIOD_S, 20.0)
        })
        .fold(0.0, f64::max)
}

fn fig9(
    plant: &Robot,
    nominal: &Robot,
    cfg: &ControlConfig,
    act: Actuation,
) -> Result<Outcome, SimError> {
    let tr = Trajectory::fig7();
    let duration = tr.end_time() + 1.5;
    let mut summary = serde_json::Map::new();
    summary.insert("experiment".into(), json!("fig9"));
    summary.insert("duration_s".into(), json!(duration));
    let mut runs = Vec::new();
    for kind in ControllerKind::PAPER {
        let cycles = simulate(
            plant,
            nominal,
            cfg,
            &scenario(act, kind, duration, tr.clone()),
        )?;
        let mut v = tracking(&cycles, duration);
        v["hold_ripple_nm"] = json!(hold_ripple(&cycles));
        summary.insert(kind.name().into(), v);
        runs.push((kind.name().to_string(), cycles));
    }
    // Not in the paper: a PSD whose whole output is projected (the DEMUX's share of the
    // gap), and the least motor load that tracks this motion on this robot.
    let full = Scenario {
        project_output: true,
        ..scenario(act, ControllerKind::Psd, duration, tr.clone())
    };
    let cycles = simulate(plant, nominal, cfg, &full)?;
    summary.insert("psd-full-projection".into(), tracking(&cycles, duration));
    runs.push(("psd-full-projection".to_string(), cycles));
    summary.insert(
        "floor_motor_load".into(),
        json!(floor_motor_load(plant, &tr, duration)),
    );
    // Both GPC forms over ψ weights up to the paper's identity weights (1 m/rad: ψ weighed
    // as metres one for one): where the ranking of the motor loads turns.
    let mut sweep = serde_json::Map::new();
    for w in FIG9_PSI_WEIGHTS {
        let mut weighted = cfg.clone();
        weighted.gpc.psi_weight_m_per_rad = w;
        let mut at = serde_json::Map::new();
        for kind in [ControllerKind::Gpc, ControllerKind::GpcIncremental] {
            let cycles = simulate(
                plant,
                nominal,
                &weighted,
                &scenario(act, kind, duration, tr.clone()),
            )?;
            at.insert(kind.name().into(), tracking(&cycles, duration));
        }
        sweep.insert(format!("{w}"), Value::Object(at));
    }
    if let Some(identity) = sweep.get("1") {
        summary.insert("identity_weights".into(), identity.clone());
    }
    // The largest weight of the sweep at which the absolute GPC still loads the motors
    // less than PSD + projection (Fig. 9's claim), none if at none.
    let psdp = summary["psd-projection"]["motor_load"]
        .as_f64()
        .unwrap_or(f64::NAN);
    let holds_to = FIG9_PSI_WEIGHTS
        .iter()
        .take_while(|w| {
            sweep[&format!("{w}")]["gpc"]["motor_load"]
                .as_f64()
                .is_some_and(|l| l < psdp)
        })
        .last();
    summary.insert(
        "gpc_below_psd_projection_up_to_psi_weight".into(),
        json!(holds_to),
    );
    summary.insert("psi_weight_sweep".into(), Value::Object(sweep));
    summary.insert(
        "psi_weight_m_per_rad".into(),
        json!(cfg.gpc.psi_weight_m_per_rad),
    );
    summary.insert(
        "units".into(),
        json!({"motor_load": "N^2 m^2 s", "hold_ripple_nm": "largest drive's torque std above 20 Hz after 4.7 s",
               "floor_motor_load": "N^2 m^2 s: the minimum-norm torques of the trajectory's inverse dynamics on the as-built robot"}),
    );
    Ok(Outcome {
        summary: Value::Object(summary),
        runs,
    })
}

/// The least motor load ∫Σuᵢ² dt (N² m² s) that tracks `tr` exactly on `robot` over
/// `duration` s: at each 1 ms sample the generalized forces of the inverse dynamics (eq. 2)
/// through the minimum-norm DEMUX (eq. 6), the smallest ‖u‖ with A u = h. No controller
/// that follows the motion can load the motors less.
pub fn floor_motor_load(robot: &Robot, tr: &Trajectory, duration: f64) -> f64 {
    let n = (duration / PERIOD_S).round() as usize;
    (0..n)
        .filter_map(|k| {
            let s = tr.sample(k as f64 * PERIOD_S);
            let red = robot.reduced(&s.x, &s.xdot).ok()?;
            let h = red.mass * s.xddot + red.bias - red.force;
            let u = quartet_control::projection::demux(&red.input, &h)?;
            Some(u.norm_squared() * PERIOD_S)
        })
        .sum()
}

fn offset(
    plant: &Robot,
    nominal: &Robot,
    cfg: &ControlConfig,
    act: Actuation,
) -> Result<Outcome, SimError> {
    let mut tilted = plant.clone();
    // The plane tilted about the x axis: gravity pulls along −y in the plane.
    tilted.gravity = Vector2::new(0.0, -9.81 * OFFSET_TILT_DEG.to_radians().sin());
    let hold =
        Trajectory::new(vec![(0.0, Trajectory::fig7().sample(1e9).x)]).expect("one waypoint");
    let duration = 5.0;
    let mut summary = serde_json::Map::new();
    summary.insert("experiment".into(), json!("offset"));
    summary.insert("tilt_deg".into(), json!(OFFSET_TILT_DEG));
    let mut runs = Vec::new();
    // The incremental form twice: with the integrated-disturbance estimate, and as the
    // paper has it (41), without.
    let mut paper = cfg.clone();
    paper.gpc.disturbance_estimate = false;
    for (name, kind, cfg) in [
        ("gpc", ControllerKind::Gpc, cfg),
        ("gpc-incremental", ControllerKind::GpcIncremental, cfg),
        (
            "gpc-incremental-paper",
            ControllerKind::GpcIncremental,
            &paper,
        ),
    ] {
        let cycles = simulate(
            &tilted,
            nominal,
            cfg,
            &scenario(act, kind, duration, hold.clone()),
        )?;
        // The steady error is the offset: the norm of the mean error over the last second
        // (the mean of the norms would measure the encoder quantisation noise instead).
        let offset_of = |f: &dyn Fn(&Cycle) -> Pose| {
            let ex = mean_over(&cycles, duration - 1.0, duration, |c| f(c).x);
            let ey = mean_over(&cycles, duration - 1.0, duration, |c| f(c).y);
            Vector2::new(ex, ey).norm()
        };
        let steady = offset_of(&|c| c.x_ref - c.x_est);
        let steady_true = offset_of(&|c| c.x_ref - c.x_true);
        summary.insert(
            name.into(),
            json!({"steady_error_mm": mm(steady), "true_steady_error_mm": mm(steady_true)}),
        );
        runs.push((name.to_string(), cycles));
    }
    Ok(Outcome {
        summary: Value::Object(summary),
        runs,
    })
}

fn limits(
    plant: &Robot,
    nominal: &Robot,
    cfg: &ControlConfig,
    act: Actuation,
) -> Result<Outcome, SimError> {
    use quartet_control::gpc::constrained::{angle, feasible};
    let tr = Trajectory::fig7_faster(LIMITS_SPEEDUP);
    let duration = tr.end_time() + 1.0;
    let mut summary = serde_json::Map::new();
    summary.insert("experiment".into(), json!("limits"));
    summary.insert("speedup".into(), json!(LIMITS_SPEEDUP));
    summary.insert("duration_s".into(), json!(duration));
    let mut runs = Vec::new();
    // What the unconstrained GPC asks, no limit in the way.
    let (mut free_plant, mut free_nominal) = (plant.clone(), nominal.clone());
    free_plant.drive.current_limit = 1e3;
    free_nominal.drive.current_limit = 1e3;
    let free = simulate(
        &free_plant,
        &free_nominal,
        cfg,
        &scenario(act, ControllerKind::Gpc, duration, tr.clone()),
    )?;
    let peak_nm = free.iter().map(|c| c.u.amax()).fold(0.0, f64::max);
    summary.insert(
        "unlimited_peak_current_a".into(),
        json!(peak_nm / nominal.drive.torque_per_amp()),
    );
    let lim_a = LIMITS_CURRENT_A;
    summary.insert("current_limit_a".into(), json!(lim_a));
    let (mut plant, mut nominal) = (plant.clone(), nominal.clone());
    plant.drive.current_limit = lim_a;
    nominal.drive.current_limit = lim_a;
    let limit_nm = nominal.drive.torque_limit();
    // Angles between generalized forces: h_ψ as the force at the criterion's radius.
    let l = cfg.gpc.psi_weight_m_per_rad;
    let scaled = |h: &nalgebra::Vector3<f64>| nalgebra::Vector3::new(h.x, h.y, h.z / l);
    // The third run: the constrained GPC with the reference time-scaled where it falls
    // short ([time_scaling]'s tuning, switched on here whatever the configuration says).
    let scaling = TimeScalingConfig {
        enabled: true,
        ..cfg.time_scaling
    };
    let path: Vec<Vector2<f64>> = (0..=(tr.end_time() / PERIOD_S).round() as usize)
        .map(|k| {
            let x = tr.sample(k as f64 * PERIOD_S).x;
            Vector2::new(x.x, x.y)
        })
        .collect();
    for (name, kind, time_scaling) in [
        ("gpc", ControllerKind::Gpc, None),
        ("gpc-constrained", ControllerKind::GpcConstrained, None),
        (
            "gpc-constrained-scaled",
            ControllerKind::GpcConstrained,
            Some(scaling),
        ),
    ] {
        let sc = Scenario {
            time_scaling,
            ..scenario(act, kind, duration, tr.clone())
        };
        let cycles = simulate(&plant, &nominal, cfg, &sc)?;
        let mut v = tracking(&cycles, duration);
        let saturated = cycles.iter().filter(|c| c.out.u.amax() > limit_nm).count();
        let (mut feasible_n, mut worst_deg, mut infeasible_n) = (0, 0.0f64, 0);
        for c in &cycles {
            let delivered = c.a * c.u;
            if feasible(&c.a, &c.out.request, limit_nm) {
                feasible_n += 1;
                let deg = angle(&scaled(&c.out.request), &scaled(&delivered)).to_degrees();
                worst_deg = worst_deg.max(deg);
            } else {
                infeasible_n += 1;
            }
        }
        v["max_current_a"] = json!(
            cycles.iter().map(|c| c.u.amax()).fold(0.0, f64::max) / nominal.drive.torque_per_amp()
        );
        v["saturated_cycles"] = json!(saturated);
        v["cycles_limits_active"] =
            json!(cycles.iter().filter(|c| c.out.limits_active > 0).count());
        v["feasible_request_cycles"] = json!(feasible_n);
        v["infeasible_request_cycles"] = json!(infeasible_n);
        v["max_shortfall"] = json!(cycles.iter().map(|c| c.out.shortfall).fold(0.0, f64::max));
        // Beyond reach the constrained GPC keeps the request's direction; clipping does not.
        let worst_any = cycles
            .iter()
            .map(|c| angle(&scaled(&c.out.request), &scaled(&(c.a * c.u))).to_degrees())
            .fold(0.0, f64::max);
        v["max_angle_deg"] = json!(worst_any);
        v["max_angle_feasible_deg"] = json!(worst_deg);
        // Against the trajectory on the loop's clock, r(t): what time scaling gives up.
        let on_time: Vec<f64> = cycles
            .iter()
            .map(|c| position_error(&tr.sample(c.t).x, &c.x_est))
            .collect();
        v["on_time_rms_error_mm"] = json!(mm(rms_of(&on_time)));
        // Against the path, time ignored: the distance to the nearest point of it.
        let to_path: Vec<f64> = cycles
            .iter()
            .map(|c| distance_to(&path, &c.x_est))
            .collect();
        v["path_rms_error_mm"] = json!(mm(rms_of(&to_path)));
        v["min_path_rate"] = json!(cycles.iter().map(|c| c.path_rate).fold(1.0, f64::min));
        v["path_lag_s"] = json!(cycles.last().map_or(0.0, |c| c.t - c.tau));
        summary.insert(name.into(), v);
        runs.push((name.to_string(), cycles));
    }
    let rms = |k: &str| summary[k]["rms_error_mm"].as_f64().unwrap_or(f64::NAN);
    let (constrained, scaled) = (
        rms("gpc-constrained") / rms("gpc"),
        rms("gpc-constrained-scaled") / rms("gpc"),
    );
    summary.insert(
        "rms_ratio_constrained_to_clipped".into(),
        json!(constrained),
    );
    summary.insert("rms_ratio_scaled_to_clipped".into(), json!(scaled));
    summary.insert(
        "units".into(),
        json!({"motor_load": "N^2 m^2 s", "angle": "between requested and delivered generalized force, h_psi / psi_weight"}),
    );
    Ok(Outcome {
        summary: Value::Object(summary),
        runs,
    })
}

/// The distance (m) from `x`'s position to the polyline `path`.
fn distance_to(path: &[Vector2<f64>], x: &Pose) -> f64 {
    let p = Vector2::new(x.x, x.y);
    path.windows(2)
        .map(|w| {
            let d = w[1] - w[0];
            let len2 = d.norm_squared();
            let s = if len2 > 0.0 {
                ((p - w[0]).dot(&d) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (w[0] + d * s - p).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Writes a run's time series as CSV.
pub fn write_csv(path: &Path, cycles: &[Cycle]) -> std::io::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        f,
        "t_s,x_ref_m,y_ref_m,psi_ref_rad,x_m,y_m,psi_rad,x_est_m,y_est_m,psi_est_rad,u1_nm,u2_nm,u3_nm,u4_nm,h_x_n,h_y_n,h_psi_nm,s1_nm,s2_nm,s3_nm,s4_nm,unprod1_nm,unprod2_nm,unprod3_nm,unprod4_nm,gpc_cost,projection,tau_s"
    )?;
    for c in cycles {
        let mut row = vec![c.t];
        row.extend(c.x_ref.iter());
        row.extend(c.x_true.iter());
        row.extend(c.x_est.iter());
        row.extend(c.u.iter());
        row.extend(c.out.h.iter());
        row.extend(c.out.sum.iter());
        row.extend(c.out.unproductive.iter());
        row.push(c.out.cost);
        row.push(c.projection as u8 as f64);
        row.push(c.tau); // the path time: t unless the reference is time-scaled
        let txt: Vec<String> = row.iter().map(|v| format!("{v}")).collect();
        writeln!(f, "{}", txt.join(","))?;
    }
    f.flush()
}
