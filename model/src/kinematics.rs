//! Kinematics of the four RRR legs: closed-form inverse kinematics x = (x, y, ψ) → drive
//! angles q1 and passive angles q2 (fixed assembly mode), velocity kinematics (the matrix
//! R = ∂s/∂x of eq. 5, per leg in closed form), the acceleration bias Ṙẋ of eq. (4),
//! least-squares forward kinematics from four inconsistent drive angles, and the
//! singularity measure cond(A).
//!
//! Physical coordinates (eq. 1), m = 19: s = [x, y, ψ, (q1ᵢ, φᵢ, xdᵢ, ydᵢ) for i = 1..4],
//! where φᵢ is the absolute angle of distal link i and (xdᵢ, ydᵢ) its centre of mass. With
//! these coordinates every body's mass matrix is constant.

use nalgebra::{
    Matrix2x3, Matrix3, Matrix3x4, Matrix4x3, SMatrix, SVector, Vector2, Vector3, Vector4,
};

use crate::robot::Robot;

/// Number of physical coordinates s.
pub const M: usize = 19;
/// Number of degrees of freedom n.
pub const N: usize = 3;
/// Physical coordinates.
pub type SVec = SVector<f64, M>;
/// R = ∂s/∂x (m × n).
pub type RMat = SMatrix<f64, M, N>;
/// Pose x = (x, y, ψ) in m, m, rad.
pub type Pose = Vector3<f64>;

/// Index of q1ᵢ in s (leg i = 0..3); φᵢ, xdᵢ, ydᵢ follow.
pub const fn leg_index(i: usize) -> usize {
    3 + 4 * i
}

/// Why a pose or measurement has no kinematic solution.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// A leg cannot reach its attachment point.
    #[error("pose outside the workspace: leg {leg} would need {distance_m:.4} m between base joint and attachment point (reach {min_m:.4} to {max_m:.4} m)")]
    Unreachable {
        /// Leg 1..4.
        leg: usize,
        /// Distance needed (m).
        distance_m: f64,
        /// Shortest reach (m).
        min_m: f64,
        /// Longest reach (m).
        max_m: f64,
    },
    /// A leg is stretched or folded: its links are aligned.
    #[error("leg {leg} is singular (proximal and distal links aligned)")]
    LegSingular {
        /// Leg 1..4.
        leg: usize,
    },
    /// The input matrix A is nearly rank deficient.
    #[error("pose too close to a singularity: cond(A) = {condition:.1} exceeds {limit:.1}")]
    NearSingular {
        /// Condition number of A.
        condition: f64,
        /// The limit.
        limit: f64,
    },
    /// Least-squares forward kinematics did not converge.
    #[error("forward kinematics did not converge (last step {step:.3e})")]
    NoConvergence {
        /// Size of the last Gauss–Newton step.
        step: f64,
    },
    /// NaN or infinite input.
    #[error("non-finite pose or angle")]
    NotFinite,
}

/// One leg's configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegConfig {
    /// Drive angle q1 (rad, absolute).
    pub q1: f64,
    /// Distal link angle φ (rad, absolute).
    pub phi: f64,
    /// Elbow B.
    pub elbow: Vector2<f64>,
    /// Attachment point C in the world.
    pub attach: Vector2<f64>,
    /// Attachment point relative to the platform centre, in the world frame: Rot(ψ)·a.
    pub attach_rel: Vector2<f64>,
    /// Distal centre of mass.
    pub distal_com: Vector2<f64>,
    /// e(q1) = (cos q1, sin q1): the proximal link's direction.
    pub e_q1: Vector2<f64>,
    /// e(φ): the distal link's direction.
    pub e_phi: Vector2<f64>,
    /// sin(φ − q1): zero where the leg is singular (its links aligned).
    pub sin_phi_q1: f64,
}

/// The configuration of the whole robot at a pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Configuration {
    /// The pose.
    pub pose: Pose,
    /// The four legs.
    pub legs: [LegConfig; 4],
}

