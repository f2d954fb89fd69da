//! Dynamics per the paper's eq. (1)–(6).
//!
//! (1) M s̈ − Φ_sᵀ λ = g + T u, f(s) = 0, with the constant mass matrix M of the physical
//! coordinates s (see [`crate::kinematics`]); (2) the reduced ODE in the independent
//! coordinates x: Rᵀ M R ẍ + Rᵀ M Ṙẋ = Rᵀ g + Rᵀ T u; (6) h = Rᵀ T u = A u.
//! [`Robot::constraints`], [`Robot::constraint_jacobian`] and [`Robot::constraint_gamma`]
//! give f, Φ_s and (Φ_s ṡ)_s ṡ for the constrained (DAE) form, used to verify the reduction.

use nalgebra::{Matrix3, Matrix3x4, SMatrix, SVector, Vector2, Vector3, Vector4};

use crate::kinematics::{
    leg_index, rotate, Configuration, Jacobian, KinematicsError, Pose, RMat, SVec, M,
};
use crate::robot::Robot;

/// Number of constraints m − n.
pub const CONSTRAINTS: usize = 16;

/// Everything eq. (2) needs at one state.
#[derive(Clone, Copy, Debug)]
pub struct Reduced {
    /// The configuration at x.
    pub config: Configuration,
    /// Velocity kinematics (R).
    pub jacobian: Jacobian,
    /// Rᵀ M R (3 × 3), symmetric positive definite.
    pub mass: Matrix3<f64>,
    /// Rᵀ M Ṙẋ.
    pub bias: Vector3<f64>,
    /// Rᵀ g: friction, gravity, external wrench in generalized forces.
    pub force: Vector3<f64>,
    /// A = Rᵀ T (3 × 4).
    pub input: Matrix3x4<f64>,
}

impl Reduced {
    /// ẍ from eq. (2) for drive torques u (N m at the drive joints).
    pub fn acceleration(&self, u: &Vector4<f64>) -> Vector3<f64> {
        self.acceleration_h(&(self.input * u))
    }

    /// ẍ from eq. (17) for generalized forces h.
    pub fn acceleration_h(&self, h: &Vector3<f64>) -> Vector3<f64> {
        let rhs = self.force + h - self.bias;
        self.mass
            .cholesky()
            .map_or_else(Vector3::zeros, |c| c.solve(&rhs))
    }
}

impl Robot {
    /// The diagonal of the constant mass matrix M.
    pub fn mass_diagonal(&self) -> SVec {
        let mut m = SVec::zeros();
        m[0] = self.platform_mass;
        m[1] = self.platform_mass;
        m[2] = self.platform_inertia;
        for (i, l) in self.legs.iter().enumerate() {
            let k = leg_index(i);
            m[k] = l.j1;
            m[k + 1] = l.j2;
            m[k + 2] = l.m2;
            m[k + 3] = l.m2;
        }
        m
    }

    /// g of eq. (1): generalized forces on s from friction (viscous and smoothed Coulomb at
    /// the drive joints, viscous at the passive joints), in-plane gravity and the external
    /// wrench. Real-time safe.
    pub fn applied_forces(&self, s: &SVec, sdot: &SVec) -> SVec {
        let f = &self.friction;
        let mut g = SVec::zeros();
        g[0] = self.platform_mass * self.gravity.x + self.external_wrench.x;
        g[1] = self.platform_mass * self.gravity.y + self.external_wrench.y;
        g[2] = self.external_wrench.z;
        for (i, l) in self.legs.iter().enumerate() {
            let k = leg_index(i);
            let (q1, q1d, phid) = (s[k], sdot[k], sdot[k + 1]);
            // Drive joint.
            g[k] -= f.drive_viscous * q1d + f.drive_coulomb * (q1d / f.coulomb_smoothing).tanh();
            // Elbow (relative angle φ − q1) and platform joint (relative ψ − φ).
            let elbow = -f.passive_viscous * (phid - q1d);
            g[k + 1] += elbow;
            g[k] -= elbow;
            let platform = -f.passive_viscous * (sdot[2] - phid);
            g[2] += platform;
            g[k + 1] -= platform;
            // Gravity on the proximal centre of mass (torque about A) and the distal one.
            let perp = Vector2::new(-q1.sin(), q1.cos());
            g[k] += l.m1 * l.c1 * perp.dot(&self.gravity);
            g[k + 2] += l.m2 * self.gravity.x;
            g[k + 3] += l.m2 * self.gravity.y;
        }
        g
    }

    /// T u of eq. (1): the drive torques on the q1 coordinates.
    pub fn input_forces(u: &Vector4<f64>) -> SVec {
        let mut t = SVec::zeros();
        for i in 0..4 {
            t[leg_index(i)] = u[i];
        }
        t
    }

    /// The terms of the reduced ODE (2) at (x, ẋ). Real-time safe.
    pub fn reduced(&self, x: &Pose, xdot: &Vector3<f64>) -> Result<Reduced, KinematicsError> {
        let config = self.inverse_kinematics(x)?;
        let jacobian = self.jacobian(&config)?;
        let r: RMat = jacobian.r();
        let mdiag = self.mass_diagonal();
        let mr = RMat::from_fn(|i, j| mdiag[i] * r[(i, j)]); // M R
        let mass = r.transpose() * mr;
        let bias_s = self.acceleration_bias(&config, &jacobian, xdot);
        let bias = mr.transpose() * bias_s; // Rᵀ M Ṙẋ (M diagonal)
        let force = self.reduced_forces(&config, &r, xdot);
        Ok(Reduced {
            config,
            jacobian,
            mass,
            bias,
            force,
            input: jacobian.input_matrix(),
        })
    }

