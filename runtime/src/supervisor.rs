//! The supervisor: the daemon's lifecycle as a pure function of its state and what one
//! cycle observed, `(state, inputs) → (transitions, action)`, after ros2_control's
//! lifecycle of hardware components (only an active state may command):
//!
//! ```text
//! Init ──► Enabling ──► Running ──► Stopping ──► Stopped
//!              │           │           │            ▲
//!              └───────────┴───────────┴─► SafeStop ┘ (after SAFE_STOP_HOLD_CYCLES)
//! ```
//!
//! The bridge gathers the inputs (drive freshness and faults, link errors, overruns, the
//! pose estimate, the stop request, the controller's outcome), asks the supervisor, then
//! carries out what it decided: records the transitions, sends the drive requests, and
//! commands currents only in Running and Stopping. The supervisor sends, records and
//! allocates nothing; every transition is table-tested below.

use quartet_record::{Reason, SafetyState};

/// Cycles a safe-stop holds zero current before the drives are disabled.
pub const SAFE_STOP_HOLD_CYCLES: u64 = 3;
/// While enabling, cycles between two repetitions of ClearFault + Enable (for a drive that
/// missed them: booting late, a lost frame, a bus that was silent).
pub const ENABLE_RETRY_CYCLES: u64 = 50;

/// A request to every drive (DriveControl to node 0) that a decision asks for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Action {
    /// Nothing to send.
    #[default]
    None,
    /// ClearFault, then Enable.
    ClearFaultAndEnable,
    /// Quick stop, sent as a safe-stop begins (zero current is commanded from that cycle on
    /// anyway; a CiA 402 drive also leaves Operation enabled by its quick-stop function).
    QuickStop,
    /// Disable.
    Disable,
}

/// What one cycle observed before the controller runs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Inputs {
    /// The first safe-stop trigger of this cycle: feedback missing or a drive fault while
    /// in motion, a drive beyond the current limit, an E2E error burst, overruns, a stall of
    /// the host beyond its limit, bus-off, a pose estimate that failed.
    pub trigger: Option<Reason>,
    /// While enabling: why a drive is not ready (silent or faulted); named if the enable
    /// timeout passes.
    pub enabling_trouble: Option<Reason>,
    /// Every drive answered this cycle and is enabled, and the pose estimate is valid.
    pub drives_ready: bool,
    /// SIGINT/SIGTERM or the end of `--duration`.
    pub stop_requested: bool,
    /// Time in the current state (s, on the clock: in lockstep a cycle without answers lasts
    /// the whole wait while the drives' time stands still).
    pub state_age_s: f64,
    /// Cycles in the current state.
    pub state_cycles: u64,
}

/// How the controller's step went in Running or Stopping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome {
    /// Currents applied; `ramped_down` when Stopping has brought them to zero.
    Applied {
        /// The ramp of a graceful stop has reached zero.
        ramped_down: bool,
    },
    /// The pose estimate is too far from the reference.
    TrackingError,
    /// The controller or the kinematics failed (workspace, singularity, solver).
    Failed(Reason),
}

/// A decision: up to two transitions in order (e.g. Enabling → Running → Stopping when the
/// stop request arrives in the cycle the drives become ready), and the drive request.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Decision {
    /// The transitions, in order.
    pub transitions: [Option<(SafetyState, Reason)>; 2],
    /// The request to the drives (sent before the transitions' events are recorded).
    pub action: Action,
}

impl Decision {
    fn go(&mut self, to: SafetyState, why: Reason) {
        let slot = self.transitions.iter_mut().find(|t| t.is_none());
        *slot.expect("at most two transitions per decision") = Some((to, why));
    }

    /// A decision that enters SafeStop from another state asks the drives for a quick stop.
    fn quick_stop_on_entry(mut self, from: SafetyState) -> Self {
        if from != SafetyState::SafeStop && self.state_after(from) == SafetyState::SafeStop {
            self.action = Action::QuickStop;
        }
        self
    }

    /// The state after the transitions, starting from `from`.
    pub fn state_after(&self, from: SafetyState) -> SafetyState {
        self.transitions
            .iter()
            .flatten()
            .last()
            .map_or(from, |t| t.0)
    }
}

/// The states that watch the drives and stop at a trigger.
fn active(s: SafetyState) -> bool {
    matches!(
        s,
        SafetyState::Enabling | SafetyState::Running | SafetyState::Stopping
    )
}