impl Configuration {
    /// The drive angles q1.
    pub fn q1(&self) -> Vector4<f64> {
        Vector4::from_fn(|i, _| self.legs[i].q1)
    }

    /// The physical coordinates s.
    pub fn s(&self) -> SVec {
        let mut s = SVec::zeros();
        s.fixed_rows_mut::<3>(0).copy_from(&self.pose);
        for (i, l) in self.legs.iter().enumerate() {
            let k = leg_index(i);
            s[k] = l.q1;
            s[k + 1] = l.phi;
            s[k + 2] = l.distal_com.x;
            s[k + 3] = l.distal_com.y;
        }
        s
    }
}

/// Velocity kinematics: the rows of R = ∂s/∂x (eq. 5), leg by leg.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jacobian {
    /// ∂q1/∂x (4 × 3); its transpose is the input matrix A = Rᵀ T.
    pub dq1: Matrix4x3<f64>,
    /// ∂φ/∂x (4 × 3).
    pub dphi: Matrix4x3<f64>,
    /// ∂(xd, yd)/∂x per leg.
    pub dcom: [Matrix2x3<f64>; 4],
}

impl Jacobian {
    /// R = ∂s/∂x as one m × n matrix.
    pub fn r(&self) -> RMat {
        let mut r = RMat::zeros();
        r.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        for i in 0..4 {
            let k = leg_index(i);
            r.fixed_view_mut::<1, 3>(k, 0).copy_from(&self.dq1.row(i));
            r.fixed_view_mut::<1, 3>(k + 1, 0)
                .copy_from(&self.dphi.row(i));
            r.fixed_view_mut::<2, 3>(k + 2, 0).copy_from(&self.dcom[i]);
        }
        r
    }

    /// The input matrix A = Rᵀ T (3 × 4) of eq. (6)–(7): h = A u.
    pub fn input_matrix(&self) -> Matrix3x4<f64> {
        self.dq1.transpose()
    }
}

/// e(α) = (cos α, sin α).
fn e(a: f64) -> Vector2<f64> {
    Vector2::new(a.cos(), a.sin())
}

/// e⊥(α) = de/dα = (−sin α, cos α), from e(α): the same numbers, without the sine and
/// cosine again.
fn perp(e: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-e.y, e.x)
}

/// Rot(ψ)·v for sin ψ and cos ψ: a platform-frame vector in the world frame.
pub(crate) fn rotate(sin: f64, cos: f64, v: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(cos * v.x - sin * v.y, sin * v.x + cos * v.y)
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(2.0 * std::f64::consts::PI);
    if w > std::f64::consts::PI {
        w - 2.0 * std::f64::consts::PI
    } else {
        w
    }
}

/// Condition number of A (3 × 4): sqrt(λmax / λmin) of A Aᵀ. Infinite when rank deficient.
pub fn condition_number(a: &Matrix3x4<f64>) -> f64 {
    let ev = (a * a.transpose()).symmetric_eigenvalues();
    let (lo, hi) = (ev.min(), ev.max());
    if lo <= 0.0 {
        f64::INFINITY
    } else {
        (hi / lo).sqrt()
    }
}

