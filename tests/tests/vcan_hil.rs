//! HIL across processes on real SocketCAN (vcan4 in the VM, recorded by candump): `quartet-plantsim` and
//! `quartet run` as two processes in lockstep, the Fig. 7 trajectory with each controller;
//! both exit 0 and the tracking error stays within the offline experiment's bounds.
#![cfg(feature = "vcan")]

use std::process::Command;

use quartet_tests::bin_dir;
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

#[test]
fn closed_loop_across_processes_for_each_controller() {
    let out = std::env::var("QUARTET_VCAN_OUT").expect("QUARTET_VCAN_OUT");
    // Offline bounds (quartet experiment fig9, 6 s): RMS observed error per controller, mm.
    let fig9 = Command::new(bin_dir().join("quartet"))
        .args(["experiment", "fig9", "--json", "--out", &out])
        .output()
        .unwrap();
    assert!(fig9.status.success());
    let offline: serde_json::Value = serde_json::from_slice(&fig9.stdout).unwrap();
    for controller in ["psd-projection", "gpc", "gpc-incremental"] {
        let cfg = format!("{out}/hil-{controller}.toml");
        std::fs::write(&cfg, format!("controller = \"{controller}\"\n")).unwrap();
        let plant = start_plant("vcan4", &["--mode", "lockstep", "--seed", "3"]);
        let run = quartet(&[
            "run",
            "--iface",
            "vcan4",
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
        eprintln!("{controller}: RMS observed error {rms:.4} mm over the processes, {bound:.4} mm offline");
        assert!(
            rms <= 1.5 * bound,
            "{controller}: {rms} mm vs offline {bound} mm"
        );
        assert!(
            table.contains("stopped after 6.000 s running (stop requested)"),
            "{table}"
        );
    }
}
