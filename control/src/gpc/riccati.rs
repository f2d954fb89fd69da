//! The structure-exploiting solver: the same least-squares problem as the dense form, solved
//! stage by stage backwards over the horizon (a square-root Riccati recursion, i.e. dynamic
//! programming on the root criterion). The cost-to-go from stage j is kept as
//! ‖R_j X_j − z_j‖²; one small Householder QR per stage eliminates u_j:
//!
//! ```text
//!   [ W_u       0      |  0             ]      [ R_uu  R_ux | c_u ]
//!   [ 0       W_y C    |  W_y w_j       ]  QR  [ 0     R_j  | z_j ]
//!   [ R_{j+1}B  R_{j+1}A | z_{j+1} − R_{j+1}d ] → [ 0     0    | ρ   ]
//! ```
//!
//! and u_0 = R_uu⁻¹ (c_u − R_ux X_0) at the first stage. O(N) instead of O(N³), no heap.
//! The incremental form runs the same recursion on the state [X, h(k−1)] with input Δh.

#![allow(clippy::needless_range_loop)] // index loops read like the matrix algebra they implement

use nalgebra::Vector3;
use quartet_model::kinematics::Pose;

use super::model::{Discrete, Vec6, Weights};
use crate::linalg::{back_substitute, householder_banded};

/// Largest state of the recursion: [X (6), h(k−1) (3)].
const MAX_NX: usize = 9;
const NU: usize = 3;
const MAX_ROWS: usize = NU + 3 + MAX_NX;
const MAX_COLS: usize = NU + MAX_NX + 1;

/// A linear system X⁺ = A X + B u + d with output rows C = [I 0] (first 3 states).
struct Lq {
    nx: usize,
    a: [[f64; MAX_NX]; MAX_NX],
    b: [[f64; NU]; MAX_NX],
    d: [f64; MAX_NX],
}

impl Lq {
    fn absolute(m: &Discrete) -> Self {
        let mut lq = Lq {
            nx: 6,
            a: [[0.0; MAX_NX]; MAX_NX],
            b: [[0.0; NU]; MAX_NX],
            d: [0.0; MAX_NX],
        };
        for i in 0..6 {
            for j in 0..6 {
                lq.a[i][j] = m.a[(i, j)];
            }
            for j in 0..3 {
                lq.b[i][j] = m.b[(i, j)];
            }
            lq.d[i] = m.d[i];
        }
        lq
    }

    /// [X; h(k−1)]⁺ = [[A, B], [0, I]] [X; h(k−1)] + [B; I] Δh + [d; 0].
    fn incremental(m: &Discrete) -> Self {
        let mut lq = Self::absolute(m);
        lq.nx = 9;
        for i in 0..6 {
            for j in 0..3 {
                lq.a[i][6 + j] = m.b[(i, j)];
            }
        }
        for j in 0..3 {
            lq.a[6 + j][6 + j] = 1.0;
            lq.b[6 + j][j] = 1.0;
        }
        lq
    }
}

/// The cost-to-go from stage j of the root criterion: ‖R_j X_j − z_j‖² + `cost`, R_j the
/// first `rows` rows of `r` (upper trapezoidal, 6 columns of X).
#[derive(Clone, Copy, Debug)]
pub struct CostToGo {
    /// R_j, row by row.
    pub r: [[f64; 6]; 6],
    /// z_j.
    pub z: [f64; 6],
    /// Rows of R_j in use.
    pub rows: usize,
    /// The part of the criterion no later move can change.
    pub cost: f64,
}

/// What the backward recursion ends with (on the stack, so the size of the larger variant
/// costs nothing).
#[allow(clippy::large_enum_variant)]
enum Backward {
    /// The first move and the criterion value (the recursion ran to stage 0).
    First(Vector3<f64>, f64),
    /// The cost-to-go from the stage it stopped at.
    ToGo(CostToGo),
}

/// Solves the GPC problem by the backward recursion; returns the first move and the
/// criterion value. Real-time safe.
fn solve_lq(lq: &Lq, x0: &[f64; MAX_NX], w: &[Pose], wt: &Weights) -> Option<(Vector3<f64>, f64)> {
    match backward(lq, x0, w, wt, 0)? {
        Backward::First(u, cost) => Some((u, cost)),
        Backward::ToGo(_) => unreachable!("stop = 0 runs to the first move"),
    }
}

