//! The daemon's lifecycle as recorded: Init → Enabling (handshake with every drive) →
//! Running → Stopping (graceful ramp-down) or SafeStop (zero current at once) → Stopped,
//! and the reason of every transition. Only Running and Stopping command currents. The
//! runtime's supervisor moves through these states; recordings name them by
//! [`SafetyState::name`].

use quartet_dbc::FaultCode;

/// Lifecycle state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum SafetyState {
    /// Before the first cycle: clear old faults.
    #[default]
    Init,
    /// Enable requested, waiting for every drive to report Enabled.
    Enabling,
    /// Controller in the loop.
    Running,
    /// Graceful stop: currents ramp to zero, then the drives are disabled.
    Stopping,
    /// A trigger fired: zero current at once, then disable.
    SafeStop,
    /// Drives disabled; the loop ends.
    Stopped,
}

impl SafetyState {
    /// Every state, in lifecycle order (the index a reader keeps).
    pub const ALL: [SafetyState; 6] = [
        SafetyState::Init,
        SafetyState::Enabling,
        SafetyState::Running,
        SafetyState::Stopping,
        SafetyState::SafeStop,
        SafetyState::Stopped,
    ];

    /// The state of a recorded name.
    pub fn from_name(name: &str) -> Option<SafetyState> {
        SafetyState::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Name for logs and recordings.
    pub const fn name(self) -> &'static str {
        match self {
            SafetyState::Init => "init",
            SafetyState::Enabling => "enabling",
            SafetyState::Running => "running",
            SafetyState::Stopping => "stopping",
            SafetyState::SafeStop => "safe-stop",
            SafetyState::Stopped => "stopped",
        }
    }
}

/// Why the state changed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Reason {
    /// Normal progress.
    #[default]
    Progress,
    /// No feedback from a drive for more than the allowed cycles.
    FeedbackMissing {
        /// Drive 1..4.
        drive: u8,
        /// Consecutive cycles without feedback.
        cycles: u32,
    },
    /// Too many CRC or counter errors from a drive.
    E2eErrors {
        /// Drive 1..4.
        drive: u8,
    },
    /// A drive reported a fault (feedback bit, heartbeat or emergency).
    DriveFault {
        /// Drive 1..4.
        drive: u8,
        /// Its code (NoFault when only the fault bit was seen).
        code: FaultCode,
    },
    /// A CiA 402 drive sent an emergency message (CiA 301 EMCY) and is in Fault.
    DriveEmergency {
        /// Drive 1..4.
        drive: u8,
        /// The emergency error code (CiA 301 table 21, CiA 402 section 8).
        code: u16,
        /// The error register 0x1001 it sent with it.
        register: u8,
    },
    /// A drive's measured current exceeded the limit.
    Overcurrent {
        /// Drive 1..4.
        drive: u8,
    },
    /// The pose estimate is too far from the reference.
    TrackingError,
    /// The pose left the workspace or approached a singularity, and which way.
    Workspace(WorkspaceCause),
    /// Too many overruns in the window (cycles whose computation outlasted the period).
    Overruns,
    /// Time scaling left the reference further behind its trajectory's time than
    /// `safety.max_path_lag_s`: the drives cannot follow the motion even slowed.
    PathLag {
        /// How far behind (ms, rounded down).
        ms: u32,
    },
    /// The host stalled the loop for longer than `safety.stall_limit_ms`.
    Stall {
        /// How long the wake-up came late (ms, rounded down).
        ms: u32,
    },
    /// A drive's heartbeat stopped: nothing from it for longer than its consumer time
    /// (3 producer periods, CiA 301 heartbeat consumer).
    HeartbeatLost {
        /// Drive 1..4.
        drive: u8,
        /// How long it has been silent (ms).
        ms: u32,
    },
    /// A drive sent its boot-up message during the run: it reset, and whatever it was
    /// configured with at start-up is gone.
    DriveRebooted {
        /// Drive 1..4.
        drive: u8,
    },
    /// Running begins with a move from the pose held to the trajectory's first point.
    Approach {
        /// Its length (µm).
        um: u32,
        /// Its rotation (millidegrees).
        mdeg: u32,
        /// Its duration (ms).
        ms: u32,
    },
    /// The trajectory does not start where the robot stands, and `approach.mode` is
    /// `refuse`.
    ApproachRefused {
        /// The distance (µm).
        um: u32,
        /// The rotation (millidegrees).
        mdeg: u32,
    },
    /// The start-up approach breaks a limit: found by its check, sample by sample, while
    /// the robot still held the pose it was found in.
    ApproachUnsafe {
        /// Where in the approach (ms from its start).
        ms: u32,
        /// Which limit.
        limit: ApproachLimit,
        /// What it would need (thousandths of the limit's unit: cond, A, V).
        milli: u32,
    },
    /// The operator asked for a safe-stop (`quartet ctl safe-stop`).
    OperatorSafeStop,
    /// The recording failed (a full disk, an I/O error) and `record.on_failure` is
    /// `safe-stop`: a rig without its record is a rig without its evidence.
    RecordingFailed,
    /// Not every drive reported Enabled in time: which ones (bit i for drive i + 1; 0 when
    /// not known), and each one's last CiA 402 statusword (0x6041) when its profile has one.
    EnableTimeout {
        /// Drives not enabled, bit i for drive i + 1.
        drives: u8,
        /// Their statuswords (CiA 402), by drive.
        statuswords: [Option<u16>; 4],
        /// The error code each one last reported (CiA 402: its EMCY's, which is 0x603F's),
        /// by drive.
        errors: [Option<u16>; 4],
    },
    /// The controller failed.
    ControllerError,
    /// The CAN controller went bus-off: nothing sent arrives.
    BusOff,
    /// SIGINT/SIGTERM or the end of `--duration`.
    StopRequested,
}

