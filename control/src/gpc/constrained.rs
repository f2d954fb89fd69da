//! Constrained GPC: the absolute form's root criterion with the drives' torque limits
//! |uᵢ(k+j)| ≤ u_max as constraints on the first M moves, and the allocation of each of
//! those moves into the four drives part of the problem. A move is (h_j, z_j) with
//!
//! ```text
//!   u_j = A⁺ h_j + ν z_j          (A ν = 0, ‖ν‖ = 1: the fourth drive's null space)
//! ```
//!
//! so that the whole set of forces the drives can deliver, A·box, is open to the optimiser,
//! not only the part where the minimum-norm DEMUX (eq. 6) alone stays in the box. z_j is
//! weighed by `null_space_weight` × λ: without limits it is 0 and u_j = A⁺ h_j as before.
//!
//! The moves from M on stay unconstrained and are eliminated by the square-root Riccati
//! recursion ([`super::riccati::cost_to_go`]); the first M are condensed into one
//! least-squares problem ‖F v − f‖ in v = (h_0, z_0, …, h_{M−1}, z_{M−1}), triangularised
//! by Householder QR (eq. 38–39) to ‖R v − c‖ + ρ, which with y = R v − c is a
//! least-distance problem under the limits, solved by NNLS ([`crate::ldp`]). If the
//! unconstrained optimum v = R⁻¹ c (eq. 40) already meets the limits, no NNLS runs: the
//! first move then equals the unconstrained GPC's to rounding. If its first move (the
//! request) lies beyond A·box, no allocation delivers it: it is scaled down along its own
//! direction as far as the drives allow and the shortfall reported.

use nalgebra::{Matrix3x4, Matrix4x3, Vector3, Vector4};
use quartet_model::kinematics::Pose;

use super::model::{Discrete, Vec6, Weights};
use super::riccati::cost_to_go;
use crate::ldp::{Ldp, LdpError};
use crate::linalg::{back_substitute, householder_in_place};
use crate::projection::{null_vector, Inverse};

/// Largest number of constrained moves M.
pub const MAX_MOVES: usize = 8;
const MAX_V: usize = 4 * MAX_MOVES;
/// Rows of the condensed problem: W_u h and the null-space weight per move (4 M), the
/// outputs of X_1 … X_{M−1} (3 (M − 1)), the cost-to-go from X_M (≤ 6).
const MAX_ROWS: usize = 4 * MAX_MOVES + 3 * (MAX_MOVES - 1) + 6;

/// What a constrained solve gives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Constrained {
    /// The first move's drive torques (N m), within ±u_max.
    pub u: Vector4<f64>,
    /// The generalized forces they deliver, A u.
    pub h: Vector3<f64>,
    /// What the unconstrained criterion asks for the first move (the request).
    pub request: Vector3<f64>,
    /// Criterion value (of the unconstrained plan when the request was beyond reach).
    pub cost: f64,
    /// Limits active in the solution (0: the unconstrained optimum met them).
    pub active: usize,
    /// The part of the request not delivered, 1 − scale, when it lies beyond A·box (then
    /// h is the request scaled along its own direction); 0 when it can be met.
    pub shortfall: f64,
    /// The NNLS could not finish (iteration bound): the request, within reach, was
    /// allocated with the null space alone ([`allocate`]), the later moves' limits not
    /// anticipated.
    pub fallback: bool,
}

/// Preallocated storage; build once per controller.
#[derive(Clone, Debug)]
pub struct ConstrainedSolver {
    moves: usize,
    inverse: Inverse,
    null_weight: f64,
    f: Vec<f64>,
    ldp: Ldp,
    plan: [f64; MAX_V],
    last_moves: usize,
}

impl ConstrainedSolver {
    /// A solver constraining the first `moves` moves (1..=[`MAX_MOVES`]), the null space
    /// weighed by `null_weight` × λ, allocating with the pseudo-inverse `inverse` (the
    /// DEMUX's: unit-consistent at the platform's radius, damped near singularity).
    pub fn new(moves: usize, null_weight: f64, inverse: Inverse) -> Self {
        assert!(
            (1..=MAX_MOVES).contains(&moves),
            "constrained moves {moves}"
        );
        ConstrainedSolver {
            moves,
            inverse,
            null_weight,
            f: vec![0.0; MAX_ROWS * (MAX_V + 1)],
            ldp: Ldp::default(),
            plan: [0.0; MAX_V],
            last_moves: 0,
        }
    }

