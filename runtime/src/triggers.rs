//! Where a cycle's safe-stop triggers are decided: from what the drives said of themselves
//! ([`drive_trouble`], [`overcurrent`]), from what the loop, the link, the operator and the
//! recorder noted between two cycles ([`Notices`]), and, while enabling, which drives are
//! not ready yet ([`enable_timeout`]). The bridge gathers them in [`Found`], in the order
//! of precedence below, and hands them to the supervisor (`supervisor::Inputs`); a new
//! trigger is a [`Reason`] and a line here. Real-time safe: no allocation.

use quartet_dbc::FaultCode;

use crate::drive::{Alarm, DriveView};
use crate::safety::{Reason, SafetyState};

/// What one cycle found, first come first kept.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Found {
    /// The first safe-stop trigger (in motion).
    pub trigger: Option<Reason>,
    /// Before motion: the first reason a drive is not ready (the enable timeout names it).
    pub enabling_trouble: Option<Reason>,
}

impl Found {
    /// A safe-stop trigger, unless an earlier one was found.
    pub fn trigger(&mut self, why: Reason) {
        self.trigger.get_or_insert(why);
    }

    /// A drive's trouble: a trigger in motion, before it what keeps enabling from ending.
    pub fn drive(&mut self, why: Reason, in_motion: bool) {
        if in_motion {
            self.trigger(why);
        } else {
            self.enabling_trouble.get_or_insert(why);
        }
    }
}

/// Why drive `drive` (1..4) cannot go on, from its view: feedback missing beyond
/// `max_missing` cycles, a fault or watchdog it reports (after Init; with its emergency
/// code where it sent one), its heartbeat lost or a reboot; the first of these.
pub fn drive_trouble(
    d: &DriveView,
    drive: u8,
    state: SafetyState,
    max_missing: u32,
) -> Option<Reason> {
    if d.missing > max_missing {
        return Some(Reason::FeedbackMissing {
            drive,
            cycles: d.missing,
        });
    }
    if state != SafetyState::Init && (d.flags.in_trouble() || d.fault != FaultCode::NoFault) {
        let code = if d.fault != FaultCode::NoFault {
            d.fault
        } else if d.flags.watchdog {
            FaultCode::CommandWatchdog
        } else {
            FaultCode::NoFault
        };
        return Some(match d.emergency {
            // A CiA 402 drive said why: its emergency code and register.
            Some((code, register)) => Reason::DriveEmergency {
                drive,
                code,
                register,
            },
            None => Reason::DriveFault { drive, code },
        });
    }
    match d.alarm {
        Some(Alarm::HeartbeatLost { ms }) => Some(Reason::HeartbeatLost { drive, ms }),
        Some(Alarm::Rebooted) => Some(Reason::DriveRebooted { drive }),
        None => None,
    }
}

/// Drive `drive` measures more than 1.5 times the current limit `limit_a` (A).
pub fn overcurrent(d: &DriveView, drive: u8, limit_a: f64) -> Option<Reason> {
    (d.current_a.abs() > 1.5 * limit_a).then_some(Reason::Overcurrent { drive })
}

/// While enabling: the drives not answering, not enabled or without a first position, with
/// every drive's statusword and emergency code (what the enable timeout names if nothing
/// else explains it); None when all are ready.
pub fn enable_timeout(drives: &[DriveView; 4]) -> Option<Reason> {
    let not_ready = (0..4)
        .filter(|&i| !ready(&drives[i]))
        .fold(0u8, |m, i| m | 1 << i);
    (not_ready != 0).then(|| Reason::EnableTimeout {
        drives: not_ready,
        statuswords: std::array::from_fn(|i| drives[i].statusword),
        errors: std::array::from_fn(|i| drives[i].emergency.map(|(c, _)| c)),
    })
}

/// Answered this cycle, enabled, and its position known.
pub fn ready(d: &DriveView) -> bool {
    d.fresh && d.flags.enabled && d.started
}

/// What was noted between two cycles, taken by the next one.
#[derive(Clone, Copy, Debug, Default)]
pub struct Notices {
    /// The drive (1..4) whose E2E errors exceeded the burst limit (set by the profile).
    pub e2e_burst: Option<u8>,
    /// Overruns beyond their burst limit.
    pub overruns: bool,
    /// A stall of the host beyond `safety.stall_limit_ms` (its length, ms).
    pub stall_ms: Option<u32>,
    /// The controller went bus-off.
    pub bus_off: bool,
    /// The operator asked for a safe-stop.
    pub operator_safe_stop: bool,
    /// The recording failed and `record.on_failure` is `safe-stop`.
    pub record_failure: bool,
}

