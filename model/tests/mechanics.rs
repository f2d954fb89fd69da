//! Kinematics and dynamics against independent computations: finite differences, the
//! constrained DAE form (1), energy conservation.

use nalgebra::{Vector3, Vector4};
use quartet_model::dae::{self, Baumgarte};
use quartet_model::integrate::{advance, MechState};
use quartet_model::kinematics::{condition_number, wrap_angle, KinematicsError, Pose, SVec};
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};

fn nominal() -> Robot {
    Robot::nominal(&Description::default_robot())
}

fn as_built() -> Robot {
    Robot::as_built(&Description::default_robot())
}

/// Poses along the Fig. 7 trajectory plus a few off it.
fn poses() -> Vec<Pose> {
    let tr = Trajectory::fig7();
    let mut v: Vec<Pose> = (0..=45).map(|k| tr.sample(0.1 * k as f64).x).collect();
    v.push(Pose::new(0.22, 0.28, 70f64.to_radians()));
    v.push(Pose::new(0.31, 0.19, 110f64.to_radians()));
    v
}

fn s_of(r: &Robot, x: &Pose) -> SVec {
    r.inverse_kinematics(x).unwrap().s()
}

#[test]
fn phi_s_times_r_vanishes() {
    for r in [nominal(), as_built()] {
        for x in poses() {
            let c = r.inverse_kinematics(&x).unwrap();
            let s = c.s();
            assert!(r.constraints(&s).norm() < 1e-14, "IK satisfies f(s) = 0");
            let pr = r.constraint_jacobian(&s) * r.jacobian(&c).unwrap().r();
            assert!(pr.amax() < 1e-12, "Φ_s R = {:e} at {x:?}", pr.amax());
        }
    }
}

#[test]
fn r_matches_finite_differences_of_inverse_kinematics() {
    let r = as_built();
    let h = 1e-6;
    for x in poses() {
        let rm = r.jacobian(&r.inverse_kinematics(&x).unwrap()).unwrap().r();
        for j in 0..3 {
            let mut dx = Vector3::zeros();
            dx[j] = h;
            let fd = (s_of(&r, &(x + dx)) - s_of(&r, &(x - dx))) / (2.0 * h);
            let err = (fd - rm.column(j)).amax();
            assert!(err < 1e-7, "column {j} at {x:?}: {err:e}");
        }
    }
}

#[test]
fn acceleration_bias_matches_finite_differences() {
    // Along x(t) = x0 + ẋ t (ẍ = 0), s̈ = Ṙẋ.
    let r = as_built();
    let h = 1e-4;
    let xdot = Vector3::new(0.3, -0.2, 1.5);
    for x in poses() {
        let c = r.inverse_kinematics(&x).unwrap();
        let bias = r.acceleration_bias(&c, &r.jacobian(&c).unwrap(), &xdot);
        let fd =
            (s_of(&r, &(x + xdot * h)) - 2.0 * s_of(&r, &x) + s_of(&r, &(x - xdot * h))) / (h * h);
        let err = (fd - bias).amax() / bias.amax().max(1e-3);
        assert!(err < 1e-5, "at {x:?}: relative {err:e}");
    }
}

#[test]
fn forward_kinematics_inverts_inverse_kinematics_and_solves_least_squares() {
    let r = as_built();
    for x in poses() {
        let q = r.drive_angles(&x).unwrap();
        let guess = x + Vector3::new(0.004, -0.003, 0.02);
        let back = r.forward_kinematics(&q, &guess).unwrap();
        assert!((back - x).amax() < 1e-12, "{x:?} -> {back:?}");
        // Inconsistent angles (a nominal model reading the as-built robot's drives):
        // the result satisfies the normal equations Jᵀ (q − q1(x)) = 0.
        let n = nominal();
        let est = n.forward_kinematics(&q, &x).unwrap();
        let c = n.inverse_kinematics(&est).unwrap();
        let res = Vector4::from_fn(|i, _| wrap_angle(q[i] - c.legs[i].q1));
        let normal = n.jacobian(&c).unwrap().dq1.transpose() * res;
        assert!(normal.amax() < 1e-12, "{normal:?}");
        assert!(
            res.amax() > 1e-5,
            "the as-built robot's angles are inconsistent for the nominal model"
        );
        assert!(
            (est - x).fixed_rows::<2>(0).amax() < 5e-3,
            "estimate within millimetres"
        );
    }
}

