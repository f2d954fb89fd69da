//! The robot as the equations see it: per-leg geometry and inertia, friction, drives.
//! `Robot::nominal` is what the controller believes; `Robot::as_built` is what the plant is.

use nalgebra::{Vector2, Vector3};

use crate::description::Description;
use crate::rng::SplitMix64;

/// One RRR leg: base joint A (driven), elbow B, attachment point C on the platform.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Leg {
    /// Base joint position A (m).
    pub base: Vector2<f64>,
    /// Proximal link length |AB| (m).
    pub l1: f64,
    /// Distal link length |BC| (m).
    pub l2: f64,
    /// Attachment point C in the platform frame (m).
    pub attach: Vector2<f64>,
    /// Assembly mode: +1 elbow left of A→C, -1 right.
    pub elbow: f64,
    /// Proximal link inertia about A, reflected rotor inertia included (kg m²).
    pub j1: f64,
    /// Proximal link mass (kg) and distance of its centre of mass from A (m).
    pub m1: f64,
    /// Distance of the proximal centre of mass from A (m).
    pub c1: f64,
    /// Distal link mass (kg).
    pub m2: f64,
    /// Distal link inertia about its centre of mass (kg m²).
    pub j2: f64,
    /// Distance of the distal centre of mass from B (m).
    pub c2: f64,
    /// Encoder zero error: measured angle = true angle + this (rad). Zero in the nominal model.
    pub encoder_zero_rad: f64,
}

/// Friction at the joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Friction {
    /// Viscous friction at the drive joints (N m s/rad).
    pub drive_viscous: f64,
    /// Coulomb friction at the drive joints (N m).
    pub drive_coulomb: f64,
    /// Viscous friction at the passive joints (N m s/rad).
    pub passive_viscous: f64,
    /// Velocity scale of the smooth Coulomb law tanh(ω/ω0) (rad/s).
    pub coulomb_smoothing: f64,
}

/// Drive (motor, gearhead, encoder) parameters, joint side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveParams {
    /// Gearhead ratio.
    pub gear_ratio: f64,
    /// Gearhead efficiency.
    pub gear_efficiency: f64,
    /// Kt = Ke (N m/A).
    pub torque_constant: f64,
    /// Winding resistance (Ω).
    pub resistance: f64,
    /// Winding inductance (H).
    pub inductance: f64,
    /// Rotor inertia (kg m²).
    pub rotor_inertia: f64,
    /// Quadrature counts per motor revolution (4 × lines).
    pub counts_per_motor_rev: u32,
    /// Supply voltage (V).
    pub supply_voltage: f64,
    /// Current limit (A).
    pub current_limit: f64,
}

impl DriveParams {
    /// Joint torque per ampere of motor current (N m/A): Kt · ratio · efficiency.
    pub fn torque_per_amp(&self) -> f64 {
        self.torque_constant * self.gear_ratio * self.gear_efficiency
    }

    /// Drive-joint angle of one encoder count (rad).
    pub fn rad_per_count(&self) -> f64 {
        2.0 * std::f64::consts::PI / (self.counts_per_motor_rev as f64 * self.gear_ratio)
    }

    /// Largest joint torque the current limit allows (N m).
    pub fn torque_limit(&self) -> f64 {
        self.current_limit * self.torque_per_amp()
    }
}

/// The whole robot.
#[derive(Clone, Debug, PartialEq)]
pub struct Robot {
    /// Legs in drive order u1..u4.
    pub legs: [Leg; 4],
    /// Platform mass (kg).
    pub platform_mass: f64,
    /// Platform inertia about its centre (kg m²).
    pub platform_inertia: f64,
    /// Joint friction.
    pub friction: Friction,
    /// Drives.
    pub drive: DriveParams,
    /// In-plane gravity (m/s²): zero for a horizontal robot; a tilted plane gives g·sin(tilt).
    pub gravity: Vector2<f64>,
    /// Constant external wrench on the platform (N, N, N m), e.g. a process force.
    pub external_wrench: Vector3<f64>,
}

