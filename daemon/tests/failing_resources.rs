//! A failing resource is an event with its cause, never a hang or a lost run: a closed
//! stderr (`quartet demo 2>&1 | head -1`) and a recording that hits the file-size limit
//! (what a full disk looks like to the recorder) mid-run.

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use quartet_record::read::{read, ReadOptions};

fn tmp(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("quartet-failing-{}-{name}", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

#[test]
fn a_closed_stderr_neither_stops_the_run_nor_loses_the_recording() {
    let rec = tmp("closed-stderr.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_quartet"))
        .args(["demo", "--lockstep", "--duration", "3", "--record"])
        .arg(&rec)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read the first line, then close the pipe: every later write to stderr fails (EPIPE).
    let mut first = String::new();
    BufReader::new(child.stderr.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.starts_with("quartet demo:"), "{first}");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("quartet demo did not end within 120 s after its stderr closed");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(0), "{status}");
    let r = read(&rec, ReadOptions::default()).unwrap();
    assert!(r.recovery.complete, "{:?}", r.recovery);
    assert!(
        r.cycles.len() > 3000,
        "{} cycles recorded of a 3 s run",
        r.cycles.len()
    );
    assert_eq!(
        r.summary.as_ref().map(|s| s.reason.as_str()),
        Some("stop requested")
    );
    let _ = std::fs::remove_file(rec);
}

/// `quartet demo --lockstep --duration 5 --record` with files limited to 300 KB (EFBIG
/// beyond: what a full disk looks like to the recorder), and `config` if any.
fn run_with_a_full_disk(
    rec: &std::path::Path,
    config: Option<&std::path::Path>,
) -> std::process::Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args(["demo", "--lockstep", "--duration", "5", "--record"])
        .arg(rec);
    if let Some(c) = config {
        cmd.arg("--config").arg(c);
    }
    // SAFETY: between fork and exec only async-signal-safe calls: setrlimit and signal.
    unsafe {
        cmd.pre_exec(|| {
            // Files up to 300 KB, and EFBIG instead of SIGXFSZ beyond: a disk that is full.
            let lim = libc::rlimit {
                rlim_cur: 300 * 1024,
                rlim_max: 300 * 1024,
            };
            libc::setrlimit(libc::RLIMIT_FSIZE, &lim);
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
    quartet_testkit::run("quartet demo", cmd, Duration::from_secs(120))
}

/// The error line of the recording's failure, and the messages it says the file holds.
fn failure_line(err: &str, rec: &std::path::Path) -> (String, u64) {
    let line = err
        .lines()
        .find(|l| l.starts_with("error: recording"))
        .unwrap_or_else(|| panic!("no error line: {err}"));
    assert!(
        line.contains(&rec.display().to_string())
            && line.contains("failed after cycle")
            && line.contains("File too large"),
        "{line}"
    );
    let holds = line
        .split("it holds ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no message count: {line}"));
    (line.to_string(), holds)
}

#[test]
fn a_recording_that_cannot_grow_safe_stops_the_run_by_default() {
    let rec = tmp("full.mcap");
    let o = run_with_a_full_disk(&rec, None);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let (line, holds) = failure_line(&err, &rec);
    assert!(
        line.ends_with("safe-stop (record.on_failure = \"safe-stop\")"),
        "{line}"
    );
    assert!(
        err.contains("error: safe-stop: the recording failed (record.on_failure = \"safe-stop\")"),
        "{err}"
    );
    assert!(!err.contains("stopped after 5.000 s running"), "{err}");
    // What it says the file holds is there, and reads.
    let r = read(&rec, ReadOptions::default()).unwrap();
    assert!(!r.recovery.complete);
    assert!(holds > 100, "{line}");
    assert!(
        r.recovery.messages >= holds,
        "{} read, {holds} said",
        r.recovery.messages
    );
    let _ = std::fs::remove_file(rec);
}

#[test]
fn a_recording_that_cannot_grow_is_reported_and_the_run_goes_on_when_asked() {
    let rec = tmp("full-continue.mcap");
    let cfg = tmp("continue.toml");
    std::fs::write(&cfg, "[record]\non_failure = \"continue\"\n").unwrap();
    let o = run_with_a_full_disk(&rec, Some(&cfg));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let (line, holds) = failure_line(&err, &rec);
    assert!(
        line.ends_with("the run goes on unrecorded (record.on_failure = \"continue\")"),
        "{line}"
    );
    // The run itself went on to its end.
    assert!(
        err.contains("stopped after 5.000 s running (stop requested)"),
        "{err}"
    );
    // What was recorded before the limit still reads.
    let r = read(&rec, ReadOptions::default()).unwrap();
    assert!(!r.recovery.complete);
    assert!(r.cycles.len() > 100, "{} cycles readable", r.cycles.len());
    assert!(
        r.recovery.messages >= holds,
        "{} read, {holds} said",
        r.recovery.messages
    );
    let _ = std::fs::remove_file(rec);
    let _ = std::fs::remove_file(cfg);
}
