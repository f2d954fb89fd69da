//! The constrained GPC's step, timed one call at a time and printed as percentiles (a
//! tail, which criterion's mean and median do not show), beside the unconstrained step and
//! beside Clarabel solving the same quadratic programs.
//!
//! `cargo bench -p quartet-control --bench constrained [-- --rounds R]`
//!
//! Inputs: 200 states along Fig. 7 at 1.5× speed, the estimate off the reference by up to
//! 1 mm and 0.6°, the drives limited at each to 30 % of the way from the least limit any
//! allocation meets the request within up to what the minimum-norm DEMUX needs: the NNLS
//! plans in nearly every one (the last line counts them). And the same states at 30 % of
//! that limit: beyond reach, the request scaled along its direction. Target on a 2-core
//! machine (issue 16): constrained step p99.9 ≤ 200 µs at N = 20; the unconstrained step
//! unchanged.

use std::hint::black_box;
use std::time::Instant;

use nalgebra::{DMatrix, DVector, Vector3};
use quartet_control::gpc::constrained::{feasible, ConstrainedSolver};
use quartet_control::gpc::model::{discretise, state, Discrete, Vec6, Weights};
use quartet_control::projection::Inverse;
use quartet_control::{ControlConfig, ControlInput, ControlOutput, Controller, ControllerKind};
use quartet_model::kinematics::Pose;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};

struct Case {
    x: Pose,
    v: Vector3<f64>,
    preview: Vec<Pose>,
    m: Discrete,
    x0: Vec6,
    limit_a: f64,
}