/// Why the loop cannot go on controlling the pose (the kinematics' error, kept).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum WorkspaceCause {
    /// The pose estimate from the encoders failed (forward kinematics).
    Estimate,
    /// A leg cannot reach the estimated pose.
    Unreachable {
        /// Leg 1..4.
        leg: u8,
    },
    /// A leg's proximal and distal links are aligned.
    LegSingular {
        /// Leg 1..4.
        leg: u8,
    },
    /// cond(A) beyond `safety.max_condition`.
    Condition {
        /// cond(A), rounded to a tenth (×10).
        x10: u32,
    },
    /// The unit-consistent cond(D A) beyond `safety.max_scaled_condition`.
    ScaledCondition {
        /// cond(D A), ×1000.
        milli: u32,
    },
    /// The reference itself has no drive angles (a trajectory nobody checked).
    Reference,
}

impl WorkspaceCause {
    fn describe(self) -> String {
        match self {
            WorkspaceCause::Estimate => "the pose estimate from the encoders failed".into(),
            WorkspaceCause::Unreachable { leg } => format!("leg {leg} cannot reach the pose"),
            WorkspaceCause::LegSingular { leg } => {
                format!("leg {leg} is singular (its links aligned)")
            }
            WorkspaceCause::Condition { x10 } => format!(
                "cond(A) = {:.1} beyond safety.max_condition",
                x10 as f64 * 0.1
            ),
            WorkspaceCause::ScaledCondition { milli } => format!(
                "cond(D A) = {:.3} beyond safety.max_scaled_condition",
                milli as f64 * 1e-3
            ),
            WorkspaceCause::Reference => "the reference is out of reach".into(),
        }
    }
}

/// Which limit an approach breaks (`quartet check-trajectory`'s limits).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ApproachLimit {
    /// No inverse kinematics: outside the workspace.
    Unreachable,
    /// cond(A) beyond `safety.max_condition`.
    Condition,
    /// The unit-consistent cond(D A) beyond `safety.max_scaled_condition`.
    ScaledCondition,
    /// A drive's current beyond `safety.current_limit_a` (nominal inverse dynamics).
    Current {
        /// Drive 1..4.
        drive: u8,
    },
    /// A drive's winding voltage beyond the supply.
    Voltage {
        /// Drive 1..4.
        drive: u8,
    },
}

impl ApproachLimit {
    fn describe(self, milli: u32) -> String {
        let v = milli as f64 * 1e-3;
        match self {
            ApproachLimit::Unreachable => "leaves the workspace (no inverse kinematics)".into(),
            ApproachLimit::Condition => {
                format!("comes too close to a singularity: cond(A) = {v:.1} beyond safety.max_condition")
            }
            ApproachLimit::ScaledCondition => format!(
                "comes too close to a singularity: cond(D A) = {v:.1} beyond safety.max_scaled_condition"
            ),
            ApproachLimit::Current { drive } => {
                format!("needs {v:.2} A of drive {drive}, beyond safety.current_limit_a")
            }
            ApproachLimit::Voltage { drive } => {
                format!("needs {v:.1} V of drive {drive}, beyond its supply")
            }
        }
    }
}

