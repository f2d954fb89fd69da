//! The CiA 402 drive state machine (IEC 61800-7-201 §6.3, "PDS FSA"): the states as the
//! statusword 0x6041 shows them, the commands as the controlword 0x6040 carries them, the
//! drive's transitions (for an emulated drive) and the master's next command on the way to
//! Operation enabled (for the daemon). Pure functions, real-time safe.
//!
//! ```
//! use quartet_canopen::ds402::{self, Command, State};
//!
//! // A statusword of Switch on disabled, and the command that leads on towards Operation
//! // enabled: Shutdown (controlword 0x0006), which the drive takes to Ready to switch on.
//! let s = State::from_statusword(0x0240).unwrap();
//! assert_eq!(s, State::SwitchOnDisabled);
//! let cmd = ds402::towards_enabled(s).unwrap();
//! assert_eq!((cmd, cmd.controlword()), (Command::Shutdown, 0x0006));
//! assert_eq!(ds402::drive_transition(s, Some(cmd), false), State::ReadyToSwitchOn);
//! ```

/// A state of the power drive system.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// Initialising; no power to the motor.
    NotReadyToSwitchOn,
    /// Initialised, high voltage may be off; waits for Shutdown.
    SwitchOnDisabled,
    /// Waits for Switch on.
    ReadyToSwitchOn,
    /// Power stage on, no torque.
    SwitchedOn,
    /// Follows the setpoints.
    OperationEnabled,
    /// Braking with the quick-stop deceleration.
    QuickStopActive,
    /// A fault occurred; the fault reaction runs.
    FaultReactionActive,
    /// Faulted; no torque. Leaves only by Fault reset.
    Fault,
}

/// Statusword bits (0x6041).
pub mod sw {
    /// Ready to switch on.
    pub const READY: u16 = 1 << 0;
    /// Switched on.
    pub const SWITCHED_ON: u16 = 1 << 1;
    /// Operation enabled.
    pub const OPERATION_ENABLED: u16 = 1 << 2;
    /// Fault.
    pub const FAULT: u16 = 1 << 3;
    /// Voltage enabled.
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Quick stop (active low: 0 = quick stop in progress).
    pub const QUICK_STOP: u16 = 1 << 5;
    /// Switch on disabled.
    pub const SWITCH_ON_DISABLED: u16 = 1 << 6;
    /// Warning.
    pub const WARNING: u16 = 1 << 7;
    /// Remote: the controlword is obeyed.
    pub const REMOTE: u16 = 1 << 9;
    /// Target reached.
    pub const TARGET_REACHED: u16 = 1 << 10;
}

impl State {
    /// The state a statusword shows (bits 0-3, 5, 6); `None` for a pattern the table does not
    /// list.
    pub fn from_statusword(s: u16) -> Option<State> {
        use State::*;
        Some(match (s & 0x4F, s & 0x6F) {
            (0x00, _) => NotReadyToSwitchOn,
            (0x40, _) => SwitchOnDisabled,
            (_, 0x21) => ReadyToSwitchOn,
            (_, 0x23) => SwitchedOn,
            (_, 0x27) => OperationEnabled,
            (_, 0x07) => QuickStopActive,
            (0x0F, _) => FaultReactionActive,
            (0x08, _) => Fault,
            _ => return None,
        })
    }

    /// The state bits of the statusword (bits 0-3, 5, 6; voltage enabled where power is on).
    pub fn statusword_bits(self) -> u16 {
        use State::*;
        match self {
            NotReadyToSwitchOn => 0x0000,
            SwitchOnDisabled => 0x0040,
            ReadyToSwitchOn => 0x0021,
            SwitchedOn => 0x0033,
            OperationEnabled => 0x0037,
            QuickStopActive => 0x0017,
            FaultReactionActive => 0x001F,
            Fault => 0x0008,
        }
    }

    /// The name as the standard writes it.
    pub fn name(self) -> &'static str {
        use State::*;
        match self {
            NotReadyToSwitchOn => "not ready to switch on",
            SwitchOnDisabled => "switch on disabled",
            ReadyToSwitchOn => "ready to switch on",
            SwitchedOn => "switched on",
            OperationEnabled => "operation enabled",
            QuickStopActive => "quick stop active",
            FaultReactionActive => "fault reaction active",
            Fault => "fault",
        }
    }
}

/// A device control command (controlword bits 0-3 and 7).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// Transitions 2, 6, 8: 0xxx x110.
    Shutdown,
    /// Transition 3 (and 5, "disable operation"): 0xxx 0111.
    SwitchOn,
    /// Transitions 4, 16 (and 3 + 4 from Ready to switch on): 0xxx 1111.
    EnableOperation,
    /// Transitions 7, 9, 10, 12: 0xxx xx0x.
    DisableVoltage,
    /// Transitions 7, 10, 11: 0xxx x01x.
    QuickStop,
    /// Transition 15: bit 7 rising.
    FaultReset,
}

