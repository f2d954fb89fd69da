//! The paper-faithful dense solver: the prediction (21)–(24) or (26)–(30) stacked into the
//! overdetermined root system (36)–(37), triangularised by Householder QR (38)–(39) and
//! solved by back substitution (40). Workspaces are sized at construction.

#![allow(clippy::needless_range_loop)] // index loops read like the matrix algebra they implement

use nalgebra::{DMatrix, Matrix3, SMatrix, Vector3};
use quartet_model::kinematics::Pose;

use super::model::{Discrete, Mat6, Vec6, Weights};
use crate::linalg::{back_substitute, householder_in_place};

/// Dense square-root GPC for horizon N.
#[derive(Clone, Debug)]
pub struct DenseSolver {
    horizon: usize,
    /// [Ḡ | b̄] of (37) then its triangular form: (2 N n) × (N n + 1).
    system: DMatrix<f64>,
    /// C Aᵐ B (absolute) or C (Aᵐ + … + I) B (incremental), m = 0..N−1.
    blocks: Vec<Matrix3<f64>>,
    solution: Vec<f64>,
}

/// C = [I 0] applied to a 6-vector / 6 × 3 matrix: the position rows.
fn c_vec(v: &Vec6) -> Vector3<f64> {
    v.fixed_rows::<3>(0).into_owned()
}

impl DenseSolver {
    /// Workspaces for horizon N.
    pub fn new(horizon: usize) -> Self {
        let nn = 3 * horizon;
        DenseSolver {
            horizon,
            system: DMatrix::zeros(2 * nn, nn + 1),
            blocks: vec![Matrix3::zeros(); horizon],
            solution: vec![0.0; nn],
        }
    }

    /// The horizon.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Solves for ū over the horizon and returns its first move (h(k) for the absolute form,
    /// Δh(k) for the incremental one) and the criterion value ‖c_z‖². `w` holds the references
    /// x(k+1)..x(k+N); `h_prev` is h(k−1) (incremental form only); `wt` the criterion's
    /// weights. Real-time safe.
    pub fn solve(
        &mut self,
        m: &Discrete,
        x0: &Vec6,
        w: &[Pose],
        h_prev: Option<&Vector3<f64>>,
        wt: &Weights,
    ) -> Option<(Vector3<f64>, f64)> {
        let n = self.horizon;
        let nn = 3 * n;
        let rhs = nn;
        self.system.fill(0.0);
        // Free response f (with the affine drift) and, for the incremental form, f_r u(k−1):
        // propagate X with ū = 0 (absolute) or h held at h(k−1) (incremental).
        let hold = h_prev.map_or(Vec6::zeros(), |h| m.b * h);
        let mut xf = *x0;
        let mut apow = Mat6::identity(); // Aᵐ
        let mut asum = Mat6::zeros(); // Aᵐ⁻¹ + … + I
        for j in 0..n {
            xf = m.a * xf + m.d + hold;
            asum += apow;
            let gm: SMatrix<f64, 6, 3> = if h_prev.is_some() {
                asum * m.b
            } else {
                apow * m.b
            };
            self.blocks[j] = Matrix3::from_diagonal(&wt.output) * gm.fixed_rows::<3>(0);
            apow = m.a * apow;
            let e = (w[j] - c_vec(&xf)).component_mul(&wt.output);
            for r in 0..3 {
                self.system[(3 * j + r, rhs)] = e[r];
            }
        }
        // Ḡ: block (j, i) = blocks[j − i] for i ≤ j (lower block-triangular Toeplitz).
        for j in 0..n {
            for i in 0..=j {
                let blk = &self.blocks[j - i];
                for r in 0..3 {
                    for c in 0..3 {
                        self.system[(3 * j + r, 3 * i + c)] = blk[(r, c)];
                    }
                }
            }
        }
        for i in 0..nn {
            self.system[(nn + i, i)] = wt.input[i % 3];
        }
        let lda = 2 * nn;
        householder_in_place(self.system.as_mut_slice(), lda, 2 * nn, nn + 1, nn);
        if !back_substitute(self.system.as_slice(), lda, nn, rhs, &mut self.solution) {
            return None;
        }
        let cost = (nn..2 * nn).map(|i| self.system[(i, rhs)].powi(2)).sum();
        Some((
            Vector3::new(self.solution[0], self.solution[1], self.solution[2]),
            cost,
        ))
    }
}