/// The decision at the start of a cycle, before the controller runs. `reason` is why the
/// current state was entered (a safe-stop keeps it when it disables the drives). Pure and
/// real-time safe.
pub fn before_control(
    state: SafetyState,
    reason: Reason,
    inp: &Inputs,
    enable_timeout_s: f64,
) -> Decision {
    let mut d = Decision::default();
    let mut now = state;
    if let (Some(why), true) = (inp.trigger, active(state)) {
        d.go(SafetyState::SafeStop, why);
        now = SafetyState::SafeStop;
    }
    // Rules below that look at time in the state apply only to a state held since an
    // earlier cycle.
    let held = now == state;
    match now {
        SafetyState::Init => {
            d.action = Action::ClearFaultAndEnable;
            d.go(SafetyState::Enabling, Reason::Progress);
        }
        SafetyState::Enabling => {
            if inp.drives_ready {
                d.go(SafetyState::Running, Reason::Progress);
            } else if inp.state_age_s > enable_timeout_s {
                d.go(
                    SafetyState::SafeStop,
                    inp.enabling_trouble.unwrap_or(Reason::EnableTimeout {
                        drives: 0,
                        statuswords: [None; 4],
                        errors: [None; 4],
                    }),
                );
            } else if inp.state_cycles % ENABLE_RETRY_CYCLES == ENABLE_RETRY_CYCLES - 1 {
                d.action = Action::ClearFaultAndEnable;
            }
        }
        SafetyState::SafeStop if held && inp.state_cycles >= SAFE_STOP_HOLD_CYCLES => {
            d.action = Action::Disable;
            d.go(SafetyState::Stopped, reason);
        }
        _ => {}
    }
    if inp.stop_requested && d.state_after(state) == SafetyState::Running {
        d.go(SafetyState::Stopping, Reason::StopRequested);
    }
    d.quick_stop_on_entry(state)
}

/// The decision after the controller's step in Running or Stopping. Pure and real-time
/// safe.
pub fn after_control(state: SafetyState, outcome: Outcome) -> Decision {
    let mut d = Decision::default();
    match outcome {
        Outcome::Failed(why) => d.go(SafetyState::SafeStop, why),
        Outcome::TrackingError => d.go(SafetyState::SafeStop, Reason::TrackingError),
        Outcome::Applied { ramped_down: true } if state == SafetyState::Stopping => {
            d.action = Action::Disable;
            d.go(SafetyState::Stopped, Reason::StopRequested);
        }
        Outcome::Applied { .. } => {}
    }
    d.quick_stop_on_entry(state)
}

#[cfg(test)]
mod tests {
    use super::*;
    use quartet_dbc::FaultCode;
    use SafetyState::*;

    const TIMEOUT_S: f64 = 5.0;

    /// Every trigger the bridge raises before the controller runs.
    fn triggers() -> [Reason; 9] {
        [
            Reason::FeedbackMissing {
                drive: 2,
                cycles: 4,
            },
            Reason::E2eErrors { drive: 1 },
            Reason::DriveFault {
                drive: 3,
                code: FaultCode::Overcurrent,
            },
            Reason::Overcurrent { drive: 4 },
            Reason::Workspace(quartet_record::state::WorkspaceCause::Unreachable { leg: 2 }),
            Reason::Overruns,
            Reason::Stall { ms: 12 },
            Reason::BusOff,
            Reason::ControllerError,
        ]
    }

    fn quiet(state_cycles: u64) -> Inputs {
        Inputs {
            state_cycles,
            ..Inputs::default()
        }
    }

    fn one(to: SafetyState, why: Reason) -> [Option<(SafetyState, Reason)>; 2] {
        [Some((to, why)), None]
    }

    /// The whole table: every state × every trigger (and no trigger), before the
    /// controller runs.
    #[test]
    fn every_state_under_every_trigger() {
        for why in triggers() {
            let inp = Inputs {
                trigger: Some(why),
                ..quiet(10)
            };
            for (state, want, action) in [
                // Not yet watching: Init enables the drives whatever came in.
                (
                    Init,
                    one(Enabling, Reason::Progress),
                    Action::ClearFaultAndEnable,
                ),
                (Enabling, one(SafeStop, why), Action::QuickStop),
                (Running, one(SafeStop, why), Action::QuickStop),
                (Stopping, one(SafeStop, why), Action::QuickStop),
                // Already stopping at zero current: the hold runs on (10 ≥ 3 cycles).
                (
                    SafeStop,
                    one(Stopped, Reason::TrackingError),
                    Action::Disable,
                ),
                (Stopped, [None, None], Action::None),
            ] {
                let d = before_control(state, Reason::TrackingError, &inp, TIMEOUT_S);
                assert_eq!(d.transitions, want, "{state:?} under {why:?}");
                assert_eq!(d.action, action, "{state:?} under {why:?}");
            }
        }
        // No trigger: every state holds, but Init (enables) and a held SafeStop (disables).
        for (state, want) in [
            (Init, one(Enabling, Reason::Progress)),
            (Enabling, [None, None]),
            (Running, [None, None]),
            (Stopping, [None, None]),
            (SafeStop, one(Stopped, Reason::Overruns)),
            (Stopped, [None, None]),
        ] {
            let d = before_control(state, Reason::Overruns, &quiet(10), TIMEOUT_S);
            assert_eq!(d.transitions, want, "{state:?}");
        }
    }