#[test]
fn workspace_and_singularity_errors_are_errors_not_nans() {
    let r = nominal();
    let far = r
        .inverse_kinematics(&Pose::new(0.9, 0.25, 0.0))
        .unwrap_err();
    assert!(
        matches!(far, KinematicsError::Unreachable { leg: 1, .. }),
        "{far}"
    );
    assert!(far
        .to_string()
        .starts_with("pose outside the workspace: leg 1"));
    assert_eq!(
        r.inverse_kinematics(&Pose::new(f64::NAN, 0.2, 0.0))
            .unwrap_err(),
        KinematicsError::NotFinite
    );
    let x = Pose::new(0.25, 0.25, 90f64.to_radians());
    let cond = r.check_pose(&x, 100.0).unwrap();
    assert!(cond > 1.0 && cond < 100.0);
    assert!(matches!(
        r.check_pose(&x, 2.0),
        Err(KinematicsError::NearSingular { .. })
    ));
    // Towards the edge of the workspace the conditioning degrades and is reported.
    let c = r
        .inverse_kinematics(&Pose::new(0.25, 0.25, 90f64.to_radians()))
        .unwrap();
    assert!((condition_number(&r.jacobian(&c).unwrap().input_matrix()) - cond).abs() < 1e-12);
}

#[test]
fn as_built_robot_is_seeded_and_of_the_specified_size() {
    let d = Description::default_robot();
    let (a, b, n) = (Robot::as_built(&d), Robot::as_built(&d), Robot::nominal(&d));
    assert_eq!(a, b);
    let mut d2 = d.clone();
    d2.as_built.seed += 1;
    assert_ne!(Robot::as_built(&d2), a);
    for (la, ln) in a.legs.iter().zip(&n.legs) {
        assert!((la.base - ln.base).amax() < 5.0 * d.as_built.base_joint_error_m);
        assert!((la.base - ln.base).amax() > 0.0);
        assert!((la.l1 - ln.l1).abs() < 5.0 * d.as_built.link_length_error_m);
        assert!(la.encoder_zero_rad.abs() < 5.0 * d.as_built.encoder_zero_error_deg.to_radians());
    }
}

#[test]
fn reduced_ode_agrees_with_the_constrained_dae_over_one_second() {
    let r = as_built();
    let x0 = Pose::new(0.24, 0.26, 85f64.to_radians());
    let xdot0 = Vector3::new(0.12, -0.08, 0.5);
    let u = Vector4::new(0.05, -0.03, 0.02, 0.01);
    let dt = 2.5e-4;
    let steps = 4_000;
    let c = r.inverse_kinematics(&x0).unwrap();
    let s0 = c.s();
    let sdot0 = r.jacobian(&c).unwrap().r() * xdot0;
    let dae = dae::integrate(&r, &s0, &sdot0, &u, dt, steps, Baumgarte::default());
    let mut ode = MechState { x: x0, xdot: xdot0 };
    let mut worst: f64 = 0.0;
    for (k, (s, _)) in dae.iter().enumerate() {
        ode = advance(&r, &ode, &u, dt, 1).unwrap();
        if k % 40 == 39 {
            worst = worst.max((ode.x - s.fixed_rows::<3>(0)).amax());
        }
    }
    let moved = (ode.x - x0).fixed_rows::<2>(0).norm();
    assert!(
        moved > 0.02,
        "the test must move the robot (moved {moved} m)"
    );
    eprintln!("ODE (2) vs DAE (1): max difference {worst:e} over 1 s, moved {moved:.4} m");
    assert!(worst < 1e-6, "ODE (2) and DAE (1) differ by {worst:e}");
}