impl Reason {
    /// One line for logs.
    pub fn describe(self) -> String {
        match self {
            Reason::Progress => "progress".into(),
            Reason::FeedbackMissing { drive, cycles } => {
                format!("feedback missing from drive {drive} for {cycles} cycles")
            }
            Reason::E2eErrors { drive } => format!("CRC/counter error burst from drive {drive}"),
            Reason::DriveFault { drive, code } => {
                format!("drive {drive} reports fault {}", code.label())
            }
            Reason::DriveEmergency {
                drive,
                code,
                register,
            } => format!(
                "drive {drive} emergency {code:#06x} ({}, error register {register:#04x})",
                quartet_canopen::ds402::emcy_meaning(code)
            ),
            Reason::Overcurrent { drive } => format!("drive {drive} current beyond the limit"),
            Reason::TrackingError => "tracking error beyond the limit".into(),
            Reason::Workspace(why) => format!(
                "pose outside the workspace or near a singularity: {}",
                why.describe()
            ),
            Reason::Overruns => "too many overruns".into(),
            Reason::Stall { ms } => format!("the host stalled the loop for {ms} ms"),
            Reason::PathLag { ms } => format!(
                "time scaling left the reference {ms} ms behind its trajectory: the drives cannot follow it"
            ),
            Reason::HeartbeatLost { drive, ms } => {
                format!("heartbeat of drive {drive} lost: silent for {ms} ms")
            }
            Reason::DriveRebooted { drive } => {
                format!("drive {drive} rebooted during the run (boot-up message)")
            }
            Reason::Approach { um, mdeg, ms } => format!(
                "approach of {:.1} mm and {:.1}° to the trajectory's start over {:.3} s",
                um as f64 * 1e-3,
                mdeg as f64 * 1e-3,
                ms as f64 * 1e-3
            ),
            Reason::ApproachRefused { um, mdeg } => format!(
                "the trajectory starts {:.1} mm and {:.1}° from the pose held (approach.mode = \"refuse\")",
                um as f64 * 1e-3,
                mdeg as f64 * 1e-3
            ),
            Reason::ApproachUnsafe { ms, limit, milli } => format!(
                "the approach from the pose held {} at {:.3} s of it (checked before it began: nothing moved)",
                limit.describe(milli),
                ms as f64 * 1e-3
            ),
            Reason::OperatorSafeStop => "safe-stop requested by the operator".into(),
            Reason::RecordingFailed => {
                "the recording failed (record.on_failure = \"safe-stop\")".into()
            }
            Reason::EnableTimeout {
                drives,
                statuswords,
                errors,
            } => {
                let mut s = String::from("not every drive enabled in time");
                let named: Vec<String> = (0..4)
                    .filter(|i| drives & (1 << i) != 0)
                    .map(|i| {
                        let mut d = match statuswords[i] {
                            Some(w) => format!(
                                "drive {} in {} (statusword {w:#06x})",
                                i + 1,
                                quartet_canopen::ds402::State::from_statusword(w).map_or(
                                    "a state the statusword does not name",
                                    |st| st.name()
                                )
                            ),
                            None => format!("drive {} not enabled", i + 1),
                        };
                        if let Some(c) = errors[i] {
                            d += &format!(
                                ", error code {c:#06x} ({})",
                                quartet_canopen::ds402::emcy_meaning(c)
                            );
                        }
                        d
                    })
                    .collect();
                if !named.is_empty() {
                    s += ": ";
                    s += &named.join("; ");
                }
                s
            }
            Reason::ControllerError => "controller failed".into(),
            Reason::BusOff => "the CAN controller is bus-off".into(),
            Reason::StopRequested => "stop requested".into(),
        }
    }

    /// Is this a fault (non-zero exit), as opposed to a requested stop?
    pub fn is_fault(self) -> bool {
        !matches!(
            self,
            Reason::Progress | Reason::StopRequested | Reason::Approach { .. }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_emergency_names_its_code_its_meaning_and_the_error_register() {
        let r = Reason::DriveEmergency {
            drive: 3,
            code: 0x2310,
            register: 0x03,
        };
        assert_eq!(
            r.describe(),
            "drive 3 emergency 0x2310 (continuous overcurrent, error register 0x03)"
        );
        assert!(r.is_fault());
    }

    #[test]
    fn an_enable_timeout_names_each_drive_with_its_state_and_the_error_it_reported() {
        // A drive whose safe torque off input is low faults while enabling: its EMCY's
        // code is the 0x603F it would read (CiA 402), and the timeout says it.
        let r = Reason::EnableTimeout {
            drives: 0b0101,
            statuswords: [Some(0x0208), Some(0x0237), Some(0x0240), None],
            errors: [Some(0x5441), None, None, Some(0x2310)],
        };
        assert_eq!(
            r.describe(),
            "not every drive enabled in time: drive 1 in fault (statusword 0x0208), error code 0x5441 (device hardware); drive 3 in switch on disabled (statusword 0x0240)"
        );
        assert!(r.is_fault());
    }
}