impl Command {
    /// The controlword that carries the command (bit 7 set for Fault reset: the drive acts
    /// on its rising edge, so send 0 before it).
    pub fn controlword(self) -> u16 {
        match self {
            Command::Shutdown => 0x0006,
            Command::SwitchOn => 0x0007,
            Command::EnableOperation => 0x000F,
            Command::DisableVoltage => 0x0000,
            Command::QuickStop => 0x0002,
            Command::FaultReset => 0x0080,
        }
    }

    /// The command a controlword carries, given the previous one (bit 7's edge).
    pub fn from_controlword(cw: u16, previous: u16) -> Option<Command> {
        if cw & 0x80 != 0 && previous & 0x80 == 0 {
            return Some(Command::FaultReset);
        }
        if cw & 0x80 != 0 {
            return None; // bit 7 held: nothing new
        }
        match (
            cw & 0b0010 != 0,
            cw & 0b0100 != 0,
            cw & 0b0001 != 0,
            cw & 0b1000 != 0,
        ) {
            (false, _, _, _) => Some(Command::DisableVoltage),
            (true, false, _, _) => Some(Command::QuickStop),
            (true, true, false, _) => Some(Command::Shutdown),
            (true, true, true, false) => Some(Command::SwitchOn),
            (true, true, true, true) => Some(Command::EnableOperation),
        }
    }
}

/// The drive's transition on a command (an emulated drive's FSA). Quick stop active ends in
/// Switch on disabled once the motor has stopped: the caller decides when (`quick_stop_done`).
pub fn drive_transition(state: State, cmd: Option<Command>, quick_stop_done: bool) -> State {
    use Command::*;
    use State::*;
    match (state, cmd) {
        (NotReadyToSwitchOn, _) => SwitchOnDisabled, // transition 1, automatic
        (FaultReactionActive, _) => Fault,           // transition 14, automatic
        (Fault, Some(FaultReset)) => SwitchOnDisabled, // 15
        (Fault, _) => Fault,
        (SwitchOnDisabled, Some(Shutdown)) => ReadyToSwitchOn, // 2
        (ReadyToSwitchOn, Some(SwitchOn)) => SwitchedOn,       // 3
        (ReadyToSwitchOn, Some(EnableOperation)) => OperationEnabled, // 3 + 4
        (ReadyToSwitchOn, Some(DisableVoltage | QuickStop)) => SwitchOnDisabled, // 7
        (SwitchedOn, Some(EnableOperation)) => OperationEnabled, // 4
        (SwitchedOn, Some(Shutdown)) => ReadyToSwitchOn,       // 6
        (SwitchedOn, Some(DisableVoltage | QuickStop)) => SwitchOnDisabled, // 10
        (OperationEnabled, Some(SwitchOn)) => SwitchedOn,      // 5
        (OperationEnabled, Some(Shutdown)) => ReadyToSwitchOn, // 8
        (OperationEnabled, Some(DisableVoltage)) => SwitchOnDisabled, // 9
        (OperationEnabled, Some(QuickStop)) => QuickStopActive, // 11
        (QuickStopActive, Some(EnableOperation)) => OperationEnabled, // 16
        (QuickStopActive, Some(DisableVoltage)) => SwitchOnDisabled, // 12
        (QuickStopActive, _) if quick_stop_done => SwitchOnDisabled, // 12
        (s, _) => s,
    }
}

/// The master's next command on the way to Operation enabled from `state`; `None` when
/// there (or in a transient state: wait).
pub fn towards_enabled(state: State) -> Option<Command> {
    use State::*;
    match state {
        SwitchOnDisabled => Some(Command::Shutdown),
        ReadyToSwitchOn => Some(Command::SwitchOn),
        SwitchedOn => Some(Command::EnableOperation),
        QuickStopActive => Some(Command::DisableVoltage),
        Fault => Some(Command::FaultReset),
        OperationEnabled | NotReadyToSwitchOn | FaultReactionActive => None,
    }
}

/// The name of a mode of operation (0x6060/0x6061, CiA 402 table 34).
pub fn mode_name(mode: i8) -> &'static str {
    match mode {
        0 => "no mode",
        1 => "profile position",
        2 => "velocity",
        3 => "profile velocity",
        4 => "profile torque",
        6 => "homing",
        7 => "interpolated position",
        8 => "cyclic synchronous position",
        9 => "cyclic synchronous velocity",
        10 => "cyclic synchronous torque",
        m if m < 0 => "manufacturer-specific",
        _ => "reserved",
    }
}

