//! The bridge's cycle and safety state machine against the emulated drives, in lockstep in
//! one thread (deterministic): tracking, graceful stop, and the safe-stop triggers.

use quartet_can::transport::embedded::{EmbeddedBus, EmbeddedNode};
use quartet_can::transport::{Bus, Received};
use quartet_control::ControllerKind;
use quartet_dbc::{decode, CanFrame, CurrentEnable, DriveState, FaultCode, Message, Request};
use quartet_model::kinematics::Pose;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};
use quartet_plantsim::{FaultPlan, PlantConfig, PlantCore};
use quartet_record::Record;
use quartet_runtime::bridge::Bridge;
use quartet_runtime::config::DaemonConfig;
use quartet_runtime::safety::{Reason, SafetyState};

struct Rig {
    bridge: Bridge,
    daemon: EmbeddedNode,
    drives: EmbeddedNode,
    plant: PlantCore,
    plant_alive: bool,
    k: u64,
    /// Frames the daemon sent, per cycle.
    sent: Vec<Vec<CanFrame>>,
    events: Vec<(u64, SafetyState, Reason)>,
    /// Frames put on the bus ahead of the drives' next answers.
    inject: Vec<CanFrame>,
    /// Every frame the drives sent.
    answers: Vec<CanFrame>,
}

impl Rig {
    fn new(kind: ControllerKind, plan: FaultPlan) -> Self {
        let cfg = DaemonConfig {
            controller: kind,
            ..DaemonConfig::default()
        };
        Self::with(cfg, plan, Trajectory::fig7())
    }

    fn with(cfg: DaemonConfig, plan: FaultPlan, traj: Trajectory) -> Self {
        let desc = Description::default_robot();
        let bus = EmbeddedBus::new(1 << 14);
        let mut plant = PlantCore::new(&desc, PlantConfig::default(), plan).unwrap();
        plant.power_up();
        Rig {
            bridge: Bridge::new(&cfg, Robot::nominal(&desc), traj),
            daemon: bus.node("daemon"),
            drives: bus.node("drives"),
            plant,
            plant_alive: true,
            k: 0,
            sent: vec![],
            events: vec![],
            inject: vec![],
            answers: vec![],
        }
    }

    /// One cycle: the bridge drains and commands; the drives answer (lockstep).
    fn cycle(&mut self) {
        let now = 1_000_000_000 + self.k * 1_000_000;
        let mut sent = vec![];
        let mut events = vec![];
        self.bridge
            .cycle(now, &mut self.daemon, None, &mut |r| match r {
                Record::Frame(f) if f.dir == quartet_record::Dir::Tx => sent.push(f.frame),
                Record::Event(e) => events.push((e.to, e.reason)),
                _ => {}
            });
        for (to, why) in events {
            self.events.push((self.k, to, why));
        }
        self.sent.push(sent);
        let mut out = vec![];
        while let Some(Received::Frame(rx)) = self.drives.recv(std::time::Duration::ZERO).unwrap() {
            if !self.plant_alive {
                continue;
            }
            let sync = self.plant.handle(&rx.frame).unwrap();
            self.plant.take_due(f64::INFINITY, &mut out);
            if sync {
                self.plant.advance_to(self.plant.time() + 1e-3).unwrap();
                self.plant.take_due(f64::INFINITY, &mut out);
            }
        }
        for f in self.inject.drain(..) {
            self.drives.send(&f).unwrap();
        }
        for f in out.drain(..) {
            self.drives.send(&f).unwrap();
            self.answers.push(f);
        }
        self.k += 1;
    }

    fn run_until(&mut self, max: u64, done: impl Fn(&Rig) -> bool) {
        for _ in 0..max {
            self.cycle();
            if done(self) {
                return;
            }
        }
        panic!("not done after {max} cycles; events {:?}", self.events);
    }
}

/// Every current command among `frames` sets zero current on all four drives.
fn commands_are_zero<'a>(frames: impl IntoIterator<Item = &'a CanFrame>) -> bool {
    frames.into_iter().all(|f| {
        command_of(std::slice::from_ref(f))
            .is_none_or(|c| (1..=4).all(|n| c.current_setpoint_a(n) == Some(0.0)))
    })
}

fn command_of(frames: &[CanFrame]) -> Option<quartet_dbc::CurrentCommand> {
    frames
        .iter()
        .find_map(|f| match decode(f.id() as u16, f.data()) {
            Ok(Message::CurrentCommand(c)) => Some(c),
            _ => None,
        })
}

fn requests_of(frames: &[CanFrame]) -> Vec<Request> {
    frames
        .iter()
        .filter_map(|f| match decode(f.id() as u16, f.data()) {
            Ok(Message::DriveControl(c)) => Some(c.request()),
            _ => None,
        })
        .collect()
}

#[test]
fn enables_tracks_the_trajectory_and_stops_gracefully() {
    let mut rig = Rig::new(ControllerKind::Gpc, FaultPlan::default());
    rig.run_until(50, |r| r.bridge.state() == SafetyState::Running);
    assert_eq!(
        requests_of(&rig.sent[0]),
        [Request::ClearFault, Request::Enable]
    );
    let enabled_at = rig.k;
    assert!(enabled_at <= 5, "enabled after {enabled_at} cycles");
    rig.run_until(6000, |r| r.bridge.run_time() >= 5.5);
    assert!(
        rig.bridge.totals.err_max < 0.2e-3,
        "max observed error {} m",
        rig.bridge.totals.err_max
    );
    let rms = (rig.bridge.totals.err_sq_sum / rig.bridge.totals.running_cycles as f64).sqrt();
    assert!(rms < 0.06e-3, "RMS {rms} m");
    assert_eq!(rig.bridge.stats.feedback_missing, [0; 4]);
    rig.bridge.request_stop();
    let k_stop = rig.k;
    rig.run_until(500, |r| r.bridge.state() == SafetyState::Stopped);
    // Ramp-down over 0.1 s, then Disable; the drives end Disabled.
    let took = rig.k - k_stop;
    assert!((95..=110).contains(&took), "ramp-down took {took} cycles");
    assert_eq!(requests_of(rig.sent.last().unwrap()), [Request::Disable]);
    rig.cycle();
    assert!((1..=4).all(|n| rig.plant.drive_state(n) == DriveState::Disabled));
    assert_eq!(rig.bridge.reason(), Reason::StopRequested);
    let states: Vec<SafetyState> = rig.events.iter().map(|e| e.1).collect();
    assert_eq!(
        states,
        [
            SafetyState::Enabling,
            SafetyState::Running,
            SafetyState::Stopping,
            SafetyState::Stopped
        ]
    );
}

