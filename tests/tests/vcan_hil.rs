//! HIL across processes on real SocketCAN: `quartet-plantsim` and `quartet run` as two
//! processes in lockstep, the Fig. 7 trajectory with each controller on its own interface
//! (vcan4, vcan12, vcan13 in the VM, each recorded by candump); both exit 0 and the
//! tracking error stays within the offline experiment's bounds.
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
    let out = std::env::var("QUARTET_VCAN_OUT").expect("QUARTET_VCAN_OUT");
    let offline = offline_fig9(&out);
    let cfg = format!("{out}/hil-{controller}.toml");
    std::fs::write(&cfg, format!("controller = \"{controller}\"\n")).unwrap();
    let plant = start_plant(iface, &["--mode", "lockstep", "--seed", "3"]);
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
        &format!("{out}/hil-{controller}.mcap"),
    ]);
    let table = String::from_utf8_lossy(&run.stderr).to_string();
    eprintln!("{table}");
    assert!(
        run.status.success(),
        "quartet run ({controller}) failed: {table}"
    );
    // SIGTERM ends the plant with its summary and exit 0.
    stop_plant(plant);
    let rms = rms_mm(&table);
    let bound = offline[controller]["rms_error_mm"].as_f64().unwrap();
    eprintln!(
        "{controller}: RMS observed error {rms:.4} mm over the processes, {bound:.4} mm offline"
    );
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
