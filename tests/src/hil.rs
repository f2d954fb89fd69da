//! Processes of a HIL run on a SocketCAN interface: the emulated drives
//! (`quartet-plantsim`), the daemon (`quartet run`), a python-can node. Every wait on them
//! has a deadline ([`quartet_testkit`]); they are killed on drop.

use std::process::{Command, Output};
use std::time::{Duration, Instant};

use quartet_can::transport::socketcan::SocketCanBus;
use quartet_can::transport::{Bus, Received};
pub use quartet_testkit::Proc;

use crate::bin_dir;

/// The longest a lockstep run of a few seconds may take on the VM's emulated CPU (about
/// 10x slower than the host); past it the run is taken as hung.
pub const RUN_DEADLINE: Duration = Duration::from_secs(300);
/// The longest a process may take to exit after SIGTERM.
pub const STOP_DEADLINE: Duration = Duration::from_secs(30);

/// Starts `quartet-plantsim --iface IFACE ARGS…` and waits for the four power-up
/// heartbeats (the VM is slow to start a process).
pub fn start_plant(iface: &str, args: &[&str]) -> Proc {
    start_plant_with(iface, args, 4)
}

/// Like [`start_plant`], waiting for `heartbeats` power-up heartbeats (fewer when a drive
/// is external).
pub fn start_plant_with(iface: &str, args: &[&str], heartbeats_expected: usize) -> Proc {
    let mut listen = SocketCanBus::open(iface).expect("open the interface");
    let mut cmd = Command::new(bin_dir().join("quartet-plantsim"));
    cmd.args(["--iface", iface]).args(args);
    let mut plant = Proc::spawn("quartet-plantsim", cmd);
    let t0 = Instant::now();
    let mut heartbeats = 0;
    while heartbeats < heartbeats_expected && t0.elapsed() < Duration::from_secs(30) {
        if let Some(Received::Frame(rx)) = listen.recv(Duration::from_millis(100)).unwrap() {
            heartbeats += (0x701..=0x704).contains(&rx.frame.id()) as usize;
        }
    }
    assert_eq!(
        heartbeats,
        heartbeats_expected,
        "the drives announce themselves on {iface}; plantsim's stderr: {}",
        plant.stderr()
    );
    assert!(plant.is_running(), "plantsim exited: {}", plant.stderr());
    plant
}

/// Ends the plant with SIGTERM; asserts exit 0 and returns its stderr (the summary).
pub fn stop_plant(mut plant: Proc) -> String {
    plant.signal(libc::SIGTERM);
    let o = plant.finish("exit after SIGTERM", STOP_DEADLINE);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        o.status.success(),
        "quartet-plantsim exit {}: {err}",
        o.status
    );
    err
}

/// `quartet ARGS…` to completion (within [`RUN_DEADLINE`]).
pub fn quartet(args: &[&str]) -> Output {
    let mut cmd = Command::new(bin_dir().join("quartet"));
    cmd.args(args);
    quartet_testkit::run(&format!("quartet {}", args.join(" ")), cmd, RUN_DEADLINE)
}

/// `quartet ARGS…` in the background.
pub fn spawn_quartet(args: &[&str]) -> Proc {
    let mut cmd = Command::new(bin_dir().join("quartet"));
    cmd.args(args);
    Proc::spawn(&format!("quartet {}", args.join(" ")), cmd)
}

/// `$QUARTET_PY tests/python/SCRIPT ARGS…` (python3 when unset).
fn python_command(script: &str, args: &[&str]) -> Command {
    let py = std::env::var("QUARTET_PY").unwrap_or_else(|_| "python3".into());
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("python");
    let mut c = Command::new(py);
    c.arg(dir.join(script)).args(args);
    c
}

/// A Python script of tests/python in the background (its stdout read with [`Proc::line`]).
pub fn python(script: &str, args: &[&str]) -> Proc {
    Proc::spawn(script, python_command(script, args))
}

/// A Python script of tests/python to completion (within [`RUN_DEADLINE`]).
pub fn python_output(script: &str, args: &[&str]) -> Output {
    quartet_testkit::run(script, python_command(script, args), RUN_DEADLINE)
}

/// RMS observed error (mm) from the results table `quartet run` and `quartet demo` print.
pub fn rms_mm(table: &str) -> f64 {
    let line = table
        .lines()
        .find(|l| l.contains("tracking (observed)"))
        .unwrap_or_else(|| panic!("no tracking line in {table}"));
    let after = line.split("RMS").nth(1).unwrap();
    after.split_whitespace().next().unwrap().parse().unwrap()
}