/// The rig's clock at cycle `k`.
fn now_of(k: u64) -> u64 {
    1_000_000_000 + k * 1_000_000
}

#[test]
fn answers_missing_after_a_late_loop_are_told_apart_but_still_count_for_safety() {
    let mut rig = Rig::new(ControllerKind::Gpc, FaultPlan::default());
    rig.run_until(50, |r| r.bridge.state() == SafetyState::Running);
    rig.run_until(500, |r| r.bridge.run_time() >= 0.2);
    let base = rig.bridge.stats;
    // The loop's command left 800 µs into its period (a stall of the host): the next wake
    // leaves the drives 200 µs, less than half a period; their answers miss that cycle.
    rig.bridge.note_sent(now_of(rig.k - 1) + 800_000);
    rig.plant_alive = false;
    rig.cycle(); // the drives never see this command: nothing comes back for the next cycle
    rig.plant_alive = true;
    rig.bridge.note_sent(now_of(rig.k - 1) + 800_000);
    rig.cycle();
    let s = rig.bridge.stats;
    let d = |a: [u64; 4], b: [u64; 4]| std::array::from_fn::<u64, 4, _>(|i| a[i] - b[i]);
    assert_eq!(d(s.feedback_missing, base.feedback_missing), [1; 4]);
    assert_eq!(
        d(
            s.feedback_missing_after_stall,
            base.feedback_missing_after_stall
        ),
        [1; 4]
    );
    // The same silence after a punctual command (sent 100 µs into the period, 900 µs to
    // answer) is the drives' own.
    rig.run_until(10, |r| r.bridge.stats.feedback_ok > s.feedback_ok + 20);
    let base = rig.bridge.stats;
    rig.bridge.note_sent(now_of(rig.k - 1) + 100_000);
    rig.plant_alive = false;
    rig.cycle();
    rig.plant_alive = true;
    rig.bridge.note_sent(now_of(rig.k - 1) + 100_000);
    rig.cycle();
    let s = rig.bridge.stats;
    assert_eq!(d(s.feedback_missing, base.feedback_missing), [1; 4]);
    assert_eq!(
        d(
            s.feedback_missing_after_stall,
            base.feedback_missing_after_stall
        ),
        [0; 4]
    );
    assert_eq!(
        rig.bridge.state(),
        SafetyState::Running,
        "single misses ride through"
    );
    // Drives that stay silent safe-stop at the 4th missing answer, late loop or not (the
    // first silent cycle still drains the answers to the command before).
    rig.run_until(10, |r| r.bridge.stats.feedback_ok > s.feedback_ok + 20);
    rig.plant_alive = false;
    for _ in 0..5 {
        rig.bridge.note_sent(now_of(rig.k - 1) + 800_000);
        rig.cycle();
    }
    assert_eq!(rig.bridge.state(), SafetyState::SafeStop);
    assert!(
        matches!(
            rig.bridge.reason(),
            Reason::FeedbackMissing { cycles: 4, .. }
        ),
        "{:?}",
        rig.bridge.reason()
    );
}

#[test]
fn stalls_of_the_host_are_ridden_out_up_to_their_limit() {
    let mut rig = Rig::new(ControllerKind::Gpc, FaultPlan::default());
    rig.run_until(50, |r| r.bridge.state() == SafetyState::Running);
    rig.run_until(500, |r| r.bridge.run_time() >= 0.2);
    // 5 ms late (five periods skipped): counted, the run goes on.
    rig.bridge.note_stall(5_300_000);
    rig.cycle();
    rig.cycle();
    assert_eq!(rig.bridge.state(), SafetyState::Running);
    assert_eq!(
        (rig.bridge.stats.stalls, rig.bridge.stats.longest_stall_us),
        (1, 5_300)
    );
    // Stalls never draw on the overrun budget (10 in 1000 cycles): 30 of them in a row ride
    // through where 11 overruns would not.
    for _ in 0..30 {
        rig.bridge.note_stall(2_000_000);
        rig.cycle();
    }
    assert_eq!(rig.bridge.state(), SafetyState::Running);
    assert_eq!(rig.bridge.stats.stalls, 31);
    // Beyond safety.stall_limit_ms (10 ms): safe-stop in that very cycle, named.
    rig.bridge.note_stall(12_500_000);
    rig.cycle();
    assert_eq!(rig.bridge.state(), SafetyState::SafeStop);
    assert_eq!(rig.bridge.reason(), Reason::Stall { ms: 12 });
    assert_eq!(
        rig.bridge.reason().describe(),
        "the host stalled the loop for 12 ms"
    );
    assert!(commands_are_zero(rig.sent.last().unwrap()));
}

#[test]
fn lost_feedback_zeroes_the_currents_within_3_cycles() {
    let mut rig = Rig::new(ControllerKind::PsdProjection, FaultPlan::default());
    rig.run_until(50, |r| r.bridge.state() == SafetyState::Running);
    rig.run_until(2000, |r| r.bridge.run_time() >= 1.0);
    // The drives fall silent (the plant process dies).
    rig.plant_alive = false;
    let k_dead = rig.k;
    rig.run_until(20, |r| r.bridge.state() == SafetyState::SafeStop);
    let k_safe = rig.k - 1; // the cycle that entered SafeStop
                            // Cycle k_dead drained the last answers; k_dead+1.. miss them; the 4th miss trips.
    assert!(
        k_safe - k_dead <= 4,
        "safe-stop {} cycles after the drives went silent",
        k_safe - k_dead
    );
    assert!(
        matches!(
            rig.bridge.reason(),
            Reason::FeedbackMissing { cycles: 4, .. }
        ),
        "{:?}",
        rig.bridge.reason()
    );
    let cmd = command_of(&rig.sent[k_safe as usize]).unwrap();
    for n in 1..=4 {
        assert_eq!(cmd.current_setpoint_a(n), Some(0.0));
        assert_eq!(cmd.current_enable(n), Some(CurrentEnable::ZeroCurrent));
    }
    // Before it, currents were being commanded.
    let before = command_of(&rig.sent[k_dead as usize - 1]).unwrap();
    assert!((1..=4).any(|n| before.current_setpoint_a(n).unwrap().abs() > 0.0));
    rig.run_until(10, |r| r.bridge.state() == SafetyState::Stopped);
    assert!(rig
        .sent
        .iter()
        .flatten()
        .any(|f| requests_of(std::slice::from_ref(f)) == [Request::Disable]));
}

