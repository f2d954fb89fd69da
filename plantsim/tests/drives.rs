//! The emulated drives as a controller sees them: protocol, watchdog, rejection of bad
//! frames, every injected fault observed on the bus, determinism, physics end to end.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use nalgebra::Vector4;
use quartet_can::transport::embedded::{EmbeddedBus, EmbeddedNode};
use quartet_can::transport::{Bus, Received};
use quartet_dbc::e2e::AliveCounter;
use quartet_dbc::{
    decode, CanFrame, CurrentCommand, CurrentEnable, DriveControl, DriveState, FaultCode, Message,
    Request,
};
use quartet_model::integrate::advance;
use quartet_model::Description;
use quartet_plantsim::faults::FaultPlan;
use quartet_plantsim::{run, Mode, PlantConfig, PlantCore, Stop, Timing};

/// A minimal controller: builds command and control frames with proper counters and CRCs.
struct TestNode {
    cmd: AliveCounter,
    ctl: AliveCounter,
}

impl TestNode {
    fn new() -> Self {
        TestNode {
            cmd: AliveCounter::default(),
            ctl: AliveCounter::default(),
        }
    }

    fn command(&mut self, currents: [f64; 4]) -> CanFrame {
        let mut c = CurrentCommand::new();
        for (i, a) in currents.iter().enumerate() {
            let n = i as u8 + 1;
            c.set_current_setpoint_a(n, *a)
                .unwrap()
                .set_current_enable(n, CurrentEnable::ApplySetpoint)
                .unwrap();
        }
        c.seal(self.cmd.next_value())
    }

    fn control(&mut self, node: u8, r: Request) -> CanFrame {
        let mut c = DriveControl::new();
        c.set_target_node(node).unwrap().set_request(r);
        c.seal(self.ctl.next_value())
    }
}

fn core_with(plan: FaultPlan) -> PlantCore {
    PlantCore::new(&Description::default_robot(), PlantConfig::default(), plan).unwrap()
}

/// Lockstep by hand: handle a frame, collect what the drives send, advance one period on SYNC.
fn exchange(core: &mut PlantCore, f: &CanFrame) -> Vec<CanFrame> {
    let mut out = Vec::new();
    let sync = core.handle(f).unwrap();
    core.take_due(f64::INFINITY, &mut out);
    if sync {
        core.advance_to(core.time() + 1e-3).unwrap();
        core.take_due(f64::INFINITY, &mut out);
    }
    out
}

fn feedback_of(frames: &[CanFrame]) -> Vec<quartet_dbc::DriveFeedback> {
    frames
        .iter()
        .filter_map(|f| match decode(f.id() as u16, f.data()) {
            Ok(Message::DriveFeedback(fb)) => Some(fb),
            _ => None,
        })
        .collect()
}

/// Counts as the receiver reads them: sign-extended 20-bit value.
fn signed_counts(raw: u32) -> i64 {
    let r = raw as i64;
    if r >= 1 << 19 {
        r - (1 << 20)
    } else {
        r
    }
}

#[test]
fn enable_handshake_and_feedback_for_every_command() {
    let mut core = core_with(FaultPlan::default());
    let mut node = TestNode::new();
    let out = exchange(&mut core, &node.control(0, Request::Enable));
    // A heartbeat from each drive confirms the state change.
    let states: Vec<_> = out
        .iter()
        .filter_map(|f| match decode(f.id() as u16, f.data()) {
            Ok(Message::DriveHeartbeat(h)) => Some((h.node(), h.drive_state())),
            _ => None,
        })
        .collect();
    assert_eq!(
        states,
        [
            (1, DriveState::Enabled),
            (2, DriveState::Enabled),
            (3, DriveState::Enabled),
            (4, DriveState::Enabled)
        ]
    );
    for k in 0..50 {
        let fb = feedback_of(&exchange(&mut core, &node.command([0.0; 4])));
        assert_eq!(
            fb.iter().map(|f| f.node()).collect::<Vec<_>>(),
            [1, 2, 3, 4],
            "cycle {k}: one answer per drive, in ID order"
        );
        assert!(fb
            .iter()
            .all(|f| f.status_enabled() && !f.status_fault() && f.crc_ok()));
        assert!(fb.iter().all(|f| f.alive_counter() == (k % 16) as u8));
    }
}

