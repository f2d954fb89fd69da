//! HIL across processes on real SocketCAN: `quartet-plantsim` and `quartet run` as two
//! processes in lockstep, the Fig. 7 trajectory with each controller on its own interface
//! (vcan4, vcan12, vcan13 in the VM, each recorded by candump), and GPC once more on CiA
//! 402 drives (vcan14); both exit 0 and the tracking error stays within the offline
//! experiment's bounds.
#![cfg(feature = "vcan")]

use quartet_tests::hil::{quartet, start_plant, stop_plant};

/// RMS observed error (mm) from the results table `quartet run` prints.
fn rms_mm(table: &str) -> f64 {
    let line = table
        .lines()
        .find(|l| l.contains("tracking (observed)"))
        .unwrap_or_else(|| panic!("no tracking line in {table}"));
    let after = line.split("RMS").nth(1).unwrap();
    after.split_whitespace().next().unwrap().parse().unwrap()
}

/// The offline bounds (`quartet experiment fig9`, 6 s): what run.sh computed natively
/// into `$QUARTET_VCAN_OUT/fig9.json` (the VM's CPU is ~10x slower), else computed here.
fn offline_fig9(out: &str) -> serde_json::Value {
    let path = format!("{out}/fig9.json");
    let json = match std::fs::read(&path) {
        Ok(b) => b,
        Err(_) => {
            let fig9 = quartet(&["experiment", "fig9", "--json", "--out", out]);
            assert!(fig9.status.success());
            fig9.stdout
        }
    };
    serde_json::from_slice(&json).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn closed_loop_across_processes(controller: &str, iface: &str) {
    closed_loop_on(controller, iface, "quartet");
}

/// The closed loop with the drives speaking `profile`; the run is recorded as
/// `hil-{controller}.mcap` (quartet) or `hil-cia402-{controller}.mcap`.
fn closed_loop_on(controller: &str, iface: &str, profile: &str) {
    let out = std::env::var("QUARTET_VCAN_OUT").expect("QUARTET_VCAN_OUT");
    let offline = offline_fig9(&out);
    let name = if profile == "quartet" {
        controller.to_string()
    } else {
        format!("{profile}-{controller}")
    };
    let cfg = format!("{out}/hil-{name}.toml");
    std::fs::write(
        &cfg,
        format!("controller = \"{controller}\"\n[drives]\nprofile = \"{profile}\"\n"),
    )
    .unwrap();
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
        "6",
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
    let bound = offline[controller]["rms_error_mm"].as_f64().unwrap();
    eprintln!("{name}: RMS observed error {rms:.4} mm over the processes, {bound:.4} mm offline");
    assert!(
        rms <= 1.5 * bound,
        "{controller}: {rms} mm vs offline {bound} mm"
    );
    assert!(
        table.contains("stopped after 6.000 s running (stop requested)"),
        "{table}"
    );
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

#[test]
fn closed_loop_across_processes_cia402_gpc() {
    // The same loop on CiA 402 drives: the daemon as CANopen master (NMT, SDO start-up, the
    // shared RPDO, SYNC, TPDOs), quartet-plantsim --profile cia402 as the four nodes.
    closed_loop_on("gpc", "vcan14", "cia402");
}
