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

/// Beyond this unit-consistent condition number cond(D A) the pseudo-inverse is damped:
/// twice the safety's default `max_scaled_condition` (10), so that inside the envelope the
/// safety keeps nothing changes, and if its limit is raised the DEMUX and the projection
/// still do not amplify by more than this.
pub const DAMPING_ONSET_CONDITION: f64 = 20.0;

/// The (damped) pseudo-inverse of A in unit-consistent form. D = diag(1, 1, 1/L) turns the
/// moment row of A into forces at the radius L; with S = D A and its singular values
/// σ₁ ≥ σ₂ ≥ σ₃, cond(D A) = σ₁/σ₃. Up to `onset` the exact A⁺ = Aᵀ (A Aᵀ)⁻¹ (the same
/// arithmetic as [`demux`], bit for bit); beyond it the damped least-squares inverse
/// (Nakamura & Hanafusa 1986) A⁺ = Aᵀ D (S Sᵀ + μ² I)⁻¹ D with μ² = σ₀² − σ₃²,
/// σ₀ = σ₁/onset: the smallest singular value is lifted to σ₀, so no direction is
/// amplified by more than `onset` times the best one, and μ grows from 0 at the onset
/// (continuous in the pose).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inverse {
    /// L of D (m): the platform radius, as the safety's cond(D A).
    pub length_m: f64,
    /// cond(D A) beyond which the inverse is damped.
    pub onset: f64,
}

impl Inverse {
    /// The inverse for a platform of radius `length_m`, damped beyond
    /// [`DAMPING_ONSET_CONDITION`].
    pub fn new(length_m: f64) -> Self {
        Inverse {
            length_m,
            onset: DAMPING_ONSET_CONDITION,
        }
    }