#[test]
fn encoder_counts_are_the_floor_of_the_measured_angle_wrapped_to_20_bits() {
    let mut core = core_with(FaultPlan::default());
    let mut node = TestNode::new();
    let fb = feedback_of(&exchange(&mut core, &node.command([0.0; 4])));
    let robot = core.robot().clone();
    let q = robot.measured_drive_angles(&core.mechanism().x).unwrap();
    let cpr = 2000.0;
    for f in &fb {
        let i = f.node() as usize - 1;
        let expect =
            (q[i] * robot.drive.gear_ratio * cpr / (2.0 * std::f64::consts::PI)).floor() as i64;
        assert_eq!(
            signed_counts(f.encoder_counts()),
            expect,
            "drive {}",
            f.node()
        );
    }
    // Leg 3 points below its base (q1 < 0): its count is negative and wraps to the top of
    // the 20-bit range, from which the receiver gets it back.
    let f3 = fb.iter().find(|f| f.node() == 3).unwrap();
    assert!(
        f3.encoder_counts() > 1 << 19,
        "negative count wrapped: {}",
        f3.encoder_counts()
    );
    let mut u = quartet_dbc::unwrap::Unwrapper::new(20);
    let first = signed_counts(f3.encoder_counts());
    assert!(first < 0);
    assert_eq!(u.update(f3.encoder_counts() as u64) - (1 << 20), first);
}

#[test]
fn watchdog_trips_20_ms_after_the_last_valid_command() {
    let mut core = core_with(FaultPlan::default());
    let mut node = TestNode::new();
    exchange(&mut core, &node.control(0, Request::Enable));
    for _ in 0..30 {
        exchange(&mut core, &node.command([0.5, -0.5, 0.5, -0.5]));
    }
    let t_last = core.time() - 1e-3; // the last valid command arrived one period ago
                                     // From now on only corrupted commands: they tick lockstep time but do not feed the
                                     // watchdog.
    let mut emergencies = vec![];
    let mut statuses = vec![];
    for _ in 0..40 {
        let good = node.command([0.5, -0.5, 0.5, -0.5]);
        let mut d = good.data().to_vec();
        d[7] ^= 0xFF;
        let out = exchange(&mut core, &CanFrame::new(0x100, &d).unwrap());
        for f in &out {
            if let Ok(Message::DriveEmergency(e)) = decode(f.id() as u16, f.data()) {
                emergencies.push((e.node(), e.fault_code()));
            }
        }
        statuses.push(core.drive_state(1));
    }
    assert_eq!(
        emergencies,
        [
            (1, FaultCode::CommandWatchdog),
            (2, FaultCode::CommandWatchdog),
            (3, FaultCode::CommandWatchdog),
            (4, FaultCode::CommandWatchdog)
        ]
    );
    for e in &core.stats().faults {
        let dt = e.t - t_last;
        assert!(
            (dt - 0.020).abs() <= 0.001,
            "drive {} tripped {dt} s after the last valid command",
            e.drive
        );
        assert_eq!(e.code, FaultCode::CommandWatchdog);
    }
    assert_eq!(core.stats().crc_rejected, [40; 4]);
    assert!(statuses.last() == Some(&DriveState::Fault));
    // Currents decay to zero; stays in Fault until cleared, then can be enabled again.
    for n in 1..=4 {
        assert!(
            core.current(n).abs() < 1e-3,
            "drive {n} current {}",
            core.current(n)
        );
    }
    exchange(&mut core, &node.control(0, Request::Enable));
    assert_eq!(
        core.drive_state(2),
        DriveState::Fault,
        "Enable does not clear a fault"
    );
    exchange(&mut core, &node.control(0, Request::ClearFault));
    assert_eq!(core.drive_state(2), DriveState::Disabled);
    exchange(&mut core, &node.control(0, Request::Enable));
    assert_eq!(core.drive_state(2), DriveState::Enabled);
    let fb = feedback_of(&exchange(&mut core, &node.command([0.0; 4])));
    assert!(fb
        .iter()
        .all(|f| f.status_enabled() && !f.status_watchdog()));
}

