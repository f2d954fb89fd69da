//! Who sends the SYNC, measured: the daemon (`quartet run`, on the wall clock) and
//! `quartet-plantsim --profile cia402` (realtime) once with `drives.sync = "loop"` (vcan28)
//! and once with `"kernel"` (vcan29), each under `candump -L`, whose kernel timestamps give
//! the SYNC periods; a second into Running the daemon is stopped (SIGSTOP) for 20 ms. The
//! table (`sync-jitter.txt`, and `drill:` lines) is the closing note's figure; asserted is
//! what cannot be the VM's noise: the loop's SYNC stops with the loop, the kernel's does not.
//! Real-time figures are the host's, not the emulated VM's: the table compares the two
//! modes side by side in one run, at a 5 ms period (at 1 ms the daemon on the emulated CPU
//! overran its period until it safe-stopped: compute p50 0.5 ms, p99.9 12 ms).
#![cfg(feature = "vcan-kernel-sync")]

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use quartet_tests::hil::{out_dir, spawn_quartet, start_plant, stop_plant};

/// The stall imposed on the daemon.
const STALL: Duration = Duration::from_millis(20);

/// The loop's and the SYNC's period (µs).
const PERIOD_US: f64 = 5000.0;

struct Row {
    mode: &'static str,
    syncs: usize,
    /// SYNC periods outside the stall (µs): p50, p99, max.
    period_us: [f64; 3],
    /// The longest SYNC period from the stall's start to 50 ms after its end (ms).
    stall_gap_ms: f64,
    /// SYNCs in that window.
    stall_syncs: usize,
    exit: String,
    /// Drive faults the plant reported (its event timers among them).
    watchdog_faults: u64,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

fn measure(mode: &'static str, iface: &str) -> Row {
    let out = out_dir();
    let cfg = format!("{out}/sync-{mode}.toml");
    // Nothing but the SYNC is to decide the run: a 500 ms RPDO event timer outlasts the
    // stall, and the loop's late wake-ups on the emulated CPU are no safe-stop here.
    std::fs::write(
        &cfg,
        format!(
            "controller = \"psd-projection\"\n[loop]\nperiod_us = {PERIOD_US}\n[drives]\nprofile = \"cia402\"\nsync = \"{mode}\"\n\
             event_timer_ms = 500\nsdo_timeout_ms = 5000\n[safety]\nenable_timeout_s = 60.0\nstall_limit_ms = 100.0\n\
             feedback_missing_cycles = 1000\noverrun_limit = 63\nmax_tracking_error_mm = 1000.0\n"
        ),
    )
    .unwrap();
    let plant = start_plant(iface, &["--profile", "cia402", "--seed", "28"]);
    let dump_path = format!("{out}/candump-sync-{mode}.log");
    let mut dump = Command::new("candump")
        .args(["-L", "-r", "16777216", iface])
        .stdout(std::fs::File::create(&dump_path).unwrap())
        .stderr(Stdio::null())
        .spawn()
        .expect("candump (can-utils)");
    std::thread::sleep(Duration::from_millis(300));
    let mut daemon = spawn_quartet(&["run", "--iface", iface, "--duration", "4", "--config", &cfg]);
    let t0 = Instant::now();
    while !daemon.stderr().contains("-> running") && t0.elapsed() < Duration::from_secs(120) {
        assert!(daemon.is_running(), "{}", daemon.stderr());
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        daemon.stderr().contains("-> running"),
        "{}",
        daemon.stderr()
    );
    std::thread::sleep(Duration::from_secs(1));
    let stall_from = now_s();
    daemon.signal(libc::SIGSTOP);
    std::thread::sleep(STALL);
    daemon.signal(libc::SIGCONT);
    let stall_to = now_s();
    let o = daemon.finish("the end of the run", Duration::from_secs(120));
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    std::thread::sleep(Duration::from_millis(200));
    // SAFETY: kill(2) of our own child, not yet reaped.
    unsafe { libc::kill(dump.id() as i32, libc::SIGTERM) };
    let _ = dump.wait();
    let summary = stop_plant(plant);
    match mode {
        "kernel" => assert!(
            err.contains(&format!(
                "SYNC from the kernel (SocketCAN broadcast manager) every {PERIOD_US} µs"
            )) && err.contains("phase to kernel SYNC"),
            "{err}"
        ),
        _ => assert!(!err.contains("SYNC from the kernel"), "{err}"),
    }
    assert!(
        !err.contains("the loop sends the SYNC"),
        "no fallback: {err}"
    );
    // candump -L: "(1734567890.123456) vcan28 080#".
    let mut t = vec![];
    for line in BufReader::new(std::fs::File::open(&dump_path).unwrap()).lines() {
        let line = line.unwrap();
        let mut f = line.split_whitespace();
        let (Some(ts), Some(_), Some(frame)) = (f.next(), f.next(), f.next()) else {
            continue;
        };
        if frame == "080#" {
            t.push(
                ts.trim_matches(|c| c == '(' || c == ')')
                    .parse::<f64>()
                    .unwrap(),
            );
        }
    }
    assert!(t.len() > 400, "{mode}: {} SYNCs in {dump_path}", t.len());
    let in_stall = |a: f64| a >= stall_from - 2.0 * PERIOD_US * 1e-6 && a <= stall_to + 0.05;
    let mut steady = vec![];
    let (mut gap, mut stall_syncs) = (0.0f64, 0);
    for w in t.windows(2) {
        let d = w[1] - w[0];
        if in_stall(w[0]) || in_stall(w[1]) {
            gap = gap.max(d);
            stall_syncs += 1;
        } else {
            steady.push(d * 1e6);
        }
    }
    steady.sort_by(f64::total_cmp);
    // "  fault: drive 3 CommandWatchdog at 1.2340 s" per fault.
    let faults = summary
        .lines()
        .filter(|l| l.trim_start().starts_with("fault: drive "))
        .count() as u64;
    Row {
        mode,
        syncs: t.len(),
        period_us: [
            quantile(&steady, 0.5),
            quantile(&steady, 0.99),
            *steady.last().unwrap(),
        ],
        stall_gap_ms: gap * 1e3,
        stall_syncs,
        exit: format!(
            "{} ({})",
            o.status.code().map_or("signal".into(), |c| c.to_string()),
            err.lines()
                .find(|l| l.starts_with("controller "))
                .unwrap_or("no table")
        ),
        watchdog_faults: faults,
    }
}

#[test]
fn the_kernels_sync_keeps_its_period_through_a_stalled_loop_the_loops_does_not() {
    let rows = [measure("loop", "vcan28"), measure("kernel", "vcan29")];
    let mut table = format!(
        "SYNC periods ({PERIOD_US} µs) from candump -L kernel timestamps, daemon SIGSTOPped for {} ms a second into Running\n\
         {:<8} {:>7} {:>11} {:>11} {:>11} {:>22} {:>9}\n",
        STALL.as_millis(),
        "sync",
        "SYNCs",
        "p50 (µs)",
        "p99 (µs)",
        "max (µs)",
        "stall: longest (ms)",
        "faults"
    );
    for r in &rows {
        table += &format!(
            "{:<8} {:>7} {:>11.1} {:>11.1} {:>11.1} {:>13.2} ({:>3} SYNCs) {:>9}\n",
            r.mode,
            r.syncs,
            r.period_us[0],
            r.period_us[1],
            r.period_us[2],
            r.stall_gap_ms,
            r.stall_syncs,
            r.watchdog_faults
        );
    }
    for r in &rows {
        table += &format!("  {}: exit {}\n", r.mode, r.exit);
    }
    std::fs::write(format!("{}/sync-jitter.txt", out_dir()), &table).unwrap();
    print!("{table}");
    let [lp, kernel] = &rows;
    for r in &rows {
        println!(
            "drill: SYNC from the {} — period p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; \
             a 20 ms SIGSTOP of the daemon: longest SYNC period {:.2} ms ({} SYNCs in the window), {} watchdog faults",
            r.mode,
            r.period_us[0],
            r.period_us[1],
            r.period_us[2],
            r.stall_gap_ms,
            r.stall_syncs,
            r.watchdog_faults
        );
    }
    // The loop's SYNC stops with the loop: a period at least as long as the stall.
    assert!(lp.stall_gap_ms >= 19.5, "{table}");
    // The kernel's goes on: no period near the stall's length (the VM's timer noise is a few
    // ms at worst), and about one SYNC per period of the window (≥ 74 ms of it).
    assert!(kernel.stall_gap_ms < 2.0 * PERIOD_US * 1e-3, "{table}");
    assert!(
        kernel.stall_syncs as f64 >= 0.6 * 74e3 / PERIOD_US,
        "{table}"
    );
    // Both on their period, median within the VM's timer noise.
    for r in &rows {
        assert!(
            (0.95 * PERIOD_US..1.2 * PERIOD_US).contains(&r.period_us[0]),
            "{table}"
        );
    }
    // A 500 ms event timer outlasts the stall either way.
    assert_eq!(
        (lp.watchdog_faults, kernel.watchdog_faults),
        (0, 0),
        "{table}"
    );
}
