//! The prediction model of section 4.1: the reduced dynamics (17)–(19) linearised at the
//! current state and discretised with a zero-order hold, giving (20) with an affine term:
//! X(k+1) = A X(k) + B h(k) + d, x(k) = C X(k), X = [x, ẋ], C = [I 0].
//!
//! Linearisation: the configuration-dependent terms (Rᵀ M R, A, the Jacobians) are frozen at
//! the current pose; the velocity-dependent ones are expanded to first order in ẋ (viscous
//! friction exactly, the Coriolis/centrifugal term Rᵀ M Ṙẋ, quadratic in ẋ, by its exact
//! derivative). Coulomb friction is left to the feedback (and to the disturbance estimate of
//! the incremental form). Discretisation: exp of the augmented matrix [[A_c, B_c, c], 0] T.

use nalgebra::{Matrix3, Matrix3x4, SMatrix, SVector, Vector3};
use quartet_model::dynamics::Reduced;
use quartet_model::kinematics::{KinematicsError, Pose, SVec};
use quartet_model::Robot;

/// State dimension of X = [x, ẋ].
pub const NX: usize = 6;
/// 6 × 6.
pub type Mat6 = SMatrix<f64, NX, NX>;
/// 6 × 3.
pub type Mat6x3 = SMatrix<f64, NX, 3>;
/// State vector.
pub type Vec6 = SVector<f64, NX>;

/// The discrete model (20) with its affine term.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Discrete {
    /// A (6 × 6).
    pub a: Mat6,
    /// B (6 × 3).
    pub b: Mat6x3,
    /// d (6): the free drift of the affine linearisation over one sample.
    pub d: Vec6,
    /// The robot's input matrix A = Rᵀ T at the linearisation point, for the DEMUX.
    pub input: Matrix3x4<f64>,
}

/// X = [x, ẋ].
pub fn state(x: &Pose, xdot: &Vector3<f64>) -> Vec6 {
    let mut s = Vec6::zeros();
    s.fixed_rows_mut::<3>(0).copy_from(x);
    s.fixed_rows_mut::<3>(3).copy_from(xdot);
    s
}

/// Linearises (19) at (x, ẋ) and discretises it for sample time `period`. Real-time safe.
pub fn discretise(
    model: &Robot,
    x: &Pose,
    xdot: &Vector3<f64>,
    period: f64,
) -> Result<Discrete, KinematicsError> {
    discretise_reduced(model, &model.reduced(x, xdot)?, xdot, period)
}

/// [`discretise`] from `model`'s reduced dynamics `red` at (x, ẋ), already at hand.
/// Real-time safe.
pub fn discretise_reduced(
    model: &Robot,
    red: &Reduced,
    xdot: &Vector3<f64>,
    period: f64,
) -> Result<Discrete, KinematicsError> {
    let minv = red
        .mass
        .try_inverse()
        .ok_or(KinematicsError::NearSingular {
            condition: f64::INFINITY,
            limit: f64::INFINITY,
        })?;
    let r = red.jacobian.r();
    let s = red.config.s();
    let mdiag = model.mass_diagonal();
    // Viscous friction: g is linear in ṡ once Coulomb friction is off, so the columns of
    // Rᵀ (g(s, R e_j) − g(s, 0)) are exactly ∂(Rᵀ g)/∂ẋ.
    let g0 = r.transpose() * model.applied_forces(&s, &SVec::zeros());
    let mut fv = Matrix3::zeros();
    // Rᵀ M Ṙẋ is a quadratic form in ẋ: central differences are exact at any step.
    let bias = |v: &Vector3<f64>| -> Vector3<f64> {
        let b = model.acceleration_bias(&red.config, &red.jacobian, v);
        r.transpose() * b.component_mul(&mdiag)
    };
    let mut jb = Matrix3::zeros();
    for j in 0..3 {
        let mut ej = Vector3::zeros();
        ej[j] = 1.0;
        fv.set_column(
            j,
            &(r.transpose() * model.applied_forces(&s, &(r * ej)) - g0),
        );
        jb.set_column(j, &((bias(&(xdot + ej)) - bias(&(xdot - ej))) * 0.5));
    }
    let acc0 = minv * (red.force - red.bias); // ẍ at h = 0
    let av = minv * (fv - jb);
    let cv = acc0 - av * xdot;
    // Augmented continuous system Z = [[A_c, B_c, c], [0, 0, 0]], scaled by T.
    let mut z = SMatrix::<f64, 10, 10>::zeros();
    for i in 0..3 {
        z[(i, 3 + i)] = period;
    }
    z.fixed_view_mut::<3, 3>(3, 3).copy_from(&(av * period));
    z.fixed_view_mut::<3, 3>(3, 6).copy_from(&(minv * period));
    z.fixed_view_mut::<3, 1>(3, 9).copy_from(&(cv * period));
    let e = z.exp();
    Ok(Discrete {
        a: e.fixed_view::<6, 6>(0, 0).into_owned(),
        b: e.fixed_view::<6, 3>(0, 6).into_owned(),
        d: e.fixed_view::<6, 1>(0, 9).into_owned(),
        input: red.input,
    })
}

/// Weights of the root criterion: ‖W_y (x̂ − w)‖² + ‖W_u ū‖² with diagonal W_y, W_u (the
/// paper's (33) has W_y = 1, W_u = λ).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    /// Diagonal of W_y (per output x, y, ψ).
    pub output: Vector3<f64>,
    /// Diagonal of W_u (per input h_x, h_y, h_ψ).
    pub input: Vector3<f64>,
}

impl Weights {
    /// λ on every input, identity on the outputs except ψ weighed by `psi_m_per_rad`
    /// (and h_ψ penalised as a force at that radius).
    pub fn new(lambda: f64, psi_m_per_rad: f64) -> Self {
        Weights {
            output: Vector3::new(1.0, 1.0, psi_m_per_rad),
            input: Vector3::new(lambda, lambda, lambda / psi_m_per_rad),
        }
    }
}