#[test]
fn bad_crc_and_stale_counters_are_ignored_and_counted() {
    let mut core = core_with(FaultPlan::default());
    let mut node = TestNode::new();
    exchange(&mut core, &node.control(0, Request::Enable));
    let good = node.command([1.0, 1.0, 1.0, 1.0]);
    assert_eq!(feedback_of(&exchange(&mut core, &good)).len(), 4);
    // The same frame again (repeated counter): ignored, no answer, counted.
    assert!(feedback_of(&exchange(&mut core, &good)).is_empty());
    // An old counter value: ignored.
    let mut stale = CurrentCommand::new();
    stale
        .set_current_setpoint_a(1, 3.0)
        .unwrap()
        .set_current_enable(1, CurrentEnable::ApplySetpoint)
        .unwrap();
    let c = (node.cmd.peek() + 16 - 6) % 16;
    assert!(feedback_of(&exchange(&mut core, &stale.seal(c))).is_empty());
    // A bad CRC: ignored.
    let mut d = node.command([2.0; 4]).data().to_vec();
    d[0] ^= 1;
    assert!(feedback_of(&exchange(&mut core, &CanFrame::new(0x100, &d).unwrap())).is_empty());
    assert_eq!(core.stats().counter_rejected, [2; 4]);
    assert_eq!(core.stats().crc_rejected, [1; 4]);
    // The valid setpoint (1 A) is still the one in force.
    for _ in 0..5 {
        core.advance_to(core.time() + 1e-3).unwrap();
    }
    assert!(
        (core.current(1) - 1.0).abs() < 0.1,
        "current {}",
        core.current(1)
    );
    // Frames of unknown identifiers, wrong length, extended IDs: ignored and counted.
    let before = core.stats().foreign;
    for f in [
        CanFrame::new(0x123, &[1, 2]).unwrap(),
        CanFrame::new(0x100, &[0; 3]).unwrap(),
        CanFrame::new_extended(0x100, &[0; 8]).unwrap(),
    ] {
        assert!(exchange(&mut core, &f).is_empty());
    }
    assert_eq!(core.stats().foreign - before, 3);
}

/// Commanded current → joint torque → motion: compare the encoder counts after 100 ms with
/// an independent integration of the mechanism under the ideal torque Kt·n·η·i.
#[test]
fn counts_move_in_the_right_direction_at_the_right_rate() {
    let desc = Description::default_robot();
    let mut core = core_with(FaultPlan::default());
    let mut node = TestNode::new();
    exchange(&mut core, &node.control(0, Request::Enable));
    let robot = core.robot().clone();
    let start = core.mechanism().x;
    // Currents for a diagonal push h = (6 N, 6 N, 0), which turns every drive.
    let kt =
        desc.drives.torque_constant_nm_per_a * desc.drives.gear_ratio * desc.drives.gear_efficiency;
    let a = robot
        .jacobian(&robot.inverse_kinematics(&start).unwrap())
        .unwrap()
        .input_matrix();
    let u_push = a.transpose()
        * (a * a.transpose()).try_inverse().unwrap()
        * nalgebra::Vector3::new(6.0, 6.0, 0.0);
    let currents: [f64; 4] = std::array::from_fn(|i| u_push[i] / kt);
    let mut ideal = *core.mechanism();
    let u = Vector4::from_fn(|i, _| currents[i] * kt);
    let first = feedback_of(&exchange(&mut core, &node.command(currents)));
    let cycles = 100;
    for _ in 0..cycles {
        exchange(&mut core, &node.command(currents));
        ideal = advance(&robot, &ideal, &u, 1e-3, 4).unwrap();
    }
    let last = feedback_of(&exchange(&mut core, &node.command(currents)));
    let per_rad = desc.drives.gear_ratio * 2000.0 / (2.0 * std::f64::consts::PI);
    let (qs, qi) = (
        robot.drive_angles(&start).unwrap(),
        robot.drive_angles(&ideal.x).unwrap(),
    );
    for (a, b) in first.iter().zip(&last) {
        let i = a.node() as usize - 1;
        let moved = signed_counts(b.encoder_counts()) - signed_counts(a.encoder_counts());
        let expect = (qi[i] - qs[i]) * per_rad;
        assert!(
            expect.abs() > 200.0,
            "drive {} should move many counts ({expect})",
            a.node()
        );
        assert_eq!(
            moved.signum() as f64,
            expect.signum(),
            "drive {} direction",
            a.node()
        );
        // The drive lags the ideal torque by its current loop (τ ≈ 0.5 ms of 100 ms).
        let rel = (moved as f64 - expect).abs() / expect.abs();
        assert!(
            rel < 0.05,
            "drive {}: {moved} counts, ideal torque predicts {expect:.0} ({:.1} %)",
            a.node(),
            rel * 100.0
        );
    }
}

