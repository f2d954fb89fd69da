//! Fault drills over real SocketCAN, daemon and drives as separate processes (each drill on
//! its own interface, vcan5..vcan11; lockstep unless the drill is about wall-clock time).
//! Every drill prints its measured figure as a `drill:` line, collected by run.sh.
#![cfg(feature = "vcan")]

use std::time::{Duration, Instant};

use quartet_can::transport::socketcan::SocketCanBus;
use quartet_can::transport::{Bus, Received};
use quartet_dbc::{decode, CurrentEnable, Message};
use quartet_model::trajectory::{file::waypoints_toml, Trajectory};
use quartet_record::read::{Dir, Recording, RUNNING};
use quartet_tests::hil::{
    assert_every_watchdog_tripped_in_20_ms, assert_ran_motion, out_dir, plant_row, python,
    python_output, quartet, recording, spawn_quartet, start_plant, start_plant_with, stop_plant,
    STOP_DEADLINE,
};

/// The current commands a recording sent, as payloads, in order.
fn commands(rec: &Recording) -> Vec<Vec<u8>> {
    rec.frames
        .iter()
        .filter(|f| f.dir == Dir::Tx && f.frame.id() == 0x100)
        .map(|f| f.frame.data().to_vec())
        .collect()
}

/// Waits until the daemon has sent `n` commands that apply a setpoint.
fn wait_for_applied_commands(bus: &mut SocketCanBus, n: usize, timeout: Duration) -> usize {
    let t0 = Instant::now();
    let mut applied = 0;
    while applied < n && t0.elapsed() < timeout {
        if let Ok(Some(Received::Frame(rx))) = bus.recv(Duration::from_millis(100)) {
            if let Some(Ok(Message::CurrentCommand(c))) =
                rx.frame.std_id().map(|id| decode(id, rx.frame.data()))
            {
                applied += (c.current_enable(1) == Some(CurrentEnable::ApplySetpoint)) as usize;
            }
        }
    }
    applied
}

fn run_args<'a>(iface: &'a str, duration: &'a str, record: &'a str) -> Vec<&'a str> {
    vec![
        "run",
        "--iface",
        iface,
        "--lockstep",
        "--duration",
        duration,
        "--record",
        record,
    ]
}

