//! Closed-loop simulation at the control period: the as-built plant integrated with RK4
//! sub-steps, drive angles quantised to the encoder resolution (with the as-built encoder
//! zero errors), the nominal model in estimator and controller, and actuators either ideal
//! (the paper's simulation) or as the HIL drives behave ([`Actuation`]).

use std::convert::Infallible;

use nalgebra::Vector4;
use quartet_model::integrate::{advance, MechState};
use quartet_model::kinematics::{KinematicsError, Pose};
use quartet_model::trajectory::Trajectory;
use quartet_model::Robot;

use quartet_control::estimator::Estimator;
use quartet_control::step::{ControlStep, StepError};
use quartet_control::time_scaling::{PathClock, TimeScalingConfig};
use quartet_control::{ControlConfig, ControlError, ControlOutput, Controller, ControllerKind};

/// How the drives turn the loop's commands into torque.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Actuation {
    /// u(k) acts over [k T, (k+1) T) at once and the loop reads the encoders at k T: no
    /// computational delay, no current loop (the offline experiments up to issue 16).
    Ideal,
    /// As quartet-plantsim's drives in the HIL loop: a drive latches its encoder when
    /// command k arrives, `delay_s` after the cycle began, and sends it back, so the loop
    /// computes command k + 1 from encoders read at k T + `delay_s` (one period old, less
    /// the delay); from the command's arrival the drive's current loop follows the new
    /// setpoint as a first-order lag of time constant `current_tau_s` (its bandwidth,
    /// 1/(2π f)). Lockstep HIL has `delay_s` = 0 (the command arrives as the simulated
    /// period begins); on the wall clock it is the loop's wake→send time and the bus.
    Drives {
        /// From the cycle's start to the command's arrival (s).
        delay_s: f64,
        /// The current loop's time constant (s).
        current_tau_s: f64,
    },
}

impl Actuation {
    /// The HIL drives of the robot `desc` in lockstep: no arrival delay, the current
    /// loop of its `drives.current_loop_bandwidth_hz`.
    pub fn hil(desc: &quartet_model::Description) -> Self {
        Actuation::Drives {
            delay_s: 0.0,
            current_tau_s: 1.0
                / (2.0 * std::f64::consts::PI * desc.drives.current_loop_bandwidth_hz),
        }
    }
}

/// The torque a first-order lag of time constant `tau` delivers on average over `dt`
/// starting at `from` towards `to`, and where it ends.
fn lag(from: &Vector4<f64>, to: &Vector4<f64>, tau: f64, dt: f64) -> (Vector4<f64>, Vector4<f64>) {
    if tau <= 0.0 {
        return (*to, *to);
    }
    let e = (-dt / tau).exp();
    let end = to + (from - to) * e;
    let mean = to + (from - to) * (tau / dt * (1.0 - e));
    (mean, end)
}

/// Advances the plant over `dt` with the current loop following `setpoint` from `torque`
/// (the RK4 sub-steps each at the lag's mean torque over them).
fn advance_lagged(
    plant: &Robot,
    mech: &MechState,
    torque: &mut Vector4<f64>,
    setpoint: &Vector4<f64>,
    tau: f64,
    dt: f64,
    substeps: usize,
) -> Result<MechState, KinematicsError> {
    let n = substeps.max(1);
    let h = dt / n as f64;
    let mut m = *mech;
    for _ in 0..n {
        let (mean, end) = lag(torque, setpoint, tau, h);
        m = advance(plant, &m, &mean, h, 1)?;
        *torque = end;
    }
    Ok(m)
}

/// One closed-loop scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The controller.
    pub controller: ControllerKind,
    /// Simulated time (s).
    pub duration_s: f64,
    /// Control period (s).
    pub period_s: f64,
    /// RK4 sub-steps of the plant per period.
    pub substeps: usize,
    /// The reference; the plant starts at rest at its first pose.
    pub trajectory: Trajectory,
    /// Switch the PSD projection on at this time (the Fig. 8 experiment).
    pub projection_on_at_s: Option<f64>,
    /// Tell the controller what the drives' limit let through (anti-windup of the
    /// incremental GPC); off only to show what it does.
    pub anti_windup: bool,
    /// The drives: ideal, or as in the HIL loop.
    pub actuation: Actuation,
    /// Slow the reference along its path where the request is beyond reach (the
    /// constrained GPC's shortfall; [`quartet_control::time_scaling`]).
    pub time_scaling: Option<TimeScalingConfig>,
    /// Project the controller's whole output, u ← P u (eq. 12 on all of it, not only in the
    /// sum channels): what a minimum-norm DEMUX does to a PSD's (fig9's
    /// `psd-full-projection`, not in the paper).
    pub project_output: bool,
}

