//! The fault drills of the native profile, on CiA 402 drives over real SocketCAN: daemon
//! (`quartet run`, CANopen master) and `quartet-plantsim --profile cia402` (four CiA 402
//! nodes) as separate processes, each drill on its own interface, in lockstep, twice: with
//! the loop's SYNC (vcan18..vcan23) and with the kernel's (`drives.sync = "kernel"`, the
//! broadcast manager pacing both, vcan30..vcan35). The kernel's SYNC runs on the wall
//! clock and does not wait for the daemon as the loop's does, and the emulated CPU stalls
//! the daemon for tens of ms (at 1 ms the daemon fell behind the bus until its socket
//! dropped frames; at 5 ms with the 20 ms event timer, an 80 ms stall tripped the drives
//! at the start of Running): those drills run at 10 ms with a 200 ms event timer, the bus
//! silence long enough to outlast it. Each drill provokes its safe-stop, checks what the daemon sent and recorded,
//! then restarts (`quartet run` again: NMT reset, SDO configuration, fault reset, enable)
//! and runs on. Every drill prints its measured figure as a `drill:` line, collected by
//! run.sh.
#![cfg(feature = "vcan")]

use std::time::{Duration, Instant};

use quartet_can::transport::socketcan::SocketCanBus;
use quartet_can::transport::{Bus, Received};
use quartet_record::read::{Dir, Recording};
use quartet_tests::hil::{
    assert_every_watchdog_tripped_in, assert_ran_motion, out_dir, plant_row, quartet, recording,
    rms_mm, spawn_quartet, start_plant, stop_plant, STOP_DEADLINE,
};

/// The shared RPDO with the four target torques (‰ of rated torque, int16 LE each).
const RPDO: u32 = 0x200;

/// Who sends the SYNC in a drill: its interface and files are its own.
#[derive(Clone, Copy)]
#[cfg_attr(not(feature = "vcan-kernel-sync"), allow(dead_code))]
enum Sync {
    /// The daemon's loop, after each RPDO (vcan18..vcan23).
    Loop,
    /// The kernel's broadcast manager (vcan30..vcan35).
    Kernel,
}

impl Sync {
    /// The drill's interface: vcan`n` with the loop's SYNC, vcan`n + 12` with the kernel's.
    fn iface(self, n: u32) -> String {
        match self {
            Sync::Loop => format!("vcan{n}"),
            Sync::Kernel => format!("vcan{}", n + 12),
        }
    }

    /// The drill's file names.
    fn name(self, drill: &str) -> String {
        match self {
            Sync::Loop => format!("cia402-{drill}"),
            Sync::Kernel => format!("cia402-kernel-sync-{drill}"),
        }
    }

    /// The loop's (and the bus's) period (µs).
    fn period_us(self) -> u64 {
        match self {
            Sync::Loop => 1000,
            Sync::Kernel => 10_000,
        }
    }

    /// The drives' RPDO event timer (ms).
    fn event_timer_ms(self) -> u64 {
        match self {
            Sync::Loop => 20,
            Sync::Kernel => 200,
        }
    }

    /// Its `drives.sync`.
    fn toml(self) -> &'static str {
        match self {
            Sync::Loop => "loop",
            Sync::Kernel => "kernel",
        }
    }

    /// How a drill's line names it.
    fn label(self) -> &'static str {
        match self {
            Sync::Loop => "",
            Sync::Kernel => " (kernel SYNC)",
        }
    }

    /// What the daemon says at start.
    fn assert_said(self, err: &str) {
        let kernel = err.contains(&format!(
            "SYNC from the kernel (SocketCAN broadcast manager) every {} µs",
            self.period_us()
        ));
        assert_eq!(kernel, matches!(self, Sync::Kernel), "{err}");
        assert!(!err.contains("the loop sends the SYNC"), "{err}");
    }
}

