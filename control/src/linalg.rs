//! Householder QR in place (Lawson & Hanson 1974, the paper's eq. 38–39) and back
//! substitution (eq. 40), on column-major storage with a leading dimension, so that the
//! dense GPC (a preallocated `DMatrix`) and the structured solver (small stack arrays) share
//! one implementation. No allocation.
//!
//! Why our own QR: nalgebra's QR allocates its result and has no banded variant; the
//! Riccati solver needs an in-place, banded, allocation-free one (tests below and the
//! counting-allocator test in quartet-runtime).

/// Triangularises the first `k` columns of the `rows × cols` column-major matrix `a`
/// (element (i, j) at `a[i + j * lda]`) by Householder reflections, applying them to all
/// `cols` columns (right-hand sides included). Afterwards the upper `k × k` block is R₁ and
/// rows k.. of the remaining columns hold Qᵀb (the residual part c_z below row k).
pub fn householder_in_place(a: &mut [f64], lda: usize, rows: usize, cols: usize, k: usize) {
    householder_banded(a, lda, rows, cols, k, |_| rows);
}

/// As [`householder_in_place`], for a matrix known to be zero in column j below row
/// `rows_of(j)` (and in every column right of it below that row, before the reflection):
/// the reflector of column j then spans only rows j..rows_of(j). Lets the structured GPC
/// solver skip rows that the first columns do not touch.
pub fn householder_banded(
    a: &mut [f64],
    lda: usize,
    rows: usize,
    cols: usize,
    k: usize,
    rows_of: impl Fn(usize) -> usize,
) {
    assert!(a.len() >= lda * cols && lda >= rows && k <= cols);
    for j in 0..k.min(rows) {
        let rows = rows_of(j).min(rows);
        if rows <= j {
            continue;
        }
        // Column j (the reflector) and the columns right of it, as disjoint slices.
        let (left, right) = a.split_at_mut((j + 1) * lda);
        let v = &mut left[j * lda + j..j * lda + rows];
        let norm2 = dot(v, v);
        if norm2 == 0.0 {
            continue;
        }
        let x0 = v[0];
        let alpha = if x0 > 0.0 {
            -norm2.sqrt()
        } else {
            norm2.sqrt()
        };
        // v = x − α e₁ in place of x; vᵀv = norm² − x₀² + (x₀ − α)².
        v[0] = x0 - alpha;
        let vtv = norm2 - x0 * x0 + v[0] * v[0];
        // Two columns at a time (one pass over v for both), each with exactly the
        // arithmetic of one column alone: the result is the same to the bit.
        let mut pairs = right[..(cols - j - 1) * lda].chunks_exact_mut(2 * lda);
        for pair in &mut pairs {
            let (c1, c2) = pair.split_at_mut(lda);
            let (c1, c2) = (&mut c1[j..rows], &mut c2[j..rows]);
            let (d1, d2) = dot2(v, c1, c2);
            let (f1, f2) = (2.0 * d1 / vtv, 2.0 * d2 / vtv);
            for ((a, b), vi) in c1.iter_mut().zip(c2.iter_mut()).zip(v.iter()) {
                *a -= f1 * vi;
                *b -= f2 * vi;
            }
        }
        let rest = pairs.into_remainder();
        if !rest.is_empty() {
            let c = &mut rest[j..rows];
            let f = 2.0 * dot(v, c) / vtv;
            for (ci, vi) in c.iter_mut().zip(v.iter()) {
                *ci -= f * vi;
            }
        }
        v[0] = alpha;
        v[1..].fill(0.0);
    }
}