fn cases(robot: &Robot, cfg: &ControlConfig) -> Vec<Case> {
    let tr = Trajectory::fig7_faster(1.5);
    let n = cfg.gpc.horizon;
    let mut rng = quartet_model::rng::SplitMix64::new(11);
    let mut rnd = move || rng.uniform() * 2.0 - 1.0;
    let wt = Weights::new(cfg.gpc.lambda_abs, cfg.gpc.psi_weight_m_per_rad);
    (0..200)
        .map(|i| {
            let t = 0.3 + 2.7 * i as f64 / 200.0;
            let s = tr.sample(t);
            let x = s.x + Vector3::new(1e-3 * rnd(), 1e-3 * rnd(), 1e-2 * rnd());
            let mut preview = vec![Pose::zeros(); n];
            tr.preview(t, 1e-3, &mut preview);
            let m = discretise(robot, &x, &s.xdot, 1e-3).unwrap();
            let x0 = state(&x, &s.xdot);
            let free = ConstrainedSolver::new(
                cfg.gpc.constraint_moves,
                cfg.gpc.null_space_weight,
                Inverse::new(robot.platform_radius()),
            )
            .solve(&m, &x0, &preview, &wt, 1e9)
            .unwrap();
            // Within reach of the drives (some allocation delivers the request), below what
            // the minimum-norm DEMUX needs: the NNLS plans around the limits.
            let (mut lo, mut hi) = (0.0, free.u.amax());
            for _ in 0..50 {
                let mid = 0.5 * (lo + hi);
                if feasible(&m.input, &free.request, mid) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            let limit_a = (hi + 0.3 * (free.u.amax() - hi)) / robot.drive.torque_per_amp();
            Case {
                x,
                v: s.xdot,
                preview,
                m,
                x0,
                limit_a,
            }
        })
        .collect()
}

fn percentiles(mut ns: Vec<u64>) -> [f64; 4] {
    ns.sort_unstable();
    let q = |p: f64| ns[((ns.len() - 1) as f64 * p).round() as usize] as f64 / 1e3;
    [q(0.5), q(0.99), q(0.999), *ns.last().unwrap() as f64 / 1e3]
}

fn time_steps(cases: &[Case], rounds: usize, mut f: impl FnMut(&Case)) -> Vec<u64> {
    for c in cases {
        f(c); // warm-up
    }
    let mut ns = Vec::with_capacity(cases.len() * rounds);
    for _ in 0..rounds {
        for c in cases {
            let t0 = Instant::now();
            f(c);
            ns.push(t0.elapsed().as_nanos() as u64);
        }
    }
    ns
}

mod common {
    pub mod clarabel_qp;
}

/// Clarabel on the same QP, set up and solved per call (as a controller would, the data
/// changing every cycle), at its default tolerances.
fn clarabel_solve(r: &DMatrix<f64>, c: &DVector<f64>, g: &DMatrix<f64>, u_max: f64) -> f64 {
    common::clarabel_qp::solve(r, c, g, u_max, false).0[0]
}

fn main() {
    let mut rounds = 100;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--rounds" {
            rounds = args.next().and_then(|v| v.parse().ok()).unwrap_or(rounds);
        }
    }
    let desc = Description::default_robot();
    let robot = Robot::nominal(&desc);
    let cfg = ControlConfig::default();
    let cs = cases(&robot, &cfg);
    let wt = Weights::new(cfg.gpc.lambda_abs, cfg.gpc.psi_weight_m_per_rad);
    let dynamics: Vec<_> = cs
        .iter()
        .map(|c| robot.reduced(&c.x, &c.v).unwrap())
        .collect();
    let inputs: Vec<ControlInput> = cs
        .iter()
        .zip(&dynamics)
        .map(|(c, d)| ControlInput {
            q1_meas: d.config.q1(),
            q1_ref: d.config.q1(),
            x_est: c.x,
            xdot_est: c.v,
            dynamics: d,
            preview: &c.preview,
        })
        .collect();
    let mut out = ControlOutput::default();
    let mut rows = Vec::new();

    let mut gpc = Controller::new(ControllerKind::Gpc, &cfg, &robot, 1e-3);
    let idx = std::cell::Cell::new(0usize);
    let next = |n: usize| {
        let i = idx.get();
        idx.set((i + 1) % n);
        i
    };
    rows.push((
        "gpc step (unconstrained, clipping after)".to_string(),
        time_steps(&cs, rounds, |_| {
            let i = next(inputs.len());
            gpc.step(black_box(&inputs[i]), &mut out).unwrap();
        }),
    ));
    // One controller per case (its limit), stepped in turn.
    let mut limited: Vec<Controller> = cs
        .iter()
        .map(|c| {
            let mut r = robot.clone();
            r.drive.current_limit = c.limit_a;
            Controller::new(ControllerKind::GpcConstrained, &cfg, &r, 1e-3)
        })
        .collect();
    let mut active = 0usize;
    rows.push((
        "gpc-constrained step, limits active (NNLS)".to_string(),
        time_steps(&cs, rounds, |_| {
            let i = next(inputs.len());
            limited[i].step(black_box(&inputs[i]), &mut out).unwrap();
            active += (out.limits_active > 0) as usize;
        }),
    ));
    let mut beyond: Vec<Controller> = cs
        .iter()
        .map(|c| {
            let mut r = robot.clone();
            r.drive.current_limit = 0.3 * c.limit_a;
            Controller::new(ControllerKind::GpcConstrained, &cfg, &r, 1e-3)
        })
        .collect();
    let mut short = 0usize;
    rows.push((
        "gpc-constrained step, request beyond reach".to_string(),
        time_steps(&cs, rounds, |_| {
            let i = next(inputs.len());
            beyond[i].step(black_box(&inputs[i]), &mut out).unwrap();
            short += (out.shortfall > 0.0) as usize;
        }),
    ));
    let mut free = Controller::new(ControllerKind::GpcConstrained, &cfg, &robot, 1e-3);
    rows.push((
        "gpc-constrained step, limits inactive".to_string(),
        time_steps(&cs, rounds, |_| {
            let i = next(inputs.len());
            free.step(black_box(&inputs[i]), &mut out).unwrap();
        }),
    ));
    // The QP alone (within reach): our NNLS against Clarabel's interior point on the same
    // problems.
    let mut solver = ConstrainedSolver::new(
        cfg.gpc.constraint_moves,
        cfg.gpc.null_space_weight,
        Inverse::new(robot.platform_radius()),
    );
    let qps: Vec<_> = cs
        .iter()
        .map(|c| {
            let u_max = c.limit_a * robot.drive.torque_per_amp();
            let (r, rhs, g) = solver.qp(&c.m, &c.x0, &c.preview, &wt).unwrap();
            (r, rhs, g, u_max)
        })
        .collect();
    let mut iterations = Vec::new();
    rows.push((
        "constrained solve alone (condense + NNLS)".to_string(),
        time_steps(&cs, rounds, |_| {
            let i = next(cs.len());
            let c = &cs[i];
            let u_max = qps[i].3;
            black_box(solver.solve(&c.m, &c.x0, &c.preview, &wt, u_max));
            iterations.push(solver.iterations());
        }),
    ));
    let clarabel_rounds = (rounds / 10).max(1);
    rows.push((
        "Clarabel on the same QP (setup + solve)".to_string(),
        time_steps(&cs, clarabel_rounds, |_| {
            let i = next(cs.len());
            let (r, rhs, g, u_max) = &qps[i];
            black_box(clarabel_solve(r, rhs, g, *u_max));
        }),
    ));
    iterations.sort_unstable();
    println!(
        "constrained GPC, N = {}, M = {} constrained moves; {} states along Fig. 7 at 1.5x, limits between the least reaching and the minimum-norm DEMUX's peak",
        cfg.gpc.horizon,
        cfg.gpc.constraint_moves,
        cs.len()
    );
    println!(
        "{:<44} {:>9} {:>9} {:>9} {:>9} {:>8}",
        "µs per call", "p50", "p99", "p99.9", "max", "calls"
    );
    let base = percentiles(rows[0].1.clone());
    for (name, ns) in &rows {
        let n = ns.len();
        let p = percentiles(ns.clone());
        println!(
            "{name:<44} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {n:>8}",
            p[0], p[1], p[2], p[3]
        );
    }
    let p = percentiles(rows[1].1.clone());
    println!(
        "ratio constrained (NNLS) / unconstrained: p50 {:.2}, p99.9 {:.2}; NNLS iterations p50 {} max {}; limits active in {} of {} steps, beyond reach in {} of {}",
        p[0] / base[0],
        p[2] / base[2],
        iterations[iterations.len() / 2],
        iterations.last().unwrap(),
        active,
        rows[1].1.len() + cs.len(),
        short,
        rows[2].1.len() + cs.len()
    );
}
