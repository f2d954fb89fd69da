//! quartet-plantsim as a separate process on real SocketCAN (vcan3): a plain test node
//! plays the controller, enables the drives, commands currents and sees the encoder counts
//! move in the right direction at the rate the commanded torque predicts.
#![cfg(feature = "vcan")]

use std::process::Command;
use std::time::{Duration, Instant};

use nalgebra::{Vector3, Vector4};
use quartet_can::transport::socketcan::SocketCanBus;
use quartet_can::transport::{Bus, Received};
use quartet_dbc::{decode, DriveFeedback, DriveState, Message, Request};
use quartet_model::integrate::{advance, MechState};
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};
use quartet_tests::hil::{Proc, STOP_DEADLINE};
use quartet_tests::{bin_dir, signed_counts, ControllerNode};

fn wait_for<T>(
    bus: &mut SocketCanBus,
    timeout: Duration,
    mut f: impl FnMut(Message) -> Option<T>,
) -> Vec<T> {
    let t0 = Instant::now();
    let mut got = vec![];
    while t0.elapsed() < timeout {
        if let Some(Received::Frame(rx)) = bus.recv(Duration::from_millis(50)).unwrap() {
            if let Ok(m) = decode(rx.frame.id() as u16, rx.frame.data()) {
                if let Some(v) = f(m) {
                    got.push(v);
                }
            }
        }
        if got.len() >= 4 {
            break;
        }
    }
    got
}

#[test]
fn plantsim_process_answers_a_plain_controller_and_moves_as_the_torque_says() {
    let out = std::env::var("QUARTET_VCAN_OUT").expect("QUARTET_VCAN_OUT");
    let truth = format!("{out}/plantsim-truth.csv");
    // Listen before the plant starts: its power-up heartbeats go out at once.
    let mut bus = SocketCanBus::open("vcan3").unwrap();
    let mut cmd = Command::new(bin_dir().join("quartet-plantsim"));
    cmd.args([
        "--iface", "vcan3", "--mode", "lockstep", "--seed", "5", "--record", &truth,
    ]);
    let mut child = Proc::spawn("quartet-plantsim", cmd);
    let mut node = ControllerNode::default();
    // Power-up heartbeats: four drives, Disabled.
    let hb = wait_for(&mut bus, Duration::from_secs(20), |m| match m {
        Message::DriveHeartbeat(h) => Some((h.node(), h.drive_state())),
        _ => None,
    });
    assert_eq!(hb.len(), 4, "heartbeats {hb:?}");
    assert!(hb.iter().all(|(_, s)| *s == DriveState::Disabled));
    bus.send(&node.control(0, Request::Enable)).unwrap();
    let hb = wait_for(&mut bus, Duration::from_secs(10), |m| match m {
        Message::DriveHeartbeat(h) if h.drive_state() == DriveState::Enabled => Some(h.node()),
        _ => None,
    });
    assert_eq!(hb.len(), 4, "all four enabled: {hb:?}");

    // Currents for a diagonal push h = (6 N, 6 N, 0) on the robot at its start pose.
    let desc = Description::default_robot();
    let (plant, nominal) = (Robot::as_built(&desc), Robot::nominal(&desc));
    let start = plant
        .pose_seen_as(&nominal, &Trajectory::fig7().sample(0.0).x)
        .unwrap();
    let kt =
        desc.drives.torque_constant_nm_per_a * desc.drives.gear_ratio * desc.drives.gear_efficiency;
    let a = plant
        .jacobian(&plant.inverse_kinematics(&start).unwrap())
        .unwrap()
        .input_matrix();
    let u =
        a.transpose() * (a * a.transpose()).try_inverse().unwrap() * Vector3::new(6.0, 6.0, 0.0);
    let currents: [f64; 4] = std::array::from_fn(|i| u[i] / kt);

    let cycles = 101;
    let mut counts: Vec<[i64; 4]> = vec![];
    for k in 0..cycles {
        bus.send(&node.command(currents)).unwrap();
        let fb: Vec<DriveFeedback> = wait_for(&mut bus, Duration::from_secs(5), |m| match m {
            Message::DriveFeedback(f) => Some(f),
            _ => None,
        });
        assert_eq!(fb.len(), 4, "cycle {k}: four answers");
        let mut c = [0; 4];
        for f in &fb {
            assert!(f.status_enabled() && f.crc_ok());
            c[f.node() as usize - 1] = signed_counts(f.encoder_counts());
        }
        counts.push(c);
    }
    // The ideal torque, integrated independently of the drive emulation.
    let mut ideal = MechState::at_rest(start);
    for _ in 0..cycles - 1 {
        ideal = advance(&plant, &ideal, &Vector4::from_fn(|i, _| u[i]), 1e-3, 4).unwrap();
    }
    let per_rad = desc.drives.gear_ratio * 2000.0 / (2.0 * std::f64::consts::PI);
    let (q0, q1) = (
        plant.drive_angles(&start).unwrap(),
        plant.drive_angles(&ideal.x).unwrap(),
    );
    for i in 0..4 {
        let moved = counts[cycles - 1][i] - counts[0][i];
        let expect = (q1[i] - q0[i]) * per_rad;
        let rel = (moved as f64 - expect).abs() / expect.abs();
        eprintln!(
            "drive {}: {moved} counts in 100 ms, ideal torque predicts {expect:.0} ({:.2} %)",
            i + 1,
            rel * 100.0
        );
        assert!(expect.abs() > 200.0);
        assert_eq!(
            moved.signum() as f64,
            expect.signum(),
            "drive {} direction",
            i + 1
        );
        assert!(rel < 0.05, "drive {} rate", i + 1);
    }
    // SIGTERM: a clean exit with the summary.
    child.signal(libc::SIGTERM);
    let o = child.finish("exit after SIGTERM", STOP_DEADLINE);
    let summary = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "plantsim exit {}: {summary}", o.status);
    assert!(
        summary.contains("valid commands") && summary.contains(&format!("{cycles}")),
        "{summary}"
    );
    let rows = std::fs::read_to_string(&truth).unwrap().lines().count();
    assert!(rows > 100, "ground truth has {rows} lines");
}