/// x · y with four partial sums: the additions of one long chain would wait on each other
/// (floating-point addition is not reassociated by the compiler).
#[inline]
fn dot(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    let (x4, xr) = x[..n].split_at(n - n % 4);
    let (y4, yr) = y[..n].split_at(n - n % 4);
    let mut acc = [0.0; 4];
    for (a, b) in x4.chunks_exact(4).zip(y4.chunks_exact(4)) {
        for l in 0..4 {
            acc[l] += a[l] * b[l];
        }
    }
    let tail: f64 = xr.iter().zip(yr).map(|(a, b)| a * b).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// (x · y, x · z), each summed exactly as [`dot`] sums it.
#[inline]
fn dot2(x: &[f64], y: &[f64], z: &[f64]) -> (f64, f64) {
    let n = x.len().min(y.len()).min(z.len());
    let m = n - n % 4;
    let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
    for ((xs, ys), zs) in x[..m]
        .chunks_exact(4)
        .zip(y[..m].chunks_exact(4))
        .zip(z[..m].chunks_exact(4))
    {
        for l in 0..4 {
            a[l] += xs[l] * ys[l];
            b[l] += xs[l] * zs[l];
        }
    }
    let ta: f64 = x[m..n].iter().zip(&y[m..n]).map(|(p, q)| p * q).sum();
    let tb: f64 = x[m..n].iter().zip(&z[m..n]).map(|(p, q)| p * q).sum();
    (
        (a[0] + a[1]) + (a[2] + a[3]) + ta,
        (b[0] + b[1]) + (b[2] + b[3]) + tb,
    )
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

    /// The reflections one column at a time, as before the paired loop.
    fn householder_one_by_one(a: &mut [f64], lda: usize, rows: usize, cols: usize, k: usize) {
        for j in 0..k.min(rows) {
            let (left, right) = a.split_at_mut((j + 1) * lda);
            let v = &mut left[j * lda + j..j * lda + rows];
            let norm2 = dot(v, v);
            if norm2 == 0.0 {
                continue;
            }
            let x0 = v[0];
            let alpha = if x0 > 0.0 {
                -norm2.sqrt()
            } else {
                norm2.sqrt()
            };
            v[0] = x0 - alpha;
            let vtv = norm2 - x0 * x0 + v[0] * v[0];
            for col in right.chunks_exact_mut(lda).take(cols - j - 1) {
                let c = &mut col[j..rows];
                let f = 2.0 * dot(v, c) / vtv;
                for (ci, vi) in c.iter_mut().zip(v.iter()) {
                    *ci -= f * vi;
                }
            }
            v[0] = alpha;
            v[1..].fill(0.0);
        }
    }

    #[test]
    fn paired_columns_reflect_to_the_bit_as_single_ones() {
        let mut rng = quartet_model::rng::SplitMix64::new(3);
        let mut rnd = || rng.uniform() - 0.5;
        for (rows, cols) in [(15, 13), (12, 10), (7, 5), (34, 17), (5, 8), (9, 2)] {
            let lda = rows + 1;
            let a: Vec<f64> = (0..lda * cols).map(|_| rnd()).collect();
            let (mut p, mut q) = (a.clone(), a);
            let k = cols.min(rows) - 1;
            householder_in_place(&mut p, lda, rows, cols, k);
            householder_one_by_one(&mut q, lda, rows, cols, k);
            assert!(
                p.iter().zip(&q).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{rows} × {cols}"
            );
        }
    }

    #[test]
    fn least_squares_matches_normal_equations() {
        // 7 × 4 overdetermined system with a known least-squares solution.
        let (m, n) = (7, 4);
        let a = DMatrix::from_fn(m, n, |i, j| {
            ((i * 7 + j * 3) % 5) as f64 - 1.5 + 0.1 * (i as f64) * (j as f64)
        });
        let b = DVector::from_fn(m, |i, _| (i as f64).sin());
        let expect = (a.transpose() * &a)
            .cholesky()
            .unwrap()
            .solve(&(a.transpose() * &b));
        let mut aug = DMatrix::zeros(m, n + 1);
        aug.view_mut((0, 0), (m, n)).copy_from(&a);
        aug.set_column(n, &b);
        householder_in_place(aug.as_mut_slice(), m, m, n + 1, n);
        let mut x = [0.0; 4];
        assert!(back_substitute(aug.as_slice(), m, n, n, &mut x));
        for i in 0..n {
            assert!(
                (x[i] - expect[i]).abs() < 1e-12,
                "{i}: {} vs {}",
                x[i],
                expect[i]
            );
        }
        // ‖c_z‖² is the least-squares residual (eq. 39).
        let resid: f64 = (n..m).map(|i| aug[(i, n)] * aug[(i, n)]).sum();
        let direct = (&a * DVector::from_column_slice(&x) - &b).norm_squared();
        assert!((resid - direct).abs() < 1e-12);
    }
}