/// A drill twice: with the loop's SYNC and with the kernel's.
macro_rules! both_syncs {
    ($drill:ident, $loop_test:ident, $kernel_test:ident) => {
        #[test]
        fn $loop_test() {
            $drill(Sync::Loop);
        }
        // Not yet in the suite (tests/Cargo.toml: vcan-kernel-sync).
        #[cfg(feature = "vcan-kernel-sync")]
        #[test]
        fn $kernel_test() {
            $drill(Sync::Kernel);
        }
    };
}

/// A configuration for CiA 402 drives (node ids 1..4) with `extra` TOML after it; a
/// restart may need a long enable timeout on the emulated CPU.
fn config(name: &str, sync: Sync, extra: &str) -> String {
    let path = format!("{}/{name}.toml", out_dir());
    std::fs::write(
        &path,
        format!(
            "[loop]\nperiod_us = {}\n[drives]\nprofile = \"cia402\"\nsync = \"{}\"\nevent_timer_ms = {}\n[safety]\nenable_timeout_s = 60.0\n{extra}",
            sync.period_us(),
            sync.toml(),
            sync.event_timer_ms()
        ),
    )
    .unwrap();
    path
}

fn run_args<'a>(iface: &'a str, cfg: &'a str, duration: &'a str, record: &'a str) -> Vec<&'a str> {
    vec![
        "run",
        "--iface",
        iface,
        "--lockstep",
        "--duration",
        duration,
        "--config",
        cfg,
        "--record",
        record,
    ]
}

fn plant_args<'a>(sync: Sync, seed: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let period_ms = match sync {
        Sync::Loop => "1",
        Sync::Kernel => "10",
    };
    let mut a = vec![
        "--mode",
        "lockstep",
        "--profile",
        "cia402",
        "--seed",
        seed,
        "--period-ms",
        period_ms,
    ];
    a.extend_from_slice(extra);
    a
}

/// The restart procedure: `quartet run` again on the same drives, `seconds` of trajectory,
/// exit 0. Returns the cycle it reached Running in.
fn restart(iface: &str, cfg: &str, name: &str, sync: Sync, seconds: &str) -> u64 {
    let path = format!("{}/{name}-restart.mcap", out_dir());
    let o = quartet(&run_args(iface, cfg, seconds, &path));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "restart: {err}");
    sync.assert_said(&err);
    assert!(err.contains("CiA 402 drives operational"), "{err}");
    assert_ran_motion(
        &err,
        seconds.parse().unwrap(),
        sync.period_us() as f64 * 1e-6,
    );
    let rec = recording(&path);
    rec.events.iter().find(|e| e.to == "running").unwrap().k
}

/// Target torques of an RPDO payload.
fn torques(data: &[u8]) -> [i16; 4] {
    std::array::from_fn(|i| i16::from_le_bytes([data[2 * i], data[2 * i + 1]]))
}

/// The controlword an SDO request writes (expedited download of 0x6040:00), if it is one.
fn controlword(id: u32, data: &[u8]) -> Option<(u8, u16)> {
    ((0x601..=0x67F).contains(&id) && data.len() == 8 && data[1..4] == [0x40, 0x60, 0x00])
        .then(|| ((id - 0x600) as u8, u16::from_le_bytes([data[4], data[5]])))
}