/// The backward recursion from stage N − 1 down to `stop` (0: through the first move).
fn backward(
    lq: &Lq,
    x0: &[f64; MAX_NX],
    w: &[Pose],
    wt: &Weights,
    stop: usize,
) -> Option<Backward> {
    let nx = lq.nx;
    let n = w.len();
    if n == 0 {
        return None;
    }
    // Cost-to-go factor (nr × nx) and target; at X_N: ‖C X_N − w_N‖².
    let mut rf = [[0.0; MAX_NX]; MAX_NX];
    let mut z = [0.0; MAX_NX];
    let mut nr = 3;
    for i in 0..3 {
        rf[i][i] = wt.output[i];
        z[i] = w[n - 1][i] * wt.output[i];
    }
    let mut cost = 0.0;
    let cols = NU + nx + 1;
    let rhs = NU + nx;
    let mut st = [0.0; MAX_ROWS * MAX_COLS];
    for j in (0..n).rev() {
        let rows = NU + if j >= 1 { 3 } else { 0 } + nr;
        let lda = rows;
        st[..lda * cols].fill(0.0);
        let at = |r: usize, c: usize| r + c * lda;
        for i in 0..NU {
            st[at(i, i)] = wt.input[i];
        }
        // Rows: W_u (NU), then R_{j+1} [B A | z − R d] (nr), then W_y C (3, from j = 1):
        // the first NU columns are zero in the C rows, so their reflectors skip them.
        let r0 = NU;
        for (i, ri) in rf.iter().enumerate().take(nr) {
            // Row i of R_{j+1} [B A | −d] and z_{j+1}; R_{j+1} is upper trapezoidal
            // (ri[k] = 0 for k < i), so the sums start at i.
            let mut rb = [0.0; NU];
            let mut ra = [0.0; MAX_NX];
            let mut rd = 0.0;
            for k in i..nx {
                let rik = ri[k];
                if rik == 0.0 {
                    continue;
                }
                for c in 0..NU {
                    rb[c] += rik * lq.b[k][c];
                }
                for c in 0..nx {
                    ra[c] += rik * lq.a[k][c];
                }
                rd += rik * lq.d[k];
            }
            for c in 0..NU {
                st[at(r0 + i, c)] = rb[c];
            }
            for c in 0..nx {
                st[at(r0 + i, NU + c)] = ra[c];
            }
            st[at(r0 + i, rhs)] = z[i] - rd;
        }
        if j >= 1 {
            let rc = NU + nr;
            for i in 0..3 {
                st[at(rc + i, NU + i)] = wt.output[i];
                st[at(rc + i, rhs)] = w[j - 1][i] * wt.output[i];
            }
        }
        let dense_rows = NU + nr;
        householder_banded(&mut st, lda, rows, cols, NU + nx, |c| {
            if c < NU {
                dense_rows
            } else {
                rows
            }
        });
        if j == 0 {
            // u_0 = R_uu⁻¹ (c_u − R_ux X_0); the rest of the criterion is ‖R_0 X_0 − z_0‖² + ρ.
            let mut c = [0.0; NU];
            for (i, ci) in c.iter_mut().enumerate() {
                *ci = st[at(i, rhs)] - (0..nx).map(|k| st[at(i, NU + k)] * x0[k]).sum::<f64>();
            }
            let mut tri = [0.0; NU * (NU + 1)];
            for r in 0..NU {
                for cc in 0..NU {
                    tri[r + cc * NU] = st[at(r, cc)];
                }
                tri[r + NU * NU] = c[r];
            }
            let mut u = [0.0; NU];
            if !back_substitute(&tri, NU, NU, NU, &mut u) {
                return None;
            }
            for r in NU..rows {
                let xr: f64 = if r < NU + nx {
                    (0..nx).map(|k| st[at(r, NU + k)] * x0[k]).sum()
                } else {
                    0.0
                };
                cost += (xr - st[at(r, rhs)]).powi(2);
            }
            return Some(Backward::First(Vector3::new(u[0], u[1], u[2]), cost));
        }
        // New factor: rows NU.. of the X columns (upper trapezoidal), target in the rhs.
        let new_nr = (rows - NU).min(nx);
        for i in 0..new_nr {
            for c in 0..nx {
                rf[i][c] = st[at(NU + i, NU + c)];
            }
            z[i] = st[at(NU + i, rhs)];
        }
        for r in NU + new_nr..rows {
            cost += st[at(r, rhs)].powi(2);
        }
        nr = new_nr;
        if j == stop {
            let mut to_go = CostToGo {
                r: [[0.0; 6]; 6],
                z: [0.0; 6],
                rows: nr.min(6),
                cost,
            };
            for i in 0..to_go.rows {
                to_go.r[i].copy_from_slice(&rf[i][..6]);
                to_go.z[i] = z[i];
            }
            return Some(Backward::ToGo(to_go));
        }
    }
    unreachable!("the loop returns at j = 0")
}

/// The cost-to-go of the absolute form from stage `stop` (1 ≤ stop ≤ N) on: what the moves
/// from `stop` on, chosen optimally, add to the criterion as a function of X_stop
/// (the constrained GPC optimises the moves before it). Real-time safe.
pub fn cost_to_go(m: &Discrete, w: &[Pose], wt: &Weights, stop: usize) -> Option<CostToGo> {
    let n = w.len();
    if stop == 0 || stop > n {
        return None;
    }
    if stop == n {
        // No move left: the output cost of X_N alone, ‖W_y (C X_N − w_N)‖².
        let mut to_go = CostToGo {
            r: [[0.0; 6]; 6],
            z: [0.0; 6],
            rows: 3,
            cost: 0.0,
        };
        for i in 0..3 {
            to_go.r[i][i] = wt.output[i];
            to_go.z[i] = w[n - 1][i] * wt.output[i];
        }
        return Some(to_go);
    }
    match backward(&Lq::absolute(m), &[0.0; MAX_NX], w, wt, stop)? {
        Backward::ToGo(c) => Some(c),
        Backward::First(..) => None,
    }
}

/// The structured solver (stateless: everything lives on the stack).
#[derive(Clone, Copy, Debug, Default)]
pub struct RiccatiSolver;

impl RiccatiSolver {
    /// Same contract as [`super::dense::DenseSolver::solve`]. Real-time safe.
    pub fn solve(
        &self,
        m: &Discrete,
        x0: &Vec6,
        w: &[Pose],
        h_prev: Option<&Vector3<f64>>,
        wt: &Weights,
    ) -> Option<(Vector3<f64>, f64)> {
        let mut x = [0.0; MAX_NX];
        for i in 0..6 {
            x[i] = x0[i];
        }
        match h_prev {
            None => solve_lq(&Lq::absolute(m), &x, w, wt),
            Some(h) => {
                for i in 0..3 {
                    x[6 + i] = h[i];
                }
                solve_lq(&Lq::incremental(m), &x, w, wt)
            }
        }
    }
}