/// The plant in lockstep on the embedded bus, in its own thread; the test plays the
/// controller on another node.
struct OnBus {
    me: EmbeddedNode,
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<(PlantCore, Timing)>>,
}

impl OnBus {
    fn start(plan: FaultPlan, seed: u64, mode: Mode) -> Self {
        let bus = EmbeddedBus::new(1 << 16);
        let me = bus.node("test");
        let mut plant_node = bus.node("plant");
        let stop = Arc::new(AtomicBool::new(false));
        let s2 = stop.clone();
        let cfg = PlantConfig {
            seed,
            ..PlantConfig::default()
        };
        let mut core = PlantCore::new(&Description::default_robot(), cfg, plan).unwrap();
        let handle = std::thread::spawn(move || {
            let mut timing = Timing::new();
            run(
                &mut core,
                &mut plant_node,
                mode,
                Stop {
                    flag: &s2,
                    after_s: None,
                },
                None,
                &mut timing,
            )
            .unwrap();
            (core, timing)
        });
        OnBus {
            me,
            stop,
            handle: Some(handle),
        }
    }

    /// Sends `f`, then collects what arrives until `quiet` passes without a frame.
    fn send(&mut self, f: &CanFrame, quiet: Duration) -> Vec<(CanFrame, u64)> {
        self.me.send(f).unwrap();
        self.collect(quiet)
    }

    fn collect(&mut self, quiet: Duration) -> Vec<(CanFrame, u64)> {
        let mut got = vec![];
        while let Some(r) = self.me.recv(quiet).unwrap() {
            if let Received::Frame(rx) = r {
                got.push((rx.frame, rx.timestamp.monotonic_ns));
            }
        }
        got
    }

    fn finish(mut self) -> (PlantCore, Timing) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.handle.take().unwrap().join().unwrap()
    }
}

/// Runs `cycles` commands in lockstep on the bus; returns every frame the test node saw.
fn lockstep_session(
    plan: FaultPlan,
    seed: u64,
    cycles: usize,
    currents: [f64; 4],
) -> (Vec<CanFrame>, PlantCore) {
    let (seen, core) = lockstep_session_paced(plan, seed, cycles, currents, Duration::ZERO);
    (seen.into_iter().map(|(f, _)| f).collect(), core)
}

/// As `lockstep_session`, the plant pacing its periods at `pace`; every frame with the time
/// it reached the bus (ns).
fn lockstep_session_paced(
    plan: FaultPlan,
    seed: u64,
    cycles: usize,
    currents: [f64; 4],
    pace: Duration,
) -> (Vec<(CanFrame, u64)>, PlantCore) {
    let mode = Mode::Lockstep {
        idle_tick: None,
        pace,
    };
    let mut bus = OnBus::start(plan, seed, mode);
    let mut node = TestNode::new();
    let mut seen = bus.collect(Duration::from_millis(50));
    seen.extend(bus.send(&node.control(0, Request::Enable), Duration::from_millis(5)));
    for _ in 0..cycles {
        seen.extend(bus.send(&node.command(currents), Duration::from_millis(2) + pace));
    }
    seen.extend(bus.collect(Duration::from_millis(50)));
    let (core, timing) = bus.finish();
    assert!(
        timing.emit_lateness.is_empty(),
        "lockstep time is simulated: nothing is late"
    );
    (seen, core)
}

#[test]
fn a_paced_lockstep_sends_the_same_frames_no_sooner_than_its_pace() {
    let pace = Duration::from_millis(3);
    let (fast, _) = lockstep_session(FaultPlan::default(), 7, 40, [0.2, -0.1, 0.1, 0.0]);
    let (paced, _) =
        lockstep_session_paced(FaultPlan::default(), 7, 40, [0.2, -0.1, 0.1, 0.0], pace);
    let frames: Vec<CanFrame> = paced.iter().map(|(f, _)| *f).collect();
    assert_eq!(frames, fast, "pacing changes when, never what");
    // Drive 1's feedback, one a period: each period began ≥ `pace` after the last (the
    // frame goes out a simulation step later, well under a millisecond).
    let t: Vec<u64> = paced
        .iter()
        .filter(|(f, _)| f.std_id() == Some(0x181))
        .map(|(_, t)| *t)
        .collect();
    assert_eq!(t.len(), 40);
    let min = t.windows(2).map(|w| w[1] - w[0]).min().unwrap();
    assert!(
        min >= 2_000_000,
        "feedback 0x181 only {min} ns after the last"
    );
    let span = t[39] - t[0];
    assert!(
        span >= 39 * 3_000_000 - 1_000_000,
        "40 periods in {span} ns"
    );
}