    /// The last plan v = (h_0, z_0, …) and the moves M it spans.
    pub fn last_plan(&self) -> (&[f64], usize) {
        (&self.plan[..4 * self.last_moves], self.last_moves)
    }

    /// Iterations of the last NNLS (0 when the unconstrained optimum was feasible).
    pub fn iterations(&self) -> usize {
        self.ldp.iterations
    }

    /// The first move of the absolute-form criterion over the preview `w` (N samples; the
    /// first min(M, N) moves constrained)
    /// under |u| ≤ `u_max` (N m). `None` if A or the criterion is singular. Real-time safe.
    pub fn solve(
        &mut self,
        m: &Discrete,
        x0: &Vec6,
        w: &[Pose],
        wt: &Weights,
        u_max: f64,
    ) -> Option<Constrained> {
        let Condensed {
            moves: mv,
            rows,
            residual,
            pinv,
            nu,
        } = self.condense(m, x0, w, wt)?;
        let nv = 4 * mv;
        let lda = rows;
        let rhs = nv;
        let f = &mut self.f[..lda * (nv + 1)];
        let at = |r: usize, c: usize| r + c * lda;
        let mut v = [0.0; MAX_V];
        if !back_substitute(f, lda, nv, rhs, &mut v) {
            return None;
        }
        let request = Vector3::new(v[0], v[1], v[2]);
        let drive = |v: &[f64], j: usize| -> Vector4<f64> {
            pinv * Vector3::new(v[4 * j], v[4 * j + 1], v[4 * j + 2]) + nu * v[4 * j + 3]
        };
        let within = |v: &[f64]| (0..mv).all(|j| drive(v, j).amax() <= u_max);
        let (mut cost, mut active, mut fallback) = (residual, 0, false);
        // A request beyond what the drives can deliver at all (h ∉ A·box): its direction
        // is kept, scaled down as far as needed, and the shortfall reported; no plan can
        // do better along it.
        let (u_kept, shortfall) = allocate(&pinv, &nu, &request, u_max);
        if shortfall > 0.0 {
            self.ldp.iterations = 0;
            self.plan = v;
            self.last_moves = mv;
            return Some(Constrained {
                u: u_kept,
                h: m.input * u_kept,
                request,
                cost,
                active: at_limit(&u_kept, u_max),
                shortfall,
                fallback,
            });
        }
        if !within(&v) {
            // G v ≤ u_max, one row per move, drive and sign; with v = R⁻¹ (y + c) and
            // K = G R⁻¹: −K y ≥ K c − u_max.
            self.ldp.reset(nv, 8 * mv);
            let mut k = [0.0; MAX_V];
            let mut g = [0.0; MAX_V];
            for j in 0..mv {
                for i in 0..4 {
                    for (s, sign) in [1.0, -1.0].into_iter().enumerate() {
                        constraint_row(&pinv, &nu, j, i, sign, &mut g[..nv]);
                        // k R = g: forward substitution with Rᵀ.
                        for a in 0..nv {
                            let mut acc = g[a];
                            for b in 0..a {
                                acc -= f[at(b, a)] * k[b];
                            }
                            k[a] = acc / f[at(a, a)];
                        }
                        let kc: f64 = (0..nv).map(|a| k[a] * f[at(a, rhs)]).sum();
                        for x in k[..nv].iter_mut() {
                            *x = -*x;
                        }
                        self.ldp
                            .set_constraint(8 * j + 2 * i + s, &k[..nv], kc - u_max);
                    }
                }
            }
            let mut y = [0.0; MAX_V];
            match self.ldp.solve(&mut y[..nv]) {
                Ok(()) => {
                    cost = residual + y[..nv].iter().map(|v| v * v).sum::<f64>();
                    // R v = y + c.
                    for a in 0..nv {
                        f[at(a, rhs)] += y[a];
                    }
                    if !back_substitute(f, lda, nv, rhs, &mut v) {
                        return None;
                    }
                    active = (0..mv).map(|j| at_limit(&drive(&v, j), u_max)).sum();
                }
                Err(LdpError::IterationLimit | LdpError::Infeasible) => fallback = true,
            }
        }
        self.plan = v;
        self.last_moves = mv;
        let u = if fallback {
            u_kept
        } else {
            // Rounding may leave a limit exceeded by an ulp.
            drive(&v, 0).map(|x| x.clamp(-u_max, u_max))
        };
        Some(Constrained {
            u,
            h: m.input * u,
            request,
            cost,
            active,
            shortfall,
            fallback,
        })
    }

