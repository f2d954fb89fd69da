//! HIL across processes on real SocketCAN (vcan3 in the VM): `quartet-plantsim` and
//! `quartet run` as two processes in lockstep, the Fig. 7 trajectory with each controller;
//! both exit 0 and the tracking error stays within the offline experiment's bounds.
#![cfg(feature = "vcan")]

use std::process::{Child, Command, Stdio};

use quartet_dbc::transport::socketcan::SocketCanBus;
use quartet_dbc::transport::{Bus, Received};
use quartet_tests::bin_dir;

struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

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
        // Listen first, start the drives, wait for their power-up heartbeats (the VM is slow
        // to start a process), then start the daemon.
        let mut listen = SocketCanBus::open("vcan3").unwrap();
        let plant = Proc(
            Command::new(bin_dir().join("quartet-plantsim"))
                .args(["--iface", "vcan3", "--mode", "lockstep", "--seed", "3"])
                .stderr(Stdio::piped())
                .spawn()
                .unwrap(),
        );
        let t0 = std::time::Instant::now();
        let mut heartbeats = 0;
        while heartbeats < 4 && t0.elapsed() < std::time::Duration::from_secs(30) {
            if let Some(Received::Frame(rx)) =
                listen.recv(std::time::Duration::from_millis(100)).unwrap()
            {
                heartbeats += (0x701..=0x704).contains(&rx.frame.id()) as usize;
            }
        }
        assert_eq!(heartbeats, 4, "the drives announce themselves");
        drop(listen);
        let run = Command::new(bin_dir().join("quartet"))
            .args([
                "run",
                "--iface",
                "vcan3",
                "--lockstep",
                "--duration",
                "6",
                "--config",
                &cfg,
                "--record",
                &format!("{out}/hil-{controller}.mcap"),
            ])
            .output()
            .unwrap();
        let table = String::from_utf8_lossy(&run.stderr).to_string();
        eprintln!("{table}");
        assert!(
            run.status.success(),
            "quartet run ({controller}) failed: {table}"
        );
        // SIGTERM ends the plant with its summary and exit 0.
        // SAFETY: kill(2) of our child.
        unsafe { libc::kill(plant.0.id() as i32, libc::SIGTERM) };
        let mut plant = plant;
        let status = plant.0.wait().unwrap();
        assert!(status.success(), "quartet-plantsim exit {status}");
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
