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

#[test]
fn a_recording_that_cannot_grow_is_reported_and_the_run_goes_on() {
    let rec = tmp("full.mcap");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args(["demo", "--lockstep", "--duration", "5", "--record"])
        .arg(&rec);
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
    let o = quartet_testkit::run("quartet demo", cmd, Duration::from_secs(120));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let line = err
        .lines()
        .find(|l| l.starts_with("error: recording"))
        .unwrap_or_else(|| panic!("no error line: {err}"));
    assert!(
        line.contains(&rec.display().to_string())
            && line.contains("failed after cycle")
            && line.contains("File too large")
            && line.ends_with("the run goes on unrecorded"),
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
    let _ = std::fs::remove_file(rec);
}
