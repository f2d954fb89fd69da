//! The constrained form (1) integrated directly, as an independent check of the reduction to
//! the ODE (2): M s̈ − Φ_sᵀ λ = g + T u with the constraint acceleration
//! Φ_s s̈ = −γ − 2α Φ_s ṡ − β² f (Baumgarte stabilisation), RK4, and after every step a
//! projection of s onto f(s) = 0 and of ṡ onto Φ_s ṡ = 0. Dense linear algebra; a test
//! reference, not for the real-time path.

use nalgebra::{DMatrix, DVector, Vector4};

use crate::dynamics::CONSTRAINTS;
use crate::kinematics::{SVec, M};
use crate::robot::Robot;

/// Baumgarte parameters (1/s).
#[derive(Clone, Copy, Debug)]
pub struct Baumgarte {
    /// Velocity feedback α.
    pub alpha: f64,
    /// Position feedback β.
    pub beta: f64,
}

impl Default for Baumgarte {
    fn default() -> Self {
        Baumgarte {
            alpha: 20.0,
            beta: 20.0,
        }
    }
}

/// s̈ and λ of eq. (1) at (s, ṡ) with drive torques u.
pub fn accelerations(
    robot: &Robot,
    s: &SVec,
    sdot: &SVec,
    u: &Vector4<f64>,
    b: Baumgarte,
) -> (SVec, DVector<f64>) {
    let n = M + CONSTRAINTS;
    let phi_s = robot.constraint_jacobian(s);
    let f = robot.constraints(s);
    let gamma = robot.constraint_gamma(s, sdot);
    let mdiag = robot.mass_diagonal();
    let mut a = DMatrix::<f64>::zeros(n, n);
    let mut rhs = DVector::<f64>::zeros(n);
    let g = robot.applied_forces(s, sdot) + Robot::input_forces(u);
    for i in 0..M {
        a[(i, i)] = mdiag[i];
        rhs[i] = g[i];
    }
    let stab = -gamma - 2.0 * b.alpha * (phi_s * sdot) - b.beta * b.beta * f;
    for r in 0..CONSTRAINTS {
        for c in 0..M {
            a[(M + r, c)] = phi_s[(r, c)];
            a[(c, M + r)] = -phi_s[(r, c)];
        }
        rhs[M + r] = stab[r];
    }
    let sol = a
        .lu()
        .solve(&rhs)
        .expect("augmented system of a regular configuration");
    (
        SVec::from_fn(|i, _| sol[i]),
        sol.rows(M, CONSTRAINTS).into_owned(),
    )
}

/// Projects (s, ṡ) back onto the constraint manifold (Gauss–Newton on f, then the velocity).
pub fn project(robot: &Robot, s: &mut SVec, sdot: &mut SVec) {
    for _ in 0..5 {
        let f = robot.constraints(s);
        if f.norm() < 1e-15 {
            break;
        }
        let j = robot.constraint_jacobian(s);
        let jjt = j * j.transpose();
        if let Some(c) = jjt.cholesky() {
            *s -= j.transpose() * c.solve(&f);
        }
    }
    let j = robot.constraint_jacobian(s);
    if let Some(c) = (j * j.transpose()).cholesky() {
        *sdot -= j.transpose() * c.solve(&(j * *sdot));
    }
}

/// Integrates (1) for `steps` RK4 steps of `dt` with `u` held; returns (s, ṡ) after each step.
pub fn integrate(
    robot: &Robot,
    s0: &SVec,
    sdot0: &SVec,
    u: &Vector4<f64>,
    dt: f64,
    steps: usize,
    b: Baumgarte,
) -> Vec<(SVec, SVec)> {
    let (mut s, mut v) = (*s0, *sdot0);
    let mut out = Vec::with_capacity(steps);
    let acc = |s: &SVec, v: &SVec| accelerations(robot, s, v, u, b).0;
    for _ in 0..steps {
        let a1 = acc(&s, &v);
        let (s1, v1) = (s + v * (dt / 2.0), v + a1 * (dt / 2.0));
        let a2 = acc(&s1, &v1);
        let (s2, v2) = (s + v1 * (dt / 2.0), v + a2 * (dt / 2.0));
        let a3 = acc(&s2, &v2);
        let (s3, v3) = (s + v2 * dt, v + a3 * dt);
        let a4 = acc(&s3, &v3);
        s += (v + 2.0 * v1 + 2.0 * v2 + v3) * (dt / 6.0);
        v += (a1 + 2.0 * a2 + 2.0 * a3 + a4) * (dt / 6.0);
        project(robot, &mut s, &mut v);
        out.push((s, v));
    }
    out
}