#[test]
fn a_drive_fault_means_safe_stop_with_its_code() {
    let plan =
        FaultPlan::parse("[[drive_fault]]\ndrive = 3\nat_s = 0.5\ncode = \"EncoderFault\"\n")
            .unwrap();
    let mut rig = Rig::new(ControllerKind::Gpc, plan);
    rig.run_until(1000, |r| r.bridge.state() == SafetyState::SafeStop);
    assert_eq!(
        rig.bridge.reason(),
        Reason::DriveFault {
            drive: 3,
            code: FaultCode::EncoderFault
        }
    );
    let t_fault = rig.plant.stats().faults[0].t;
    // The fault shows in the next feedback (fault bit) and the emergency frame: one cycle.
    assert!(
        (rig.k as f64 - 1.0) * 1e-3 - t_fault <= 2.5e-3,
        "detected at cycle {} for a fault at {t_fault} s",
        rig.k
    );
}

#[test]
fn a_drive_that_never_answers_is_named_at_the_enable_timeout() {
    // Drive 2 hears nothing: it stays disabled and silent. While enabling (zero current)
    // the bridge keeps asking (ClearFault + Enable every 50 cycles) until the enable
    // timeout (0.5 s), then safe-stops naming drive 2.
    let plan = FaultPlan {
        drop_rx_per_drive: Some([0.0, 1.0, 0.0, 0.0]),
        ..FaultPlan::default()
    };
    let mut rig = Rig::new(ControllerKind::Gpc, plan);
    rig.run_until(600, |r| r.bridge.state() == SafetyState::SafeStop);
    assert!(
        matches!(
            rig.bridge.reason(),
            Reason::FeedbackMissing { drive: 2, .. }
        ),
        "{:?}",
        rig.bridge.reason()
    );
    let k = rig.events.last().unwrap().0;
    assert!((500..=502).contains(&k), "safe-stop at cycle {k}");
    let enables = rig
        .sent
        .iter()
        .flatten()
        .filter(|f| f.id() == 0x010)
        .count();
    assert_eq!(
        enables,
        2 + 2 * 10,
        "ClearFault + Enable at start and every 50 cycles"
    );
    assert!(commands_are_zero(rig.sent.iter().flatten()));
}

#[test]
fn the_command_never_exceeds_the_current_limit() {
    let desc = Description::default_robot();
    let mut cfg = DaemonConfig {
        controller: ControllerKind::Psd,
        ..DaemonConfig::default()
    };
    cfg.safety.current_limit_a = 0.5;
    cfg.psd.kp_nm_per_rad = 5000.0; // absurd gains: the controller asks for far too much
    let bus = EmbeddedBus::new(1 << 14);
    let mut rig = Rig::new(ControllerKind::Psd, FaultPlan::default());
    rig.bridge = Bridge::new(&cfg, Robot::nominal(&desc), Trajectory::fig7());
    rig.daemon = bus.node("daemon");
    rig.drives = bus.node("drives");
    for _ in 0..1500 {
        rig.cycle();
        if rig.bridge.state() == SafetyState::Stopped {
            break;
        }
    }
    let mut max: f64 = 0.0;
    for frames in &rig.sent {
        if let Some(c) = command_of(frames) {
            for n in 1..=4 {
                max = max.max(c.current_setpoint_a(n).unwrap().abs());
            }
        }
    }
    assert!(max <= 0.5 + 1e-9, "largest setpoint {max} A");
    assert!(
        max >= 0.5 - 0.005,
        "the limit was reached ({max} A): the test exercises it"
    );
}

#[test]
fn a_burst_of_crc_errors_means_safe_stop() {
    // A third of the drives' frames arrive with a wrong CRC: more than 5 errors within 100
    // cycles from one drive trips the E2E trigger.
    let plan = FaultPlan {
        corrupt_crc: 0.3,
        ..FaultPlan::default()
    };
    let mut rig = Rig::new(ControllerKind::Gpc, plan);
    rig.run_until(200, |r| r.bridge.state() == SafetyState::SafeStop);
    assert!(
        matches!(rig.bridge.reason(), Reason::E2eErrors { .. }),
        "{:?}",
        rig.bridge.reason()
    );
    let errors: u64 = rig.bridge.stats.crc_errors.iter().sum();
    assert!(errors >= 6, "{errors} CRC errors counted");
}

#[test]
fn too_many_overruns_mean_safe_stop() {
    let mut rig = Rig::new(ControllerKind::Gpc, FaultPlan::default());
    rig.run_until(50, |r| r.bridge.state() == SafetyState::Running);
    // The default allows 10 overruns per 1000 cycles; the 11th trips at the next cycle.
    for _ in 0..10 {
        rig.bridge.note_overrun();
        rig.cycle();
    }
    assert_eq!(rig.bridge.state(), SafetyState::Running);
    rig.bridge.note_overrun();
    rig.cycle();
    assert_eq!(rig.bridge.state(), SafetyState::SafeStop);
    assert_eq!(rig.bridge.reason(), Reason::Overruns);
}

#[test]
fn drives_left_in_fault_by_a_dead_controller_are_cleared_and_the_run_continues() {
    // The restart after a safe-stop: the drives were enabled by a controller that died,
    // their watchdogs tripped (Fault). A new bridge clears them, enables them, runs.
    let mut rig = Rig::new(ControllerKind::PsdProjection, FaultPlan::default());
    let mut c = quartet_dbc::DriveControl::new();
    c.set_request(Request::Enable);
    c.set_target_node(0).unwrap();
    rig.plant.handle(&c.seal(0)).unwrap();
    rig.plant.advance_to(0.05).unwrap();
    for n in 1..=4 {
        assert_eq!(rig.plant.drive_state(n), DriveState::Fault, "drive {n}");
    }
    rig.run_until(100, |r| r.bridge.state() == SafetyState::Running);
    rig.run_until(300, |r| r.k > 300);
    assert_eq!(rig.bridge.state(), SafetyState::Running, "{:?}", rig.events);
    for n in 1..=4 {
        assert_eq!(rig.plant.drive_state(n), DriveState::Enabled);
    }
}

