//! The reductive projection of eq. (7)–(16) and the DEMUX of eq. (6).
//!
//! For A (n × r, here 3 × 4) of full row rank, P = Aᵀ (A Aᵀ)⁻¹ A (eq. 12) projects drive
//! quantities onto the row space of A: P u is the part of u that produces generalized forces
//! (A P u = A u), (I − P) u the unproductive part with which the drives only fight each
//! other. P is symmetric, idempotent, of rank n, and ‖P u‖ ≤ ‖u‖ (eq. 16). The same
//! (A Aᵀ)⁻¹ gives the minimum-norm solution u = Aᵀ (A Aᵀ)⁻¹ h of A u = h (the DEMUX).

use nalgebra::{Matrix3, Matrix3x4, Matrix4, Matrix4x3, Vector3, Vector4};

/// (A Aᵀ)⁻¹, or `None` when A is rank deficient (a singular pose).
fn gram_inverse(a: &Matrix3x4<f64>) -> Option<Matrix3<f64>> {
    (a * a.transpose()).cholesky().map(|c| c.inverse())
}

/// P = Aᵀ (A Aᵀ)⁻¹ A, eq. (12). Real-time safe.
pub fn projection(a: &Matrix3x4<f64>) -> Option<Matrix4<f64>> {
    Some(a.transpose() * gram_inverse(a)? * a)
}

/// A⁺ = Aᵀ (A Aᵀ)⁻¹ (4 × 3), the DEMUX of eq. (6) as a matrix. Real-time safe.
pub fn pseudo_inverse(a: &Matrix3x4<f64>) -> Option<Matrix4x3<f64>> {
    Some(a.transpose() * gram_inverse(a)?)
}

/// The unit vector ν spanning the null space of A (A ν = 0): the drive torques that only
/// fight each other. By cofactors, νᵢ = (−1)ⁱ det(A without column i); `None` when A has
/// lost rank. Real-time safe.
pub fn null_vector(a: &Matrix3x4<f64>) -> Option<Vector4<f64>> {
    let minor = |skip: usize| {
        let mut m = Matrix3::zeros();
        for (c, k) in (0..4).filter(|&k| k != skip).enumerate() {
            m.set_column(c, &a.column(k));
        }
        m.determinant()
    };
    let v = Vector4::new(minor(0), -minor(1), minor(2), -minor(3));
    let n = v.norm();
    (n > 0.0 && n.is_finite()).then(|| v / n)
}

/// The minimum-norm drive torques u with A u = h (DEMUX, eq. 6 by pseudo-inverse).
/// Real-time safe.
pub fn demux(a: &Matrix3x4<f64>, h: &Vector3<f64>) -> Option<Vector4<f64>> {
    Some(a.transpose() * (gram_inverse(a)? * h))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn a_strategy() -> impl Strategy<Value = Matrix3x4<f64>> {
        proptest::collection::vec(-5.0f64..5.0, 12).prop_filter_map("full row rank", |v| {
            let a = Matrix3x4::from_row_slice(&v);
            let ev = (a * a.transpose()).symmetric_eigenvalues();
            (ev.min() > 1e-3 * ev.max()).then_some(a)
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1000))]

        /// Eq. (13)–(16): symmetric, idempotent, rank n, ‖u_red‖ ≤ ‖u‖, A u_red = A u.
        #[test]
        fn projection_properties(a in a_strategy(), u in proptest::collection::vec(-10.0f64..10.0, 4)) {
            let u = Vector4::from_column_slice(&u);
            let p = projection(&a).unwrap();
            prop_assert!((p - p.transpose()).amax() < 1e-12);
            prop_assert!((p * p - p).amax() < 1e-10);
            let ev = p.symmetric_eigenvalues();
            let ones = ev.iter().filter(|e| (*e - 1.0).abs() < 1e-9).count();
            let zeros = ev.iter().filter(|e| e.abs() < 1e-9).count();
            prop_assert_eq!((ones, zeros), (3, 1));
            let ured = p * u;
            prop_assert!(ured.norm() <= u.norm() * (1.0 + 1e-12));
            prop_assert!((a * ured - a * u).amax() < 1e-9 * (1.0 + (a * u).amax()));
        }

        #[test]
        fn demux_is_the_minimum_norm_solution(a in a_strategy(), h in proptest::collection::vec(-10.0f64..10.0, 3), z in proptest::collection::vec(-1.0f64..1.0, 4)) {
            let h = Vector3::from_column_slice(&h);
            let u = demux(&a, &h).unwrap();
            prop_assert!((a * u - h).amax() < 1e-9 * (1.0 + h.amax()));
            // Any other solution u + n (A n = 0) is longer.
            let p = projection(&a).unwrap();
            let n = (Matrix4::identity() - p) * Vector4::from_column_slice(&z);
            prop_assert!((u + n).norm() >= u.norm() - 1e-12);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(500))]

        /// ν spans the null space: A ν = 0, ‖ν‖ = 1, and ν is what I − P leaves of any u.
        #[test]
        fn null_vector_spans_the_null_space(a in a_strategy(), z in proptest::collection::vec(-1.0f64..1.0, 4)) {
            let nu = null_vector(&a).unwrap();
            prop_assert!((a * nu).amax() < 1e-12 * (1.0 + a.amax()));
            prop_assert!((nu.norm() - 1.0).abs() < 1e-14);
            let z = Vector4::from_column_slice(&z);
            let unproductive = (Matrix4::identity() - projection(&a).unwrap()) * z;
            prop_assert!((unproductive - nu * nu.dot(&z)).amax() < 1e-9);
            let pinv = pseudo_inverse(&a).unwrap();
            prop_assert!((a * pinv - Matrix3::identity()).amax() < 1e-9);
        }
    }

    #[test]
    fn rank_deficient_a_is_reported() {
        let a = Matrix3x4::new(1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        assert!(projection(&a).is_none());
        assert!(demux(&a, &Vector3::new(1.0, 0.0, 0.0)).is_none());
    }
}