#[test]
fn kinetic_energy_is_conserved_without_friction_and_input() {
    let mut r = as_built();
    r.friction.drive_viscous = 0.0;
    r.friction.drive_coulomb = 0.0;
    r.friction.passive_viscous = 0.0;
    let mut st = MechState {
        x: Pose::new(0.25, 0.25, 90f64.to_radians()),
        xdot: Vector3::new(0.04, 0.03, 0.4),
    };
    let e0 = r.kinetic_energy(&st.x, &st.xdot).unwrap();
    let mut worst: f64 = 0.0;
    for _ in 0..2000 {
        st = advance(&r, &st, &Vector4::zeros(), 1e-3, 10).unwrap();
        worst = worst.max(((r.kinetic_energy(&st.x, &st.xdot).unwrap() - e0) / e0).abs());
    }
    assert!(
        (st.x - Pose::new(0.25, 0.25, 90f64.to_radians())).norm() > 0.01,
        "the robot moved"
    );
    eprintln!("relative kinetic energy drift over 2 s: {worst:e}");
    assert!(worst < 1e-6, "relative energy drift {worst:e}");
}

#[test]
fn generalized_forces_are_a_times_u() {
    // Eq. (6): h = Rᵀ T u = A u.
    let r = as_built();
    let x = Pose::new(0.25, 0.25, 90f64.to_radians());
    let c = r.inverse_kinematics(&x).unwrap();
    let j = r.jacobian(&c).unwrap();
    let u = Vector4::new(0.3, -0.1, 0.2, 0.05);
    let h = j.r().transpose() * Robot::input_forces(&u);
    assert!((h - j.input_matrix() * u).amax() < 1e-15);
}

#[test]
fn the_model_with_generalized_forces_gives_the_dae_acceleration() {
    // Eq. (17): the reduced model driven by h = A u (eq. 6) has the platform acceleration
    // the constrained DAE of eq. (1) gives for the torques u (computed independently, with
    // the Lagrange multipliers; no Baumgarte terms on the manifold).
    let r = as_built();
    let xdot = Vector3::new(0.05, -0.02, 0.3);
    let u = Vector4::new(0.3, -0.1, 0.2, 0.05);
    for x in poses() {
        let c = r.inverse_kinematics(&x).unwrap();
        let j = r.jacobian(&c).unwrap();
        let by_h = r
            .reduced(&x, &xdot)
            .unwrap()
            .acceleration_h(&(j.input_matrix() * u));
        let (sddot, _) = dae::accelerations(&r, &c.s(), &(j.r() * xdot), &u, Baumgarte::default());
        let by_dae = sddot.fixed_rows::<3>(0).into_owned();
        assert!(
            (by_h - by_dae).amax() < 1e-6 * by_dae.amax().max(1.0),
            "{x:?}: eq. (17) {by_h} vs DAE {by_dae}"
        );
    }
}

#[test]
fn the_reduced_dynamics_with_another_models_forces_are_that_models_bit_for_bit() {
    // The GPC's model: the nominal robot without Coulomb friction; here also tilted and
    // pushed, so that every applied force differs.
    let n = nominal();
    let mut other = n.clone();
    other.friction.drive_coulomb = 0.0;
    other.gravity = nalgebra::Vector2::new(0.3, -0.2);
    other.external_wrench = Vector3::new(1.5, -0.5, 0.02);
    let v = Vector3::new(0.04, -0.03, 0.2);
    for x in poses() {
        let want = other.reduced(&x, &v).unwrap();
        let from_nominal = n.reduced(&x, &v).unwrap();
        let got = other.reduced_with_own_forces(&from_nominal, &v);
        assert_ne!(from_nominal.force, want.force, "the forces differ at {x:?}");
        assert_eq!(
            (got.force, got.mass, got.bias, got.input, got.config.s()),
            (
                want.force,
                want.mass,
                want.bias,
                want.input,
                want.config.s()
            ),
            "at {x:?}"
        );
    }
}
