//! The mechanism the drives move: the as-built robot integrated in simulated time with the
//! drives' current loops ticking at their PWM rate inside each step, and what its encoders
//! read.

use nalgebra::Vector4;
use quartet_dbc::DriveState;
use quartet_model::integrate::{advance, MechState};
use quartet_model::kinematics::KinematicsError;
use quartet_model::Robot;

use crate::drive::{encoder_counts, MotorParams};
use crate::node::Node;

/// The robot and the phase of the current loops' PWM.
pub(crate) struct Mechanism {
    pub robot: Robot,
    pub state: MechState,
    pwm_phase: f64,
}

impl Mechanism {
    /// At rest at `state`.
    pub fn new(robot: Robot, state: MechState) -> Self {
        Mechanism {
            robot,
            state,
            pwm_phase: 0.0,
        }
    }

    /// One step of `h` (s): the enabled drives' current loops tick at their PWM period
    /// through it (the others are off), and the robot moves under the mean torque of those
    /// ticks. Returns the mean motor currents of the step (A).
    pub fn step(
        &mut self,
        h: f64,
        motor: &MotorParams,
        nodes: &mut [Node; 4],
    ) -> Result<[f64; 4], KinematicsError> {
        let conf = self.robot.inverse_kinematics(&self.state.x)?;
        let jac = self.robot.jacobian(&conf)?;
        let omega = (jac.dq1 * self.state.xdot) * motor.gear;
        let mut sum_i = [0.0; 4];
        let mut ticks = 0;
        self.pwm_phase += h;
        while self.pwm_phase >= motor.loop_period - 1e-12 {
            self.pwm_phase -= motor.loop_period;
            ticks += 1;
            for (i, d) in nodes.iter_mut().enumerate() {
                if d.state == DriveState::Enabled {
                    let sp = if d.apply { d.setpoint } else { 0.0 };
                    d.current_loop.step(sp, omega[i]);
                } else {
                    d.current_loop.disable();
                }
                sum_i[i] += d.current_loop.current;
            }
        }
        let currents: [f64; 4] = std::array::from_fn(|i| {
            if ticks > 0 {
                sum_i[i] / ticks as f64
            } else {
                nodes[i].current_loop.current
            }
        });
        let u = Vector4::from_fn(|i, _| currents[i] * motor.torque_per_amp());
        self.state = advance(&self.robot, &self.state, &u, h, 1)?;
        Ok(currents)
    }

    /// What drive `i`'s (0-based) encoder reads: the as-built drive angle with its zero
    /// error, through the gear, in counts.
    pub fn counts(&self, i: usize, motor: &MotorParams) -> Result<i64, KinematicsError> {
        let q = self.robot.measured_drive_angles(&self.state.x)?[i];
        Ok(encoder_counts(q * motor.gear, motor.counts_per_rev))
    }
}