/// What the daemon sent from the safe-stop on: every RPDO zero torque; in the safe-stop's
/// cycle a quick stop (controlword 0x0002) to every drive; `SAFE_STOP_HOLD_CYCLES` later
/// disable voltage (0x0000) to every drive and NMT pre-operational to all. Returns the
/// cycles from quick stop to disable.
fn assert_safe_stop_sequence(rec: &Recording) -> u64 {
    let stop = rec.events.iter().find(|e| e.to == "safe-stop").unwrap();
    let tx: Vec<_> = rec
        .frames
        .iter()
        .filter(|f| f.dir == Dir::Tx && f.k >= stop.k)
        .collect();
    for f in tx.iter().filter(|f| f.frame.id() == RPDO) {
        assert_eq!(torques(f.frame.data()), [0; 4], "cycle {}", f.k);
    }
    let writes = |cw: u16| -> Vec<(u64, u8)> {
        tx.iter()
            .filter_map(|f| match controlword(f.frame.id(), f.frame.data()) {
                Some((node, c)) if c == cw => Some((f.k, node)),
                _ => None,
            })
            .collect()
    };
    let quick = writes(0x0002);
    assert_eq!(
        quick,
        (1..=4).map(|n| (stop.k, n)).collect::<Vec<_>>(),
        "quick stop to every drive in the safe-stop's cycle"
    );
    let disable = writes(0x0000);
    assert_eq!(disable.len(), 4, "{disable:?}");
    let k_disable = disable[0].0;
    assert!(disable.iter().all(|(k, _)| *k == k_disable));
    let nmt: Vec<_> = tx
        .iter()
        .filter(|f| f.frame.id() == 0x000 && f.frame.data() == [128, 0])
        .map(|f| f.k)
        .collect();
    assert_eq!(nmt, [k_disable], "NMT pre-operational with the disable");
    k_disable - stop.k
}

/// Waits until the daemon has sent `n` RPDOs with a torque in them.
fn wait_for_torque(bus: &mut SocketCanBus, n: usize, timeout: Duration) -> usize {
    let t0 = Instant::now();
    let mut seen = 0;
    while seen < n && t0.elapsed() < timeout {
        if let Ok(Some(Received::Frame(rx))) = bus.recv(Duration::from_millis(100)) {
            seen += (rx.frame.id() == RPDO && torques(rx.frame.data()) != [0; 4]) as usize;
        }
    }
    seen
}

/// SIGKILL of the drives mid-trajectory: the missing TPDOs safe-stop the run within the
/// tolerated cycles, exit 1 naming the silent drives, zero torque from that cycle on, quick
/// stop → disable → NMT pre-operational, a complete recording; new drives, and the run
/// again.
fn killing_the_drives_means_safe_stop_and_a_complete_recording(sync: Sync) {
    let iface = &sync.iface(18);
    let cfg = config(&sync.name("kill-plant"), sync, "");
    let path = format!("{}/{}.mcap", out_dir(), sync.name("kill-plant"));
    let mut listen = SocketCanBus::open(iface).unwrap();
    let mut plant = start_plant(iface, &plant_args(sync, "18", &[]));
    let daemon = spawn_quartet(&run_args(iface, &cfg, "6", &path));
    assert_eq!(
        wait_for_torque(&mut listen, 200, Duration::from_secs(120)),
        200
    );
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
    let stop = rec.events.iter().find(|e| e.to == "safe-stop").unwrap();
    assert!(
        stop.message.contains("feedback missing"),
        "{}",
        stop.message
    );
    let cycles = stop.k - last_answer;
    assert!(
        cycles <= 4,
        "safe-stop {cycles} cycles after the last TPDOs"
    );
    let hold = assert_safe_stop_sequence(&rec);
    let plant = start_plant(iface, &plant_args(sync, "18", &[]));
    let running = restart(iface, &cfg, &sync.name("kill-plant"), sync, "0.5");
    stop_plant(plant);
    println!(
        "drill: cia402{} kill plantsim — safe-stop {cycles} cycles after the last TPDOs, exit 1 \"{}\"; \
         zero torque, quick stop, disable + NMT pre-operational {hold} cycles later; recording complete ({} cycles); \
         new drives: running after {running} cycles, 0.5 s, exit 0", sync.label(),
        err.lines().last().unwrap_or(""),
        rec.cycles.len()
    );
}

