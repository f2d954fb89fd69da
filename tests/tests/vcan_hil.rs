//! HIL across processes on real SocketCAN: `quartet-plantsim` and `quartet run` as two
//! processes in lockstep, the Fig. 7 trajectory with each controller on its own interface
//! (vcan4, vcan12, vcan13 in the VM, each recorded by candump), and each once more on CiA
//! 402 drives (vcan14 for GPC, recorded by candump; vcan16, vcan17); both exit 0 and the
//! tracking error is that of the same daemon and drives in one process (`quartet demo
//! --lockstep [--profile cia402]`) to the table's last digit. The constrained GPC runs once
//! with the drives' current limit low enough to act (vcan18).
#![cfg(feature = "vcan")]

use quartet_tests::hil::{quartet, rms_mm, start_plant, stop_plant};

/// Seconds of the Fig. 7 trajectory each HIL run tracks: on the VM's emulated CPU a
/// simulated second across processes costs 10-17 s, so half the trajectory (the transient
/// and the first turn) rather than all of it.
const HIL_S: &str = "3";

/// The in-process reference: `quartet demo --lockstep --duration 3 --controller C
/// --profile P`, the same daemon and emulated drives in one process, which run.sh ran
/// natively into `$QUARTET_VCAN_OUT/demo-P-C.txt` (the VM's CPU is ~10x slower); else run
/// here.
fn reference_rms_mm(out: &str, controller: &str, profile: &str, cfg: &str) -> f64 {
    let path = format!("{out}/demo-{profile}-{controller}.txt");
    let table = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(_) => {
            let args = [
                "demo",
                "--lockstep",
                "--duration",
                HIL_S,
                "--controller",
                controller,
                "--profile",
                profile,
                "--config",
                cfg,
            ];
            let demo = quartet(&args);
            assert!(demo.status.success());
            String::from_utf8_lossy(&demo.stderr).into_owned()
        }
    };
    let stopped = format!("stopped after {HIL_S}.000 s running (stop requested)");
    assert!(table.contains(&stopped), "{path}: {table}");
    rms_mm(&table)
}

fn closed_loop_across_processes(controller: &str, iface: &str) {
    closed_loop_on(controller, iface, "quartet");
}

fn closed_loop_on(controller: &str, iface: &str, profile: &str) {
    closed_loop_with(controller, iface, profile, "");
}

/// The closed loop with the drives speaking `profile`, `extra` appended to the
/// configuration; the run is recorded as `hil-{controller}.mcap` (quartet) or
/// `hil-cia402-{controller}.mcap`.
fn closed_loop_with(controller: &str, iface: &str, profile: &str, extra: &str) {
    let out = std::env::var("QUARTET_VCAN_OUT").expect("QUARTET_VCAN_OUT");
    let name = if profile == "quartet" {
        controller.to_string()
    } else {
        format!("{profile}-{controller}")
    };
    let cfg = format!("{out}/hil-{name}.toml");
    std::fs::write(
        &cfg,
        format!("controller = \"{controller}\"\n{extra}[drives]\nprofile = \"{profile}\"\n"),
    )
    .unwrap();
    let reference = reference_rms_mm(&out, controller, profile, &cfg);
    // A CiA 402 node's boot-up message has the heartbeat's COB-ID: the same wait.
    let plant = start_plant(
        iface,
        &["--mode", "lockstep", "--seed", "3", "--profile", profile],
    );
    let run = quartet(&[
        "run",
        "--iface",
        iface,
        "--lockstep",
        "--duration",
        HIL_S,
        "--config",
        &cfg,
        "--record",
        &format!("{out}/hil-{name}.mcap"),
    ]);
    let table = String::from_utf8_lossy(&run.stderr).to_string();
    eprintln!("{table}");
    assert!(
        run.status.success(),
        "quartet run ({controller}) failed: {table}"
    );
    // SIGTERM ends the plant with its summary and exit 0.
    let summary = stop_plant(plant);
    if profile == "cia402" {
        assert!(summary.contains("CANopen: SYNC"), "{summary}");
        assert!(table.contains("CiA 402 drives operational"), "{table}");
    }
    let rms = rms_mm(&table);
    eprintln!("{name}: RMS observed error {rms:.4} mm over the processes, {reference:.4} mm in one process");
    // Lockstep is deterministic: across processes over the kernel's CAN the loop computes
    // what it computes in one process, to the table's last printed digit.
    assert!(
        (rms - reference).abs() < 0.5e-4,
        "{controller}: {rms} mm over the processes vs {reference} mm in one process"
    );
    let stopped = format!("stopped after {HIL_S}.000 s running (stop requested)");
    assert!(table.contains(&stopped), "{table}");
}

#[test]
fn closed_loop_across_processes_psd_projection() {
    closed_loop_across_processes("psd-projection", "vcan4");
}

#[test]
fn closed_loop_across_processes_gpc() {
    closed_loop_across_processes("gpc", "vcan12");
}

#[test]
fn closed_loop_across_processes_gpc_incremental() {
    closed_loop_across_processes("gpc-incremental", "vcan13");
}

/// The drives' current limit of the constrained run (A): Fig. 7's first 3 s pass
/// check-trajectory at it, and the constrained GPC commands it in 37 cycles (measured in
/// one process; 9 at 0.36 A, 20 at 0.35 A).
const LIMITED_A: f64 = 0.345;

#[test]
fn closed_loop_across_processes_gpc_constrained() {
    // The constrained GPC with the drives limited: it plans within the limit (the loop's
    // clipping never acts), commands the limit itself where it must, and over the kernel's
    // CAN computes what it computes in one process.
    closed_loop_with(
        "gpc-constrained",
        "vcan18",
        "quartet",
        &format!("[safety]\ncurrent_limit_a = {LIMITED_A}\n"),
    );
    let out = std::env::var("QUARTET_VCAN_OUT").unwrap();
    let rec = quartet_tests::hil::recording(&format!("{out}/hil-gpc-constrained.mcap"));
    let peak = |c: &quartet_record::read::Cycle| c.i_cmd.iter().fold(0.0f64, |m, i| m.max(i.abs()));
    let at_limit = rec
        .cycles
        .iter()
        .filter(|c| peak(c) >= 0.999 * LIMITED_A)
        .count();
    let beyond = rec.cycles.iter().filter(|c| peak(c) > LIMITED_A).count();
    eprintln!(
        "gpc-constrained: {at_limit} of {} cycles at the {LIMITED_A} A limit, {beyond} beyond",
        rec.cycles.len()
    );
    assert!(rec.cycles.len() > 3000, "{} cycles", rec.cycles.len());
    assert!(
        at_limit >= 10,
        "the limit was reached in {at_limit} cycles only"
    );
    assert_eq!(beyond, 0);
}

#[test]
fn closed_loop_across_processes_cia402_gpc() {
    // The same loop on CiA 402 drives: the daemon as CANopen master (NMT, SDO start-up, the
    // shared RPDO, SYNC, TPDOs), quartet-plantsim --profile cia402 as the four nodes.
    closed_loop_on("gpc", "vcan14", "cia402");
}

#[test]
fn closed_loop_across_processes_cia402_psd_projection() {
    closed_loop_on("psd-projection", "vcan16", "cia402");
}

#[test]
fn closed_loop_across_processes_cia402_gpc_incremental() {
    closed_loop_on("gpc-incremental", "vcan17", "cia402");
}