/// Corrupted CRCs, replayed frames and frames the DBC does not know, injected by a
/// python-can node during a run: all rejected and counted exactly, and the motion is the
/// same bit for bit as a run without them (same seed, lockstep). The node injects only at
/// the head of the bus (a replay that lands 11 frames late could pass as fresh) and
/// measures how late its replays landed; the plant paces the lockstep run at 8 ms a period
/// (2000 periods, 16 s on the wall) so that a python-can node in the emulated VM, beside
/// another test, catches up with the bus often enough to inject its whole plan (due by a
/// drive's 240th frame, allowed until its 1800th). Unpaced it
/// injected 0 of 24 in one CI run and 8 of 24 in another; paced at 4 ms for 1 s, 16 of 24
/// in a CI run where it had read about 150 frames of drive 1 by the end.
#[test]
fn injected_crc_errors_replays_and_foreign_frames_are_all_rejected() {
    let out = out_dir();
    let iface = "vcan5";
    let clean = format!("{out}/drill-clean.mcap");
    let plant = start_plant(iface, &["--mode", "lockstep", "--seed", "5"]);
    let o = quartet(&run_args(iface, "2", &clean));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    stop_plant(plant);
    let dirty = format!("{out}/drill-injected.mcap");
    let plant = start_plant(
        iface,
        &["--mode", "lockstep", "--seed", "5", "--pace-ms", "8"],
    );
    let mut inj = python(
        "inject.py",
        &[
            iface,
            "--per-drive",
            "6",
            "--foreign",
            "5",
            "--window",
            "1800",
        ],
    );
    assert_eq!(inj.line("its ready line", Duration::from_secs(60)), "ready");
    let o = quartet(&run_args(iface, "2", &dirty));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    inj.signal(libc::SIGTERM);
    let injected: serde_json::Value =
        serde_json::from_str(&inj.line("what it injected, after SIGTERM", STOP_DEADLINE)).unwrap();
    assert!(inj.wait("exit after its report", STOP_DEADLINE).success());
    stop_plant(plant);
    let rec = recording(&dirty);
    let s = rec.summary.clone().expect("a complete recording");
    let crc: Vec<u64> = serde_json::from_value(injected["crc"].clone()).unwrap();
    let replay: Vec<u64> = serde_json::from_value(injected["replay"].clone()).unwrap();
    let foreign = injected["foreign"].as_u64().unwrap();
    // The plan: 6 per drive, CRC and replay alternating; 5 of each of 4 foreign kinds.
    assert_eq!(crc, [3; 4], "bad CRCs injected: {injected}");
    assert_eq!(replay, [3; 4], "replays injected: {injected}");
    assert_eq!(foreign, 20, "foreign frames injected: {injected}");
    // The precondition of "rejected": a copy of frame n - 1 landing after frame n + j is
    // stale for the 4-bit counter while 1 + j <= 11.
    let lag = injected["replay_lag_max"].as_u64().unwrap();
    assert!(
        lag <= 10,
        "a replay landed {lag} frames after its decision: {injected}"
    );
    assert_eq!(
        s.crc_errors.to_vec(),
        crc,
        "every corrupted CRC rejected and counted"
    );
    assert_eq!(
        s.counter_errors.to_vec(),
        replay,
        "every replay rejected and counted"
    );
    assert_eq!(
        s.foreign, foreign,
        "every foreign frame ignored and counted"
    );
    assert_eq!(s.reason, "stop requested");
    let (a, b) = (commands(&recording(&clean)), commands(&rec));
    assert_eq!(a.len(), b.len());
    let same = a.iter().zip(&b).filter(|(x, y)| x == y).count();
    assert_eq!(same, a.len(), "the commands equal those of the clean run");
    let injection_line = format!(
        "drill: injection — {} bad CRC + {} replays (lag 1, landed ≤ {lag} frames late) + {} \
         foreign frames injected; rejected and counted: {} + {} + {}; {} of {} commands \
         identical to the clean run",
        crc.iter().sum::<u64>(),
        replay.iter().sum::<u64>(),
        foreign,
        s.crc_errors.iter().sum::<u64>(),
        s.counter_errors.iter().sum::<u64>(),
        s.foreign,
        same,
        a.len()
    );
    println!("{injection_line}");
    // 5 % of the drives' frames lost: the run completes, every loss is counted as missing
    // feedback, the tracking error stays within twice the clean run's.
    let lossy = format!("{out}/drill-loss.mcap");
    let plant = start_plant(
        iface,
        &["--mode", "lockstep", "--seed", "5", "--drop-tx", "0.05"],
    );
    let mut args = run_args(iface, "1", &lossy);
    args.extend(["--lockstep-wait-ms", "50"]);
    let o = quartet(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let summary = stop_plant(plant);
    let answered = plant_row(&summary, "valid commands");
    let rec = recording(&lossy);
    let missing = rec.summary.clone().unwrap().feedback_missing;
    let mut lost = [0u64; 4];
    let mut late = [0u64; 4];
    for n in 0..4 {
        let id = 0x181 + n as u32;
        let received = rec.ids.get(&(Dir::Rx, id)).map_or(0, |s| s.count);
        lost[n] = answered[n] - received;
        // An answer later than the wait (the emulated CPU stalls now and then) is missing in
        // its cycle and arrives with the next one's: taken, but its cycle counted missing.
        let mut per_cycle = std::collections::BTreeMap::<u64, u64>::new();
        for f in rec
            .frames
            .iter()
            .filter(|f| f.dir == Dir::Rx && f.frame.id() == id)
        {
            *per_cycle.entry(f.k).or_default() += 1;
        }
        late[n] = per_cycle.values().map(|c| c - 1).sum();
        assert!(
            (lost[n] + late[n]).abs_diff(missing[n]) <= 1,
            "drive {}: {} lost + {} late, {} missing",
            n + 1,
            lost[n],
            late[n],
            missing[n]
        );
        let share = lost[n] as f64 / answered[n] as f64;
        assert!(
            (0.03..0.07).contains(&share),
            "drive {}: {share} lost",
            n + 1
        );
    }
    let rms = |r: &Recording| {
        quartet_analysis::metrics::compute(r, 1e-3, None)
            .tracking
            .position_mm
            .rms
    };
    let (nominal, with_loss) = (rms(&recording(&clean)), rms(&rec));
    assert!(
        with_loss <= 2.0 * nominal,
        "RMS {with_loss} mm with loss vs {nominal} mm"
    );
    println!(
        "drill: 5 % loss — feedback lost per drive {lost:?} of {answered:?} answered (+ {late:?} late), counted missing {missing:?}; \
         RMS error {with_loss:.4} mm vs {nominal:.4} mm without loss ({:.2}x)",
        with_loss / nominal
    );
}

/// 50 ms of bus silence while holding at the start: safe-stop on missing feedback; then the
/// restart procedure (run again: it clears the drives' faults, enables them and continues).
#[test]
fn bus_silence_means_safe_stop_and_a_restart_continues() {
    let out = out_dir();
    let iface = "vcan9";
    let plan = format!("{out}/drill-silence.toml");
    std::fs::write(&plan, "[[bus_silence]]\nfrom_s = 0.3\nduration_s = 0.05\n").unwrap();
    let plant = start_plant(
        iface,
        &["--mode", "lockstep", "--seed", "9", "--faults", &plan],
    );
    let first = format!("{out}/drill-silence.mcap");
    let mut args = run_args(iface, "3", &first);
    args.extend(["--lockstep-wait-ms", "50"]);
    let o = quartet(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("feedback missing") && err.contains("drives 1, 2, 3, 4 went silent"),
        "{err}"
    );
    let rec = recording(&first);
    let stop = rec.events.iter().find(|e| e.to == "safe-stop").unwrap();
    // The first cycle without answers (the silence began at 0.3 s of the drives' clock).
    let first_missing = rec
        .cycles
        .iter()
        .find(|c| c.state == RUNNING && c.k > 280 && !c.fb_fresh.iter().all(|f| *f))
        .unwrap()
        .k;
    assert!(
        (295..=305).contains(&first_missing),
        "silence seen from cycle {first_missing}"
    );
    let latency = stop.k - first_missing + 1;
    assert!(
        latency <= 4,
        "safe-stop in the {latency}th cycle of silence"
    );
    // The restart procedure: run again (a slow bus may need a longer enable timeout).
    let cfg = format!("{out}/drill-restart.toml");
    std::fs::write(&cfg, "[safety]\nenable_timeout_s = 60.0\n").unwrap();
    let second = format!("{out}/drill-restart.mcap");
    let mut args = run_args(iface, "1", &second);
    args.extend(["--lockstep-wait-ms", "50", "--config", &cfg]);
    let o = quartet(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "restart: {err}");
    assert_ran_motion(&err, 1.0, 1e-3);
    let summary = stop_plant(plant);
    assert!(
        summary.contains("CommandWatchdog"),
        "the silence tripped the watchdogs: {summary}"
    );
    let rec = recording(&second);
    let running = rec.events.iter().find(|e| e.to == "running").unwrap();
    println!(
        "drill: bus silence 50 ms — safe-stop in its {latency}th cycle, exit 1 naming drives 1–4; \
         restart: faults cleared and drives enabled after {} cycles (the rest of the silence), 1 s of trajectory, exit 0",
        running.k
    );
}

/// SIGKILL of the drives mid-trajectory: safe-stop on missing feedback, zero current from
/// that cycle on, exit 1 naming the silent drives, a complete recording.
#[test]
fn killing_the_drives_means_safe_stop_and_a_complete_recording() {
    let out = out_dir();
    let iface = "vcan6";
    let path = format!("{out}/drill-kill-plant.mcap");
    let mut listen = SocketCanBus::open(iface).unwrap();
    let mut plant = start_plant(iface, &["--mode", "lockstep", "--seed", "6"]);
    let daemon = spawn_quartet(&run_args(iface, "6", &path));
    let applied = wait_for_applied_commands(&mut listen, 300, Duration::from_secs(120));
    assert_eq!(applied, 300);
    plant.signal(libc::SIGKILL);
    drop(plant);
    let o = daemon.finish(
        "its safe-stop after the drives died",
        Duration::from_secs(60),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("drives 1, 2, 3, 4 went silent"), "{err}");
    let rec = recording(&path);
    assert!(rec.recovery.complete, "{:?}", rec.recovery);
    let last_answer = rec
        .cycles
        .iter()
        .filter(|c| c.fb_fresh.iter().all(|f| *f))
        .map(|c| c.k)
        .max()
        .unwrap();
    let stop = rec
        .events
        .iter()
        .find(|e| e.to == "safe-stop")
        .expect("a safe-stop event");
    assert!(
        stop.message.contains("feedback missing"),
        "{}",
        stop.message
    );
    let cycles = stop.k - last_answer;
    assert!(
        cycles <= 4,
        "safe-stop {cycles} cycles after the last answer"
    );
    // From the safe-stop cycle on, every command is zero current.
    for f in rec
        .frames
        .iter()
        .filter(|f| f.dir == Dir::Tx && f.k >= stop.k)
    {
        if let Some(Ok(Message::CurrentCommand(c))) =
            f.frame.std_id().map(|id| decode(id, f.frame.data()))
        {
            for n in 1..=4 {
                assert_eq!(c.current_setpoint_a(n), Some(0.0));
                assert_eq!(c.current_enable(n), Some(CurrentEnable::ZeroCurrent));
            }
        }
    }
    println!(
        "drill: kill plantsim — safe-stop {cycles} cycles after the last answer ({} missing cycles tolerated), \
         exit 1 \"{}\", recording complete ({} cycles)",
        cycles - 1,
        err.lines().last().unwrap_or(""),
        rec.cycles.len()
    );
}

/// A drive fault injected at t = 1 s: safe-stop with the fault code in the exit message,
/// the summary and the recording's events.
#[test]
fn a_drive_fault_means_safe_stop_with_its_code_everywhere() {
    let out = out_dir();
    let iface = "vcan7";
    let plan = format!("{out}/drill-fault.toml");
    std::fs::write(
        &plan,
        "[[drive_fault]]\ndrive = 3\nat_s = 1.0\ncode = \"Overcurrent\"\n",
    )
    .unwrap();
    let path = format!("{out}/drill-fault.mcap");
    let plant = start_plant(
        iface,
        &["--mode", "lockstep", "--seed", "7", "--faults", &plan],
    );
    let o = quartet(&run_args(iface, "3", &path));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("safe-stop: drive 3 reports fault Overcurrent"),
        "{err}"
    );
    stop_plant(plant);
    let rec = recording(&path);
    let stop = rec.events.iter().find(|e| e.to == "safe-stop").unwrap();
    assert!(
        stop.message.contains("drive 3 reports fault Overcurrent"),
        "{}",
        stop.message
    );
    assert!(rec.summary.unwrap().reason.contains("Overcurrent"));
    // The drive's emergency frame: raised at 1.000 s of its clock; the daemon stops in the
    // cycle that takes it or the next.
    let (k_em, uptime) = rec
        .frames
        .iter()
        .filter(|f| f.dir == Dir::Rx && f.frame.id() == 0x083)
        .find_map(|f| match decode(0x083, f.frame.data()) {
            Ok(Message::DriveEmergency(e)) => Some((f.k, e.uptime_ms())),
            _ => None,
        })
        .expect("drive 3's emergency frame in the recording");
    assert!(
        (999..=1002).contains(&uptime),
        "fault raised at {uptime} ms"
    );
    let latency = stop.k as i64 - k_em as i64;
    assert!(
        (0..=1).contains(&latency),
        "safe-stop {latency} cycles after the emergency frame arrived"
    );
    println!(
        "drill: drive fault — Overcurrent on drive 3 raised at {uptime} ms of the drives' clock, \
         its emergency frame taken in cycle {k_em}, safe-stop in cycle {} ({latency} later); code in exit message, summary and /events",
        stop.k
    );
}

