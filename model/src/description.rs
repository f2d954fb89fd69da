//! The robot description file (TOML): geometry, inertia, drives, friction, and the size of
//! the as-built errors. Parsing is from text; reading the file is the caller's business.

use serde::Deserialize;

/// Why a description was rejected: the message names the key.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DescriptionError {
    /// Not TOML, an unknown key, a wrong type, a missing key.
    #[error("robot description: {0}")]
    Syntax(String),
    /// A value outside what makes physical sense.
    #[error("robot description: {key} {why}, got {value}")]
    Invalid {
        /// Dotted key, e.g. `geometry.proximal_length_m`.
        key: String,
        /// What is required.
        why: &'static str,
        /// What was given.
        value: String,
    },
}

/// `[geometry]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Actuated base joints A1..A4 (m).
    pub base_joints_m: [[f64; 2]; 4],
    /// Proximal (driven) link length (m).
    pub proximal_length_m: f64,
    /// Distal link length (m).
    pub distal_length_m: f64,
    /// Radius of the platform attachment points (m).
    pub platform_radius_m: f64,
    /// Angle of each attachment point in the platform frame (deg).
    pub attachment_angles_deg: [f64; 4],
    /// Assembly mode per leg: +1 elbow left of the line base → attachment, -1 right.
    pub elbow: [i8; 4],
}

/// `[inertia]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Inertia {
    /// Proximal link mass (kg), uniform bar.
    pub proximal_mass_kg: f64,
    /// Distal link mass (kg), uniform bar.
    pub distal_mass_kg: f64,
    /// Platform mass (kg).
    pub platform_mass_kg: f64,
    /// Platform inertia about its centre (kg m²).
    pub platform_inertia_kg_m2: f64,
}

/// `[drives]`: the same for all four drives.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Drives {
    /// Gearhead ratio (motor revolutions per joint revolution).
    pub gear_ratio: f64,
    /// Gearhead efficiency (0, 1].
    pub gear_efficiency: f64,
    /// Motor torque constant Kt = back-EMF constant Ke (N m/A = V s/rad).
    pub torque_constant_nm_per_a: f64,
    /// Winding resistance (Ω).
    pub resistance_ohm: f64,
    /// Winding inductance (H).
    pub inductance_h: f64,
    /// Rotor inertia (kg m²).
    pub rotor_inertia_kg_m2: f64,
    /// Encoder lines per motor revolution (4 counts per line in quadrature).
    pub encoder_lines: u32,
    /// Supply voltage (V).
    pub supply_voltage_v: f64,
    /// Drive current limit (A): setpoints are clamped to it.
    pub current_limit_a: f64,
    /// Current the winding carries continuously; the I²t model trips above it (A).
    #[serde(default = "defaults::continuous_current_a")]
    pub continuous_current_a: f64,
    /// Thermal time constant of the winding for the I²t model (s).
    #[serde(default = "defaults::thermal_time_constant_s")]
    pub thermal_time_constant_s: f64,
    /// Instantaneous overcurrent trip of the drive's protection (A).
    #[serde(default = "defaults::overcurrent_trip_a")]
    pub overcurrent_trip_a: f64,
    /// Bandwidth of the drive's inner PI current loop (Hz).
    #[serde(default = "defaults::current_loop_bandwidth_hz")]
    pub current_loop_bandwidth_hz: f64,
    /// Rate of the current loop and PWM (Hz).
    #[serde(default = "defaults::current_loop_rate_hz")]
    pub current_loop_rate_hz: f64,
    /// Standard deviation of the current sensor's noise (A).
    #[serde(default = "defaults::current_sensor_noise_a")]
    pub current_sensor_noise_a: f64,
    /// Standard deviation of each drive's current sensor offset (A, seeded).
    #[serde(default = "defaults::current_sensor_offset_a")]
    pub current_sensor_offset_a: f64,
}

/// Defaults of the optional `[drives]` keys.
mod defaults {
    pub fn continuous_current_a() -> f64 {
        2.0
    }
    pub fn thermal_time_constant_s() -> f64 {
        10.0
    }
    pub fn overcurrent_trip_a() -> f64 {
        9.0
    }
    pub fn current_loop_bandwidth_hz() -> f64 {
        300.0
    }
    pub fn current_loop_rate_hz() -> f64 {
        20_000.0
    }
    pub fn current_sensor_noise_a() -> f64 {
        0.01
    }
    pub fn current_sensor_offset_a() -> f64 {
        0.005
    }
}