/// One control cycle of a simulation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Cycle {
    /// Time (s).
    pub t: f64,
    /// Reference pose (at the path time `tau`).
    pub x_ref: Pose,
    /// Path time (s): `t` unless the reference is time-scaled.
    pub tau: f64,
    /// The path time's rate in this cycle (1 unless time-scaled).
    pub path_rate: f64,
    /// True pose of the plant.
    pub x_true: Pose,
    /// Observed pose: least-squares forward kinematics of the quantised encoders through the
    /// nominal model (unfiltered).
    pub x_est: Pose,
    /// Applied drive torques (N m), saturated.
    pub u: Vector4<f64>,
    /// Everything else the controller reported.
    pub out: ControlOutput,
    /// PSD projection on in this cycle?
    pub projection: bool,
    /// The nominal input matrix A at the estimate (what the controller allocated with).
    pub a: nalgebra::Matrix3x4<f64>,
}

/// Why a simulation stopped.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The plant left its workspace (or the nominal model could not follow).
    #[error("at t = {t:.3} s: {err}")]
    Kinematics {
        /// Time.
        t: f64,
        /// What failed.
        err: KinematicsError,
    },
    /// The controller failed.
    #[error("at t = {t:.3} s: {err}")]
    Control {
        /// Time.
        t: f64,
        /// What failed.
        err: ControlError,
    },
}

/// Encoder reading of a drive angle: counts = floor(angle / resolution), read back at the
/// middle of the count.
pub fn quantise(angle: f64, rad_per_count: f64) -> f64 {
    ((angle / rad_per_count).floor() + 0.5) * rad_per_count
}

/// Runs a scenario: `plant` is the as-built robot (with any unmodelled forces), `nominal` the
/// model the controller believes.
pub fn simulate(
    plant: &Robot,
    nominal: &Robot,
    cfg: &ControlConfig,
    sc: &Scenario,
) -> Result<Vec<Cycle>, SimError> {
    let t_end = sc.duration_s;
    let steps = (t_end / sc.period_s).round() as usize;
    let mut cycles = Vec::with_capacity(steps);
    let start = sc.trajectory.sample(0.0).x;
    let mut mech = MechState::at_rest(
        plant
            .pose_seen_as(nominal, &start)
            .map_err(|err| SimError::Kinematics { t: 0.0, err })?,
    );
    let mut ctl = Controller::new(sc.controller, cfg, nominal, sc.period_s);
    if sc.projection_on_at_s.is_some() {
        ctl.set_projection(false);
    }
    let est = Estimator::new(cfg.estimator.alpha, sc.period_s, start);
    let clock = sc.time_scaling.map(|c| PathClock::new(&c, sc.period_s));
    let mut cs = ControlStep::new(ctl, est, clock, sc.period_s, 0);
    let res = plant.drive.rad_per_count();
    let limit = plant.drive.torque_limit();
    let mut u = Vector4::zeros();
    let encoders = |mech: &MechState| -> Result<Vector4<f64>, KinematicsError> {
        let truth = plant.inverse_kinematics(&mech.x)?;
        Ok(Vector4::from_fn(|i, _| {
            quantise(truth.legs[i].q1 + plant.legs[i].encoder_zero_rad, res)
        }))
    };
    // Drives: the encoders latched with the last command, and the torque their current
    // loops deliver.
    let mut latched = encoders(&mech).map_err(|err| SimError::Kinematics { t: 0.0, err })?;
    let mut torque = Vector4::zeros();
    for k in 0..steps {
        let t = k as f64 * sc.period_s;
        let kin = |err| SimError::Kinematics { t, err };
        let q1_meas = match sc.actuation {
            Actuation::Ideal => encoders(&mech).map_err(kin)?,
            Actuation::Drives { .. } => latched,
        };
        cs.estimate(nominal, &q1_meas, &u).map_err(kin)?;
        let tau = cs.path_time(t);
        let path_rate = cs.path.as_ref().map_or(1.0, PathClock::rate);
        let projection = sc.projection_on_at_s.is_some_and(|ts| t >= ts);
        if sc.projection_on_at_s.is_some() {
            cs.ctl.set_projection(projection);
        }
        let followed = cs
            .step(nominal, &sc.trajectory, tau, &q1_meas, |_| {
                Ok::<(), Infallible>(())
            })
            .map_err(|e| step_error(t, e))?;
        let asked = if sc.project_output {
            quartet_control::projection::projection(&followed.a)
                .map(|p| p * cs.out.u)
                .ok_or(SimError::Control {
                    t,
                    err: quartet_control::ControlError::Singular,
                })?
        } else {
            cs.out.u
        };
        u = cs.limit(&asked, limit, 1.0, sc.anti_windup);
        cs.advance_path();
        cycles.push(Cycle {
            t,
            x_ref: followed.x_ref,
            tau,
            path_rate,
            x_true: mech.x,
            x_est: cs.est.raw_pose(),
            u,
            out: cs.out,
            projection,
            a: followed.a,
        });
        match sc.actuation {
            Actuation::Ideal => {
                mech = advance(plant, &mech, &u, sc.period_s, sc.substeps).map_err(kin)?;
            }
            Actuation::Drives {
                delay_s,
                current_tau_s,
            } => {
                // Until command k arrives the drives follow command k − 1 …
                let before = delay_s.clamp(0.0, sc.period_s);
                if before > 0.0 {
                    let prev = cycles
                        .len()
                        .checked_sub(2)
                        .map_or(Vector4::zeros(), |i| cycles[i].u);
                    mech =
                        advance_lagged(plant, &mech, &mut torque, &prev, current_tau_s, before, 1)
                            .map_err(kin)?;
                }
                // … then latch their encoders for the next cycle and follow command k.
                latched = encoders(&mech).map_err(kin)?;
                mech = advance_lagged(
                    plant,
                    &mech,
                    &mut torque,
                    &u,
                    current_tau_s,
                    sc.period_s - before,
                    sc.substeps,
                )
                .map_err(kin)?;
            }
        }
    }
    Ok(cycles)
}

