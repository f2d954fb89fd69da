//! Least-distance programming by non-negative least squares (Lawson & Hanson 1974, ch. 23,
//! the book whose Householder QR the paper's eq. (38)–(40) use): minimise ‖y‖ subject to
//! G y ≥ h. With E = [Gᵀ; hᵀ] and f = (0, …, 0, 1), the NNLS problem min ‖E w − f‖, w ≥ 0,
//! has the residual r = E w − f, and y = −r₁..ₙ / rₙ₊₁ (r = 0: the constraints contradict
//! each other). The constrained GPC puts its quadratic program into this form (its root
//! criterion, triangularised, is already ‖R v − c‖: y = R v − c).
//!
//! Why our own: an active-set method on a problem this small (≤ 33 × 64) that is warm in
//! cache, allocation-free and bounded in its iterations; Clarabel, the interior-point
//! solver benchmarked beside it (`benches/constrained.rs`), allocates per solve and takes
//! longer at the median (docs/experiments.md, "The constrained GPC"; how much: the figures in
//! docs/measurements.md). Column-major storage as in [`crate::linalg`].

use crate::linalg::{back_substitute, householder_in_place};

/// Largest number of unknowns y.
pub const MAX_VARS: usize = 32;
/// Largest number of constraints (rows of G).
pub const MAX_CONS: usize = 64;
const P: usize = MAX_VARS + 1;

/// Why no solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LdpError {
    /// The constraints admit no y.
    Infeasible,
    /// The iteration bound (3 per constraint, as Lawson & Hanson's NNLS) was reached.
    IterationLimit,
}

/// Preallocated storage of one problem size bound: E, the NNLS iterate and the inner
/// least-squares systems. About 40 KB; build once, reuse every cycle.
#[derive(Clone, Debug)]
pub struct Ldp {
    /// E = [Gᵀ; hᵀ], column l = (row l of G, h_l), column-major with leading dimension P.
    e: Vec<f64>,
    w: [f64; MAX_CONS],
    s: [f64; MAX_CONS],
    passive: [bool; MAX_CONS],
    qr: Vec<f64>,
    sol: [f64; P],
    idx: [usize; P],
    n: usize,
    m: usize,
    /// Iterations of the last solve (outer + inner).
    pub iterations: usize,
}

impl Default for Ldp {
    fn default() -> Self {
        Ldp {
            e: vec![0.0; P * MAX_CONS],
            w: [0.0; MAX_CONS],
            s: [0.0; MAX_CONS],
            passive: [false; MAX_CONS],
            qr: vec![0.0; P * (P + 1)],
            sol: [0.0; P],
            idx: [0; P],
            n: 0,
            m: 0,
            iterations: 0,
        }
    }
}

impl Ldp {
    /// Starts a problem with `n` unknowns and `m` constraints (all zero). Panics beyond
    /// [`MAX_VARS`] / [`MAX_CONS`]: a sizing bug, not a run-time condition.
    pub fn reset(&mut self, n: usize, m: usize) {
        assert!(
            n <= MAX_VARS && m <= MAX_CONS,
            "LDP of {n} × {m} beyond its storage"
        );
        self.n = n;
        self.m = m;
        self.e[..P * m].fill(0.0);
    }

    /// Sets constraint `l`: Σ g_i y_i ≥ h, with `g` of length n.
    pub fn set_constraint(&mut self, l: usize, g: &[f64], h: f64) {
        let col = &mut self.e[l * P..l * P + self.n + 1];
        col[..self.n].copy_from_slice(&g[..self.n]);
        col[self.n] = h;
    }

    /// Solves; writes the minimum-norm y into `y[..n]`. Real-time safe: no allocation,
    /// at most 3 m outer iterations.
    pub fn solve(&mut self, y: &mut [f64]) -> Result<(), LdpError> {
        let (n, m) = (self.n, self.m);
        let p = n + 1;
        self.w[..m].fill(0.0);
        self.passive[..m].fill(false);
        self.iterations = 0;
        // Scale of the dual: a gradient below this is zero.
        let scale = (0..m)
            .map(|l| self.e[l * P..l * P + p].iter().map(|v| v * v).sum::<f64>())
            .fold(1.0, f64::max)
            .sqrt();
        let tol = 1e-12 * scale;
        let mut resid = [0.0; P];
        let max_iter = 3 * m.max(1);
        loop {
            // r = f − E w, the dual g = Eᵀ r.
            self.residual(&mut resid);
            let mut best = None;
            let mut gmax = tol;
            for l in 0..m {
                if !self.passive[l] {
                    let g: f64 = (0..p).map(|i| self.e[l * P + i] * resid[i]).sum();
                    if g > gmax {
                        (gmax, best) = (g, Some(l));
                    }
                }
            }
            let Some(t) = best else { break };
            self.passive[t] = true;
            loop {
                self.iterations += 1;
                if self.iterations > max_iter {
                    return Err(LdpError::IterationLimit);
                }
                if !self.passive_least_squares() {
                    // The new column depends on the passive ones: leave it out, done with it.
                    self.passive[t] = false;
                    self.s[t] = 0.0;
                    break;
                }
                if (0..m).all(|l| !self.passive[l] || self.s[l] > 0.0) {
                    self.w[..m].copy_from_slice(&self.s[..m]);
                    break;
                }
                // Step from w towards s as far as w stays non-negative; drop what hits zero.
                let mut alpha = f64::INFINITY;
                for l in 0..m {
                    if self.passive[l] && self.s[l] <= 0.0 {
                        alpha = alpha.min(self.w[l] / (self.w[l] - self.s[l]));
                    }
                }
                for l in 0..m {
                    if self.passive[l] {
                        self.w[l] += alpha * (self.s[l] - self.w[l]);
                        if self.w[l] <= 1e-15 * scale.max(1.0) {
                            self.w[l] = 0.0;
                            self.passive[l] = false;
                        }
                    }
                }
            }
        }
        self.residual(&mut resid);
        // r = E w − f = −resid.
        let r_last = -resid[n];
        let norm: f64 = resid[..p].iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm <= 1e-12 || r_last.abs() <= 1e-15 {
            return Err(LdpError::Infeasible);
        }
        for i in 0..n {
            y[i] = resid[i] / r_last; // −r_i / r_{n+1} with r = −resid
        }
        Ok(())
    }