/// What an EMCY error code means (CiA 301 table 21 classes, the codes quartet's emulated
/// drives send by name).
pub fn emcy_meaning(code: u16) -> &'static str {
    match code {
        0x0000 => "error reset or no error",
        0x2310 => "continuous overcurrent",
        0x3210 => "DC link overvoltage",
        0x3220 => "DC link undervoltage",
        0x4310 => "drive temperature",
        0x5210 => "measurement circuit",
        0x6100 => "internal software",
        0x7305 => "incremental sensor 1 fault",
        0x8130 => "life guard or heartbeat error",
        0x8250..=0x8254 => "RPDO timeout",
        0x8611 => "following error",
        _ => match code >> 12 {
            0x1 => "generic error",
            0x2 => "current",
            0x3 => "voltage",
            0x4 => "temperature",
            0x5 => "device hardware",
            0x6 => "device software",
            0x7 => "additional modules",
            0x8 => "monitoring",
            0x9 => "external error",
            0xF => "additional functions",
            _ => "device specific",
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use State::*;

    const ALL: [State; 8] = [
        NotReadyToSwitchOn,
        SwitchOnDisabled,
        ReadyToSwitchOn,
        SwitchedOn,
        OperationEnabled,
        QuickStopActive,
        FaultReactionActive,
        Fault,
    ];

    #[test]
    fn statuswords_decode_to_their_state_whatever_the_other_bits() {
        for s in ALL {
            let bits = s.statusword_bits();
            assert_eq!(State::from_statusword(bits), Some(s), "{}", s.name());
            // Warning, remote, target reached and manufacturer bits change nothing.
            let noisy = bits | sw::WARNING | sw::REMOTE | sw::TARGET_REACHED | 0xC000;
            assert_eq!(
                State::from_statusword(noisy),
                Some(s),
                "{} {noisy:#06x}",
                s.name()
            );
        }
        // Values a maxon EPOS4 reports: 0x0250 switch on disabled (remote), 0x0637 enabled.
        assert_eq!(State::from_statusword(0x0250), Some(SwitchOnDisabled));
        assert_eq!(State::from_statusword(0x0637), Some(OperationEnabled));
        assert_eq!(State::from_statusword(0x0218), Some(Fault));
        assert_eq!(State::from_statusword(0x0001), None, "not in the table");
    }

    #[test]
    fn controlwords_carry_their_commands() {
        for c in [
            Command::Shutdown,
            Command::SwitchOn,
            Command::EnableOperation,
            Command::DisableVoltage,
            Command::QuickStop,
        ] {
            assert_eq!(Command::from_controlword(c.controlword(), 0), Some(c));
        }
        // Fault reset acts on the rising edge of bit 7 only.
        assert_eq!(
            Command::from_controlword(0x80, 0x00),
            Some(Command::FaultReset)
        );
        assert_eq!(Command::from_controlword(0x80, 0x80), None);
        // Bits beyond 0-3 and 7 (halt, manufacturer) do not change the command.
        assert_eq!(
            Command::from_controlword(0x010F, 0),
            Some(Command::EnableOperation)
        );
    }

    #[test]
    fn the_master_walks_every_state_to_operation_enabled() {
        for start in ALL {
            let mut s = start;
            let mut cw_prev = 0;
            for _ in 0..8 {
                let cmd = towards_enabled(s);
                let cw = cmd.map_or(cw_prev & !0x80, |c| c.controlword());
                let seen = Command::from_controlword(cw, cw_prev);
                s = drive_transition(s, seen, false);
                cw_prev = cw;
                if s == OperationEnabled {
                    break;
                }
            }
            assert_eq!(s, OperationEnabled, "from {}", start.name());
        }
    }

    #[test]
    fn emcy_codes_are_named_by_their_class() {
        assert_eq!(emcy_meaning(0x8250), "RPDO timeout");
        assert_eq!(emcy_meaning(0x4210), "temperature");
    }

    #[test]
    fn the_transitions_of_the_standard() {
        use Command::*;
        let t = |s, c| drive_transition(s, Some(c), false);
        assert_eq!(t(SwitchOnDisabled, Shutdown), ReadyToSwitchOn); // 2
        assert_eq!(t(ReadyToSwitchOn, SwitchOn), SwitchedOn); // 3
        assert_eq!(t(SwitchedOn, EnableOperation), OperationEnabled); // 4
        assert_eq!(t(OperationEnabled, SwitchOn), SwitchedOn); // 5
        assert_eq!(t(SwitchedOn, Shutdown), ReadyToSwitchOn); // 6
        assert_eq!(t(ReadyToSwitchOn, QuickStop), SwitchOnDisabled); // 7
        assert_eq!(t(OperationEnabled, Shutdown), ReadyToSwitchOn); // 8
        assert_eq!(t(OperationEnabled, DisableVoltage), SwitchOnDisabled); // 9
        assert_eq!(t(SwitchedOn, DisableVoltage), SwitchOnDisabled); // 10
        assert_eq!(t(OperationEnabled, QuickStop), QuickStopActive); // 11
        assert_eq!(t(QuickStopActive, DisableVoltage), SwitchOnDisabled); // 12
        assert_eq!(
            drive_transition(QuickStopActive, None, true),
            SwitchOnDisabled
        ); // 12
        assert_eq!(drive_transition(FaultReactionActive, None, false), Fault); // 14
        assert_eq!(t(Fault, FaultReset), SwitchOnDisabled); // 15
        assert_eq!(t(QuickStopActive, EnableOperation), OperationEnabled); // 16
                                                                           // A fault stays until reset, whatever else is commanded.
        for c in [
            Shutdown,
            SwitchOn,
            EnableOperation,
            DisableVoltage,
            QuickStop,
        ] {
            assert_eq!(t(Fault, c), Fault);
        }
        // Commands that do not apply leave the state alone.
        assert_eq!(t(SwitchOnDisabled, EnableOperation), SwitchOnDisabled);
    }
}
