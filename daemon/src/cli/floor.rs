//! The compute floor of `quartet doctor --compute`: one step of the configured controller
//! on a fixed input (the Fig. 7 trajectory at 1.2 s, the estimate a little off it, as
//! criterion's `controller_step` benchmark times it), run by the bare timer loop after
//! each wake-up. On a host whose hypervisor takes the CPU away now and then, a fixed
//! computation's tail is the host's as much as the code's; the daemon's compute percentiles
//! are read against this floor, measured in the same invocation.

use anyhow::{Context, Result};
use nalgebra::Vector3;
use quartet_control::{ControlInput, ControlOutput};
use quartet_model::kinematics::Pose;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};
use quartet_rt::timer::Work;
use quartet_runtime::config::DaemonConfig;

/// The step, ready to run once per wake-up, and what it is (e.g. "gpc step, N = 20").
pub fn controller_step(cfg: &DaemonConfig, desc: &Description) -> Result<(Work, String)> {
    let robot = Robot::nominal(desc);
    let period_s = cfg.period_s();
    let tr = Trajectory::fig7();
    let t = 1.2;
    let s = tr.sample(t);
    let x_est: Pose = s.x + Vector3::new(1e-4, -5e-5, 1e-3);
    // The nominal dynamics at the estimate, as the bridge's estimator hands them over.
    let dynamics = robot
        .reduced(&x_est, &s.xdot)
        .context("the compute floor's input pose")?;
    let q1_meas = dynamics.config.q1();
    let q1_ref = robot
        .drive_angles(&s.x)
        .context("the compute floor's reference pose")?;
    // The daemon's controller as the bridge builds it (knowing the loop's current limit).
    let mut ctl = cfg.controller(cfg.controller, &robot);
    let mut preview = vec![Pose::zeros(); ctl.preview_len()];
    tr.preview(t, period_s, &mut preview);
    let what = match ctl.preview_len() {
        0 => format!("{} step", cfg.controller.name()),
        n => format!("{} step, N = {n}", cfg.controller.name()),
    };
    let mut out = ControlOutput::default();
    let mut step = move || {
        let input = ControlInput {
            q1_meas,
            q1_ref,
            x_est,
            xdot_est: s.xdot,
            dynamics: &dynamics,
            preview: &preview,
        };
        ctl.step(std::hint::black_box(&input), &mut out)
            .map(|()| std::hint::black_box(out.u))
    };
    step().map_err(|e| anyhow::anyhow!("the compute floor's {what}: {e:?}"))?;
    // It succeeded on this input; the same input gives the same result every time.
    let step = move || {
        let _ = step();
    };
    Ok((Box::new(step), what))
}