#[test]
fn bus_off_means_safe_stop() {
    // The CAN controller went bus-off: nothing the daemon sends arrives any more. The
    // bridge stops at once, before the drives' watchdogs would.
    let mut rig = Rig::new(ControllerKind::Gpc, FaultPlan::default());
    rig.run_until(200, |r| r.bridge.state() == SafetyState::Running);
    rig.run_until(200, |r| r.k > 150);
    rig.drives
        .send_event(quartet_can::transport::BusEvent::BusOff);
    let k_off = rig.k;
    rig.run_until(10, |r| r.bridge.state() == SafetyState::SafeStop);
    let (k, _, why) = *rig.events.last().unwrap();
    assert_eq!(k, k_off, "safe-stop in the cycle that saw bus-off");
    assert_eq!(why, Reason::BusOff);
    assert!(commands_are_zero(rig.sent.last().unwrap()));
}

#[test]
fn a_copy_of_an_old_frame_ahead_of_the_genuine_one_is_rejected() {
    // A copy of drive 1's feedback from 14 frames ago, put on the bus just before the
    // drive's genuine answer: its counter is 2 ahead of the last accepted one, which alone
    // would pass as "one frame lost". The genuine, in-sequence frame of the same cycle wins;
    // the copy is counted; the commands are bit-identical to a run without it.
    let mut clean = Rig::new(ControllerKind::Gpc, FaultPlan::default());
    let mut rig = Rig::new(ControllerKind::Gpc, FaultPlan::default());
    for _ in 0..300 {
        clean.cycle();
        rig.cycle();
    }
    let fb1: Vec<CanFrame> = rig
        .answers
        .iter()
        .filter(|f| f.id() == 0x181)
        .copied()
        .collect();
    let old = fb1[fb1.len() - 14];
    rig.inject.push(old);
    for _ in 0..200 {
        clean.cycle();
        rig.cycle();
    }
    assert_eq!(rig.bridge.stats.counter_errors, [1, 0, 0, 0]);
    assert_eq!(clean.bridge.stats.counter_errors, [0, 0, 0, 0]);
    assert_eq!(rig.bridge.stats.feedback_missing, [0, 0, 0, 0]);
    assert_eq!(rig.sent, clean.sent, "the motion is unaffected");
    assert_eq!(rig.bridge.state(), SafetyState::Running);
}

#[test]
fn a_genuinely_lost_frame_is_still_bridged_by_the_next() {
    // Drive 2's answers are lost now and then: the next frame (counter 2 ahead) is held
    // until the end of the drain and then taken, so a loss costs one cycle, not two.
    let plan = FaultPlan {
        drop_tx_per_drive: Some([0.0, 0.05, 0.0, 0.0]),
        ..FaultPlan::default()
    };
    let mut rig = Rig::new(ControllerKind::Gpc, plan);
    for _ in 0..1500 {
        rig.cycle();
    }
    let lost = rig.plant.injected().dropped_tx[1];
    assert!(lost > 30, "{lost} frames lost");
    assert_eq!(rig.bridge.state(), SafetyState::Running);
    assert_eq!(rig.bridge.stats.counter_errors, [0, 0, 0, 0]);
    // Each loss is one cycle without feedback (heartbeats lost too are not feedback).
    let missing = rig.bridge.stats.feedback_missing[1];
    assert!(
        missing <= lost && missing + 20 >= lost,
        "{missing} missing cycles for {lost} lost frames"
    );
}

#[test]
fn a_trajectory_elsewhere_is_approached_within_the_speed_bound_or_refused() {
    use quartet_model::kinematics::Pose;
    use quartet_runtime::config::ApproachMode;
    // The robot stands at Fig. 7's start, (200, 200) mm and 80°; this motion starts at
    // (230, 230) mm and 90°.
    let p = |x: f64, y: f64, psi: f64| Pose::new(x, y, psi.to_radians());
    let traj =
        Trajectory::new(vec![(0.2, p(0.23, 0.23, 90.0)), (1.0, p(0.27, 0.23, 90.0))]).unwrap();
    let mut rig = Rig::with(DaemonConfig::default(), FaultPlan::default(), traj.clone());
    rig.run_until(300, |r| r.bridge.state() == SafetyState::Running);
    let (k_run, _, why) = *rig.events.last().unwrap();
    let Reason::Approach { um, mdeg, ms } = why else {
        panic!("{why:?}")
    };
    // 42.4 mm and 10°: at a peak of 20 mm/s the distance decides, 1.875 × 42.4 / 20 s.
    assert!(
        (42_000..43_000).contains(&um) && (9_800..10_200).contains(&mdeg),
        "{why:?}"
    );
    let want_ms = 1.875 * um as f64 * 1e-3 / 20.0 * 1e3;
    assert!((ms as f64 - want_ms).abs() <= 1.0, "{ms} ms for {want_ms}");
    assert_eq!(
        why.describe(),
        format!(
            "approach of {:.1} mm and {:.1}° to the trajectory's start over {:.3} s",
            um as f64 * 1e-3,
            mdeg as f64 * 1e-3,
            ms as f64 * 1e-3
        )
    );
    // Through the approach and the motion: the reference starts where the robot stood
    // (no jump) and holds it while the approach's ms + 1 samples are checked, 8 a cycle;
    // then it moves, the error stays small, the motion's end is reached and held.
    let first = rig.bridge.last().x_ref;
    let held = rig.bridge.last().x_est;
    let jump = ((first[0] - held[0]).powi(2) + (first[1] - held[1]).powi(2)).sqrt();
    assert!(jump < 1e-4, "reference {jump} m from the pose held");
    let checking = (ms as usize + 1).div_ceil(quartet_runtime::bridge::PREFLIGHT_SAMPLES) as u32;
    let mut worst: f64 = 0.0;
    let mut moved_after = None;
    for c in 1..ms + checking + 1500 {
        rig.cycle();
        let r = rig.bridge.last();
        if moved_after.is_none() && r.x_ref != first {
            moved_after = Some(c);
        }
        worst = worst
            .max(((r.x_ref[0] - r.x_est[0]).powi(2) + (r.x_ref[1] - r.x_est[1]).powi(2)).sqrt());
    }
    assert_eq!(
        moved_after,
        Some(checking),
        "held for the check of the approach"
    );
    assert_eq!(rig.bridge.state(), SafetyState::Running, "{:?}", rig.events);
    assert!(worst < 1e-3, "tracking error up to {worst} m");
    let end = rig.bridge.last().x_ref;
    assert!((end[0] - 0.27).abs() < 1e-12 && (end[1] - 0.23).abs() < 1e-12);
    assert!(k_run > 0);
    // approach.mode = "refuse": safe-stop as Running would begin, naming the distance.
    let mut cfg = DaemonConfig::default();
    cfg.approach.mode = ApproachMode::Refuse;
    let mut rig = Rig::with(cfg, FaultPlan::default(), traj);
    rig.run_until(300, |r| r.bridge.state() == SafetyState::SafeStop);
    let refused = rig.bridge.reason();
    assert_eq!(refused, Reason::ApproachRefused { um, mdeg });
    assert!(
        refused.describe().starts_with("the trajectory starts 42."),
        "{}",
        refused.describe()
    );
    assert!(rig.events.iter().all(|e| e.1 != SafetyState::Running));
    // Fig. 7 starts where the robot stands: no approach, Running by plain progress.
    let mut rig = Rig::new(ControllerKind::Gpc, FaultPlan::default());
    rig.run_until(300, |r| r.bridge.state() == SafetyState::Running);
    assert_eq!(rig.events.last().unwrap().2, Reason::Progress);
}