/// The python `canopen` package as master of the emulated CiA 402 drives on vcan15: every
/// object of the EDS read over SDO, aborts as CiA 301 says, TPDO1 remapped by canopen's own
/// procedure, heartbeat, the state machine to Operation enabled, torque through RPDO1 and a
/// TPDO on every SYNC (tests/python/canopen_master.py).
#[test]
fn python_canopen_masters_the_emulated_cia402_drives() {
    use quartet_tests::hil::{python_output, start_plant, stop_plant};
    let iface = "vcan15";
    // The nodes' boot-up messages have the heartbeats' COB-IDs: start_plant's wait holds.
    let plant = start_plant(iface, &["--profile", "cia402", "--mode", "lockstep"]);
    let eds = concat!(env!("CARGO_MANIFEST_DIR"), "/../plantsim/cia402.eds");
    let o = python_output("canopen_master.py", &[iface, eds]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let summary = stop_plant(plant);
    assert!(
        o.status.success() && out.contains(" 0 failed"),
        "{out}{}\nplantsim: {summary}",
        String::from_utf8_lossy(&o.stderr)
    );
    let line = out.lines().last().unwrap_or_default();
    println!("drill: python canopen as master of the CiA 402 nodes — {line}");
}

/// The other way round: four `canopen.LocalNode`s built from the same EDS are the drives
/// (tests/python/canopen_drives.py: canopen's SDO server, NMT slave, heartbeat, EMCY and
/// PDO mapping, a harness for the CiA 402 state machine and CST on SYNC) on vcan24, with
/// quartet-plantsim's native drives as their power stages on vcan25; `quartet run` boots,
/// configures, enables them and tracks the trajectory as it does on the emulated nodes:
/// the same tracking error as `quartet demo --profile cia402` in one process.
#[test]
fn python_canopen_local_nodes_are_the_drives_of_quartet_run() {
    use quartet_tests::hil::{
        out_dir, python, quartet, recording, rms_mm, start_plant, stop_plant,
    };
    let (iface, sim) = ("vcan24", "vcan25");
    let out = out_dir();
    let plant = start_plant(sim, &["--mode", "lockstep", "--seed", "3"]);
    let mut drives = python("canopen_drives.py", &[iface, sim]);
    assert_eq!(
        drives.line("its ready line", Duration::from_secs(60)),
        "ready"
    );
    let cfg = format!("{out}/localnodes.toml");
    std::fs::write(
        &cfg,
        // canopen's LocalNodes in the emulated VM, beside another test, answered the first
        // SDO write (0x1017) later than the default 500 ms (CI of d3de0fb, and again).
        "[drives]\nprofile = \"cia402\"\nsdo_timeout_ms = 5000\n[safety]\nenable_timeout_s = 60.0\n",
    )
    .unwrap();
    let path = format!("{out}/localnodes.mcap");
    let o = quartet(&[
        "run",
        "--iface",
        iface,
        "--lockstep",
        "--duration",
        "0.5",
        "--config",
        &cfg,
        "--record",
        &path,
    ]);
    let table = String::from_utf8_lossy(&o.stderr).into_owned();
    drives.signal(libc::SIGTERM);
    let report = drives.line("its summary, after SIGTERM", STOP_DEADLINE);
    assert!(drives
        .wait("exit after its summary", STOP_DEADLINE)
        .success());
    let summary = stop_plant(plant);
    assert!(
        o.status.success(),
        "quartet run: {table}\nplantsim: {summary}"
    );
    assert!(table.contains("CiA 402 drives operational"), "{table}");
    assert!(
        table.contains("stopped after 0.500 s running (stop requested)"),
        "{table}"
    );
    let report: serde_json::Value = serde_json::from_str(&report).unwrap();
    let rec = recording(&path);
    let running = rec.events.iter().find(|e| e.to == "running").unwrap().k;
    for n in 1..=4 {
        let d = &report["drives"][n.to_string()];
        // The daemon's graceful stop: disable voltage, NMT pre-operational.
        assert_eq!(d["state"], "switch on disabled", "{report}");
        assert_eq!(d["nmt"], "PRE-OPERATIONAL", "{report}");
        assert_eq!(d["resets"], 1, "{report}");
        let tpdos = d["tpdos"].as_u64().unwrap();
        assert!(tpdos >= 500 + running, "drive {n}: {tpdos} TPDOs: {report}");
    }
    assert_eq!(report["sim_timeouts"], 0, "{report}");
    // The same run in one process on the emulated nodes (run.sh ran it natively).
    let reference = std::fs::read_to_string(format!("{out}/demo-cia402-localnodes.txt"))
        .unwrap_or_else(|_| {
            let demo = quartet(&[
                "demo",
                "--lockstep",
                "--duration",
                "0.5",
                "--profile",
                "cia402",
            ]);
            assert!(demo.status.success());
            String::from_utf8_lossy(&demo.stderr).into_owned()
        });
    let (rms, reference) = (rms_mm(&table), rms_mm(&reference));
    println!(
        "drill: python canopen LocalNodes as the drives — booted, configured, enabled, running after {running} cycles; \
         RMS error {rms:.4} mm vs {reference:.4} mm on the emulated nodes; {} SYNCs",
        report["syncs"]
    );
    assert!(
        (rms - reference).abs() < 0.5e-4,
        "{rms} mm through canopen's nodes vs {reference} mm on the emulated ones"
    );
}

/// Field drives that fail the master's start-up, as canopen LocalNodes (vcan36, power
/// stages on vcan37): each refusal names the drive, its node and what it reported, exit 1,
/// no torque ever commanded (issue 30: D4, D5, and a safe torque off input low at power-up).
#[test]
fn python_canopen_local_nodes_that_fail_the_start_up_are_named_with_what_they_report() {
    use quartet_tests::hil::{out_dir, python, quartet, start_plant, stop_plant};
    let (iface, sim) = ("vcan36", "vcan37");
    let out = out_dir();
    let plant = start_plant(sim, &["--mode", "lockstep", "--seed", "36"]);
    let cfg = format!("{out}/localnodes-refused.toml");
    std::fs::write(
        &cfg,
        "[drives]\nprofile = \"cia402\"\nsdo_timeout_ms = 5000\n[safety]\nenable_timeout_s = 3.0\n",
    )
    .unwrap();
    let mut lines = vec![];
    for (misbehaviour, said) in [
        (
            ["--mode-display", "2=8"],
            "drive u2 (node 2): modes of operation display 0x6061 = 8 (cyclic synchronous position)",
        ),
        (
            ["--sto", "3=0x5441"],
            "drive u3 (node 3) is in Fault at start-up and stays there after a fault reset (statusword 0x0208): error code 0x603F = 0x5441 (device hardware)",
        ),
        (
            ["--deaf", "4"],
            "safe-stop: not every drive enabled in time: drive 1 in switched on (statusword 0x0233); drive 2 in switched on (statusword 0x0233); drive 3 in switched on (statusword 0x0233); drive 4 in switch on disabled (statusword 0x0240)",
        ),
    ] {
        let mut drives = python("canopen_drives.py", &[&[iface, sim][..], &misbehaviour].concat());
        assert_eq!(drives.line("its ready line", Duration::from_secs(60)), "ready");
        let path = format!("{out}/localnodes-refused-{}.mcap", &misbehaviour[0][2..]);
        let o = quartet(&[
            "run", "--iface", iface, "--lockstep", "--duration", "0.5", "--config", &cfg,
            "--record", &path,
        ]);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        drives.signal(libc::SIGTERM);
        let report = drives.line("its summary, after SIGTERM", STOP_DEADLINE);
        assert!(drives.wait("exit after its summary", STOP_DEADLINE).success());
        assert_eq!(o.status.code(), Some(1), "{misbehaviour:?}: {err}");
        assert!(err.contains(said), "{misbehaviour:?}: {err}");
        let report: serde_json::Value = serde_json::from_str(&report).unwrap();
        // Nothing reached Operation enabled: no torque was ever applied.
        for n in 1..=4 {
            assert_ne!(report["drives"][n.to_string()]["state"], "operation enabled", "{report}");
        }
        lines.push(format!("{}: \"{}\"", misbehaviour.join(" "), err.lines().rfind(|l| l.contains(said)).unwrap_or("")));
    }
    stop_plant(plant);
    println!(
        "drill: python canopen LocalNodes refused at start-up — {}",
        lines.join("; ")
    );
}