/// A failed step as the simulation's error at time `t`.
fn step_error(t: f64, e: StepError<Infallible>) -> SimError {
    match e {
        StepError::Estimate(err) | StepError::Reference(err) => SimError::Kinematics { t, err },
        StepError::Control(err) => SimError::Control { t, err },
        // Every cycle estimates before it steps.
        StepError::NoEstimate => SimError::Kinematics {
            t,
            err: KinematicsError::NotFinite,
        },
        StepError::Refused(never) => match never {},
    }
}

/// Position error norm (m) of the x, y part.
pub fn position_error(a: &Pose, b: &Pose) -> f64 {
    (a - b).fixed_rows::<2>(0).norm()
}

/// Motor load ∫ Σ uᵢ² dt over the cycles (N² m² s).
pub fn motor_load(cycles: &[Cycle], period: f64) -> f64 {
    cycles.iter().map(|c| c.u.norm_squared()).sum::<f64>() * period
}

/// Mean of `f` over the cycles with t in [t0, t1).
pub fn mean_over(cycles: &[Cycle], t0: f64, t1: f64, f: impl Fn(&Cycle) -> f64) -> f64 {
    let sel: Vec<f64> = cycles
        .iter()
        .filter(|c| c.t >= t0 - 1e-9 && c.t < t1 - 1e-9)
        .map(f)
        .collect();
    sel.iter().sum::<f64>() / sel.len().max(1) as f64
}

/// The value of `f` at the last cycle before time t.
pub fn at(cycles: &[Cycle], t: f64, f: impl Fn(&Cycle) -> f64) -> f64 {
    cycles
        .iter()
        .rev()
        .find(|c| c.t < t - 1e-9)
        .map(f)
        .unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;
    use quartet_model::Description;

    /// The incremental GPC along Fig. 7 with the drives' torque limited below what it asks
    /// (0.215 N m unlimited): RMS and largest error of the observed pose (mm).
    fn limited(limit_nm: f64, anti_windup: bool) -> Result<(f64, f64), SimError> {
        let desc = Description::default_robot();
        let (mut plant, mut nominal) = (Robot::as_built(&desc), Robot::nominal(&desc));
        for r in [&mut plant, &mut nominal] {
            r.drive.current_limit = limit_nm / r.drive.torque_per_amp();
        }
        let sc = Scenario {
            controller: ControllerKind::GpcIncremental,
            duration_s: 6.0,
            period_s: 1e-3,
            substeps: 4,
            trajectory: Trajectory::fig7(),
            projection_on_at_s: None,
            project_output: false,
            anti_windup,
            actuation: Actuation::Ideal,
            time_scaling: None,
        };
        let cycles = simulate(&plant, &nominal, &ControlConfig::default(), &sc)?;
        let e: Vec<f64> = cycles
            .iter()
            .map(|c| (c.x_ref - c.x_est).fixed_rows::<2>(0).norm() * 1e3)
            .collect();
        let rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
        Ok((rms, e.iter().cloned().fold(0.0, f64::max)))
    }

    #[test]
    fn anti_windup_keeps_the_incremental_gpc_tracking_through_saturation() {
        // Measured (λ_inc 5e-4, τ 1 s, α 0.16): at 0.12 N m both track (RMS 0.188 and
        // 0.273 mm); at 0.115 N m the limit holds the drives through the fast part of the
        // motion, and the form that remembers what it asked for winds up until the robot
        // leaves its workspace (t = 5.13 s), while the one told what was applied tracks
        // on (0.324 mm RMS, 1.98 mm at most). Below 0.11 N m neither follows Fig. 7.
        let (rms, max) = limited(0.115, true).unwrap();
        assert!(rms < 0.4 && max < 2.5, "RMS {rms} mm, max {max} mm");
        let wound_up = limited(0.115, false);
        assert!(
            matches!(wound_up, Err(SimError::Kinematics { t, .. }) if t > 1.0 && t < 6.0),
            "{wound_up:?}"
        );
    }
}
