//! The native profile: quartet.dbc. One `CurrentCommand` per cycle (all four setpoints,
//! the drives' SYNC), `DriveControl` requests to node 0 (every drive), and per drive its
//! `DriveFeedback` (20-bit encoder, current, status bits), heartbeat and emergency; every
//! frame E2E-protected (CRC-8 + 4-bit alive counter).

use quartet_dbc::e2e::{AliveCounter, CounterChecker};
use quartet_dbc::unwrap::Unwrapper;
use quartet_dbc::{
    decode, CanFrame, CurrentCommand, CurrentEnable, DecodeError, DriveControl, DriveFeedback,
    DriveState, FaultCode, Message, Request,
};

use super::{DriveFlags, DriveProfile, DriveView, Frames, Wire};
use crate::safety::BurstDetector;
use crate::supervisor::Action;

/// Largest forward step of a drive's alive counter that is still accepted (as lost frames).
const MAX_COUNTER_STEP: u8 = 4;

/// The native profile's state: counters, unwrapping, frames held back within a drain.
pub struct Native {
    unwrap: [Unwrapper; 4],
    checker: [CounterChecker; 4],
    e2e_burst: [BurstDetector; 4],
    cmd_counter: AliveCounter,
    ctl_counter: AliveCounter,
    /// Feedback held back during a drain: (counter step, frame, receive time).
    deferred: [Option<(u8, DriveFeedback, u64)>; 4],
}

impl Native {
    /// A profile whose E2E burst detector trips at more than `burst` errors of one drive
    /// within `window` cycles.
    pub fn new(burst: u32, window: u32) -> Self {
        Native {
            unwrap: [Unwrapper::signed(20); 4],
            checker: [CounterChecker::new(MAX_COUNTER_STEP); 4],
            e2e_burst: [BurstDetector::new(burst, window); 4],
            cmd_counter: AliveCounter::default(),
            ctl_counter: AliveCounter::default(),
            deferred: [None; 4],
        }
    }

    fn counter_error(&mut self, i: usize, wire: &mut Wire) {
        wire.stats.counter_errors[i] += 1;
        if self.e2e_burst[i].event(wire.k) {
            *wire.e2e_burst = Some(i as u8 + 1);
        }
    }

    fn apply_feedback(
        &mut self,
        i: usize,
        fb: &DriveFeedback,
        rx_ns: u64,
        d: &mut DriveView,
        wire: &mut Wire,
    ) {
        let raw = fb.encoder_counts();
        // The first sample is absolute (sign-extended), the rest unwrapped from it.
        d.counts = self.unwrap[i].update(raw as u64);
        d.started = true;
        d.counts_raw = raw;
        d.current_a = fb.motor_current_a();
        d.flags = DriveFlags {
            enabled: fb.status_enabled(),
            watchdog: fb.status_watchdog(),
            overcurrent: fb.status_overcurrent(),
            fault: fb.status_fault(),
        };
        d.rx_ns = rx_ns;
        d.fresh = true;
        if d.flags.enabled && !d.flags.in_trouble() {
            // Enabled without a fault: whatever was reported before is cleared.
            d.fault = FaultCode::NoFault;
        }
        wire.stats.feedback_ok += 1;
    }

    fn control_frame(&mut self, r: Request) -> CanFrame {
        let mut c = DriveControl::new();
        c.set_request(r);
        let _ = c.set_target_node(0);
        c.seal(self.ctl_counter.next_value())
    }
}