    /// Rᵀ g(s, R ẋ): the applied forces of eq. (1) in generalized forces.
    fn reduced_forces(
        &self,
        config: &Configuration,
        r: &RMat,
        xdot: &Vector3<f64>,
    ) -> Vector3<f64> {
        r.transpose() * self.applied_forces(&config.s(), &(r * xdot))
    }

    /// The reduced dynamics `red`, found by a robot with this one's geometry and masses at
    /// (x, `xdot`), with this robot's applied forces (friction, gravity, external wrench)
    /// in place of that robot's: what `self.reduced(x, xdot)` gives, bit for bit, without
    /// the kinematics, the mass matrix and the bias again. Real-time safe.
    pub fn reduced_with_own_forces(&self, red: &Reduced, xdot: &Vector3<f64>) -> Reduced {
        Reduced {
            force: self.reduced_forces(&red.config, &red.jacobian.r(), xdot),
            ..*red
        }
    }

    /// Kinetic energy ½ ṡᵀ M ṡ = ½ ẋᵀ Rᵀ M R ẋ (J).
    pub fn kinetic_energy(&self, x: &Pose, xdot: &Vector3<f64>) -> Result<f64, KinematicsError> {
        let red = self.reduced(x, xdot)?;
        Ok(0.5 * xdot.dot(&(red.mass * xdot)))
    }

    /// The constraints f(s) = 0 of eq. (1): per leg, loop closure at the attachment point
    /// (2) and the distal centre of mass on its link (2).
    pub fn constraints(&self, s: &SVec) -> SVector<f64, CONSTRAINTS> {
        let mut f = SVector::<f64, CONSTRAINTS>::zeros();
        let (sp, cp) = s[2].sin_cos();
        for (i, l) in self.legs.iter().enumerate() {
            let k = leg_index(i);
            let (q1, phi) = (s[k], s[k + 1]);
            let rel = rotate(sp, cp, &l.attach);
            let b = l.base + l.l1 * Vector2::new(q1.cos(), q1.sin());
            let closure =
                b + l.l2 * Vector2::new(phi.cos(), phi.sin()) - Vector2::new(s[0], s[1]) - rel;
            let com =
                b + l.c2 * Vector2::new(phi.cos(), phi.sin()) - Vector2::new(s[k + 2], s[k + 3]);
            f.fixed_rows_mut::<2>(4 * i).copy_from(&closure);
            f.fixed_rows_mut::<2>(4 * i + 2).copy_from(&com);
        }
        f
    }

    /// Φ_s = ∂f/∂s ((m − n) × m).
    pub fn constraint_jacobian(&self, s: &SVec) -> SMatrix<f64, CONSTRAINTS, M> {
        let mut j = SMatrix::<f64, CONSTRAINTS, M>::zeros();
        let (sp, cp) = s[2].sin_cos();
        for (i, l) in self.legs.iter().enumerate() {
            let k = leg_index(i);
            let (q1, phi) = (s[k], s[k + 1]);
            let rel = rotate(sp, cp, &l.attach);
            let r = 4 * i;
            // closure: ∂/∂(x, y) = −I, ∂/∂ψ = −E Rot(ψ) a, ∂/∂q1 = l1 e⊥(q1), ∂/∂φ = l2 e⊥(φ)
            j[(r, 0)] = -1.0;
            j[(r + 1, 1)] = -1.0;
            j[(r, 2)] = rel.y;
            j[(r + 1, 2)] = -rel.x;
            j[(r, k)] = -l.l1 * q1.sin();
            j[(r + 1, k)] = l.l1 * q1.cos();
            j[(r, k + 1)] = -l.l2 * phi.sin();
            j[(r + 1, k + 1)] = l.l2 * phi.cos();
            // distal centre of mass: ∂/∂q1 = l1 e⊥(q1), ∂/∂φ = c2 e⊥(φ), ∂/∂(xd, yd) = −I
            j[(r + 2, k)] = -l.l1 * q1.sin();
            j[(r + 3, k)] = l.l1 * q1.cos();
            j[(r + 2, k + 1)] = -l.c2 * phi.sin();
            j[(r + 3, k + 1)] = l.c2 * phi.cos();
            j[(r + 2, k + 2)] = -1.0;
            j[(r + 3, k + 3)] = -1.0;
        }
        j
    }

    /// γ = (Φ_s ṡ)_s ṡ, so that Φ_s s̈ = −γ on the constraint manifold.
    pub fn constraint_gamma(&self, s: &SVec, sdot: &SVec) -> SVector<f64, CONSTRAINTS> {
        let mut g = SVector::<f64, CONSTRAINTS>::zeros();
        let (sp, cp) = s[2].sin_cos();
        let psid = sdot[2];
        for (i, l) in self.legs.iter().enumerate() {
            let k = leg_index(i);
            let (q1, phi, q1d, phid) = (s[k], s[k + 1], sdot[k], sdot[k + 1]);
            let rel = rotate(sp, cp, &l.attach);
            let eq = Vector2::new(q1.cos(), q1.sin());
            let ep = Vector2::new(phi.cos(), phi.sin());
            let closure = -l.l1 * eq * q1d * q1d - l.l2 * ep * phid * phid + rel * psid * psid;
            let com = -l.l1 * eq * q1d * q1d - l.c2 * ep * phid * phid;
            g.fixed_rows_mut::<2>(4 * i).copy_from(&closure);
            g.fixed_rows_mut::<2>(4 * i + 2).copy_from(&com);
        }
        g
    }
}