impl Robot {
    /// The platform's radius (m): where the legs attach, the L of the unit-consistent
    /// cond(D A), D = diag(1, 1, 1/L).
    pub fn platform_radius(&self) -> f64 {
        self.legs[0].attach.norm()
    }

    /// The nominal model of a description: what the controller believes.
    pub fn nominal(d: &Description) -> Self {
        let g = &d.geometry;
        let i = &d.inertia;
        let dr = &d.drives;
        let drive = DriveParams {
            gear_ratio: dr.gear_ratio,
            gear_efficiency: dr.gear_efficiency,
            torque_constant: dr.torque_constant_nm_per_a,
            resistance: dr.resistance_ohm,
            inductance: dr.inductance_h,
            rotor_inertia: dr.rotor_inertia_kg_m2,
            counts_per_motor_rev: 4 * dr.encoder_lines,
            supply_voltage: dr.supply_voltage_v,
            current_limit: dr.current_limit_a,
        };
        let reflected = dr.rotor_inertia_kg_m2 * dr.gear_ratio * dr.gear_ratio;
        let legs = std::array::from_fn(|k| {
            let (l1, l2) = (g.proximal_length_m, g.distal_length_m);
            let a = g.attachment_angles_deg[k].to_radians();
            Leg {
                base: Vector2::new(g.base_joints_m[k][0], g.base_joints_m[k][1]),
                l1,
                l2,
                attach: Vector2::new(a.cos(), a.sin()) * g.platform_radius_m,
                elbow: g.elbow[k] as f64,
                j1: i.proximal_mass_kg * l1 * l1 / 3.0 + reflected,
                m1: i.proximal_mass_kg,
                c1: l1 / 2.0,
                m2: i.distal_mass_kg,
                j2: i.distal_mass_kg * l2 * l2 / 12.0,
                c2: l2 / 2.0,
                encoder_zero_rad: 0.0,
            }
        });
        Robot {
            legs,
            platform_mass: i.platform_mass_kg,
            platform_inertia: i.platform_inertia_kg_m2,
            friction: Friction {
                drive_viscous: d.friction.drive_viscous_nm_s_per_rad,
                drive_coulomb: d.friction.drive_coulomb_nm,
                passive_viscous: d.friction.passive_viscous_nm_s_per_rad,
                coulomb_smoothing: 1e-3,
            },
            drive,
            gravity: Vector2::zeros(),
            external_wrench: Vector3::zeros(),
        }
    }

    /// The as-built robot: the nominal one with seeded random errors of the sizes in
    /// `[as_built]` (base joints, link lengths, attachment points, encoder zeros). Same seed,
    /// same robot.
    pub fn as_built(d: &Description) -> Self {
        Self::nominal(d).perturbed(d.as_built.seed, &d.as_built)
    }

    /// This robot with errors drawn from `seed` with the standard deviations of `spec`.
    pub fn perturbed(&self, seed: u64, spec: &crate::description::AsBuiltSpec) -> Self {
        let mut rng = SplitMix64::new(seed);
        let mut r = self.clone();
        for leg in &mut r.legs {
            leg.base += Vector2::new(rng.normal(), rng.normal()) * spec.base_joint_error_m;
            let dl1 = rng.normal() * spec.link_length_error_m;
            let dl2 = rng.normal() * spec.link_length_error_m;
            // Uniform links: the centres of mass stay at the middle.
            leg.l1 += dl1;
            leg.c1 = leg.l1 / 2.0;
            leg.l2 += dl2;
            leg.c2 = leg.l2 / 2.0;
            leg.attach += Vector2::new(rng.normal(), rng.normal()) * spec.attachment_error_m;
            leg.encoder_zero_rad = rng.normal() * spec.encoder_zero_error_deg.to_radians();
        }
        r
    }
}
