//! Fixed-step integration of the reduced ODE (2) for the plant side: classical RK4 with
//! sub-steps, inputs held constant over a step (zero-order hold, as a drive applies them).

use nalgebra::{Vector3, Vector4};

use crate::kinematics::{KinematicsError, Pose};
use crate::robot::Robot;

/// The mechanism's state X = [x, ẋ].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MechState {
    /// Pose (m, m, rad).
    pub x: Pose,
    /// Velocity (m/s, m/s, rad/s).
    pub xdot: Vector3<f64>,
}

impl MechState {
    /// At rest at `x`.
    pub fn at_rest(x: Pose) -> Self {
        MechState {
            x,
            xdot: Vector3::zeros(),
        }
    }
}

/// One RK4 step of length `dt` with drive torques `u` held. Real-time safe.
pub fn rk4_step(
    robot: &Robot,
    s: &MechState,
    u: &Vector4<f64>,
    dt: f64,
) -> Result<MechState, KinematicsError> {
    let f = |x: &Pose, v: &Vector3<f64>| -> Result<Vector3<f64>, KinematicsError> {
        Ok(robot.reduced(x, v)?.acceleration(u))
    };
    let (x0, v0) = (s.x, s.xdot);
    let a1 = f(&x0, &v0)?;
    let (x1, v1) = (x0 + v0 * (dt / 2.0), v0 + a1 * (dt / 2.0));
    let a2 = f(&x1, &v1)?;
    let (x2, v2) = (x0 + v1 * (dt / 2.0), v0 + a2 * (dt / 2.0));
    let a3 = f(&x2, &v2)?;
    let (x3, v3) = (x0 + v2 * dt, v0 + a3 * dt);
    let a4 = f(&x3, &v3)?;
    Ok(MechState {
        x: x0 + (v0 + 2.0 * v1 + 2.0 * v2 + v3) * (dt / 6.0),
        xdot: v0 + (a1 + 2.0 * a2 + 2.0 * a3 + a4) * (dt / 6.0),
    })
}

/// Advances by `period` in `substeps` RK4 steps with `u` held. Real-time safe.
pub fn advance(
    robot: &Robot,
    s: &MechState,
    u: &Vector4<f64>,
    period: f64,
    substeps: usize,
) -> Result<MechState, KinematicsError> {
    let n = substeps.max(1);
    let dt = period / n as f64;
    let mut st = *s;
    for _ in 0..n {
        st = rk4_step(robot, &st, u, dt)?;
    }
    Ok(st)
}