impl DriveProfile for Native {
    fn take(&mut self, frame: &CanFrame, rx_ns: u64, drives: &mut [DriveView; 4], mut wire: Wire) {
        let Some(id) = frame.std_id() else {
            wire.stats.foreign += 1;
            return;
        };
        match decode(id, frame.data()) {
            Ok(Message::DriveFeedback(fb)) => {
                let i = fb.node() as usize - 1;
                let c = fb.alive_counter();
                let ahead = self.checker[i]
                    .last()
                    .map(|last| c.wrapping_sub(last) & 0x0F);
                if let Some(step @ 2..=MAX_COUNTER_STEP) = ahead {
                    // Acceptable only as "frames were lost", and the in-sequence frame may
                    // still come this cycle (a copy of an old frame can land ahead of the
                    // genuine one): hold it until the end of the drain.
                    match self.deferred[i] {
                        Some((held, ..)) if held <= step => self.counter_error(i, &mut wire),
                        Some(_) => {
                            self.counter_error(i, &mut wire);
                            self.deferred[i] = Some((step, fb, rx_ns));
                        }
                        None => self.deferred[i] = Some((step, fb, rx_ns)),
                    }
                    return;
                }
                if !self.checker[i].check(c).accepted() {
                    self.counter_error(i, &mut wire);
                    return;
                }
                if self.deferred[i].take().is_some() {
                    self.counter_error(i, &mut wire); // the in-sequence frame wins
                }
                self.apply_feedback(i, &fb, rx_ns, &mut drives[i], &mut wire);
            }
            Ok(Message::DriveHeartbeat(hb)) => {
                drives[hb.node() as usize - 1].fault = if hb.drive_state() == DriveState::Fault {
                    hb.fault_code()
                } else {
                    FaultCode::NoFault
                };
            }
            Ok(Message::DriveEmergency(em)) => {
                drives[em.node() as usize - 1].fault = em.fault_code();
            }
            Ok(_) => {}
            Err(DecodeError::BadCrc { id, .. }) => match DriveFeedback::node_of(id) {
                Some(n) => {
                    wire.stats.crc_errors[n as usize - 1] += 1;
                    if self.e2e_burst[n as usize - 1].event(wire.k) {
                        *wire.e2e_burst = Some(n);
                    }
                }
                None => wire.stats.foreign += 1,
            },
            Err(_) => wire.stats.foreign += 1,
        }
    }

    /// Takes the frames held back in this cycle's drain: used when no in-sequence frame of
    /// that drive came, rejected when one did.
    fn end_drain(&mut self, drives: &mut [DriveView; 4], mut wire: Wire) {
        for (i, d) in drives.iter_mut().enumerate() {
            let Some((_, fb, t)) = self.deferred[i].take() else {
                continue;
            };
            if !d.fresh && self.checker[i].check(fb.alive_counter()).accepted() {
                self.apply_feedback(i, &fb, t, d, &mut wire);
            } else {
                self.counter_error(i, &mut wire);
            }
        }
    }

    fn request(&mut self, action: Action) -> Frames {
        let mut out = Frames::new();
        match action {
            // The zero current every command carries from the safe-stop on is this drive's
            // quick stop: nothing else to send.
            Action::None | Action::QuickStop => {}
            Action::ClearFaultAndEnable => {
                out.push(self.control_frame(Request::ClearFault));
                out.push(self.control_frame(Request::Enable));
            }
            Action::Disable => out.push(self.control_frame(Request::Disable)),
        }
        out
    }