/// `[friction]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FrictionSpec {
    /// Viscous friction at each drive joint (N m s/rad).
    pub drive_viscous_nm_s_per_rad: f64,
    /// Coulomb friction at each drive joint (N m).
    pub drive_coulomb_nm: f64,
    /// Viscous friction at each passive joint (N m s/rad).
    pub passive_viscous_nm_s_per_rad: f64,
}

/// `[as_built]`: standard deviations of the manufacturing errors, and the seed.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AsBuiltSpec {
    /// Seed of the error generator: same seed, same robot.
    pub seed: u64,
    /// Per axis error of each base joint position (m).
    pub base_joint_error_m: f64,
    /// Error of each link length (m).
    pub link_length_error_m: f64,
    /// Per axis error of each platform attachment point (m).
    pub attachment_error_m: f64,
    /// Error of each encoder's zero position, at the joint (deg).
    pub encoder_zero_error_deg: f64,
}

/// A whole robot description file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Description {
    /// `[geometry]`
    pub geometry: Geometry,
    /// `[inertia]`
    pub inertia: Inertia,
    /// `[drives]`
    pub drives: Drives,
    /// `[friction]`
    pub friction: FrictionSpec,
    /// `[as_built]`
    pub as_built: AsBuiltSpec,
}

/// The default robot (our assumption: the lab robot's numbers are not published), as
/// shipped in `model/robots/default.toml`.
pub const DEFAULT_TOML: &str = include_str!("../robots/default.toml");

/// The most a robot description, configuration or fault plan may be (bytes): a real one is
/// a few kilobytes; the limit keeps `/dev/zero` or a wrong file from filling the memory.
pub const MAX_TEXT_BYTES: u64 = 1 << 20;

/// Reads a text file (`what`: robot description, configuration, fault plan) of at most
/// [`MAX_TEXT_BYTES`], as UTF-8: a regular file only (a FIFO, device or directory is refused
/// by kind, without waiting on it).
pub fn read_text(
    path: &std::path::Path,
    what: &'static str,
) -> Result<String, quartet_files::FileError> {
    quartet_files::read_text(path, MAX_TEXT_BYTES, what)
}

fn positive(key: &str, v: f64) -> Result<(), DescriptionError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(DescriptionError::Invalid {
            key: key.into(),
            why: "must be positive",
            value: v.to_string(),
        })
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), DescriptionError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(DescriptionError::Invalid {
            key: key.into(),
            why: "must be zero or positive",
            value: v.to_string(),
        })
    }
}

impl Drives {
    /// Encoder counts of one joint revolution: 4 per line (quadrature) × lines × gear.
    pub fn counts_per_joint_rev(&self) -> f64 {
        4.0 * self.encoder_lines as f64 * self.gear_ratio
    }
}

impl Description {
    /// Parses and validates a description.
    pub fn parse(text: &str) -> Result<Self, DescriptionError> {
        let d: Description = toml::from_str(text)
            .map_err(|e| DescriptionError::Syntax(toml_error_line(&e.to_string())))?;
        d.validate()?;
        Ok(d)
    }

    /// The default robot.
    pub fn default_robot() -> Self {
        Self::parse(DEFAULT_TOML).expect("the shipped default robot is valid")
    }