#[test]
fn the_safety_check_watches_the_unit_consistent_condition_number() {
    use quartet_model::kinematics::{condition_number, Pose};
    use quartet_model::trajectory::check::scaled_condition;
    // Slowly out towards (600, 250) mm over 20 s (check-trajectory would refuse it; the
    // bridge is given it anyway): the unit-consistent cond(D A) passes its limit of 10
    // before the raw cond(A) passes 200, and the safe-stop comes there.
    let p = |x: f64, y: f64, psi: f64| Pose::new(x, y, psi.to_radians());
    let far =
        Trajectory::new(vec![(0.0, p(0.25, 0.25, 90.0)), (20.0, p(0.6, 0.25, 90.0))]).unwrap();
    let cfg = DaemonConfig::default();
    let (raw_limit, scaled_limit) = (cfg.safety.max_condition, cfg.safety.max_scaled_condition);
    let mut rig = Rig::with(cfg, FaultPlan::default(), far);
    rig.run_until(30_000, |r| r.bridge.state() == SafetyState::SafeStop);
    let (_, _, why) = *rig.events.last().unwrap();
    let Reason::Workspace(quartet_record::state::WorkspaceCause::ScaledCondition { milli }) = why
    else {
        panic!("{:?}", rig.events)
    };
    assert_eq!(
        why.describe(),
        format!(
            "pose outside the workspace or near a singularity: cond(D A) = {:.3} beyond safety.max_scaled_condition",
            milli as f64 * 1e-3
        )
    );
    let x = rig.bridge.last().x_est;
    let nominal = Robot::nominal(&Description::default_robot());
    let a = nominal
        .jacobian(
            &nominal
                .inverse_kinematics(&Pose::new(x[0], x[1], x[2]))
                .unwrap(),
        )
        .unwrap()
        .input_matrix();
    let radius = Description::default_robot().geometry.platform_radius_m;
    let (raw, scaled) = (condition_number(&a), scaled_condition(&a, radius));
    // Tripped in the cycle cond(D A) crossed 10 (printed by the assertion below); without
    // this check the loop went on further out, until the inverse kinematics gave.
    assert!(
        scaled > scaled_limit && scaled < 1.005 * scaled_limit && raw < raw_limit,
        "stopped at x = {:.2} mm: cond(D A) {scaled:.3}, cond(A) {raw:.2}",
        x[0] * 1e3
    );
    // The figure the configuration's reference (from `max_scaled_condition`'s doc comment)
    // and the operating page quote is this run's.
    let quoted = format!("at x = {:.1} mm, where cond(A) is {raw:.0}", x[0] * 1e3);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for page in ["docs/configuration.md", "docs/operating.md"] {
        let text = std::fs::read_to_string(root.join(page)).unwrap();
        assert!(text.contains(&quoted), "{page} does not say {quoted:?}");
    }
}

#[test]
fn the_incremental_gpc_rides_through_the_current_limit_without_winding_up() {
    // Fig. 7 with the daemon's current limit at 0.12 N m of torque (the incremental GPC
    // asks up to 0.22 N m): the bridge clips the commands through the fast part, tells the
    // controller what was applied, and the run tracks on. Offline, the same saturation
    // without anti-windup winds up until the robot leaves its workspace (sim.rs's test).
    let desc = Description::default_robot();
    let tpa = Robot::nominal(&desc).drive.torque_per_amp();
    let mut cfg = DaemonConfig {
        controller: ControllerKind::GpcIncremental,
        ..DaemonConfig::default()
    };
    cfg.safety.current_limit_a = 0.12 / tpa;
    let limit = cfg.safety.current_limit_a;
    let mut rig = Rig::with(cfg, FaultPlan::default(), Trajectory::fig7());
    rig.run_until(300, |r| r.bridge.state() == SafetyState::Running);
    let (mut clipped, mut worst) = (0, 0.0f64);
    for _ in 0..6000 {
        rig.cycle();
        let r = rig.bridge.last();
        clipped += r.i_cmd.iter().any(|i| i.abs() >= limit * (1.0 - 1e-12)) as u32;
        worst = worst
            .max(((r.x_ref[0] - r.x_est[0]).powi(2) + (r.x_ref[1] - r.x_est[1]).powi(2)).sqrt());
    }
    eprintln!(
        "{clipped} cycles at the limit, largest error {:.4} mm",
        worst * 1e3
    );
    assert_eq!(rig.bridge.state(), SafetyState::Running, "{:?}", rig.events);
    assert!(clipped > 100, "{clipped} cycles at the limit");
    assert!(worst < 1.5e-3, "error up to {worst} m");
}

#[test]
fn a_stop_while_the_approach_is_checked_holds_the_pose_found() {
    use quartet_model::kinematics::Pose;
    // The motion 42.4 mm away: Running begins holding while its approach is checked
    // (≈ 500 cycles); a stop requested meanwhile ramps down with the reference still there,
    // the unchecked approach never begins.
    let p = |x: f64, y: f64, psi: f64| Pose::new(x, y, psi.to_radians());
    let traj =
        Trajectory::new(vec![(0.2, p(0.23, 0.23, 90.0)), (1.0, p(0.27, 0.23, 90.0))]).unwrap();
    let mut rig = Rig::with(DaemonConfig::default(), FaultPlan::default(), traj);
    rig.run_until(300, |r| r.bridge.state() == SafetyState::Running);
    let held = rig.bridge.last().x_ref;
    for _ in 0..50 {
        rig.cycle();
    }
    rig.bridge.request_stop();
    let mut seen_stopping = false;
    for _ in 0..2000 {
        rig.cycle();
        seen_stopping |= rig.bridge.state() == SafetyState::Stopping;
        assert_eq!(
            rig.bridge.last().x_ref,
            held,
            "the reference left the pose found"
        );
        if rig.bridge.state() == SafetyState::Stopped {
            break;
        }
    }
    assert!(seen_stopping, "{:?}", rig.events);
    assert_eq!(rig.bridge.state(), SafetyState::Stopped, "{:?}", rig.events);
    assert_eq!(rig.bridge.reason(), Reason::StopRequested);
}