    /// G with A⁺ = Aᵀ G: (A Aᵀ)⁻¹, or its damped form D (S Sᵀ + μ² I)⁻¹ D; and μ² (0:
    /// undamped). `None` when A has lost rank. Real-time safe.
    pub fn gram(&self, a: &Matrix3x4<f64>) -> Option<(Matrix3<f64>, f64)> {
        let d = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0 / self.length_m));
        let s = d * a;
        let sst = s * s.transpose();
        // Cheap sufficient test first (the common case, a few flops): with t the trace and
        // δ the determinant of S Sᵀ, λ₁ ≤ t and λ₃ ≥ δ / (λ₁ λ₂) ≥ 4 δ / t², so
        // cond² ≤ t³ / (4 δ); within onset², the exact inverse.
        let (t, det) = (sst.trace(), sst.determinant());
        if det > 0.0 && t * t * t <= 4.0 * det * self.onset * self.onset {
            return Some((gram_inverse(a)?, 0.0));
        }
        let ev = sst.symmetric_eigenvalues();
        let (hi, lo) = (ev.max(), ev.min().max(0.0));
        if !(hi > 0.0 && hi.is_finite()) {
            return None;
        }
        // cond(D A)² = σ₁² / σ₃².
        let sigma0_sq = hi / (self.onset * self.onset);
        if lo >= sigma0_sq {
            return Some((gram_inverse(a)?, 0.0));
        }
        let mu2 = sigma0_sq - lo;
        let damped = (sst + Matrix3::identity() * mu2).cholesky()?.inverse();
        Some((d * damped * d, mu2))
    }

    /// P = Aᵀ G A, eq. (12) (damped beyond the onset). Real-time safe.
    pub fn projection(&self, a: &Matrix3x4<f64>) -> Option<Matrix4<f64>> {
        Some(a.transpose() * self.gram(a)?.0 * a)
    }

    /// The DEMUX u = Aᵀ G h, eq. (6) (damped beyond the onset). Real-time safe.
    pub fn demux(&self, a: &Matrix3x4<f64>, h: &Vector3<f64>) -> Option<Vector4<f64>> {
        Some(a.transpose() * (self.gram(a)?.0 * h))
    }

    /// A⁺ = Aᵀ G (4 × 3) (damped beyond the onset). Real-time safe.
    pub fn pinv(&self, a: &Matrix3x4<f64>) -> Option<Matrix4x3<f64>> {
        Some(a.transpose() * self.gram(a)?.0)
    }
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

    /// A 3 × 4 input matrix with the unit-consistent singular values `sigma` (L = 0.05 m).
    fn with_singular_values(sigma: [f64; 3]) -> Matrix3x4<f64> {
        let u = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.1).into_inner();
        let q = Matrix4::from_fn(|i, j| ((i * 4 + j) as f64 * 0.7).sin())
            .qr()
            .q();
        let mut s = Matrix3x4::zeros();
        for i in 0..3 {
            s[(i, i)] = sigma[i];
        }
        let scaled = u * s * q.transpose();
        Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.05)) * scaled
    }

    #[test]
    fn inside_the_onset_the_inverse_is_the_exact_one_bit_for_bit() {
        let inv = Inverse::new(0.05);
        let a = with_singular_values([3.0, 1.0, 3.0 / 19.0]); // cond 19
        let h = Vector3::new(1.0, -2.0, 0.03);
        assert_eq!(inv.gram(&a).unwrap().1, 0.0);
        assert_eq!(inv.demux(&a, &h), demux(&a, &h));
        assert_eq!(inv.projection(&a), projection(&a));
        assert_eq!(inv.pinv(&a).unwrap(), pseudo_inverse(&a).unwrap());
    }

    #[test]
    fn beyond_the_onset_no_direction_is_amplified_more_than_onset_times() {
        let inv = Inverse::new(0.05);
        for cond in [25.0, 1e3, 1e6, 1e12] {
            let a = with_singular_values([3.0, 1.0, 3.0 / cond]);
            let (g, mu2) = inv.gram(&a).unwrap();
            assert!(mu2 > 0.0);
            // The gain of the scaled DEMUX, S⁺ = Sᵀ (S Sᵀ + μ² I)⁻¹, is at most
            // max σ/(σ² + μ²) ≤ 1/σ₀ = onset/σ₁, where the exact one is cond/σ₁.
            let d = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0 / 0.05));
            let s = d * a;
            let dinv = d.try_inverse().unwrap();
            let gain = (a.transpose() * g * dinv)
                .svd(false, false)
                .singular_values
                .max();
            let exact = s.svd(false, false).singular_values.min().recip();
            assert!(
                gain <= 20.0 / 3.0 * (1.0 + 1e-9),
                "cond {cond}: gain {gain}"
            );
            assert!(exact > gain, "cond {cond}: {exact} vs {gain}");
        }
        // A has lost rank entirely: the damped DEMUX still answers, bounded.
        let a = with_singular_values([3.0, 1.0, 0.0]);
        let u = inv.demux(&a, &Vector3::new(1.0, 1.0, 0.05)).unwrap();
        assert!(u.norm() < 20.0 / 3.0 * 2.0, "{u}");
    }

    #[test]
    fn the_damping_sets_in_continuously_at_the_onset() {
        let inv = Inverse::new(0.05);
        let h = Vector3::new(0.4, -0.1, 0.01);
        let below = inv
            .demux(&with_singular_values([3.0, 1.0, 3.0 / 19.999]), &h)
            .unwrap();
        let above = inv
            .demux(&with_singular_values([3.0, 1.0, 3.0 / 20.001]), &h)
            .unwrap();
        assert!(
            (below - above).norm() < 1e-3 * below.norm(),
            "{below} vs {above}"
        );
    }

    #[test]
    fn rank_deficient_a_is_reported() {
        let a = Matrix3x4::new(1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        assert!(projection(&a).is_none());
        assert!(demux(&a, &Vector3::new(1.0, 0.0, 0.0)).is_none());
    }
}