    fn validate(&self) -> Result<(), DescriptionError> {
        let g = &self.geometry;
        for (i, b) in g.base_joints_m.iter().enumerate() {
            for v in b {
                if !v.is_finite() {
                    return Err(DescriptionError::Invalid {
                        key: format!("geometry.base_joints_m[{i}]"),
                        why: "must be finite",
                        value: format!("{b:?}"),
                    });
                }
            }
        }
        for i in 0..4 {
            for j in 0..i {
                let (a, b) = (g.base_joints_m[i], g.base_joints_m[j]);
                if (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-3 {
                    return Err(DescriptionError::Invalid {
                        key: format!("geometry.base_joints_m[{i}]"),
                        why: "must be at least 1 mm from every other base joint",
                        value: format!("{a:?} (base joint {j}: {b:?})"),
                    });
                }
            }
        }
        for (i, a) in g.attachment_angles_deg.iter().enumerate() {
            if !a.is_finite() {
                return Err(DescriptionError::Invalid {
                    key: format!("geometry.attachment_angles_deg[{i}]"),
                    why: "must be finite",
                    value: a.to_string(),
                });
            }
        }
        positive("geometry.proximal_length_m", g.proximal_length_m)?;
        positive("geometry.distal_length_m", g.distal_length_m)?;
        positive("geometry.platform_radius_m", g.platform_radius_m)?;
        for (i, e) in g.elbow.iter().enumerate() {
            if *e != 1 && *e != -1 {
                return Err(DescriptionError::Invalid {
                    key: format!("geometry.elbow[{i}]"),
                    why: "must be +1 or -1",
                    value: e.to_string(),
                });
            }
        }
        let i = &self.inertia;
        positive("inertia.proximal_mass_kg", i.proximal_mass_kg)?;
        positive("inertia.distal_mass_kg", i.distal_mass_kg)?;
        positive("inertia.platform_mass_kg", i.platform_mass_kg)?;
        positive("inertia.platform_inertia_kg_m2", i.platform_inertia_kg_m2)?;
        let d = &self.drives;
        positive("drives.gear_ratio", d.gear_ratio)?;
        if d.gear_ratio > 1000.0 {
            return Err(DescriptionError::Invalid {
                key: "drives.gear_ratio".into(),
                why: "must be at most 1000 (a gearhead, not a typo)",
                value: d.gear_ratio.to_string(),
            });
        }
        positive("drives.gear_efficiency", d.gear_efficiency)?;
        if d.gear_efficiency > 1.0 {
            return Err(DescriptionError::Invalid {
                key: "drives.gear_efficiency".into(),
                why: "must be at most 1",
                value: d.gear_efficiency.to_string(),
            });
        }
        positive(
            "drives.torque_constant_nm_per_a",
            d.torque_constant_nm_per_a,
        )?;
        positive("drives.resistance_ohm", d.resistance_ohm)?;
        positive("drives.inductance_h", d.inductance_h)?;
        positive("drives.rotor_inertia_kg_m2", d.rotor_inertia_kg_m2)?;
        positive("drives.encoder_lines", d.encoder_lines as f64)?;
        // Counts are 4 per line (quadrature) in u32 arithmetic downstream.
        if d.encoder_lines > 1 << 24 {
            return Err(DescriptionError::Invalid {
                key: "drives.encoder_lines".into(),
                why: "must be at most 16777216",
                value: d.encoder_lines.to_string(),
            });
        }
        positive("drives.supply_voltage_v", d.supply_voltage_v)?;
        positive("drives.current_limit_a", d.current_limit_a)?;
        positive("drives.continuous_current_a", d.continuous_current_a)?;
        positive("drives.thermal_time_constant_s", d.thermal_time_constant_s)?;
        positive("drives.overcurrent_trip_a", d.overcurrent_trip_a)?;
        positive(
            "drives.current_loop_bandwidth_hz",
            d.current_loop_bandwidth_hz,
        )?;
        positive("drives.current_loop_rate_hz", d.current_loop_rate_hz)?;
        if d.current_loop_rate_hz < 10_000.0 {
            return Err(DescriptionError::Invalid {
                key: "drives.current_loop_rate_hz".into(),
                why: "must be at least 10000 (the inner loop runs at >= 10 kHz)",
                value: d.current_loop_rate_hz.to_string(),
            });
        }
        non_negative("drives.current_sensor_noise_a", d.current_sensor_noise_a)?;
        non_negative("drives.current_sensor_offset_a", d.current_sensor_offset_a)?;
        let f = &self.friction;
        non_negative(
            "friction.drive_viscous_nm_s_per_rad",
            f.drive_viscous_nm_s_per_rad,
        )?;
        non_negative("friction.drive_coulomb_nm", f.drive_coulomb_nm)?;
        non_negative(
            "friction.passive_viscous_nm_s_per_rad",
            f.passive_viscous_nm_s_per_rad,
        )?;
        let a = &self.as_built;
        non_negative("as_built.base_joint_error_m", a.base_joint_error_m)?;
        non_negative("as_built.link_length_error_m", a.link_length_error_m)?;
        non_negative("as_built.attachment_error_m", a.attachment_error_m)?;
        non_negative("as_built.encoder_zero_error_deg", a.encoder_zero_error_deg)?;
        Ok(())
    }
}

/// One line out of a toml error message (which spans several lines with a source excerpt):
/// the reason, then where it is.
pub fn toml_error_line(msg: &str) -> String {
    let lines: Vec<&str> = msg
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    // toml: "TOML parse error at line 3, column 1", excerpt lines "|", then the reason.
    let reason = lines
        .iter()
        .rev()
        .find(|l| !l.starts_with('|') && !l.chars().next().is_some_and(|c| c.is_ascii_digit()))
        .copied()
        .unwrap_or("");
    let place = lines.first().copied().unwrap_or("");
    if place == reason {
        reason.to_string()
    } else {
        format!(
            "{reason} ({})",
            place
                .trim_start_matches("TOML parse error ")
                .trim_end_matches(':')
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_robot_parses() {
        let d = Description::default_robot();
        assert_eq!(d.geometry.base_joints_m[2], [0.5, 0.5]);
        assert_eq!(d.drives.encoder_lines, 500);
    }

    #[test]
    fn errors_name_the_key() {
        let bad = DEFAULT_TOML.replace("proximal_length_m = 0.25", "proximal_length_m = -0.1");
        assert_eq!(
            Description::parse(&bad).unwrap_err().to_string(),
            "robot description: geometry.proximal_length_m must be positive, got -0.1"
        );
        let bad = DEFAULT_TOML.replace("elbow = [1, 1, 1, 1]", "elbow = [1, 1, 0, 1]");
        assert!(Description::parse(&bad)
            .unwrap_err()
            .to_string()
            .contains("geometry.elbow[2] must be +1 or -1"));
        let bad = DEFAULT_TOML.replace("gear_ratio = 20.0", "gear_ratio = 20.0\ngear_backlash = 1");
        let e = Description::parse(&bad).unwrap_err().to_string();
        assert!(
            e.contains("unknown field `gear_backlash`") && e.contains("line"),
            "{e}"
        );
        assert!(!e.contains('\n'));
        let bad = DEFAULT_TOML.replace("gear_ratio = 20.0", "gear_ratio = \"twenty\"");
        let e = Description::parse(&bad).unwrap_err().to_string();
        assert!(
            e.contains("gear_ratio") || e.contains("invalid type"),
            "{e}"
        );
        let bad = DEFAULT_TOML.replace("seed = 2026\n", "");
        let e = Description::parse(&bad).unwrap_err().to_string();
        assert!(e.contains("missing field `seed`"), "{e}");
        // Values of the right type that no robot has.
        for (from, to, want) in [
            (
                "gear_ratio = 20.0",
                "gear_ratio = 1e300",
                "drives.gear_ratio must be at most 1000",
            ),
            (
                "encoder_lines = 500",
                "encoder_lines = 1073741825",
                "drives.encoder_lines must be at most 16777216",
            ),
            (
                "[0.5, 0.0]",
                "[0.0, 0.0]",
                "geometry.base_joints_m[1] must be at least 1 mm from every other base joint",
            ),
        ] {
            let bad = DEFAULT_TOML.replacen(from, to, 1);
            assert_ne!(bad, DEFAULT_TOML, "{from}");
            let e = Description::parse(&bad).unwrap_err().to_string();
            assert!(e.contains(want), "{to}: {e}");
        }
        let angles = DEFAULT_TOML
            .lines()
            .find(|l| l.starts_with("attachment_angles_deg"))
            .unwrap();
        let bad = DEFAULT_TOML.replace(angles, "attachment_angles_deg = [nan, 135.0, 45.0, -45.0]");
        let e = Description::parse(&bad).unwrap_err().to_string();
        assert!(
            e.contains("geometry.attachment_angles_deg[0] must be finite"),
            "{e}"
        );
    }
}