    #[test]
    fn enabling_runs_when_ready_retries_and_times_out_naming_the_drive() {
        let ready = Inputs {
            drives_ready: true,
            ..quiet(3)
        };
        let d = before_control(Enabling, Reason::Progress, &ready, TIMEOUT_S);
        assert_eq!(d.transitions, one(Running, Reason::Progress));
        // ClearFault + Enable again on cycle 49, 99, …, not in between.
        for c in 0..200 {
            let d = before_control(Enabling, Reason::Progress, &quiet(c), TIMEOUT_S);
            let retry = c % 50 == 49;
            assert_eq!(d.action == Action::ClearFaultAndEnable, retry, "cycle {c}");
            assert_eq!(d.transitions, [None, None]);
        }
        // The timeout, on the clock: names the trouble, else says it timed out.
        let silent = Reason::FeedbackMissing {
            drive: 3,
            cycles: 7,
        };
        let late = Inputs {
            state_age_s: TIMEOUT_S + 0.001,
            enabling_trouble: Some(silent),
            ..quiet(4)
        };
        let d = before_control(Enabling, Reason::Progress, &late, TIMEOUT_S);
        assert_eq!(d.transitions, one(SafeStop, silent));
        assert_eq!(d.action, Action::QuickStop);
        let d = before_control(
            Enabling,
            Reason::Progress,
            &Inputs {
                enabling_trouble: None,
                ..late
            },
            TIMEOUT_S,
        );
        let unnamed = Reason::EnableTimeout {
            drives: 0,
            statuswords: [None; 4],
            errors: [None; 4],
        };
        assert_eq!(d.transitions, one(SafeStop, unnamed));
        // Exactly at the timeout it still waits.
        let at = Inputs {
            state_age_s: TIMEOUT_S,
            ..quiet(4)
        };
        assert_eq!(
            before_control(Enabling, Reason::Progress, &at, TIMEOUT_S).transitions,
            [None, None]
        );
    }

    #[test]
    fn a_stop_request_ramps_down_from_running_only() {
        let stop = Inputs {
            stop_requested: true,
            ..quiet(5)
        };
        assert_eq!(
            before_control(Running, Reason::Progress, &stop, TIMEOUT_S).transitions,
            one(Stopping, Reason::StopRequested)
        );
        // In the cycle the drives become ready: Running, then Stopping.
        let both = Inputs {
            drives_ready: true,
            ..stop
        };
        assert_eq!(
            before_control(Enabling, Reason::Progress, &both, TIMEOUT_S).transitions,
            [
                Some((Running, Reason::Progress)),
                Some((Stopping, Reason::StopRequested))
            ]
        );
        for s in [Init, Enabling, Stopping, SafeStop, Stopped] {
            let d = before_control(s, Reason::Progress, &stop, TIMEOUT_S);
            assert!(
                !d.transitions
                    .contains(&Some((Stopping, Reason::StopRequested))),
                "{s:?}"
            );
        }
        // A trigger wins over the stop request.
        let both = Inputs {
            trigger: Some(Reason::BusOff),
            ..stop
        };
        assert_eq!(
            before_control(Running, Reason::Progress, &both, TIMEOUT_S).transitions,
            one(SafeStop, Reason::BusOff)
        );
    }

    #[test]
    fn a_safe_stop_holds_zero_current_for_three_cycles_then_disables() {
        let why = Reason::DriveFault {
            drive: 1,
            code: FaultCode::CommandWatchdog,
        };
        for c in 0..SAFE_STOP_HOLD_CYCLES {
            let d = before_control(SafeStop, why, &quiet(c), TIMEOUT_S);
            assert_eq!(d, Decision::default(), "cycle {c} of the hold");
        }
        let d = before_control(SafeStop, why, &quiet(SAFE_STOP_HOLD_CYCLES), TIMEOUT_S);
        assert_eq!(
            d.transitions,
            one(Stopped, why),
            "the stop keeps its reason"
        );
        assert_eq!(d.action, Action::Disable);
        // Entered in this very cycle (by a trigger): the hold begins with a quick stop.
        let trig = Inputs {
            trigger: Some(Reason::Overruns),
            ..quiet(100)
        };
        let d = before_control(Running, Reason::Progress, &trig, TIMEOUT_S);
        assert_eq!(d.transitions, one(SafeStop, Reason::Overruns));
        assert_eq!(d.action, Action::QuickStop);
    }

    #[test]
    fn after_the_controller_every_state_under_every_outcome() {
        let ws = Reason::Workspace(quartet_record::state::WorkspaceCause::Estimate);
        let failed = Outcome::Failed(ws);
        for state in [Running, Stopping] {
            assert_eq!(
                after_control(state, failed),
                Decision {
                    transitions: one(SafeStop, ws),
                    action: Action::QuickStop
                }
            );
            assert_eq!(
                after_control(state, Outcome::TrackingError).transitions,
                one(SafeStop, Reason::TrackingError)
            );
            assert_eq!(
                after_control(state, Outcome::Applied { ramped_down: false }),
                Decision::default()
            );
        }
        let d = after_control(Stopping, Outcome::Applied { ramped_down: true });
        assert_eq!(d.transitions, one(Stopped, Reason::StopRequested));
        assert_eq!(d.action, Action::Disable);
        // Running has no ramp: nothing to end.
        assert_eq!(
            after_control(Running, Outcome::Applied { ramped_down: true }),
            Decision::default()
        );
    }
}