/// SIGKILL of the daemon while the drives apply its torques: the RPDO event timer (20 ms,
/// the command watchdog) trips every drive, whose current goes to zero (from the plant's
/// ground truth; the drives' clock ticks on by itself once nobody sends SYNC); the run
/// again clears their faults (fault reset) and continues.
fn killing_the_daemon_trips_every_event_timer_in_20_ms(sync: Sync) {
    let iface = &sync.iface(19);
    let cfg = config(&sync.name("kill-daemon"), sync, "");
    let out = out_dir();
    let truth = format!("{out}/{}-truth.csv", sync.name("kill-daemon"));
    let path = format!("{out}/{}.mcap", sync.name("kill-daemon"));
    let mut listen = SocketCanBus::open(iface).unwrap();
    let plant = start_plant(
        iface,
        &plant_args(sync, "19", &["--idle-tick-ms", "50", "--record", &truth]),
    );
    let mut daemon = spawn_quartet(&run_args(iface, &cfg, "6", &path));
    assert_eq!(
        wait_for_torque(&mut listen, 200, Duration::from_secs(120)),
        200
    );
    assert!(daemon.is_running(), "the daemon is still running");
    daemon.signal(libc::SIGKILL);
    daemon.wait("exit after SIGKILL", STOP_DEADLINE);
    // 20 ms of the drives' clock at one period per 50 ms idle tick, and some margin.
    std::thread::sleep(Duration::from_millis(3000));
    drop(listen);
    let running = restart(iface, &cfg, &sync.name("kill-daemon"), sync, "0.5");
    let summary = stop_plant(plant);
    assert!(summary.contains("CommandWatchdog"), "{summary}");
    // The event timer is the plant's command watchdog: the same 20 ms.
    let (lo, hi, zero_max) = assert_every_watchdog_tripped_in(
        &truth,
        sync.event_timer_ms() as f64,
        sync.period_us() as f64 * 1e-3,
    );
    let t = quartet_analysis::truth::summarise(std::path::Path::new(&truth)).unwrap();
    // Each fault was cleared by the restart: Fault → Disabled, then Enabled again.
    for d in 1..=4 {
        let after: Vec<_> = t
            .transitions
            .iter()
            .filter(|tr| tr.drive == d && tr.from == "Fault")
            .collect();
        assert_eq!(after.len(), 1, "drive {d}: {:?}", t.transitions);
    }
    println!(
        "drill: cia402{} kill daemon — 4 RPDO event timers tripped {lo:.2}–{hi:.2} ms after the last RPDO, \
         currents < 10 mA within {zero_max:.2} ms; restart: faults reset, running after {running} cycles, 0.5 s, exit 0", sync.label()
    );
}