impl Notices {
    /// Every notice as a trigger into `found`, in this order, and clears them.
    pub fn take_into(&mut self, found: &mut Found) {
        let n = std::mem::take(self);
        if let Some(drive) = n.e2e_burst {
            found.trigger(Reason::E2eErrors { drive });
        }
        let flags = [
            (n.overruns, Reason::Overruns),
            (
                n.stall_ms.is_some(),
                Reason::Stall {
                    ms: n.stall_ms.unwrap_or(0),
                },
            ),
            (n.bus_off, Reason::BusOff),
            (n.operator_safe_stop, Reason::OperatorSafeStop),
            (n.record_failure, Reason::RecordingFailed),
        ];
        for (set, why) in flags {
            if set {
                found.trigger(why);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fresh_enabled() -> DriveView {
        let mut d = DriveView {
            fresh: true,
            started: true,
            ..DriveView::default()
        };
        d.flags.enabled = true;
        d
    }

    #[test]
    fn missing_feedback_comes_before_a_fault_and_a_fault_before_an_alarm() {
        let mut d = fresh_enabled();
        d.flags.fault = true;
        d.alarm = Some(Alarm::Rebooted);
        let s = SafetyState::Running;
        assert_eq!(
            drive_trouble(&d, 2, s, 10),
            Some(Reason::DriveFault {
                drive: 2,
                code: FaultCode::NoFault
            })
        );
        d.missing = 11;
        assert_eq!(
            drive_trouble(&d, 2, s, 10),
            Some(Reason::FeedbackMissing {
                drive: 2,
                cycles: 11
            })
        );
        d.missing = 0;
        d.flags.fault = false;
        assert_eq!(
            drive_trouble(&d, 2, s, 10),
            Some(Reason::DriveRebooted { drive: 2 })
        );
    }

    #[test]
    fn a_watchdog_names_the_watchdog_and_an_emergency_its_code_but_not_in_init() {
        let mut d = fresh_enabled();
        d.flags.watchdog = true;
        assert_eq!(
            drive_trouble(&d, 1, SafetyState::Enabling, 5),
            Some(Reason::DriveFault {
                drive: 1,
                code: FaultCode::CommandWatchdog
            })
        );
        d.emergency = Some((0x8250, 0x11));
        assert_eq!(
            drive_trouble(&d, 1, SafetyState::Enabling, 5),
            Some(Reason::DriveEmergency {
                drive: 1,
                code: 0x8250,
                register: 0x11
            })
        );
        assert_eq!(drive_trouble(&d, 1, SafetyState::Init, 5), None);
    }

    #[test]
    fn the_first_notice_in_order_is_the_trigger_and_notices_are_taken_once() {
        let mut n = Notices {
            bus_off: true,
            stall_ms: Some(42),
            record_failure: true,
            ..Notices::default()
        };
        let mut f = Found::default();
        n.take_into(&mut f);
        assert_eq!(f.trigger, Some(Reason::Stall { ms: 42 }));
        let mut g = Found::default();
        n.take_into(&mut g);
        assert_eq!(g, Found::default());
        // An earlier trigger (a drive's) keeps its place.
        let mut n = Notices {
            operator_safe_stop: true,
            ..Notices::default()
        };
        let mut f = Found::default();
        f.drive(Reason::Overcurrent { drive: 3 }, true);
        n.take_into(&mut f);
        assert_eq!(f.trigger, Some(Reason::Overcurrent { drive: 3 }));
    }

    #[test]
    fn a_drive_trouble_before_motion_is_what_keeps_enabling_not_a_trigger() {
        let mut f = Found::default();
        f.drive(Reason::DriveRebooted { drive: 4 }, false);
        assert_eq!(f.trigger, None);
        assert_eq!(f.enabling_trouble, Some(Reason::DriveRebooted { drive: 4 }));
    }

    #[test]
    fn the_enable_timeout_names_exactly_the_drives_not_ready() {
        let mut drives = [fresh_enabled(); 4];
        assert_eq!(enable_timeout(&drives), None);
        drives[1].flags.enabled = false;
        drives[1].statusword = Some(0x0240);
        drives[3].fresh = false;
        drives[3].emergency = Some((0x5441, 0x01));
        assert_eq!(
            enable_timeout(&drives),
            Some(Reason::EnableTimeout {
                drives: 0b1010,
                statuswords: [None, Some(0x0240), None, None],
                errors: [None, None, None, Some(0x5441)],
            })
        );
    }

    #[test]
    fn overcurrent_is_beyond_one_and_a_half_times_the_limit() {
        let mut d = fresh_enabled();
        d.current_a = -3.0;
        assert_eq!(overcurrent(&d, 1, 2.0), None);
        d.current_a = -3.001;
        assert_eq!(
            overcurrent(&d, 1, 2.0),
            Some(Reason::Overcurrent { drive: 1 })
        );
    }
}
