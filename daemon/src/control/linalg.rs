//! Householder QR in place (Lawson & Hanson 1974, the paper's eq. 38–39) and back
//! substitution (eq. 40), on column-major storage with a leading dimension, so that the
//! dense GPC (a preallocated `DMatrix`) and the structured solver (small stack arrays) share
//! one implementation. No allocation.

/// Triangularises the first `k` columns of the `rows × cols` column-major matrix `a`
/// (element (i, j) at `a[i + j * lda]`) by Householder reflections, applying them to all
/// `cols` columns (right-hand sides included). Afterwards the upper `k × k` block is R₁ and
/// rows k.. of the remaining columns hold Qᵀb (the residual part c_z below row k).
pub fn householder_in_place(a: &mut [f64], lda: usize, rows: usize, cols: usize, k: usize) {
    debug_assert!(a.len() >= lda * cols && lda >= rows && k <= cols);
    for j in 0..k.min(rows) {
        let col = j * lda;
        let mut norm2 = 0.0;
        for i in j..rows {
            norm2 += a[col + i] * a[col + i];
        }
        if norm2 == 0.0 {
            continue;
        }
        let norm = norm2.sqrt();
        let alpha = if a[col + j] > 0.0 { -norm } else { norm };
        // v = x − α e₁, stored in place of x; vᵀv = 2(norm² − α x₀).
        let v0 = a[col + j] - alpha;
        let vtv = norm2 - a[col + j] * a[col + j] + v0 * v0;
        a[col + j] = v0;
        for c in j + 1..cols {
            let cc = c * lda;
            let mut dot = 0.0;
            for i in j..rows {
                dot += a[col + i] * a[cc + i];
            }
            let f = 2.0 * dot / vtv;
            for i in j..rows {
                a[cc + i] -= f * a[col + i];
            }
        }
        a[col + j] = alpha;
        for i in j + 1..rows {
            a[col + i] = 0.0;
        }
    }
}

/// Solves R₁ x = c by back substitution, R₁ the upper-triangular `n × n` block of `a` and
/// c its column `rhs_col`; writes x into `out[..n]`. Returns false if R₁ is singular.
pub fn back_substitute(a: &[f64], lda: usize, n: usize, rhs_col: usize, out: &mut [f64]) -> bool {
    for i in (0..n).rev() {
        let mut s = a[i + rhs_col * lda];
        for j in i + 1..n {
            s -= a[i + j * lda] * out[j];
        }
        let d = a[i + i * lda];
        if d == 0.0 || !d.is_finite() {
            return false;
        }
        out[i] = s / d;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    #[test]
    fn least_squares_matches_normal_equations() {
        // 7 × 4 overdetermined system with a known least-squares solution.
        let (m, n) = (7, 4);
        let a = DMatrix::from_fn(m, n, |i, j| ((i * 7 + j * 3) % 5) as f64 - 1.5 + 0.1 * (i as f64) * (j as f64));
        let b = DVector::from_fn(m, |i, _| (i as f64).sin());
        let expect = (a.transpose() * &a).cholesky().unwrap().solve(&(a.transpose() * &b));
        let mut aug = DMatrix::zeros(m, n + 1);
        aug.view_mut((0, 0), (m, n)).copy_from(&a);
        aug.set_column(n, &b);
        householder_in_place(aug.as_mut_slice(), m, m, n + 1, n);
        let mut x = [0.0; 4];
        assert!(back_substitute(aug.as_slice(), m, n, n, &mut x));
        for i in 0..n {
            assert!((x[i] - expect[i]).abs() < 1e-12, "{i}: {} vs {}", x[i], expect[i]);
        }
        // ‖c_z‖² is the least-squares residual (eq. 39).
        let resid: f64 = (n..m).map(|i| aug[(i, n)] * aug[(i, n)]).sum();
        let direct = (&a * DVector::from_column_slice(&x) - &b).norm_squared();
        assert!((resid - direct).abs() < 1e-12);
    }
}