/// 5 % of the drives' TPDOs lost: the run completes, every lost TPDO is a cycle counted
/// missing (a late one too), the tracking error stays within twice that of the same run
/// without loss in one process.
fn five_percent_tpdo_loss_is_counted_and_ridden_out(sync: Sync) {
    let iface = &sync.iface(20);
    let out = out_dir();
    let cfg = config(&sync.name("loss"), sync, "");
    let path = format!("{out}/{}.mcap", sync.name("loss"));
    let plant = start_plant(iface, &plant_args(sync, "20", &["--drop-tx", "0.05"]));
    let mut args = run_args(iface, &cfg, "1", &path);
    args.extend(["--lockstep-wait-ms", "50"]);
    let o = quartet(&args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    let summary = stop_plant(plant);
    let dropped = plant_row(&summary, "injected: dropped from drive");
    let rec = recording(&path);
    let missing = rec.summary.clone().unwrap().feedback_missing;
    let mut late = [0u64; 4];
    let mut received = [0u64; 4];
    for n in 0..4 {
        let id = 0x181 + n as u32;
        received[n] = rec.ids.get(&(Dir::Rx, id)).map_or(0, |s| s.count);
        // A TPDO later than the wait arrives with the next cycle's: taken, its cycle missing.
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
            (dropped[n] + late[n]).abs_diff(missing[n]) <= 1,
            "drive {}: {} dropped + {} late, {} missing",
            n + 1,
            dropped[n],
            late[n],
            missing[n]
        );
        let share = dropped[n] as f64 / (received[n] + dropped[n]) as f64;
        assert!(
            (0.03..0.07).contains(&share),
            "drive {}: {share} lost",
            n + 1
        );
    }
    // The same run without loss, in one process: run.sh computed it natively.
    let demo = |extra: &[&str]| {
        let mut args = vec![
            "demo",
            "--lockstep",
            "--duration",
            "1",
            "--profile",
            "cia402",
            "--seed",
            "20",
        ];
        args.extend_from_slice(extra);
        let demo = quartet(&args);
        assert!(demo.status.success());
        String::from_utf8_lossy(&demo.stderr).into_owned()
    };
    let reference = match sync {
        Sync::Loop => std::fs::read_to_string(format!("{out}/demo-cia402-drill-loss.txt"))
            .unwrap_or_else(|_| demo(&[])),
        // The same period, in one process (the loop's SYNC: the embedded bus has no kernel).
        Sync::Kernel => {
            let c = format!("{out}/{}-reference.toml", sync.name("loss"));
            std::fs::write(&c, format!("[loop]\nperiod_us = {}\n", sync.period_us())).unwrap();
            demo(&["--config", &c])
        }
    };
    let (nominal, with_loss) = (rms_mm(&reference), rms_mm(&err));
    assert!(
        with_loss <= 2.0 * nominal,
        "RMS {with_loss} mm with loss vs {nominal} mm"
    );
    println!(
        "drill: cia402{} 5 % TPDO loss — lost per drive {dropped:?} of {:?} (+ {late:?} late), counted missing {missing:?}; \
         RMS error {with_loss:.4} mm vs {nominal:.4} mm without loss ({:.2}x)", sync.label(),
        std::array::from_fn::<u64, 4, _>(|i| received[i] + dropped[i]),
        with_loss / nominal
    );
}

/// A drive fault at 0.5 s of drive 3: its EMCY (0x2310, continuous overcurrent) safe-stops
/// the run in the cycle that takes it or the next, named with code, meaning and error
/// register in the exit message, the summary and the recording's events; the run again
/// resets the fault.
fn a_drive_fault_emcy_means_safe_stop_with_its_code_everywhere(sync: Sync) {
    let iface = &sync.iface(21);
    let out = out_dir();
    let cfg = config(&sync.name("emcy"), sync, "");
    let plan = format!("{out}/{}-plan.toml", sync.name("emcy"));
    std::fs::write(
        &plan,
        "[[drive_fault]]\ndrive = 3\nat_s = 0.5\ncode = \"Overcurrent\"\n",
    )
    .unwrap();
    let path = format!("{out}/{}.mcap", sync.name("emcy"));
    let plant = start_plant(iface, &plant_args(sync, "21", &["--faults", &plan]));
    let o = quartet(&run_args(iface, &cfg, "3", &path));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let named = "drive 3 emergency 0x2310 (continuous overcurrent, error register 0x03)";
    assert!(err.contains(&format!("safe-stop: {named}")), "{err}");
    let rec = recording(&path);
    let stop = rec.events.iter().find(|e| e.to == "safe-stop").unwrap();
    assert!(stop.message.contains(named), "{}", stop.message);
    assert_eq!(rec.summary.clone().unwrap().reason, named);
    let k_emcy = rec
        .frames
        .iter()
        .find(|f| f.dir == Dir::Rx && f.frame.id() == 0x083)
        .map(|f| {
            assert_eq!(f.frame.data()[..3], [0x10, 0x23, 0x03]);
            f.k
        })
        .expect("drive 3's EMCY in the recording");
    let latency = stop.k - k_emcy;
    assert!(latency <= 1, "safe-stop {latency} cycles after the EMCY");
    let hold = assert_safe_stop_sequence(&rec);
    let running = restart(iface, &cfg, &sync.name("emcy"), sync, "0.5");
    stop_plant(plant);
    println!(
        "drill: cia402{} drive fault — EMCY 0x2310 reg 0x03 of drive 3 taken in cycle {k_emcy}, safe-stop {latency} later, \
         named in exit message, summary and /events; quick stop, disable {hold} cycles later; restart: fault reset, \
         running after {running} cycles, 0.5 s, exit 0", sync.label()
    );
}