/// SIGKILL of the daemon while the drives apply its setpoints: every drive's watchdog
/// trips 20 ± 2 ms after its last command and its current goes to zero (from the plant's
/// ground truth; in lockstep the drives' clock ticks on by itself, slowly, once nobody
/// commands); the recording stays readable up to about the last second (Python mcap
/// NonSeekingReader, `pymcap-cli recover`).
#[test]
fn killing_the_daemon_trips_every_watchdog_in_20_ms() {
    let out = out_dir();
    let iface = "vcan8";
    let truth = format!("{out}/drill-kill-daemon-truth.csv");
    let path = format!("{out}/drill-kill-daemon.mcap");
    let mut listen = SocketCanBus::open(iface).unwrap();
    let plant = start_plant(
        iface,
        &[
            "--mode",
            "lockstep",
            "--idle-tick-ms",
            "50",
            "--seed",
            "8",
            "--record",
            &truth,
        ],
    );
    let mut daemon = spawn_quartet(&run_args(iface, "6", &path));
    let applied = wait_for_applied_commands(&mut listen, 300, Duration::from_secs(120));
    assert_eq!(applied, 300);
    // Count every command until the kill, on a thread (a socket buffer would overflow).
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let counter = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut n = 0u64;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if let Ok(Some(Received::Frame(rx))) = listen.recv(Duration::from_millis(50)) {
                    n += (rx.frame.id() == 0x100) as u64;
                }
            }
            n
        })
    };
    std::thread::sleep(Duration::from_millis(1500));
    assert!(daemon.is_running(), "the daemon is still running");
    daemon.signal(libc::SIGKILL);
    daemon.wait("exit after SIGKILL", STOP_DEADLINE);
    // 20 ms of the drives' clock at one period per 50 ms idle tick, and some margin.
    std::thread::sleep(Duration::from_millis(3000));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let after = counter.join().unwrap();
    stop_plant(plant);
    let (lo, hi, zero_max) = assert_every_watchdog_tripped_in_20_ms(&truth);
    // The killed daemon's recording: readable up to about its last second.
    let rec = recording(&path);
    assert!(!rec.recovery.complete);
    let last_k = rec.cycles.last().unwrap().k;
    let on_bus = 300 + after;
    assert!(
        last_k + 1000 >= on_bus,
        "recording ends at cycle {last_k}, ≥ {on_bus} commands on the bus"
    );
    let recovered = format!("{out}/drill-kill-daemon-recovered.mcap");
    let check = python_output("check_killed_mcap.py", &[&path, &recovered]);
    let report = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success(),
        "{report} {}",
        String::from_utf8_lossy(&check.stderr)
    );
    println!(
        "drill: kill daemon — 4 watchdogs tripped {lo:.2}–{hi:.2} ms after the last command, currents < 10 mA \
         within {zero_max:.2} ms; recording readable to cycle {last_k} of ≥ {on_bus} commands on the bus; {}",
        report.trim()
    );
}