#[test]
fn lockstep_runs_with_the_same_seed_are_identical_frame_by_frame() {
    let plan = FaultPlan {
        drop_tx: 0.05,
        duplicate: 0.02,
        corrupt_crc: 0.02,
        ..FaultPlan::default()
    };
    let (a, _) = lockstep_session(plan.clone(), 42, 300, [0.3, -0.2, 0.1, 0.0]);
    let (b, _) = lockstep_session(plan.clone(), 42, 300, [0.3, -0.2, 0.1, 0.0]);
    let (c, _) = lockstep_session(plan, 43, 300, [0.3, -0.2, 0.1, 0.0]);
    assert!(a.len() > 1000);
    assert_eq!(a, b, "same seed, same bytes");
    assert_ne!(a, c, "another seed, other noise and faults");
}

fn count_feedback(frames: &[CanFrame], node: u8) -> usize {
    frames
        .iter()
        .filter(|f| f.id() == 0x180 + node as u32)
        .count()
}

#[test]
fn every_injected_fault_is_observed_on_the_bus() {
    let cycles = 400;
    // Drops, duplicates and corrupted CRCs from the drives.
    let plan = FaultPlan {
        drop_tx_per_drive: Some([0.0, 0.1, 0.0, 0.0]),
        duplicate: 0.05,
        corrupt_crc: 0.05,
        ..FaultPlan::default()
    };
    let (frames, core) = lockstep_session(plan, 7, cycles, [0.0; 4]);
    let inj = core.injected().clone();
    let fb1 = count_feedback(&frames, 1);
    let fb2 = count_feedback(&frames, 2);
    assert!(inj.dropped_tx[1] > 10 && inj.dropped_tx[0] == 0);
    assert!(fb2 < fb1, "drive 2 loses frames: {fb2} vs {fb1}");
    let is_bad = |f: &CanFrame| {
        matches!(
            decode(f.id() as u16, f.data()),
            Err(quartet_dbc::DecodeError::BadCrc { .. })
        )
    };
    let bad_crc = frames.iter().filter(|f| is_bad(f)).count();
    let bad_dups = frames
        .windows(2)
        .filter(|w| w[0] == w[1] && is_bad(&w[0]))
        .count();
    assert_eq!(
        (bad_crc - bad_dups) as u64,
        inj.corrupted,
        "every corrupted frame fails its CRC"
    );
    assert!(inj.corrupted > 10 && inj.duplicated > 10);
    let dups = frames.windows(2).filter(|w| w[0] == w[1]).count();
    assert!(
        dups as u64 >= inj.duplicated,
        "{dups} back-to-back copies for {} duplicates",
        inj.duplicated
    );

    // Frames to the drives lost: drive 3 misses commands and does not answer them.
    let plan = FaultPlan {
        drop_rx_per_drive: Some([0.0, 0.0, 0.2, 0.0]),
        ..FaultPlan::default()
    };
    let (frames, core) = lockstep_session(plan, 8, cycles, [0.0; 4]);
    let dropped = core.injected().dropped_rx[2];
    let enable_dropped = (core.drive_state(3) != DriveState::Enabled) as u64;
    assert!(dropped > 40);
    assert_eq!(count_feedback(&frames, 1), cycles);
    assert_eq!(count_feedback(&frames, 3) as u64, core.stats().commands[2]);
    assert_eq!(
        cycles as u64 - core.stats().commands[2] + enable_dropped,
        dropped,
        "every lost command is a missing answer"
    );

    // Stuck encoder, glitch, drive fault, bus silence, in simulated time.
    let plan = FaultPlan::parse(
        "[[stuck_encoder]]\ndrive = 1\nfrom_s = 0.10\nto_s = 0.20\n\
         [[encoder_glitch]]\ndrive = 2\nat_s = 0.25\ncounts = 77\n\
         [[drive_fault]]\ndrive = 4\nat_s = 0.30\ncode = \"EncoderFault\"\n\
         [[bus_silence]]\nfrom_s = 0.35\nduration_s = 0.01\n",
    )
    .unwrap();
    let mut core = core_with(plan);
    let mut node = TestNode::new();
    exchange(&mut core, &node.control(0, Request::Enable));
    let mut log: Vec<(f64, Vec<CanFrame>)> = vec![];
    for _ in 0..380 {
        let t = core.time();
        log.push((t, exchange(&mut core, &node.command([0.6, 0.6, -0.6, 0.3]))));
    }
    let counts = |node: u8, t0: f64, t1: f64| -> Vec<i64> {
        log.iter()
            .filter(|(t, _)| *t >= t0 && *t < t1)
            .flat_map(|(_, fs)| feedback_of(fs))
            .filter(|f| f.node() == node)
            .map(|f| signed_counts(f.encoder_counts()))
            .collect()
    };
    let stuck = counts(1, 0.10, 0.20);
    assert!(
        stuck.len() > 90 && stuck.iter().all(|c| *c == stuck[0]),
        "drive 1 encoder stuck"
    );
    let moving = counts(1, 0.20, 0.25);
    assert!(
        moving.first() != moving.last(),
        "counts again after the window"
    );
    let d2 = counts(2, 0.24, 0.26);
    let jumps: Vec<i64> = d2.windows(2).map(|w| w[1] - w[0]).collect();
    let typical = jumps.iter().map(|j| j.abs()).min().unwrap();
    assert!(
        jumps.iter().any(|j| (j - 77).abs() <= typical + 5),
        "a jump of 77 counts in {jumps:?}"
    );
    let fault = core
        .stats()
        .faults
        .iter()
        .find(|e| e.drive == 4)
        .copied()
        .unwrap();
    assert_eq!(fault.code, FaultCode::EncoderFault);
    assert!(fault.injected && (fault.t - 0.30).abs() < 1e-3);
    let em: Vec<_> = log
        .iter()
        .flat_map(|(t, fs)| fs.iter().map(move |f| (*t, *f)))
        .filter(|(_, f)| f.id() == 0x084)
        .collect();
    assert_eq!(em.len(), 1, "one emergency frame from drive 4");
    let silent: usize = log
        .iter()
        .filter(|(t, _)| *t >= 0.35 && *t < 0.36)
        .map(|(_, fs)| fs.len())
        .sum();
    let before: usize = log
        .iter()
        .filter(|(t, _)| *t >= 0.34 && *t < 0.35)
        .map(|(_, fs)| fs.len())
        .sum();
    assert_eq!(silent, 0, "nothing crosses the bus during the silence");
    assert!(before >= 30);
    assert!(core.injected().silenced >= 10);
    // 10 ms of silence is below the 20 ms watchdog: the other drives stay enabled.
    assert_eq!(core.drive_state(1), DriveState::Enabled);
}