/// Drive 2's heartbeats lost from 0.5 s of its clock on (its TPDOs still arrive): the
/// heartbeat consumer (3 × 100 ms) safe-stops the run naming the drive and the silence;
/// after the loss ends, the run again.
fn a_lost_heartbeat_means_safe_stop_naming_the_drive(sync: Sync) {
    let iface = &sync.iface(22);
    let out = out_dir();
    let cfg = config(&sync.name("heartbeat"), sync, "");
    let plan = format!("{out}/{}-plan.toml", sync.name("heartbeat"));
    std::fs::write(
        &plan,
        "[[heartbeat_loss]]\ndrive = 2\nfrom_s = 0.5\nduration_s = 0.45\n",
    )
    .unwrap();
    let path = format!("{out}/{}.mcap", sync.name("heartbeat"));
    let plant = start_plant(iface, &plant_args(sync, "22", &["--faults", &plan]));
    let o = quartet(&run_args(iface, &cfg, "3", &path));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let rec = recording(&path);
    let stop = rec.events.iter().find(|e| e.to == "safe-stop").unwrap();
    let ms: u32 = stop
        .message
        .split("heartbeat of drive 2 lost: silent for ")
        .nth(1)
        .and_then(|r| r.strip_suffix(" ms"))
        .unwrap_or_else(|| panic!("{}", stop.message))
        .parse()
        .unwrap();
    // The last heartbeat came at most one period (100 ms) before the loss began; silent
    // for more than 300 ms, counted in loop periods.
    let p = (sync.period_us() / 1000) as u32;
    assert!((300 + p..=300 + 2 * p).contains(&ms), "{ms} ms");
    let reason = format!("heartbeat of drive 2 lost: silent for {ms} ms");
    assert!(err.contains(&reason), "{err}");
    assert_eq!(rec.summary.clone().unwrap().reason, reason);
    // Until then every TPDO of drive 2 arrived: this was its heartbeat alone.
    let last = rec.cycles.iter().rfind(|c| c.k < stop.k).unwrap();
    assert!(last.fb_fresh.iter().all(|f| *f), "cycle {}", last.k);
    let hold = assert_safe_stop_sequence(&rec);
    let running = restart(iface, &cfg, &sync.name("heartbeat"), sync, "0.5");
    let summary = stop_plant(plant);
    let lost = plant_row(&summary, "injected: heartbeats lost");
    assert_eq!([lost[0], lost[2], lost[3]], [0; 3]);
    // 100 ms heartbeats in a 450 ms window (the restart's reset restarts their period).
    assert!((3..=5).contains(&lost[1]), "{lost:?}");
    println!(
        "drill: cia402{} heartbeat lost — drive 2 silent {ms} ms ({} heartbeats lost), safe-stop in cycle {} naming it; \
         disable {hold} cycles after the quick stop; restart once the loss ended: running after {running} cycles, 0.5 s, exit 0", sync.label(),
        lost[1], stop.k
    );
}