    /// The quadratic program [`solve`](Self::solve) would solve for this step, condensed
    /// anew, for cross-checks against another solver: minimise ‖R v − c‖² subject to
    /// G v ≤ u_max (returns R, c, G). Allocates; not for the loop.
    pub fn qp(
        &mut self,
        m: &Discrete,
        x0: &Vec6,
        w: &[Pose],
        wt: &Weights,
    ) -> Option<(
        nalgebra::DMatrix<f64>,
        nalgebra::DVector<f64>,
        nalgebra::DMatrix<f64>,
    )> {
        let c = self.condense(m, x0, w, wt)?;
        let nv = 4 * c.moves;
        let f = &self.f;
        let at = |r: usize, col: usize| r + col * c.rows;
        let r = nalgebra::DMatrix::from_fn(nv, nv, |i, j| if i <= j { f[at(i, j)] } else { 0.0 });
        let rhs = nalgebra::DVector::from_fn(nv, |i, _| f[at(i, nv)]);
        let mut g = nalgebra::DMatrix::zeros(8 * c.moves, nv);
        let mut row = [0.0; MAX_V];
        for l in 0..8 * c.moves {
            let sign = if l % 2 == 0 { 1.0 } else { -1.0 };
            constraint_row(&c.pinv, &c.nu, l / 8, (l % 8) / 2, sign, &mut row[..nv]);
            for (col, x) in row[..nv].iter().enumerate() {
                g[(l, col)] = *x;
            }
        }
        Some((r, rhs, g))
    }

    /// Builds and triangularises the condensed least-squares problem of the first M moves
    /// in `self.f`: rows 0..4M of its first 4M columns hold R, its last column c.
    fn condense(&mut self, m: &Discrete, x0: &Vec6, w: &[Pose], wt: &Weights) -> Option<Condensed> {
        let mv = self.moves.min(w.len());
        if mv == 0 {
            return None;
        }
        let to_go = cost_to_go(m, w, wt, mv)?;
        let pinv = self.inverse.pinv(&m.input)?;
        let nu = null_vector(&m.input)?;
        let nv = 4 * mv;
        let rows = 4 * mv + 3 * (mv - 1) + to_go.rows;
        let lda = rows;
        let rhs = nv;
        let f = &mut self.f[..lda * (nv + 1)];
        f.fill(0.0);
        let at = |r: usize, c: usize| r + c * lda;
        // X_j = S_j v + s_j, built forward: S_{j+1} = A S_j + B E_j, s_{j+1} = A s_j + d.
        let mut sens = [[0.0; MAX_V]; 6];
        let mut free = [0.0; 6];
        for i in 0..6 {
            free[i] = x0[i];
        }
        let sqrt_null = self.null_weight * wt.input[0];
        let mut r = 0;
        for j in 0..mv {
            if j >= 1 {
                // W_y (C X_j − w_{j−1}).
                for i in 0..3 {
                    for c in 0..nv {
                        f[at(r, c)] = wt.output[i] * sens[i][c];
                    }
                    f[at(r, rhs)] = wt.output[i] * (w[j - 1][i] - free[i]);
                    r += 1;
                }
            }
            for i in 0..3 {
                f[at(r, 4 * j + i)] = wt.input[i];
                r += 1;
            }
            f[at(r, 4 * j + 3)] = sqrt_null;
            r += 1;
            let mut next = [[0.0; MAX_V]; 6];
            let mut next_free = [0.0; 6];
            for i in 0..6 {
                for k in 0..6 {
                    let a = m.a[(i, k)];
                    for c in 0..nv {
                        next[i][c] += a * sens[k][c];
                    }
                    next_free[i] += a * free[k];
                }
                for k in 0..3 {
                    next[i][4 * j + k] += m.b[(i, k)];
                }
                next_free[i] += m.d[i];
            }
            sens = next;
            free = next_free;
        }
        // The cost-to-go from X_M: R_M (S_M v + s_M) − z_M.
        for i in 0..to_go.rows {
            let ri = &to_go.r[i];
            for c in 0..nv {
                f[at(r, c)] = (0..6).map(|k| ri[k] * sens[k][c]).sum();
            }
            f[at(r, rhs)] = to_go.z[i] - (0..6).map(|k| ri[k] * free[k]).sum::<f64>();
            r += 1;
        }
        debug_assert_eq!(r, rows);
        householder_in_place(f, lda, rows, nv + 1, nv);
        let residual: f64 = (nv..rows).map(|i| f[at(i, rhs)].powi(2)).sum::<f64>() + to_go.cost;
        Some(Condensed {
            moves: mv,
            rows,
            residual,
            pinv,
            nu,
        })
    }
}