#[test]
fn a_start_up_approach_beyond_a_limit_is_found_before_it_begins() {
    use quartet_model::kinematics::Pose;
    use quartet_record::state::ApproachLimit;
    // The motion of the test above, 42.4 mm from where the robot stands, with an approach
    // a hundred times faster: the shortest one planned, 0.2 s (peak acceleration 6 m/s²),
    // against a current limit of 1 A (holding needs a few mA). Checked 8 samples a cycle while the robot holds: safe-stop naming the drive,
    // the current and the time; the reference never left the pose held.
    let p = |x: f64, y: f64, psi: f64| Pose::new(x, y, psi.to_radians());
    let traj =
        Trajectory::new(vec![(0.2, p(0.23, 0.23, 90.0)), (1.0, p(0.27, 0.23, 90.0))]).unwrap();
    let mut cfg = DaemonConfig::default();
    cfg.approach.speed_mm_s = 2000.0;
    cfg.approach.turn_deg_s = 2000.0;
    cfg.safety.current_limit_a = 1.0;
    let limit_a = cfg.safety.current_limit_a;
    let mut rig = Rig::with(cfg, FaultPlan::default(), traj);
    rig.run_until(300, |r| r.bridge.state() == SafetyState::Running);
    let (k_run, _, started) = *rig.events.last().unwrap();
    let Reason::Approach {
        ms: approach_ms, ..
    } = started
    else {
        panic!("{:?}", rig.events)
    };
    assert_eq!(approach_ms, 200);
    let held = rig.bridge.last().x_ref;
    let mut moved = false;
    for _ in 0..30 {
        rig.cycle();
        moved |= rig.bridge.last().x_ref != held;
        if rig.bridge.state() == SafetyState::SafeStop {
            break;
        }
    }
    let (k_stop, to, why) = *rig.events.last().unwrap();
    assert_eq!(to, SafetyState::SafeStop, "{:?}", rig.events);
    assert!(!moved, "the reference left the pose held");
    let Reason::ApproachUnsafe {
        ms,
        limit: ApproachLimit::Current { drive },
        milli,
    } = why
    else {
        panic!("{why:?}")
    };
    assert!(
        (1..=4).contains(&drive) && milli as f64 * 1e-3 > limit_a,
        "{why:?}"
    );
    assert!(ms < approach_ms, "{ms} ms into a {approach_ms} ms approach");
    // Found in the cycle that checked its sample: 8 samples a cycle from Running's first.
    let cycle_of_sample = k_run + ms as u64 / quartet_runtime::bridge::PREFLIGHT_SAMPLES as u64;
    assert_eq!(k_stop, cycle_of_sample, "{why:?}");
    assert!(
        why.describe().starts_with(&format!(
            "the approach from the pose held needs {:.2} A of drive {drive}",
            milli as f64 * 1e-3
        )),
        "{}",
        why.describe()
    );
    assert!(commands_are_zero(rig.sent.last().unwrap()));
}

#[test]
fn a_held_daemon_follows_moves_holds_where_told_and_safe_stops_on_request() {
    use quartet_model::kinematics::Pose;
    use quartet_runtime::operator::command::Command;
    let p = |x: f64, y: f64, psi: f64| Pose::new(x, y, psi.to_radians());
    let mut rig = Rig::with(
        DaemonConfig::default(),
        FaultPlan::default(),
        Trajectory::hold_here(),
    );
    rig.run_until(300, |r| r.bridge.state() == SafetyState::Running);
    assert_eq!(
        rig.events.last().unwrap().2,
        Reason::Progress,
        "no approach to a hold"
    );
    // Holding where it stood: the reference does not move.
    let held = rig.bridge.last().x_est;
    for _ in 0..200 {
        rig.cycle();
    }
    let r = rig.bridge.last().x_ref;
    assert!(
        (0..3).all(|i| (r[i] - held[i]).abs() < 1e-4),
        "{r:?} vs {held:?}"
    );
    // A move: the replaced trajectory comes back in the command; an approach, then the motion.
    let square =
        Trajectory::new(vec![(0.1, p(0.21, 0.2, 80.0)), (0.5, p(0.23, 0.2, 80.0))]).unwrap();
    let mut cmd = Command::Move(Box::new(square));
    assert!(rig.bridge.operate(&mut cmd));
    let Command::Move(old) = cmd else {
        unreachable!()
    };
    assert!(
        old.is_here(),
        "the hold came back to be freed outside the loop"
    );
    let end = rig.bridge.trajectory().end_time();
    let approach = rig.bridge.trajectory().approach_s();
    assert!(
        approach > 0.5 && approach < 1.0,
        "{approach} s to cover 10 mm at 20 mm/s peak"
    );
    for _ in 0..(end * 1000.0) as u64 + 100 {
        rig.cycle();
    }
    let r = rig.bridge.last().x_ref;
    assert!(
        (r[0] - 0.23).abs() < 1e-12 && (r[1] - 0.2).abs() < 1e-12,
        "{r:?}"
    );
    let worst = rig.bridge.totals.err_max;
    assert!(worst < 1e-3, "{worst} m");
    // Hold mid-motion: from that cycle the reference stays where it was.
    let back = Trajectory::new(vec![(0.0, p(0.23, 0.2, 80.0)), (1.0, p(0.2, 0.2, 80.0))]).unwrap();
    assert!(rig.bridge.operate(&mut Command::Move(Box::new(back))));
    for _ in 0..500 {
        rig.cycle();
    }
    let mid = rig.bridge.last().x_ref;
    assert!(mid[0] > 0.2 && mid[0] < 0.23, "moving back: {mid:?}");
    assert!(rig
        .bridge
        .operate(&mut Command::Hold(Box::new(Trajectory::hold_here()))));
    rig.cycle();
    let at = rig.bridge.last().x_ref;
    for _ in 0..300 {
        rig.cycle();
    }
    assert_eq!(rig.bridge.last().x_ref, at, "held");
    assert!(
        (at[0] - mid[0]).abs() < 1e-4,
        "held where it was: {at:?} vs {mid:?}"
    );
    // Safe-stop on request: in the next cycle, named.
    assert!(rig.bridge.operate(&mut Command::SafeStop));
    rig.cycle();
    assert_eq!(rig.bridge.state(), SafetyState::SafeStop);
    assert_eq!(rig.bridge.reason(), Reason::OperatorSafeStop);
    assert_eq!(
        Reason::OperatorSafeStop.describe(),
        "safe-stop requested by the operator"
    );
    // Once stopping, requests are not taken.
    assert!(!rig
        .bridge
        .operate(&mut Command::Hold(Box::new(Trajectory::hold_here()))));
}