    /// resid = f − E w.
    fn residual(&self, resid: &mut [f64; P]) {
        let p = self.n + 1;
        resid[..p].fill(0.0);
        resid[self.n] = 1.0;
        for l in 0..self.m {
            let wl = self.w[l];
            if wl != 0.0 {
                for (r, e) in resid[..p].iter_mut().zip(&self.e[l * P..l * P + p]) {
                    *r -= e * wl;
                }
            }
        }
    }

    /// s = argmin ‖E_P s − f‖ over the passive columns (0 elsewhere) by Householder QR.
    /// False if E_P has lost rank.
    fn passive_least_squares(&mut self) -> bool {
        let p = self.n + 1;
        let mut k = 0;
        for l in 0..self.m {
            if self.passive[l] {
                self.idx[k] = l;
                k += 1;
            }
        }
        if k > p {
            return false;
        }
        let lda = p;
        for (c, &l) in self.idx[..k].iter().enumerate() {
            self.qr[c * lda..c * lda + p].copy_from_slice(&self.e[l * P..l * P + p]);
        }
        let rhs = &mut self.qr[k * lda..k * lda + p];
        rhs.fill(0.0);
        rhs[self.n] = 1.0;
        householder_in_place(&mut self.qr, lda, p, k + 1, k);
        // Rank: a diagonal of R negligible against the column it came from.
        for c in 0..k {
            let d = self.qr[c + c * lda].abs();
            if d.is_nan() || d <= 1e-12 {
                return false;
            }
        }
        if !back_substitute(&self.qr, lda, k, k, &mut self.sol) {
            return false;
        }
        self.s[..self.m].fill(0.0);
        for (c, &l) in self.idx[..k].iter().enumerate() {
            self.s[l] = self.sol[c];
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn solve(g: &[&[f64]], h: &[f64]) -> Result<Vec<f64>, LdpError> {
        let n = g[0].len();
        let mut l = Ldp::default();
        l.reset(n, g.len());
        for (i, (row, hi)) in g.iter().zip(h).enumerate() {
            l.set_constraint(i, row, *hi);
        }
        let mut y = vec![0.0; n];
        l.solve(&mut y).map(|_| y)
    }

    #[test]
    fn inactive_constraints_leave_the_origin() {
        // y ≥ −1 and −y ≥ −1 hold at y = 0.
        let y = solve(&[&[1.0, 0.0], &[-1.0, 0.0]], &[-1.0, -1.0]).unwrap();
        assert_eq!(y, vec![0.0, 0.0]);
    }

    #[test]
    fn a_half_plane_projects_the_origin_onto_it() {
        // y1 + y2 ≥ 2: the nearest point is (1, 1).
        let y = solve(&[&[1.0, 1.0]], &[2.0]).unwrap();
        assert!(
            (y[0] - 1.0).abs() < 1e-14 && (y[1] - 1.0).abs() < 1e-14,
            "{y:?}"
        );
        // Two half-planes meeting in a corner: y1 ≥ 1, y2 ≥ 3 → (1, 3).
        let y = solve(&[&[1.0, 0.0], &[0.0, 1.0], &[1.0, 1.0]], &[1.0, 3.0, 0.0]).unwrap();
        assert!(
            (y[0] - 1.0).abs() < 1e-14 && (y[1] - 3.0).abs() < 1e-14,
            "{y:?}"
        );
    }

    #[test]
    fn contradicting_constraints_are_infeasible() {
        // y ≥ 1 and −y ≥ 0.
        assert_eq!(
            solve(&[&[1.0], &[-1.0]], &[1.0, 0.0]),
            Err(LdpError::Infeasible)
        );
    }

    #[test]
    fn matches_brute_force_on_random_boxes() {
        // min ‖y − c‖ over a box |y_i| ≤ b_i has the answer clamp(c): as LDP in z = y − c,
        // ±z_i ≥ ∓c_i − b_i. The clamp is exact, so the solver must reach it to rounding.
        let mut rng = quartet_model::rng::SplitMix64::new(7);
        let mut rnd = || rng.uniform() * 2.0 - 1.0;
        for _ in 0..200 {
            let n = 6;
            let c: Vec<f64> = (0..n).map(|_| 3.0 * rnd()).collect();
            let b: Vec<f64> = (0..n).map(|_| 0.5 + rnd().abs()).collect();
            let mut l = Ldp::default();
            l.reset(n, 2 * n);
            let mut row = vec![0.0; n];
            for i in 0..n {
                row.fill(0.0);
                row[i] = 1.0;
                l.set_constraint(2 * i, &row, -c[i] - b[i]);
                row[i] = -1.0;
                l.set_constraint(2 * i + 1, &row, c[i] - b[i]);
            }
            let mut z = vec![0.0; n];
            l.solve(&mut z).unwrap();
            for i in 0..n {
                let want = c[i].clamp(-b[i], b[i]);
                assert!(
                    (c[i] + z[i] - want).abs() < 1e-12,
                    "{i}: {} vs {want}",
                    c[i] + z[i]
                );
            }
        }
    }
}