/// Row (move `j`, drive `i`, `sign`) of G: sign · uᵢ(j) = sign · (A⁺ᵢ h_j + νᵢ z_j), the
/// left side of that limit, over v = (h_0, z_0, …) (`g` of length 4M).
fn constraint_row(
    pinv: &Matrix4x3<f64>,
    nu: &Vector4<f64>,
    j: usize,
    i: usize,
    sign: f64,
    g: &mut [f64],
) {
    g.fill(0.0);
    for c in 0..3 {
        g[4 * j + c] = sign * pinv[(i, c)];
    }
    g[4 * j + 3] = sign * nu[i];
}

/// How many of the drives of `u` stand at the limit (to rounding).
fn at_limit(u: &Vector4<f64>, u_max: f64) -> usize {
    u.iter().filter(|x| x.abs() >= u_max * (1.0 - 1e-9)).count()
}

/// Drive torques for the generalized force `h` within ±`u_max`: A⁺ h plus the part of
/// the null space ν that brings it into the box, if any does (the one nearest A⁺ h);
/// otherwise h scaled down along its own direction as far as the box allows, with the null
/// space used to go as far as possible. Returns (u, shortfall): shortfall = 1 − the scale
/// (0: h delivered). Real-time safe.
pub fn allocate(
    pinv: &Matrix4x3<f64>,
    nu: &Vector4<f64>,
    h: &Vector3<f64>,
    u_max: f64,
) -> (Vector4<f64>, f64) {
    let p = pinv * h;
    // The z for which |p_i α + ν_i z| ≤ u_max for all i at a given α: an interval.
    let interval = |alpha: f64| -> Option<(f64, f64)> {
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..4 {
            let (pi, ni) = (p[i] * alpha, nu[i]);
            if ni.abs() < 1e-15 {
                if pi.abs() > u_max {
                    return None;
                }
                continue;
            }
            let (a, b) = ((-u_max - pi) / ni, (u_max - pi) / ni);
            lo = lo.max(a.min(b));
            hi = hi.min(a.max(b));
        }
        (lo <= hi).then_some((lo, hi))
    };
    let pick = |alpha: f64, (lo, hi): (f64, f64)| -> Vector4<f64> {
        let z = 0.0f64.clamp(lo, hi);
        (p * alpha + nu * z).map(|x| x.clamp(-u_max, u_max))
    };
    if let Some(iv) = interval(1.0) {
        return (pick(1.0, iv), 0.0);
    }
    // Bisection on the scale: the feasible set of α is an interval containing 0.
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if interval(mid).is_some() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let iv = interval(lo).unwrap_or((0.0, 0.0));
    (pick(lo, iv), 1.0 - lo)
}

/// The angle between two generalized forces (rad), in the units they come in (scale h_ψ
/// by a length first to compare it with forces); 0 if either is zero.
pub fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    // atan2 of |a × b| and a · b: exact near 0, where acos of the cosine loses half the
    // digits.
    a.cross(b).norm().atan2(a.dot(b))
}

/// Whether some drive torques within ±`u_max` deliver `h` exactly (h ∈ A·box).
pub fn feasible(a: &Matrix3x4<f64>, h: &Vector3<f64>, u_max: f64) -> bool {
    match (crate::projection::pseudo_inverse(a), null_vector(a)) {
        (Some(p), Some(nu)) => allocate(&p, &nu, h, u_max).1 == 0.0,
        _ => false,
    }
}

/// What [`ConstrainedSolver::condense`] leaves besides the triangularised problem.
struct Condensed {
    moves: usize,
    rows: usize,
    residual: f64,
    pinv: Matrix4x3<f64>,
    nu: Vector4<f64>,
}