    fn command(&mut self, currents_a: [f64; 4], apply: bool) -> Frames {
        let mut cmd = CurrentCommand::new();
        for n in 1..=4u8 {
            let i = if apply {
                currents_a[n as usize - 1]
            } else {
                0.0
            };
            let _ = cmd.set_current_setpoint_a(n, i);
            let _ = cmd.set_current_enable(
                n,
                if apply {
                    CurrentEnable::ApplySetpoint
                } else {
                    CurrentEnable::ZeroCurrent
                },
            );
        }
        let mut out = Frames::new();
        out.push(cmd.seal(self.cmd_counter.next_value()));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quartet_record::BridgeStats;

    fn feedback(node: u8, counter: u8, counts: u32) -> CanFrame {
        let mut fb = DriveFeedback::new(node).unwrap();
        fb.set_encoder_counts(counts).unwrap();
        fb.set_status_enabled(true);
        fb.seal(counter)
    }

    fn take(p: &mut Native, f: &CanFrame, drives: &mut [DriveView; 4], stats: &mut BridgeStats) {
        let mut burst = None;
        p.take(
            f,
            1,
            drives,
            Wire {
                k: 0,
                stats,
                e2e_burst: &mut burst,
            },
        );
    }

    #[test]
    fn requests_and_commands_on_the_wire() {
        let mut p = Native::new(5, 100);
        let frames = p.request(Action::ClearFaultAndEnable);
        let reqs: Vec<(Request, u8)> = frames
            .as_slice()
            .iter()
            .map(|f| match decode(f.id() as u16, f.data()) {
                Ok(Message::DriveControl(c)) => (c.request(), c.alive_counter()),
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(reqs, [(Request::ClearFault, 0), (Request::Enable, 1)]);
        assert!(p.request(Action::None).as_slice().is_empty());
        assert!(
            p.request(Action::QuickStop).as_slice().is_empty(),
            "zero current is the quick stop"
        );
        let cmd = |f: &CanFrame| match decode(f.id() as u16, f.data()) {
            Ok(Message::CurrentCommand(c)) => c,
            other => panic!("{other:?}"),
        };
        let on = p.command([1.5, -2.25, 0.0, 6.0], true);
        let c = cmd(&on.as_slice()[0]);
        assert_eq!(on.as_slice().len(), 1);
        assert_eq!(
            (1..=4)
                .map(|n| c.current_setpoint_a(n).unwrap())
                .collect::<Vec<_>>(),
            [1.5, -2.25, 0.0, 6.0]
        );
        assert_eq!(c.current_enable(2), Some(CurrentEnable::ApplySetpoint));
        let off = cmd(&p.command([1.5, -2.25, 0.0, 6.0], false).as_slice()[0]);
        assert!((1..=4).all(|n| off.current_setpoint_a(n) == Some(0.0)
            && off.current_enable(n) == Some(CurrentEnable::ZeroCurrent)));
        assert_eq!(off.alive_counter(), c.alive_counter() + 1);
    }

    #[test]
    fn a_frame_two_counts_ahead_waits_for_the_end_of_the_drain() {
        let mut p = Native::new(5, 100);
        let mut drives = [DriveView::default(); 4];
        let mut stats = BridgeStats::default();
        take(&mut p, &feedback(3, 0, 1000), &mut drives, &mut stats);
        assert!(drives[2].fresh && drives[2].counts == 1000);
        drives[2].fresh = false;
        // Counter 2 (one frame lost): held back, not yet applied.
        take(&mut p, &feedback(3, 2, 1010), &mut drives, &mut stats);
        assert!(!drives[2].fresh);
        let mut burst = None;
        p.end_drain(
            &mut drives,
            Wire {
                k: 0,
                stats: &mut stats,
                e2e_burst: &mut burst,
            },
        );
        assert!(drives[2].fresh && drives[2].counts == 1010);
        assert_eq!((stats.feedback_ok, stats.counter_errors), (2, [0; 4]));
        // A wrapped 20-bit reading unwraps: 1010 -> 2^20 - 6 is 1016 counts backwards.
        drives[2].fresh = false;
        take(
            &mut p,
            &feedback(3, 3, (1 << 20) - 6),
            &mut drives,
            &mut stats,
        );
        assert_eq!(drives[2].counts, -6);
        // A bad CRC is counted for its drive.
        let mut bad = feedback(4, 0, 5);
        let mut data = [0u8; 8];
        data[..bad.len()].copy_from_slice(bad.data());
        data[0] ^= 0x40;
        bad = CanFrame::new(bad.id(), &data[..bad.len()]).unwrap();
        take(&mut p, &bad, &mut drives, &mut stats);
        assert_eq!(stats.crc_errors, [0, 0, 0, 1]);
    }
}