/// The wall-clock smoke run: `quartet run` paced at 1 kHz on the emulated CPU (which cannot
/// keep it), safety triggers relaxed (the stall limit too: the emulated CPU stalls the loop
/// for tens of milliseconds): the loop stays alive for its duration and ends in an orderly
/// way; its overruns and lateness are reported, not asserted. It holds Fig. 7's start pose:
/// the lockstep plant's mechanism moves one period per command while the reference follows
/// the wall clock, skipped periods and all, so a motion runs ahead of the mechanism, and the
/// PSD kicked by the jumps (tracking error relaxed to 1 m) once drove it out of its
/// workspace (plantsim exit 2, CI of d17c2bb): a run that says nothing about the loop.
#[test]
fn wall_clock_smoke_run_stays_alive() {
    let out = out_dir();
    let iface = "vcan10";
    let cfg = format!("{out}/smoke-relaxed.toml");
    std::fs::write(
        &cfg,
        "controller = \"psd-projection\"\n[safety]\nfeedback_missing_cycles = 1000\noverrun_limit = 63\n\
         overrun_window_cycles = 1\nstall_limit_ms = 100.0\nmax_tracking_error_mm = 1000.0\nenable_timeout_s = 30.0\n",
    )
    .unwrap();
    let hold = format!("{out}/smoke-hold.toml");
    let start = Trajectory::fig7().start();
    std::fs::write(&hold, waypoints_toml(&[(0.5, start)])).unwrap();
    // A stall of the emulated machine beyond the configuration's largest stall limit
    // (100 ms) safe-stops the run, as it must: that run says nothing about the loop, so it
    // is run again, at most three times in all, each into a recording of its own.
    let mut attempt = 0;
    let (s, m) = loop {
        attempt += 1;
        let path = format!("{out}/smoke-realtime-{attempt}.mcap");
        let plant = start_plant(iface, &["--mode", "lockstep", "--seed", "10"]);
        let o = quartet(&[
            "run",
            "--iface",
            iface,
            "--config",
            &cfg,
            "--trajectory",
            &hold,
            "--duration",
            "1",
            "--record",
            &path,
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        let plant_summary = stop_plant(plant);
        assert!(
            matches!(o.status.code(), Some(0) | Some(1)),
            "an orderly end: {err}"
        );
        // What the lockstep plant rejected and why (not asserted: the emulated CPU decides).
        for l in plant_summary.lines().filter(|l| {
            l.contains("stale counter")
                || l.contains("dropped unread")
                || l.contains("valid commands")
        }) {
            println!(
                "drill: wall-clock smoke run {attempt}, the plant: {}",
                l.trim()
            );
        }
        let rec = recording(&path);
        assert!(rec.recovery.complete);
        let s = rec.summary.clone().unwrap();
        let m = quartet_analysis::metrics::compute(&rec, 1e-3, None);
        if m.run.cycles < 100 && s.reason.contains("stalled the loop") && attempt < 3 {
            println!(
                "drill: wall-clock smoke run {attempt} ended by the host: {}",
                s.reason
            );
            continue;
        }
        break (s, m);
    };
    assert!(
        m.run.cycles >= 100,
        "the loop ran: {} cycles, ended {} ({}), attempt {attempt}",
        m.run.cycles,
        s.state,
        s.reason
    );
    println!(
        "drill: wall-clock smoke run — attempt {attempt}: {} cycles, {} running, ended {} ({}); overruns {}, skipped periods {}, \
         lateness p50/p99/max {:.0}/{:.0}/{:.0} µs, compute p99 {:.0} µs (emulated CPU: not asserted)",
        m.run.cycles,
        m.run.running_cycles,
        s.state,
        s.reason,
        s.overruns,
        s.skipped_periods,
        m.timing.lateness_us.p50,
        m.timing.lateness_us.p99,
        m.timing.lateness_us.max,
        m.timing.compute_us.p99
    );
}

/// A third-party drive: tests/python/drive_node.py, written from the DBC alone (cantools),
/// speaks for drive 4 while quartet-plantsim simulates its motor (`--external-drive 4`)
/// and the other three drives. The daemon controls it; its commands are bit-identical to a
/// run in which quartet-plantsim is drive 4 (same seed, lockstep).
#[test]
fn a_third_party_drive_node_written_from_the_dbc_is_controlled() {
    let out = out_dir();
    let iface = "vcan11";
    let reference = format!("{out}/third-party-reference.mcap");
    let plant = start_plant(iface, &["--mode", "lockstep", "--seed", "11"]);
    // The node is Python on an emulated CPU: the daemon waits for late answers (5 s) rather
    // than count them missing, so the commands depend on the node's content, not its speed.
    let mut args = run_args(iface, "1", &reference);
    args.extend(["--lockstep-wait-ms", "5000"]);
    let o = quartet(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    stop_plant(plant);
    let path = format!("{out}/third-party.mcap");
    let mut listen = SocketCanBus::open(iface).unwrap();
    let plant = start_plant_with(
        iface,
        &[
            "--mode",
            "lockstep",
            "--seed",
            "11",
            "--external-drive",
            "4",
        ],
        3,
    );
    // The emulated CPU stalls for tens of ms: the node's wall-clock watchdog is relaxed.
    let mut node = python(
        "drive_node.py",
        &[iface, "--node", "4", "--watchdog-ms", "5000"],
    );
    assert_eq!(
        node.line("its ready line", Duration::from_secs(60)),
        "ready"
    );
    // Three heartbeats from the plant, one from the node.
    let t0 = Instant::now();
    let mut seen = std::collections::BTreeSet::new();
    while seen.len() < 4 && t0.elapsed() < Duration::from_secs(30) {
        if let Ok(Some(Received::Frame(rx))) = listen.recv(Duration::from_millis(100)) {
            if (0x701..=0x704).contains(&rx.frame.id()) {
                seen.insert(rx.frame.id());
            }
        }
    }
    assert_eq!(seen.len(), 4, "heartbeats from {seen:x?}");
    drop(listen);
    let mut args = run_args(iface, "1", &path);
    args.extend(["--lockstep-wait-ms", "5000"]);
    let o = quartet(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    node.signal(libc::SIGTERM);
    let stats: serde_json::Value =
        serde_json::from_str(&node.line("its statistics after SIGTERM", STOP_DEADLINE)).unwrap();
    assert!(node
        .wait("exit after its statistics", STOP_DEADLINE)
        .success());
    stop_plant(plant);
    let (a, b) = (
        commands(&recording(&reference)),
        commands(&recording(&path)),
    );
    assert_eq!(a.len(), b.len());
    let same = a.iter().zip(&b).filter(|(x, y)| x == y).count();
    assert_eq!(
        same,
        a.len(),
        "the commands equal those of the run with the emulated drive 4"
    );
    let rec = recording(&path);
    let fb4 = rec.ids.get(&(Dir::Rx, 0x184)).map_or(0, |s| s.count);
    assert_eq!(
        fb4,
        rec.cycles.len() as u64 - 1,
        "drive 4 answered every command"
    );
    assert_eq!(stats["rejected_crc"], 0);
    assert_eq!(stats["rejected_counter"], 0);
    assert_eq!(stats["commands"].as_u64().unwrap(), a.len() as u64);
    println!(
        "drill: third-party drive — drive_node.py (python-can + cantools, from the DBC) as drive 4: {} commands \
         accepted, {} feedback frames sent, {} heartbeats, 0 rejected; {same} of {} daemon commands identical to the \
         run with the emulated drive 4",
        stats["commands"], stats["feedback"], stats["heartbeats"], a.len()
    );
}