/// 50 ms of bus silence early in the run: nothing crosses in either direction (TPDOs,
/// heartbeats, SDO answers); the missing TPDOs safe-stop the run; the silence outlasts the
/// 20 ms event timers, which trip every drive; the run again resets them and continues.
fn bus_silence_means_safe_stop_and_a_restart_continues(sync: Sync) {
    let iface = &sync.iface(23);
    let out = out_dir();
    let cfg = config(&sync.name("silence"), sync, "");
    let plan = format!("{out}/{}-plan.toml", sync.name("silence"));
    // Longer than the event timer: 50 ms, or 300 ms with the kernel's SYNC's 200 ms.
    let silence_s = match sync {
        Sync::Loop => 0.05,
        Sync::Kernel => 0.3,
    };
    std::fs::write(
        &plan,
        format!("[[bus_silence]]\nfrom_s = 0.3\nduration_s = {silence_s}\n"),
    )
    .unwrap();
    let path = format!("{out}/{}.mcap", sync.name("silence"));
    // Between the runs the drives' clock ticks on by itself (one period per 50 ms without
    // a frame), so that the silence, which outlasts the first run, ends.
    let plant = start_plant(
        iface,
        &plant_args(sync, "23", &["--faults", &plan, "--idle-tick-ms", "50"]),
    );
    let mut args = run_args(iface, &cfg, "3", &path);
    args.extend(["--lockstep-wait-ms", "50"]);
    let o = quartet(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("feedback missing") && err.contains("drives 1, 2, 3, 4 went silent"),
        "{err}"
    );
    let rec = recording(&path);
    let stop = rec.events.iter().find(|e| e.to == "safe-stop").unwrap();
    let first_missing = rec
        .cycles
        .iter()
        .filter(|c| c.k < stop.k)
        .rev()
        .take_while(|c| !c.fb_fresh.iter().all(|f| *f))
        .last()
        .unwrap()
        .k;
    let latency = stop.k - first_missing + 1;
    assert!(
        latency <= 4,
        "safe-stop in the {latency}th cycle of silence"
    );
    let hold = assert_safe_stop_sequence(&rec);
    // The first heartbeat after the first run (and so after the silence): the bus speaks
    // again.
    let mut listen = SocketCanBus::open(iface).unwrap();
    let t0 = Instant::now();
    let mut heard = false;
    while !heard && t0.elapsed() < Duration::from_secs(60) {
        if let Ok(Some(Received::Frame(rx))) = listen.recv(Duration::from_millis(100)) {
            heard = rx.frame.id() == 0x701;
        }
    }
    assert!(heard, "a heartbeat after the silence");
    drop(listen);
    let running = restart(iface, &cfg, &sync.name("silence"), sync, "0.5");
    let summary = stop_plant(plant);
    assert!(
        summary.contains("CommandWatchdog"),
        "the event timers tripped: {summary}"
    );
    println!(
        "drill: cia402{} bus silence 50 ms — safe-stop in its {latency}th cycle, exit 1 naming drives 1–4; \
         disable {hold} cycles after the quick stop; restart: event-timer faults reset, running after {running} cycles, 0.5 s, exit 0", sync.label()
    );
}

both_syncs!(
    killing_the_drives_means_safe_stop_and_a_complete_recording,
    cia402_killing_the_drives_means_safe_stop_and_a_complete_recording,
    cia402_kernel_sync_killing_the_drives_means_safe_stop_and_a_complete_recording
);
both_syncs!(
    killing_the_daemon_trips_every_event_timer_in_20_ms,
    cia402_killing_the_daemon_trips_every_event_timer_in_20_ms,
    cia402_kernel_sync_killing_the_daemon_trips_every_event_timer_in_200_ms
);
both_syncs!(
    five_percent_tpdo_loss_is_counted_and_ridden_out,
    cia402_five_percent_tpdo_loss_is_counted_and_ridden_out,
    cia402_kernel_sync_five_percent_tpdo_loss_is_counted_and_ridden_out
);
both_syncs!(
    a_drive_fault_emcy_means_safe_stop_with_its_code_everywhere,
    cia402_a_drive_fault_emcy_means_safe_stop_with_its_code_everywhere,
    cia402_kernel_sync_a_drive_fault_emcy_means_safe_stop_with_its_code_everywhere
);
both_syncs!(
    a_lost_heartbeat_means_safe_stop_naming_the_drive,
    cia402_a_lost_heartbeat_means_safe_stop_naming_the_drive,
    cia402_kernel_sync_a_lost_heartbeat_means_safe_stop_naming_the_drive
);
both_syncs!(
    bus_silence_means_safe_stop_and_a_restart_continues,
    cia402_bus_silence_means_safe_stop_and_a_restart_continues,
    cia402_kernel_sync_bus_silence_means_safe_stop_and_a_restart_continues
);