/// Switching the controller while holding (what `quartet ctl controller NAME` and
/// `projection on|off` hand the loop): the torque step at the switch, against the
/// cycle-to-cycle variation of the torques before it.
#[test]
fn switching_the_controller_while_holding_steps_the_torques_by_a_bounded_amount() {
    use nalgebra::{Vector3, Vector4};
    use quartet_control::Controller;
    use quartet_runtime::operator::command::Command;
    let desc = Description::default_robot();
    let cfg = DaemonConfig::default();
    let nominal = Robot::nominal(&desc);
    let mut rig = Rig::with(cfg.clone(), FaultPlan::default(), Trajectory::hold_here());
    rig.run_until(300, |r| r.bridge.state() == SafetyState::Running);
    let u = |rig: &Rig| Vector4::from(rig.bridge.last().u);
    let step_max = |a: Vector4<f64>, b: Vector4<f64>| (a - b).amax();
    for _ in 0..500 {
        rig.cycle();
    }
    let mut report = vec![];
    // Measured (and bounded here at about 1.5×): into a PSD or the absolute GPC the drive
    // torques continue (PSD: its sum channels take them over; absolute GPC: from a GPC the
    // two laws agree); into the incremental GPC from a PSD they step by 0.14 N m: its DEMUX
    // is minimum-norm, so the PSD's internal preload (I − P) u, which moves nothing, goes at
    // once, and its first increment answers the PSD's noisy h (0.25 N from cycle to cycle).
    for (kind, bound) in [
        (ControllerKind::Psd, 0.002f64),
        (ControllerKind::GpcIncremental, 0.2),
        (ControllerKind::Gpc, 0.002),
        (ControllerKind::PsdProjection, 0.002),
    ] {
        // The noise floor: the largest change from one cycle to the next while holding.
        let mut floor: f64 = 0.0;
        for _ in 0..200 {
            let before = u(&rig);
            rig.cycle();
            floor = floor.max(step_max(u(&rig), before));
        }
        let before = u(&rig);
        let c = Controller::new(kind, &cfg.control(), &nominal, cfg.period_s());
        let mut cmd = Command::Controller(Box::new(c), kind);
        assert!(rig.bridge.operate(&mut cmd));
        rig.cycle();
        let step = step_max(u(&rig), before);
        report.push(format!("{}: {step:.4} N m (floor {floor:.4})", kind.name()));
        assert!(
            step <= bound,
            "to {}: u steps by {step} N m (floor {floor})",
            kind.name()
        );
        // It holds on: the error stays small.
        for _ in 0..500 {
            rig.cycle();
            let r = rig.bridge.last();
            let e = ((r.x_ref[0] - r.x_est[0]).powi(2) + (r.x_ref[1] - r.x_est[1]).powi(2)).sqrt();
            assert!(e < 2e-4, "{}: error {e} m", kind.name());
        }
    }
    println!("torque steps at the switch: {}", report.join(", "));
    // The projection on a PSD (Fig. 8): A P = A, the generalized forces do not change
    // beyond their own noise from cycle to cycle (the PSD's h answers quantised encoders:
    // ~0.1 N), where a projection that moved h would move it by the sum channels' whole
    // unproductive part (N m of torque through A).
    let mut h_floor: f64 = 0.0;
    for _ in 0..200 {
        let before = Vector3::from(rig.bridge.last().h);
        rig.cycle();
        h_floor = h_floor.max((Vector3::from(rig.bridge.last().h) - before).amax());
    }
    let h0 = Vector3::from(rig.bridge.last().h);
    assert!(rig.bridge.operate(&mut Command::Projection(false)));
    rig.cycle();
    assert!(rig.bridge.operate(&mut Command::Projection(true)));
    rig.cycle();
    let h1 = Vector3::from(rig.bridge.last().h);
    println!(
        "projection toggled: h steps by {:.4} N (floor {h_floor:.4})",
        (h1 - h0).amax()
    );
    assert!(
        (h1 - h0).amax() <= 2.0 * h_floor,
        "{h0:?} → {h1:?} (floor {h_floor})"
    );
    assert_eq!(rig.bridge.state(), SafetyState::Running);
}