/// The cross-check's Clarabel, shared with the benchmark.
#[cfg(test)]
#[path = "../../benches/common/clarabel_qp.rs"]
mod clarabel_qp;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpc::model::{discretise, state};
    use crate::gpc::riccati::RiccatiSolver;
    use crate::projection::{demux, pseudo_inverse};
    use nalgebra::Matrix3x4;
    use nalgebra::{DMatrix, DVector};
    use quartet_model::trajectory::Trajectory;
    use quartet_model::{Description, Robot};

    struct Case {
        m: Discrete,
        x0: Vec6,
        w: Vec<Pose>,
        wt: Weights,
    }

    /// Fig. 7 at t, the estimate off the reference by (dx, dy, dψ) and moving at its speed.
    fn case(t: f64, off: Vector3<f64>) -> Case {
        let robot = Robot::nominal(&Description::default_robot());
        let tr = Trajectory::fig7();
        let s = tr.sample(t);
        let x = s.x + off;
        let mut w = vec![Pose::zeros(); 20];
        tr.preview(t, 1e-3, &mut w);
        Case {
            m: discretise(&robot, &x, &s.xdot, 1e-3).unwrap(),
            x0: state(&x, &s.xdot),
            w,
            wt: Weights::new(1e-4, 0.05),
        }
    }

    use super::clarabel_qp;

    /// The QP solved by Clarabel, tightly: min ‖R v − c‖² s.t. G v ≤ u_max.
    fn clarabel(r: &DMatrix<f64>, c: &DVector<f64>, g: &DMatrix<f64>, u_max: f64) -> Vec<f64> {
        let (x, solved) = clarabel_qp::solve(r, c, g, u_max, true);
        assert!(solved, "Clarabel did not solve it");
        x
    }

    #[test]
    fn without_active_limits_it_is_the_unconstrained_gpc() {
        for (t, off) in [
            (1.2, Vector3::new(1e-4, -5e-5, 1e-3)),
            (0.3, Vector3::new(-2e-4, 1e-4, -2e-3)),
            (2.5, Vector3::zeros()),
        ] {
            let c = case(t, off);
            let mut s = ConstrainedSolver::new(4, 0.01, Inverse::new(0.05));
            let got = s.solve(&c.m, &c.x0, &c.w, &c.wt, 1e6).unwrap();
            let (h, _) = RiccatiSolver.solve(&c.m, &c.x0, &c.w, None, &c.wt).unwrap();
            let u = demux(&c.m.input, &h).unwrap();
            assert_eq!((got.active, got.fallback, s.iterations()), (0, false, 0));
            assert!((got.h - h).norm() <= 1e-9 * h.norm(), "{} vs {h}", got.h);
            assert!((got.u - u).norm() <= 1e-9 * u.norm(), "{} vs {u}", got.u);
            assert!((got.request - h).norm() <= 1e-9 * h.norm());
        }
    }

    #[test]
    fn a_horizon_shorter_than_the_constrained_moves_constrains_all_of_it() {
        let c = case(1.2, Vector3::new(1e-3, -5e-4, 1e-2));
        for n in [1, 2, 4, 5] {
            let w = &c.w[..n];
            let mut s = ConstrainedSolver::new(4, 0.01, Inverse::new(0.05));
            let free = s.solve(&c.m, &c.x0, w, &c.wt, 1e6).unwrap();
            let (h, _) = RiccatiSolver.solve(&c.m, &c.x0, w, None, &c.wt).unwrap();
            assert!(
                (free.h - h).norm() <= 1e-9 * h.norm(),
                "N = {n}: {} vs {h}",
                free.h
            );
            let u_max = 0.5 * free.u.amax();
            let got = s.solve(&c.m, &c.x0, w, &c.wt, u_max).unwrap();
            assert!(got.active > 0 && got.u.amax() <= u_max, "N = {n}: {got:?}");
        }
    }

    /// The smallest limit at which some allocation delivers `h` (bisection on [`feasible`]).
    fn reach_limit(a: &Matrix3x4<f64>, h: &Vector3<f64>) -> f64 {
        let (mut lo, mut hi) = (0.0, 10.0 * (pseudo_inverse(a).unwrap() * h).amax());
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if feasible(a, h, mid) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        hi
    }

    #[test]
    fn active_limits_are_met_and_the_optimum_is_clarabels() {
        for (t, off, margin) in [
            (1.2, Vector3::new(1e-3, -5e-4, 1e-2), 0.1),
            (0.3, Vector3::new(-2e-3, 1e-3, -2e-2), 0.3),
            (3.3, Vector3::new(5e-4, 5e-4, 0.0), 0.5),
        ] {
            let c = case(t, off);
            let mut free = ConstrainedSolver::new(4, 0.01, Inverse::new(0.05));
            let unlimited = free.solve(&c.m, &c.x0, &c.w, &c.wt, 1e6).unwrap();
            // Within reach, but below what the minimum-norm DEMUX needs: the NNLS plans.
            let reach = reach_limit(&c.m.input, &unlimited.request);
            let peak = unlimited.u.amax();
            assert!(peak > 1.05 * reach, "t = {t}: reach {reach}, peak {peak}");
            let u_max = reach + margin * (peak - reach);
            let mut s = ConstrainedSolver::new(4, 0.01, Inverse::new(0.05));
            let got = s.solve(&c.m, &c.x0, &c.w, &c.wt, u_max).unwrap();
            assert!(
                !got.fallback && got.active > 0 && got.shortfall == 0.0,
                "{got:?}"
            );
            assert!(s.iterations() > 0);
            assert!(got.u.amax() <= u_max, "{} beyond {u_max}", got.u.amax());
            assert!((c.m.input * got.u - got.h).norm() < 1e-12);
            let (r, rhs, g) = s.qp(&c.m, &c.x0, &c.w, &c.wt).unwrap();
            let x = clarabel(&r, &rhs, &g, u_max);
            let (v_ours, _) = s.last_plan();
            let obj = |v: &[f64]| (&r * DVector::from_column_slice(v) - &rhs).norm_squared();
            let viol = |v: &[f64]| (&g * DVector::from_column_slice(v)).amax() - u_max;
            // Ours sits on the limits, Clarabel's interior point ~1e-8 inside them; the
            // criterion is the judge: ours no higher.
            assert!(viol(v_ours) <= 1e-9 * u_max, "violates by {}", viol(v_ours));
            assert!(
                obj(v_ours) <= obj(&x) * (1.0 + 1e-6),
                "t = {t}: criterion {} above Clarabel's {}",
                obj(v_ours),
                obj(&x)
            );
            // The generalized force of the first move is fixed by the criterion's strongly
            // convex part; its split into the drives only by the small null-space weight,
            // along which both optima may lie apart at no cost worth the name.
            let h_ref = Vector3::new(x[0], x[1], x[2]);
            assert!(
                (got.h - h_ref).norm() < 1e-4 * h_ref.norm(),
                "t = {t}: NNLS {} vs Clarabel {h_ref}",
                got.h
            );
        }
    }

    #[test]
    fn a_request_beyond_reach_keeps_its_direction_and_reports_the_shortfall() {
        let c = case(0.3, Vector3::new(-2e-3, 1e-3, -2e-2));
        let mut s = ConstrainedSolver::new(4, 0.01, Inverse::new(0.05));
        let unlimited = s.solve(&c.m, &c.x0, &c.w, &c.wt, 1e6).unwrap();
        let reach = reach_limit(&c.m.input, &unlimited.request);
        let got = s.solve(&c.m, &c.x0, &c.w, &c.wt, 0.5 * reach).unwrap();
        assert!(got.u.amax() <= 0.5 * reach);
        assert!((got.shortfall - 0.5).abs() < 1e-6, "{got:?}");
        assert!(angle(&got.h, &got.request) < 1e-9);
        assert!((got.h.norm() / got.request.norm() - (1.0 - got.shortfall)).abs() < 1e-9);
    }

    #[test]
    fn allocation_uses_the_null_space_then_keeps_the_direction() {
        let c = case(1.2, Vector3::zeros());
        let a = c.m.input;
        let (pinv, nu) = (pseudo_inverse(&a).unwrap(), null_vector(&a).unwrap());
        let h = a * Vector4::new(0.3, -0.3, 0.3, -0.3);
        let u_min = (pinv * h).amax();
        // Some drive beyond the limit under the minimum-norm DEMUX, yet h within A·box.
        let mut found = None;
        for k in 1..200 {
            let lim = u_min * (1.0 - k as f64 * 0.005);
            if feasible(&a, &h, lim) {
                found = Some(lim);
            }
        }
        let lim = found.expect("the null space reaches below the minimum-norm peak");
        let (u, short) = allocate(&pinv, &nu, &h, lim);
        assert_eq!(short, 0.0);
        assert!(u.amax() <= lim && (a * u - h).norm() < 1e-12 * h.norm().max(1.0));
        // Half of that limit: h is out of reach; the direction is kept, the shortfall told.
        let (u, short) = allocate(&pinv, &nu, &h, 0.5 * lim);
        let got = a * u;
        assert!(short > 0.0 && short < 1.0 && u.amax() <= 0.5 * lim);
        assert!(angle(&got, &h) < 1e-9, "{}", angle(&got, &h));
        assert!(((1.0 - short) - got.norm() / h.norm()).abs() < 1e-9);
    }
}
