//! The real-time path does not allocate: a counting global allocator around many steps of
//! every controller, the estimator, the GPC solvers and the plant integrator.

mod common;

use nalgebra::Vector4;
use quartet_control::config::GpcSolver;
use quartet_control::estimator::Estimator;
use quartet_control::{ControlConfig, ControlInput, ControlOutput, Controller, ControllerKind};
use quartet_model::integrate::{advance, MechState};
use quartet_model::kinematics::Pose;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};
use quartet_testkit::alloc::{allocations, allocations_and_frees, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The emulated drives take what the bridge sent and answer, in lockstep (one period per
/// command); outside the counted region.
fn answer(
    plant: &mut quartet_plantsim::PlantCore,
    drives: &mut quartet_can::transport::embedded::EmbeddedNode,
    out: &mut Vec<quartet_dbc::CanFrame>,
) {
    use quartet_can::transport::{Bus, Received};
    while let Some(Received::Frame(rx)) = drives.recv(std::time::Duration::ZERO).unwrap() {
        if plant.handle(&rx.frame).unwrap() {
            plant.take_due(f64::INFINITY, out);
            plant.advance_to(plant.time() + 1e-3).unwrap();
        }
        plant.take_due(f64::INFINITY, out);
    }
    for f in out.drain(..) {
        drives.send(&f).unwrap();
    }
}

#[test]
fn the_counter_counts() {
    assert!(allocations(|| drop(std::hint::black_box(vec![1u8; 64]))) >= 1);
}

#[test]
fn controller_steps_estimator_and_plant_do_not_allocate() {
    let desc = Description::default_robot();
    let nominal = Robot::nominal(&desc);
    let plant = Robot::as_built(&desc);
    let tr = Trajectory::fig7();
    let period = 1e-3;
    for solver in [GpcSolver::Structured, GpcSolver::Dense] {
        let mut cfg = ControlConfig::default();
        cfg.gpc.solver = solver;
        // Every controller, and the constrained GPC once more with its limits active (its
        // NNLS running): a 0.2 A limit at the start of the motion.
        let cases = ControllerKind::ALL
            .map(|k| (k, None))
            .into_iter()
            .chain([(ControllerKind::GpcConstrained, Some(0.2))]);
        for (kind, limit_a) in cases {
            // Set-up allocates (workspaces sized once); the loop must not.
            let mut limited = nominal.clone();
            if let Some(a) = limit_a {
                limited.drive.current_limit = a;
            }
            let mut ctl = Controller::new(kind, &cfg, &limited, period);
            let mut active = 0;
            let mut est = Estimator::new(cfg.estimator.alpha, period, tr.sample(0.0).x);
            let mut preview = vec![Pose::zeros(); ctl.preview_len()];
            let mut out = ControlOutput::default();
            let mut mech = MechState::at_rest(tr.sample(0.0).x);
            let mut u = Vector4::zeros();
            let n = allocations(|| {
                for k in 0..300 {
                    let t = 0.4 + k as f64 * period; // through the start of the motion
                    let q1 = plant.drive_angles(&mech.x).unwrap();
                    est.update(&nominal, &q1, &u, &out.disturbance).unwrap();
                    tr.preview(t, period, &mut preview);
                    let inp = ControlInput {
                        q1_meas: q1,
                        q1_ref: nominal.drive_angles(&tr.sample(t).x).unwrap(),
                        x_est: est.pose(),
                        xdot_est: est.velocity(),
                        dynamics: est.dynamics().unwrap().unwrap(),
                        preview: &preview,
                    };
                    ctl.step(&inp, &mut out).unwrap();
                    active += (out.limits_active > 0) as usize;
                    u = out.u;
                    mech = advance(&plant, &mech, &u, period, 4).unwrap();
                }
            });
            if limit_a.is_some() {
                assert!(active > 50, "limits active in only {active} of 300 cycles");
            }
            assert_eq!(
                n,
                0,
                "{} ({solver:?}) allocated {n} times in 300 cycles",
                kind.name()
            );
            assert!(out.u.norm() > 0.0 && (mech.x - tr.sample(0.0).x).norm() > 0.0);
        }
    }
}

#[test]
fn bridge_cycles_do_not_allocate() {
    use quartet_can::transport::embedded::EmbeddedBus;
    use quartet_plantsim::{FaultPlan, PlantConfig, PlantCore};
    use quartet_record::Record;
    use quartet_runtime::bridge::Bridge;
    use quartet_runtime::config::DaemonConfig;
    use quartet_runtime::spsc;

    let desc = Description::default_robot();
    // Every controller along Fig. 7, and a motion elsewhere: its start-up approach checked
    // in the loop (≈ 500 cycles of 8 samples), then followed.
    let p = |x: f64, y: f64, psi: f64| Pose::new(x, y, psi.to_radians());
    let elsewhere =
        Trajectory::new(vec![(0.2, p(0.23, 0.23, 90.0)), (1.0, p(0.27, 0.23, 90.0))]).unwrap();
    // And the constrained GPC on Fig. 7 at 1.5× with the current limited to 0.6 A and
    // [time_scaling] on: the reference slows where the drives fall short.
    let fast = Trajectory::fig7_faster(1.5);
    let cases = ControllerKind::ALL
        .map(|kind| (kind, Trajectory::fig7(), false))
        .into_iter()
        .chain([
            (ControllerKind::Gpc, elsewhere, false),
            (ControllerKind::GpcConstrained, fast, true),
        ]);
    for (kind, traj, scaled) in cases {
        let mut cfg = DaemonConfig {
            controller: kind,
            ..DaemonConfig::default()
        };
        if scaled {
            cfg.safety.current_limit_a = 0.6;
            cfg.time_scaling.enabled = true;
        }
        let approach = !traj.is_here() && traj.start() != Trajectory::fig7().start();
        let mut bridge = Bridge::new(&cfg, Robot::nominal(&desc), traj);
        let bus = EmbeddedBus::new(1 << 14);
        let (mut daemon, mut drives) = (bus.node("daemon"), bus.node("drives"));
        let mut plant =
            PlantCore::new(&desc, PlantConfig::default(), FaultPlan::default()).unwrap();
        plant.power_up();
        let (mut producer, mut consumer) = spsc::channel::<Record>(1 << 12);
        let mut out = Vec::with_capacity(64);
        let mut in_cycles = 0;
        let mut lagged = false;
        for k in 0..if scaled { 3500u64 } else { 1500 } {
            in_cycles += allocations(|| {
                bridge.cycle(1_000_000_000 + k * 1_000_000, &mut daemon, None, &mut |r| {
                    producer.push(r);
                });
            });
            while consumer.pop().is_some() {}
            answer(&mut plant, &mut drives, &mut out);
            lagged |= bridge.last().path_lag_s > 0.0;
        }
        assert_eq!(lagged, scaled, "the path clock slowed: {}", kind.name());
        assert_eq!(
            bridge.state(),
            quartet_runtime::safety::SafetyState::Running,
            "{}",
            kind.name()
        );
        assert!(bridge.totals.running_cycles > 1400);
        if approach {
            let checked = bridge.trajectory().approach_s();
            assert!(
                checked > 3.9 && bridge.traj_time() > 0.5,
                "{checked} s approach"
            );
        }
        assert_eq!(
            in_cycles,
            0,
            "{}: {in_cycles} allocations in 1500 bridge cycles",
            kind.name()
        );
    }
}

/// A client of the live view, spoken from the Foxglove WebSocket protocol's specification:
/// subscribes to every advertised channel; then, `reading`, reads all along and counts the
/// /control/state messages in `seen`; else never reads again (a stalled client). Until `done`.
fn live_client(
    port: u16,
    done: std::sync::Arc<std::sync::atomic::AtomicBool>,
    seen: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    reading: bool,
) -> std::thread::JoinHandle<()> {
    use std::sync::atomic::Ordering::Relaxed;
    use tungstenite::Message;
    std::thread::spawn(move || {
        let mut ws = common::session(port, std::time::Duration::from_millis(100)).unwrap();
        let timed_out = |e: &tungstenite::Error| {
            matches!(e, tungstenite::Error::Io(e) if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ))
        };
        let mut channels: Vec<(u64, String)> = Vec::new();
        let t0 = std::time::Instant::now();
        let topics = quartet_record::messages::Topic::RECORDED.len();
        while channels.len() < topics {
            assert!(
                t0.elapsed().as_secs() < 10,
                "live client: not {topics} channels in 10 s"
            );
            match ws.read() {
                Ok(Message::Text(t)) => {
                    let m: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
                    for c in m["channels"].as_array().into_iter().flatten() {
                        let topic = c["topic"].as_str().unwrap().to_string();
                        channels.push((c["id"].as_u64().unwrap(), topic));
                    }
                }
                Ok(_) => {}
                Err(e) if timed_out(&e) => {}
                Err(e) => panic!("live client: {e}"),
            }
        }
        let subs: Vec<_> = channels
            .iter()
            .enumerate()
            .map(|(i, (id, _))| serde_json::json!({"id": i + 1, "channelId": id}))
            .collect();
        let sub = serde_json::json!({"op": "subscribe", "subscriptions": subs});
        ws.send(Message::text(sub.to_string())).unwrap();
        let state = 1 + channels
            .iter()
            .position(|(_, t)| t == "/control/state")
            .unwrap() as u32;
        while !done.load(Relaxed) {
            if !reading {
                std::thread::sleep(std::time::Duration::from_millis(10));
                continue;
            }
            match ws.read() {
                // Opcode 1, message data: subscription id (u32 LE), log time, payload.
                Ok(Message::Binary(b))
                    if b[0] == 1 && u32::from_le_bytes(b[1..5].try_into().unwrap()) == state =>
                {
                    seen.fetch_add(1, Relaxed);
                }
                Ok(_) => {}
                Err(e) if timed_out(&e) => {}
                Err(e) => panic!("live client: {e}"),
            }
        }
    })
}

/// The loop's side of the operator socket, with a real server and a client sending
/// requests all along, and the live view fed off the loop (as the recorder thread does)
/// with a client reading every channel and a stalled one attached: taking requests
/// (status, move, hold, controller switches, garbage) and swapping trajectories and
/// controllers neither allocates nor frees on the loop's thread.
#[test]
fn operator_requests_in_the_loop_neither_allocate_nor_free() {
    use std::io::{BufRead, BufReader, Write};
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering::Relaxed};
    use std::sync::Arc;

    use quartet_can::transport::embedded::EmbeddedBus;
    use quartet_plantsim::{FaultPlan, PlantConfig, PlantCore};
    use quartet_record::Record;
    use quartet_runtime::bridge::Bridge;
    use quartet_runtime::config::DaemonConfig;
    use quartet_runtime::live::LiveView;
    use quartet_runtime::operator::{self, command};
    use quartet_runtime::rt::Progress;
    use quartet_runtime::safety::{Reason, SafetyState};
    use quartet_runtime::spsc;

    let desc = Description::default_robot();
    let cfg = DaemonConfig::default();
    let mut bridge = Bridge::new(&cfg, Robot::nominal(&desc), Trajectory::hold_here());
    let dir = std::env::temp_dir().join(format!("quartet-noalloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let square = dir.join("square.toml");
    std::fs::write(
        &square,
        "[[waypoint]]\nt_s = 0.1\nx_mm = 210\ny_mm = 210\npsi_deg = 80\n\
         [[waypoint]]\nt_s = 0.4\nx_mm = 220\ny_mm = 210\npsi_deg = 80\n",
    )
    .unwrap();
    let (mut loop_end, op_end) = command::rings();
    let (notes_tx, _notes_rx) = std::sync::mpsc::sync_channel(operator::NOTES);
    static STOP: AtomicBool = AtomicBool::new(false);
    let progress = Arc::new(Progress::default());
    let sock = dir.join("ctl.sock");
    let server = operator::start(
        &sock,
        &cfg,
        &desc,
        "hold",
        op_end,
        operator::Link {
            progress: progress.clone(),
            stop: &STOP,
            notes: notes_tx,
        },
    )
    .unwrap();
    // The client: requests all along, each answered.
    let client = {
        let (sock, square) = (sock.clone(), square.clone());
        std::thread::spawn(move || {
            let mut s = std::os::unix::net::UnixStream::connect(&sock).unwrap();
            s.set_read_timeout(Some(std::time::Duration::from_secs(5)))
                .unwrap();
            let mut r = BufReader::new(s.try_clone().unwrap());
            let mut ok = 0;
            for i in 0..60 {
                let req = match i % 6 {
                    4 => "{\"cmd\":\"controller\",\"name\":\"psd-projection\"}".to_string(),
                    5 => "{\"cmd\":\"controller\",\"name\":\"gpc\"}".to_string(),
                    0 => "{\"cmd\":\"status\"}".to_string(),
                    1 => serde_json::json!({
                        "cmd": "move",
                        "name": square.display().to_string(),
                        "text": std::fs::read_to_string(&square).unwrap(),
                        "replace": true,
                    })
                    .to_string(),
                    2 => "{\"cmd\":\"hold\"}".to_string(),
                    _ => "not json at all".to_string(),
                };
                s.write_all(format!("{req}\n").as_bytes()).unwrap();
                let mut line = String::new();
                r.read_line(&mut line).unwrap();
                ok += line.contains("\"ok\":true") as usize;
                std::thread::sleep(std::time::Duration::from_millis(2));
            }
            ok
        })
    };
    let bus = EmbeddedBus::new(1 << 14);
    let (mut daemon, mut drives) = (bus.node("daemon"), bus.node("drives"));
    let mut plant = PlantCore::new(&desc, PlantConfig::default(), FaultPlan::default()).unwrap();
    plant.power_up();
    let (mut producer, mut consumer) = spsc::channel::<Record>(1 << 12);
    // The recorder's part: every record off the ring into the live view, on its own thread.
    let mut live = LiveView::start("127.0.0.1:0".parse().unwrap(), false, 100.0, 1e-3).unwrap();
    let port = live.port();
    let done = Arc::new(AtomicBool::new(false));
    let recorder = {
        let done = done.clone();
        std::thread::spawn(move || {
            while !done.load(Relaxed) {
                while let Some(r) = consumer.pop() {
                    live.observe(&r);
                }
                std::thread::sleep(std::time::Duration::from_micros(100));
            }
            live
        })
    };
    let seen = Arc::new(AtomicUsize::new(0));
    let viewers =
        [true, false].map(|reading| live_client(port, done.clone(), seen.clone(), reading));
    let mut out = Vec::with_capacity(64);
    let (mut allocs, mut frees, mut taken) = (0, 0, 0);
    let mut k = 0u64;
    while !client.is_finished() || k < 300 || seen.load(Relaxed) < 100 {
        let (a, f) = allocations_and_frees(|| {
            if let Ok(mut cmd) = loop_end.commands.pop() {
                taken += bridge.operate(&mut cmd) as usize;
                assert!(loop_end.retired.push(cmd).is_ok());
            }
            let rec = bridge.cycle(1_000_000_000 + k * 1_000_000, &mut daemon, None, &mut |r| {
                producer.push(r);
            });
            producer.push(Record::Cycle(rec)); // as the loop does (rt.rs)
        });
        (allocs, frees) = (allocs + a, frees + f);
        progress.state.store(bridge.state() as u64, Relaxed);
        answer(&mut plant, &mut drives, &mut out);
        // The loop's pace: the server sees the state and the client its replies.
        std::thread::sleep(std::time::Duration::from_micros(200));
        k += 1;
        assert!(
            k < 200_000,
            "the client did not finish, or the live client saw {} messages",
            seen.load(Relaxed)
        );
    }
    let accepted = client.join().unwrap();
    server.stop();
    done.store(true, Relaxed);
    let live = recorder.join().unwrap();
    for v in viewers {
        v.join().unwrap();
    }
    assert!(live.sent() > 0);
    live.stop();
    assert_eq!(
        bridge.state(),
        SafetyState::Running,
        "{:?}",
        bridge.reason()
    );
    assert_eq!(bridge.reason(), Reason::Progress);
    assert!(
        accepted >= 40 && taken >= 25,
        "{accepted} accepted, {taken} taken by the loop"
    );
    assert_eq!(
        (allocs, frees),
        (0, 0),
        "allocations and frees on the loop's thread in {k} cycles with {taken} requests \
         and {} /control/state messages to the live client",
        seen.load(Relaxed)
    );
    let _ = std::fs::remove_dir_all(dir);
}