/// Fig. 8 on the live path: PSD without projection along Fig. 7 and into its hold, the
/// drives fighting; at 10 s the operator's `projection on` (the command the socket hands the
/// loop); 2 s later the unproductive torques are gone and the motion did not notice — as the
/// offline experiment shows it (tests/fixtures/f082af7/fig8.json: 1.79 N m at 10 s, 2.88 at
/// 15.8 s, 0.00017 two seconds after the switch). Not at 15.8 s as the paper: the emulated
/// drives model their winding's heating (I²t, 2 A continuous, τ = 10 s), and the fight trips
/// drive 1's protection at 14.6 s — the offline plant has no thermal model.
#[test]
fn projection_on_from_the_operator_reproduces_fig8_on_the_live_path() {
    use quartet_runtime::operator::command::Command;
    let cfg = DaemonConfig {
        controller: ControllerKind::Psd,
        ..DaemonConfig::default()
    };
    let mut rig = Rig::with(cfg, FaultPlan::default(), Trajectory::fig7());
    rig.run_until(300, |r| r.bridge.state() == SafetyState::Running);
    let norm = |v: [f64; 4]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    // The mean over the last 100 cycles (encoder quantisation makes single samples noisy).
    let mean_over = |rig: &mut Rig, n: usize, f: &dyn Fn(&quartet_record::CycleRecord) -> f64| {
        (0..n)
            .map(|_| {
                rig.cycle();
                f(rig.bridge.last())
            })
            .sum::<f64>()
            / n as f64
    };
    for _ in 0..9_899 {
        rig.cycle();
    }
    assert_eq!(rig.bridge.state(), SafetyState::Running, "{:?}", rig.events);
    let before = mean_over(&mut rig, 100, &|c| norm(c.unproductive));
    let torque_before = mean_over(&mut rig, 1, &|c| norm(c.u));
    let at = rig.bridge.last().x_est;
    assert!(rig.bridge.operate(&mut Command::Projection(true)));
    let mut bump: f64 = 0.0;
    for _ in 0..1_900 {
        rig.cycle();
        let x = rig.bridge.last().x_est;
        bump = bump.max(((x[0] - at[0]).powi(2) + (x[1] - at[1]).powi(2)).sqrt());
    }
    let after = mean_over(&mut rig, 100, &|c| norm(c.unproductive));
    let torque_after = mean_over(&mut rig, 100, &|c| norm(c.u));
    println!(
        "unproductive {before:.4} -> {after:.6} N m, torque {torque_before:.3} -> {torque_after:.3} N m, bump {:.4} mm",
        bump * 1e3
    );
    assert!(before > 1.0, "the drives fight before: {before} N m");
    assert!(after < 1e-3 * before, "{before} -> {after} N m");
    assert!(
        torque_after < 0.2 * torque_before,
        "{torque_before} -> {torque_after}"
    );
    assert!(bump < 1e-4, "the motion noticed: {bump} m");
    assert_eq!(rig.bridge.state(), SafetyState::Running);
}

/// Fig. 7 at 1.5× its speed with the drives limited to 0.6 A (the limits experiment's
/// case), constrained GPC, with or without `[time_scaling]`: (RMS and largest error
/// against the reference followed (m), largest commanded current (A), path lag at the end
/// (s), the reference's pose at the end).
fn limited_fast_fig7(time_scaling: bool) -> (f64, f64, f64, f64, Pose) {
    let mut cfg = DaemonConfig {
        controller: ControllerKind::GpcConstrained,
        ..DaemonConfig::default()
    };
    cfg.safety.current_limit_a = 0.6;
    cfg.time_scaling.enabled = time_scaling;
    let traj = Trajectory::fig7_faster(1.5);
    let mut rig = Rig::with(cfg, FaultPlan::default(), traj);
    rig.run_until(300, |r| r.bridge.state() == SafetyState::Running);
    let (mut sq, mut worst, mut peak, mut n) = (0.0, 0.0f64, 0.0f64, 0);
    for _ in 0..4000 {
        rig.cycle();
        let r = rig.bridge.last();
        let e = ((r.x_ref[0] - r.x_est[0]).powi(2) + (r.x_ref[1] - r.x_est[1]).powi(2)).sqrt();
        sq += e * e;
        n += 1;
        worst = worst.max(e);
        peak = peak.max(r.i_cmd.iter().fold(0.0, |m, i| m.max(i.abs())));
    }
    assert_eq!(rig.bridge.state(), SafetyState::Running, "{:?}", rig.events);
    let r = rig.bridge.last();
    (
        (sq / n as f64).sqrt(),
        worst,
        peak,
        r.path_lag_s,
        Pose::new(r.x_ref[0], r.x_ref[1], r.x_ref[2]),
    )
}

#[test]
fn time_scaling_slows_the_reference_where_the_drives_fall_short() {
    let (rms0, max0, peak0, lag0, _) = limited_fast_fig7(false);
    let (rms, max, peak, lag, end) = limited_fast_fig7(true);
    eprintln!(
        "on time: RMS {:.4} mm, max {:.4} mm; time-scaled: RMS {:.4} mm, max {:.4} mm, lag {:.1} ms",
        rms0 * 1e3,
        max0 * 1e3,
        rms * 1e3,
        max * 1e3,
        lag * 1e3
    );
    // Within the limit either way; the scaled reference is followed at less than half the
    // error, a few ms of time given up, and the motion still ends where it should.
    assert!(peak0 <= 0.6 && peak <= 0.6, "{peak0} {peak} A");
    assert!(
        peak > 0.6 - 1e-9,
        "the limit is reached ({peak} A): the test exercises it"
    );
    assert_eq!(lag0, 0.0);
    assert!(rms < 0.5 * rms0, "RMS {rms} against {rms0} m");
    assert!(max < 0.5 * max0, "max {max} against {max0} m");
    assert!(lag > 1e-3 && lag < 0.05, "lag {lag} s");
    let traj_end = Trajectory::fig7().sample(100.0).x;
    assert!((end - traj_end).norm() < 1e-12, "{end:?}");
}

#[test]
fn a_motion_the_drives_cannot_follow_even_slowed_safe_stops_at_the_path_lag_limit() {
    // Fig. 7 at 1.5× with the drives limited to 0.3 A (half of what they need): time scaling
    // slows the reference, which still falls behind; at 20 ms behind (before the tracking
    // error's 10 mm, reached in cycle 670 with a 0.1 s limit), safe-stop naming it, with
    // the currents zero from that cycle on.
    let mut cfg = DaemonConfig {
        controller: ControllerKind::GpcConstrained,
        ..DaemonConfig::default()
    };
    cfg.safety.current_limit_a = 0.3;
    cfg.safety.max_path_lag_s = 0.02;
    cfg.time_scaling.enabled = true;
    let mut rig = Rig::with(cfg, FaultPlan::default(), Trajectory::fig7_faster(1.5));
    rig.run_until(300, |r| r.bridge.state() == SafetyState::Running);
    rig.run_until(4000, |r| r.bridge.state() != SafetyState::Running);
    let (k, to, why) = *rig.events.last().unwrap();
    eprintln!("cycle {k}: {to:?} {why:?}");
    let Reason::PathLag { ms } = rig.bridge.reason() else {
        panic!("{:?}", rig.events)
    };
    assert!((20..=21).contains(&ms), "{ms} ms");
    assert!(
        rig.bridge
            .reason()
            .describe()
            .contains(&format!("{ms} ms behind")),
        "{}",
        rig.bridge.reason().describe()
    );
    let r = rig.bridge.last();
    assert_eq!(r.i_cmd, [0.0; 4], "zero current in the cycle it stops");
    // The reference of that cycle was within the limit; the cycle's advance passed it.
    assert!(
        r.path_lag_s > 0.019 && r.path_lag_s <= 0.02,
        "{}",
        r.path_lag_s
    );
}
