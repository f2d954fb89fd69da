//! Benchmarks of the control path (criterion): the GPC solve, dense vs structured, at
//! N = 10, 20, 40; the pieces of a GPC cycle beside the solve (the reduced dynamics at the
//! estimate, the discretisation's 10 × 10 matrix exponential, the estimator's update and its
//! Gauss–Newton forward kinematics); the full GPC step (linearise the nominal dynamics at the estimate, which
//! the estimator hands over, discretise, solve, DEMUX); one PSD +
//! projection step; one simulated second of the plant; one cycle's share of the daemon's
//! check of a start-up approach (8 samples of `check_span`).
//!
//! `cargo bench -p quartet-control --bench control`; targets on a 2-core machine: structured solve
//! at N = 20 ≤ 20 µs and ≥ 10× faster than dense; full GPC step at N = 20 ≤ 100 µs.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::{Vector3, Vector4};
use quartet_control::gpc::dense::DenseSolver;
use quartet_control::gpc::model::{discretise, state, Weights};
use quartet_control::gpc::riccati::RiccatiSolver;
use quartet_control::{ControlConfig, ControlInput, ControlOutput, Controller, ControllerKind};
use quartet_model::dynamics::Reduced;
use quartet_model::integrate::{advance, MechState};
use quartet_model::kinematics::Pose;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};

struct Setup {
    nominal: Robot,
    /// The nominal reduced dynamics at (x, v), as the estimator hands them over.
    dynamics: Reduced,
    plant: Robot,
    x: Pose,
    v: Vector3<f64>,
    tr: Trajectory,
    t: f64,
}

fn setup() -> Setup {
    let d = Description::default_robot();
    let tr = Trajectory::fig7();
    let t = 1.2;
    let s = tr.sample(t);
    let nominal = Robot::nominal(&d);
    let x = s.x + Vector3::new(1e-4, -5e-5, 1e-3);
    Setup {
        dynamics: nominal.reduced(&x, &s.xdot).unwrap(),
        nominal,
        plant: Robot::as_built(&d),
        x,
        v: s.xdot,
        tr,
        t,
    }
}

fn gpc_solve(c: &mut Criterion) {
    let s = setup();
    let m = discretise(&s.nominal, &s.x, &s.v, 1e-3).unwrap();
    let x0 = state(&s.x, &s.v);
    let h_prev = Vector3::new(0.3, -0.2, 0.01);
    let mut g = c.benchmark_group("gpc_solve");
    for n in [10usize, 20, 40] {
        let mut w = vec![Pose::zeros(); n];
        s.tr.preview(s.t, 1e-3, &mut w);
        let mut dense = DenseSolver::new(n);
        for (form, hp, lambda) in [
            ("absolute", None, 1e-4),
            ("incremental", Some(&h_prev), 1e-5),
        ] {
            let wt = Weights::new(lambda, 0.05);
            g.bench_with_input(BenchmarkId::new(format!("dense/{form}"), n), &n, |b, _| {
                b.iter(|| dense.solve(black_box(&m), black_box(&x0), &w, hp, &wt))
            });
            g.bench_with_input(
                BenchmarkId::new(format!("structured/{form}"), n),
                &n,
                |b, _| b.iter(|| RiccatiSolver.solve(black_box(&m), black_box(&x0), &w, hp, &wt)),
            );
        }
    }
    g.finish();
}

fn input<'a>(s: &'a Setup, preview: &'a [Pose]) -> ControlInput<'a> {
    ControlInput {
        q1_meas: s.dynamics.config.q1(),
        q1_ref: s.nominal.drive_angles(&s.tr.sample(s.t).x).unwrap(),
        x_est: s.x,
        xdot_est: s.v,
        dynamics: &s.dynamics,
        preview,
    }
}

fn controller_steps(c: &mut Criterion) {
    let s = setup();
    let cfg = ControlConfig::default();
    let mut g = c.benchmark_group("controller_step");
    for kind in ControllerKind::ALL {
        let mut ctl = Controller::new(kind, &cfg, &s.nominal, 1e-3);
        let mut preview = vec![Pose::zeros(); ctl.preview_len()];
        s.tr.preview(s.t, 1e-3, &mut preview);
        let inp = input(&s, &preview);
        let mut out = ControlOutput::default();
        g.bench_function(format!("{}/N={}", kind.name(), cfg.gpc.horizon), |b| {
            b.iter(|| ctl.step(black_box(&inp), &mut out))
        });
    }
    g.finish();
}

fn plant_second(c: &mut Criterion) {
    let s = setup();
    let u = Vector4::new(0.1, -0.05, 0.08, -0.02);
    c.bench_function("plant/one_simulated_second_4_substeps", |b| {
        b.iter(|| {
            let mut m = MechState::at_rest(s.x);
            for _ in 0..1000 {
                m = advance(&s.plant, &m, black_box(&u), 1e-3, 4).unwrap();
            }
            m
        })
    });
}

fn approach_check(c: &mut Criterion) {
    use quartet_model::trajectory::check::{check_span, Limits, Report};
    let d = Description::default_robot();
    let s = setup();
    let mut tr = Trajectory::fig7();
    // 42 mm and 10° away, over 4 s: what the daemon checks 8 samples a cycle before moving.
    tr.set_approach(tr.start() + Vector3::new(0.03, 0.03, 0.17), 4.0);
    let limits = Limits {
        current_a: 6.0,
        max_condition: 200.0,
        max_scaled_condition: 10.0,
        length_m: d.geometry.platform_radius_m,
        dt: 1e-3,
        max_duration_s: 3600.0,
        slows_where_short: false,
    };
    c.bench_function("approach_check/8_samples", |b| {
        let mut t = 0.0;
        b.iter(|| {
            let mut r = Report::default();
            check_span(&s.nominal, &tr, &limits, t, t + 7e-3, &mut r).unwrap();
            t = if t > 3.9 { 0.0 } else { t + 8e-3 };
            r
        })
    });
}

/// What a GPC cycle computes beside the solve, one piece at a time.
fn gpc_parts(c: &mut Criterion) {
    use quartet_control::estimator::Estimator;
    use quartet_control::gpc::model::discretise_reduced;
    let s = setup();
    let mut g = c.benchmark_group("gpc_parts");
    g.bench_function("reduced_dynamics", |b| {
        b.iter(|| s.nominal.reduced(black_box(&s.x), black_box(&s.v)))
    });
    g.bench_function("discretise_expm", |b| {
        b.iter(|| discretise_reduced(&s.nominal, black_box(&s.dynamics), &s.v, 1e-3))
    });
    let q1 = s.dynamics.config.q1();
    let mut est = Estimator::new(0.5, 1e-3, s.x);
    est.update(&s.nominal, &q1, &Vector4::zeros(), &Vector3::zeros())
        .unwrap();
    g.bench_function("estimator_update", |b| {
        b.iter(|| {
            est.update(
                &s.nominal,
                black_box(&q1),
                &Vector4::zeros(),
                &Vector3::zeros(),
            )
        })
    });
    g.bench_function("forward_kinematics", |b| {
        b.iter(|| s.nominal.forward_kinematics(black_box(&q1), &s.x))
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(40);
    targets = gpc_solve, gpc_parts, controller_steps, plant_second, approach_check
}
criterion_main!(benches);