#[test]
fn realtime_replies_follow_processing_delay_latency_and_arbitration() {
    realtime_replies(Duration::ZERO);
}

#[test]
fn realtime_replies_when_polling_are_never_early() {
    // Polling the last 300 µs before a frame falls due changes when the drives wake, never
    // when they answer.
    realtime_replies(Duration::from_micros(300));
}

fn realtime_replies(spin: Duration) {
    let plan = FaultPlan {
        extra_latency_us: 300.0,
        jitter_us: 100.0,
        ..FaultPlan::default()
    };
    let mut bus = OnBus::start(plan, 3, Mode::Realtime { spin });
    let mut node = TestNode::new();
    bus.collect(Duration::from_millis(30));
    bus.send(&node.control(0, Request::Enable), Duration::from_millis(5));
    let mut delays = vec![];
    for _ in 0..50 {
        let t_send = quartet_rt::clock::monotonic_ns();
        let got = bus.send(&node.command([0.0; 4]), Duration::from_millis(3));
        let fb: Vec<_> = got
            .iter()
            .filter(|(f, _)| (0x181..=0x184).contains(&f.id()))
            .collect();
        if fb.len() == 4 {
            assert!(
                fb.windows(2).all(|w| w[0].0.id() < w[1].0.id()),
                "arbitration order"
            );
            delays.push((fb[0].1 - t_send) as f64 * 1e-6);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let (core, timing) = bus.finish();
    assert!(delays.len() >= 40, "{} complete answers", delays.len());
    // One lateness sample per batch the drives sent on the wall clock: no more than the
    // frames, at least one per answered command (the next is sent after its answers came).
    // Each drive's answer falls due at its own time, but a drives' thread woken late sends
    // whatever is due in one batch (seen on a loaded machine: 147 batches for 216 frames).
    let batches = timing.emit_lateness.len();
    assert!(
        batches >= delays.len() as u64 && batches <= core.stats().frames_tx,
        "{batches} batches for {} frames and {} answered commands",
        core.stats().frames_tx,
        delays.len()
    );
    delays.sort_by(f64::total_cmp);
    let median = delays[delays.len() / 2];
    // 100 µs processing + 300..400 µs injected latency + one 6-byte frame on the bus.
    assert!(median >= 0.40, "median reply after {median:.3} ms");
    assert!(
        delays[0] >= 0.39,
        "no reply before processing delay and latency: {:.3} ms",
        delays[0]
    );
}

#[test]
fn an_external_drive_gets_sensor_frames_instead_of_its_own() {
    // Drive 4's electronics are another node: the plant sends its sensor readings, equal to
    // what its own feedback would have said, and none of its frames.
    let ext = PlantConfig {
        external_drive: Some(4),
        ..PlantConfig::default()
    };
    let desc = Description::default_robot();
    let mut a = core_with(FaultPlan::default());
    let mut b = PlantCore::new(&desc, ext, FaultPlan::default()).unwrap();
    let (mut na, mut nb) = (TestNode::new(), TestNode::new());
    let mut out = Vec::new();
    b.power_up();
    b.take_due(f64::INFINITY, &mut out);
    assert_eq!(
        out.iter().map(|f| f.id()).collect::<Vec<_>>(),
        [0x701, 0x702, 0x703],
        "no heartbeat of drive 4"
    );
    a.power_up();
    exchange(&mut a, &na.control(0, Request::Enable));
    exchange(&mut b, &nb.control(0, Request::Enable));
    for k in 0..50 {
        let i = 0.2 * (k as f64 * 0.1).sin();
        let fa = exchange(&mut a, &na.command([i, -i, i, 0.3]));
        let fb = exchange(&mut b, &nb.command([i, -i, i, 0.3]));
        assert!(fb
            .iter()
            .all(|f| f.id() != 0x184 && f.id() != 0x704 && f.id() != 0x084));
        let own = feedback_of(&fa)
            .into_iter()
            .find(|f| f.node() == 4)
            .unwrap();
        let sensor = fb.iter().find(|f| f.id() == 0x7F4).expect("a sensor frame");
        let d = sensor.data();
        let counts = u32::from_le_bytes(d[..4].try_into().unwrap());
        let code = i16::from_le_bytes(d[4..6].try_into().unwrap());
        assert_eq!(counts, own.encoder_counts(), "cycle {k}");
        assert!(
            (code as f64 * 0.005 - own.motor_current_a()).abs() < 1e-12,
            "cycle {k}: {code} vs {}",
            own.motor_current_a()
        );
        // The other three drives answer exactly as before.
        let others = |v: &[CanFrame]| {
            v.iter()
                .filter(|f| (0x181..=0x183).contains(&f.id()))
                .copied()
                .collect::<Vec<_>>()
        };
        assert_eq!(others(&fa), others(&fb), "cycle {k}");
    }
}

#[test]
fn ground_truth_is_kept_only_for_a_log_and_bounded() {
    // Without a truth log nothing accumulates (an hour would be 600 MB); with one, a sample
    // per period until drained, at most TRUTH_LIMIT.
    let mut core = core_with(FaultPlan::default());
    core.power_up();
    core.advance_to(0.5).unwrap();
    let mut got = Vec::new();
    core.drain_truth(&mut got);
    assert!(got.is_empty(), "{} samples kept for nobody", got.len());
    core.keep_truth(true);
    core.advance_to(1.0).unwrap();
    core.drain_truth(&mut got);
    assert!(
        (499..=501).contains(&got.len()),
        "{} samples in 0.5 s",
        got.len()
    );
    got.clear();
    let limit = quartet_plantsim::core::TRUTH_LIMIT;
    core.advance_to(1.0 + (limit as f64 + 100.0) * 1e-3)
        .unwrap();
    core.drain_truth(&mut got);
    assert_eq!(got.len(), limit);
    assert!(
        (99..=101).contains(&core.truth_dropped()),
        "{}",
        core.truth_dropped()
    );
}