impl Robot {
    /// Closed-form inverse kinematics. Real-time safe.
    pub fn inverse_kinematics(&self, x: &Pose) -> Result<Configuration, KinematicsError> {
        if !x.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NotFinite);
        }
        let (s, c) = x.z.sin_cos();
        let p = Vector2::new(x.x, x.y);
        let mut legs = [LegConfig {
            q1: 0.0,
            phi: 0.0,
            elbow: Vector2::zeros(),
            attach: Vector2::zeros(),
            attach_rel: Vector2::zeros(),
            distal_com: Vector2::zeros(),
            e_q1: Vector2::zeros(),
            e_phi: Vector2::zeros(),
            sin_phi_q1: 0.0,
        }; 4];
        for (i, leg) in self.legs.iter().enumerate() {
            let rel = rotate(s, c, &leg.attach);
            let attach = p + rel;
            let d = attach - leg.base;
            let dist = d.norm();
            let (min, max) = ((leg.l1 - leg.l2).abs(), leg.l1 + leg.l2);
            if dist <= min || dist >= max {
                return Err(KinematicsError::Unreachable {
                    leg: i + 1,
                    distance_m: dist,
                    min_m: min,
                    max_m: max,
                });
            }
            let theta = d.y.atan2(d.x);
            let cos_beta =
                (leg.l1 * leg.l1 + dist * dist - leg.l2 * leg.l2) / (2.0 * leg.l1 * dist);
            let q1 = theta + leg.elbow * cos_beta.clamp(-1.0, 1.0).acos();
            let e_q1 = e(q1);
            let elbow = leg.base + leg.l1 * e_q1;
            let bc = attach - elbow;
            let phi = bc.y.atan2(bc.x);
            let e_phi = e(phi);
            legs[i] = LegConfig {
                q1,
                phi,
                elbow,
                attach,
                attach_rel: rel,
                distal_com: elbow + leg.c2 * e_phi,
                e_q1,
                e_phi,
                sin_phi_q1: (phi - q1).sin(),
            };
        }
        Ok(Configuration { pose: *x, legs })
    }

    /// Velocity kinematics at a configuration. Real-time safe.
    pub fn jacobian(&self, c: &Configuration) -> Result<Jacobian, KinematicsError> {
        let mut j = Jacobian {
            dq1: Matrix4x3::zeros(),
            dphi: Matrix4x3::zeros(),
            dcom: [Matrix2x3::zeros(); 4],
        };
        for (i, (leg, lc)) in self.legs.iter().zip(&c.legs).enumerate() {
            // Closure A + l1 e(q1) + l2 e(φ) = p + Rot(ψ) a, differentiated:
            // l1 e⊥(q1) q̇1 + l2 e⊥(φ) φ̇ = J_C ẋ with J_C = [I₂ | E Rot(ψ) a].
            let sin_d = lc.sin_phi_q1;
            if sin_d.abs() < 1e-9 {
                return Err(KinematicsError::LegSingular { leg: i + 1 });
            }
            let jc = Matrix2x3::new(1.0, 0.0, -lc.attach_rel.y, 0.0, 1.0, lc.attach_rel.x);
            let dq1 = lc.e_phi.transpose() * jc / (leg.l1 * sin_d);
            let dphi = lc.e_q1.transpose() * jc / (-leg.l2 * sin_d);
            j.dq1.set_row(i, &dq1);
            j.dphi.set_row(i, &dphi);
            j.dcom[i] = leg.l1 * perp(&lc.e_q1) * dq1 + leg.c2 * perp(&lc.e_phi) * dphi;
        }
        Ok(j)
    }

    /// The acceleration bias Ṙẋ (eq. 4 with ẍ = 0) as physical coordinates. Real-time safe.
    pub fn acceleration_bias(&self, c: &Configuration, j: &Jacobian, xdot: &Vector3<f64>) -> SVec {
        let mut b = SVec::zeros();
        let psi_dot = xdot.z;
        for (i, (leg, lc)) in self.legs.iter().zip(&c.legs).enumerate() {
            let q1d = j.dq1.row(i).dot(&xdot.transpose());
            let phid = j.dphi.row(i).dot(&xdot.transpose());
            // l1 e⊥(q1) q̈1 + l2 e⊥(φ) φ̈ = C̈ + l1 e(q1) q̇1² + l2 e(φ) φ̇², C̈ bias = −ψ̇² Rot(ψ) a.
            let (e_q1, e_phi, sin_d) = (lc.e_q1, lc.e_phi, lc.sin_phi_q1);
            let rhs = -psi_dot * psi_dot * lc.attach_rel
                + leg.l1 * e_q1 * q1d * q1d
                + leg.l2 * e_phi * phid * phid;
            let q1dd = e_phi.dot(&rhs) / (leg.l1 * sin_d);
            let phidd = e_q1.dot(&rhs) / (-leg.l2 * sin_d);
            let comdd = leg.l1 * (perp(&e_q1) * q1dd - e_q1 * q1d * q1d)
                + leg.c2 * (perp(&e_phi) * phidd - e_phi * phid * phid);
            let k = leg_index(i);
            b[k] = q1dd;
            b[k + 1] = phidd;
            b[k + 2] = comdd.x;
            b[k + 3] = comdd.y;
        }
        b
    }

    /// Drive angles q1 of a pose.
    pub fn drive_angles(&self, x: &Pose) -> Result<Vector4<f64>, KinematicsError> {
        Ok(self.inverse_kinematics(x)?.q1())
    }

    /// Checks that a pose is in the workspace and away from singularities:
    /// returns cond(A), or an error when IK fails or cond(A) exceeds `limit`.
    pub fn check_pose(&self, x: &Pose, limit: f64) -> Result<f64, KinematicsError> {
        let c = self.inverse_kinematics(x)?;
        let cond = condition_number(&self.jacobian(&c)?.input_matrix());
        if cond.is_finite() && cond <= limit {
            Ok(cond)
        } else {
            Err(KinematicsError::NearSingular {
                condition: cond,
                limit,
            })
        }
    }

    /// Least-squares forward kinematics: the pose whose drive angles are closest to the four
    /// measured ones (which an imperfect model cannot match exactly), by Gauss–Newton from
    /// `guess`. Real-time safe.
    pub fn forward_kinematics(
        &self,
        q1_meas: &Vector4<f64>,
        guess: &Pose,
    ) -> Result<Pose, KinematicsError> {
        if !q1_meas.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NotFinite);
        }
        let mut x = *guess;
        let mut step = f64::INFINITY;
        for _ in 0..20 {
            let c = self.inverse_kinematics(&x)?;
            let j = self.jacobian(&c)?;
            let r = Vector4::from_fn(|i, _| wrap_angle(q1_meas[i] - c.legs[i].q1));
            let jt = j.dq1.transpose();
            let dx = (jt * j.dq1)
                .cholesky()
                .ok_or(KinematicsError::NearSingular {
                    condition: f64::INFINITY,
                    limit: f64::INFINITY,
                })?
                .solve(&(jt * r));
            x += dx;
            step = dx.norm();
            if step < 1e-13 {
                return Ok(x);
            }
        }
        // Gauss–Newton converges only linearly when the angles are inconsistent (a
        // non-zero residual); a nanometre step is far below one encoder count.
        if step < 1e-9 {
            Ok(x)
        } else {
            Err(KinematicsError::NoConvergence { step })
        }
    }
}

impl Robot {
    /// The drive angles this robot's encoders read at pose `x`: true angles plus the
    /// encoder zero errors (zero in a nominal model).
    pub fn measured_drive_angles(&self, x: &Pose) -> Result<Vector4<f64>, KinematicsError> {
        Ok(self.drive_angles(x)? + Vector4::from_fn(|i, _| self.legs[i].encoder_zero_rad))
    }

    /// The pose at which this (as-built) robot must stand for its encoders, read through the
    /// `nominal` model, to say `seen`: where a homed robot with calibration errors stands
    /// when its controller believes it is at `seen`. Fixed-point iteration.
    pub fn pose_seen_as(&self, nominal: &Robot, seen: &Pose) -> Result<Pose, KinematicsError> {
        let mut x = *seen;
        for _ in 0..50 {
            let est = nominal.forward_kinematics(&self.measured_drive_angles(&x)?, seen)?;
            let d = seen - est;
            x += d;
            if d.norm() < 1e-13 {
                break;
            }
        }
        Ok(x)
    }
}