/// Asserts that a run whose stderr is `err` stopped as asked after `seconds` of its motion
/// (`--duration`), at `period_s`: its time in Running is that, plus an approach to the
/// trajectory's start where the drives stood away from it (its event says how long) and
/// the approach's check before it (an eighth of it, in whole periods), within two periods.
pub fn assert_ran_motion(err: &str, seconds: f64, period_s: f64) {
    let ran: f64 = err
        .split("stopped after ")
        .nth(1)
        .and_then(|t| t.split(" s running (stop requested)").next()?.parse().ok())
        .unwrap_or_else(|| panic!("no graceful stop in {err}"));
    let approach_s: f64 = err
        .split("to the trajectory's start over ")
        .nth(1)
        .map_or(0.0, |t| t.split(" s").next().unwrap().parse().unwrap());
    let check_s = (approach_s / 8.0 / period_s).ceil() * period_s;
    let want = check_s + approach_s + seconds;
    assert!(
        (ran - want).abs() <= 2.0 * period_s,
        "{ran} s running, expected {want} s ({check_s} + {approach_s} + {seconds}): {err}"
    );
}

/// Where the vcan suite keeps its files (`$QUARTET_VCAN_OUT`).
pub fn out_dir() -> String {
    std::env::var("QUARTET_VCAN_OUT").expect("QUARTET_VCAN_OUT")
}

/// A recording read with its frames.
pub fn recording(path: &str) -> quartet_record::read::Recording {
    quartet_record::read::read(
        std::path::Path::new(path),
        quartet_record::read::ReadOptions {
            keep_frames: true,
            progress: None,
        },
    )
    .unwrap()
}

/// A row of four numbers from the plant's exit summary.
pub fn plant_row(summary: &str, name: &str) -> [u64; 4] {
    let l = summary
        .lines()
        .find(|l| l.trim_start().starts_with(name))
        .unwrap_or_else(|| panic!("{name} in {summary}"));
    let v: Vec<u64> = l[l.find(name).unwrap() + name.len()..]
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    [v[0], v[1], v[2], v[3]]
}

/// From the plant's ground truth `truth` (CSV): every drive's command watchdog tripped
/// (Enabled → Fault) 20 ± 2 ms after its last command, and its current reached zero within
/// 5 ms. Returns the earliest and latest trip (ms after the last command) and the slowest
/// current decay (ms).
pub fn assert_every_watchdog_tripped_in_20_ms(truth: &str) -> (f64, f64, f64) {
    assert_every_watchdog_tripped_in(truth, 20.0, 1.0)
}

/// Like [`assert_every_watchdog_tripped_in_20_ms`] for a watchdog of `deadline_ms` in
/// periods of `period_ms`: tripped `deadline_ms` ± 2 periods after the last command, the
/// current zero within 5 ms or a period, whichever is longer.
pub fn assert_every_watchdog_tripped_in(
    truth: &str,
    deadline_ms: f64,
    period_ms: f64,
) -> (f64, f64, f64) {
    let t = quartet_analysis::truth::summarise(std::path::Path::new(truth)).unwrap();
    let trips: Vec<_> = t
        .transitions
        .iter()
        .filter(|tr| tr.from == "Enabled" && tr.to == "Fault")
        .collect();
    assert_eq!(trips.len(), 4, "{:?}", t.transitions);
    let (mut lo, mut hi, mut zero_max) = (f64::INFINITY, 0.0f64, 0.0f64);
    for tr in &trips {
        let since = tr.since_last_command_ms.unwrap();
        let zero = tr.current_zero_after_ms.expect("current reaches zero");
        // 20 ± 2 ms, the ground truth's times in whole periods summed as floats (22 comes
        // out as 22.00000000000002). A CiA 402 node's deadline runs from its last RPDO
        // (CiA 301): when the daemon dies between an RPDO and its SYNC, that RPDO was never
        // applied, and the trip comes a period after the last command applied: 22.
        let (lo_ok, hi_ok) = (deadline_ms - 2.0 * period_ms, deadline_ms + 2.0 * period_ms);
        assert!(
            (lo_ok - 1e-9..=hi_ok + 1e-9).contains(&since),
            "drive {}: tripped {since} ms after its last command",
            tr.drive
        );
        assert!(
            zero <= 5.0f64.max(period_ms),
            "drive {}: current zero {zero} ms after the trip",
            tr.drive
        );
        (lo, hi, zero_max) = (lo.min(since), hi.max(since), zero_max.max(zero));
    }
    (lo, hi, zero_max)
}
