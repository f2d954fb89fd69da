//! Signals against a running `quartet demo`: SIGTERM ends it gracefully with exit 0 and a
//! complete recording; SIGKILL leaves a recording readable up to about the last second.

use std::process::Command;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use mcap::read::{MessageStream, Options};
use prost::Message as _;
use quartet_record::proto::Cycle;
use quartet_testkit::{wait_until, Proc};

fn demo(rec: &std::path::Path) -> Proc {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args([
        "demo",
        "--lockstep",
        "--duration",
        "100000",
        "--controller",
        "psd-projection",
        "--record",
        rec.to_str().unwrap(),
    ]);
    Proc::spawn("quartet demo", cmd)
}

fn wait_for_size(p: &std::path::Path, bytes: u64) {
    wait_until(
        &format!("the recording grows to {bytes} bytes"),
        Duration::from_secs(30),
        || std::fs::metadata(p).map(|m| m.len()).unwrap_or(0) >= bytes,
    );
}

fn states(buf: &[u8], opts: enumset::EnumSet<Options>) -> (Vec<String>, u64, bool) {
    let mut states = vec![];
    let mut last_time = 0;
    let mut clean = true;
    for m in MessageStream::new_with_options(buf, opts).unwrap() {
        match m {
            Ok(m) => {
                last_time = last_time.max(m.log_time);
                if m.channel.topic == "/control/state" {
                    assert_eq!(m.channel.message_encoding, "protobuf");
                    let v = Cycle::decode(&m.data[..]).unwrap();
                    states.push(v.state);
                }
            }
            Err(_) => {
                clean = false;
                break;
            }
        }
    }
    (states, last_time, clean)
}

#[test]
fn sigterm_stops_gracefully_with_exit_0_and_a_complete_recording() {
    graceful_stop(libc::SIGTERM, "sigterm");
}

#[test]
fn sighup_stops_gracefully_like_sigterm() {
    // A closed terminal or an SSH session that ends must not leave an unfinished file.
    graceful_stop(libc::SIGHUP, "sighup");
}

fn graceful_stop(sig: i32, name: &str) {
    let rec = std::env::temp_dir().join(format!("quartet-{name}-{}.mcap", std::process::id()));
    let mut child = demo(&rec);
    wait_for_size(&rec, 200_000);
    child.signal(sig);
    let out = child.finish("a graceful exit after SIGTERM", Duration::from_secs(30));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("running -> stopping: stop requested") && err.contains("stopping -> stopped"),
        "{err}"
    );
    let buf = std::fs::read(&rec).unwrap();
    assert!(
        mcap::Summary::read(&buf).unwrap().is_some(),
        "a finished file has its summary"
    );
    let (st, _, clean) = states(&buf, enumset::EnumSet::empty());
    assert!(clean, "every message reads");
    assert_eq!(st.last().map(String::as_str), Some("stopped"));
    assert!(st.iter().filter(|s| *s == "running").count() > 100);
    let _ = std::fs::remove_file(rec);
}

#[test]
fn sigkill_leaves_a_recording_readable_up_to_the_last_second() {
    let rec = std::env::temp_dir().join(format!("quartet-sigkill-{}.mcap", std::process::id()));
    let mut child = demo(&rec);
    wait_for_size(&rec, 400_000);
    std::thread::sleep(Duration::from_millis(500));
    let killed_at = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    child.signal(libc::SIGKILL);
    child.wait("exit after SIGKILL", Duration::from_secs(10));
    let buf = std::fs::read(&rec).unwrap();
    assert!(
        mcap::Summary::read(&buf)
            .map(|s| s.is_none())
            .unwrap_or(true),
        "a killed writer leaves no summary"
    );
    let (st, last, _) = states(&buf, Options::IgnoreEndMagic.into());
    assert!(
        st.iter().filter(|s| *s == "running").count() > 100,
        "{} cycles readable",
        st.len()
    );
    let lost_ms = (killed_at as i128 - last as i128) as f64 * 1e-6;
    eprintln!(
        "SIGKILL: last readable message {lost_ms:.0} ms before the kill, {} cycles readable",
        st.len()
    );
    assert!(
        lost_ms < 1000.0,
        "the last readable message is {lost_ms:.0} ms before the kill"
    );
    let _ = std::fs::remove_file(rec);
}

#[test]
fn a_second_sigterm_ends_a_stop_that_takes_too_long_at_once() {
    // The longest ramp-down allowed, 10 s on the wall clock (this machine may be late now
    // and then: the other triggers are relaxed): the first SIGTERM starts it, the second
    // ends the process at once.
    let dir = std::env::temp_dir();
    let cfg = dir.join(format!("quartet-slow-stop-{}.toml", std::process::id()));
    std::fs::write(
        &cfg,
        "[safety]\nramp_down_s = 10.0\nfeedback_missing_cycles = 1000\noverrun_limit = 63\n\
         overrun_window_cycles = 1\nmax_tracking_error_mm = 1000.0\nenable_timeout_s = 30.0\n",
    )
    .unwrap();
    let rec = dir.join(format!(
        "quartet-second-sigterm-{}.mcap",
        std::process::id()
    ));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args([
        "demo",
        "--duration",
        "100000",
        "--config",
        cfg.to_str().unwrap(),
    ])
    .arg("--record")
    .arg(&rec);
    let mut child = Proc::spawn("quartet demo (wall clock)", cmd);
    wait_for_size(&rec, 200_000);
    child.signal(libc::SIGTERM);
    assert!(
        child.wait_for(Duration::from_millis(1500)).is_none(),
        "still ramping down after the first SIGTERM"
    );
    child.signal(libc::SIGTERM);
    let status = child.wait("exit after the second SIGTERM", Duration::from_secs(5));
    assert_eq!(status.code(), Some(1));
    let buf = std::fs::read(&rec).unwrap();
    let (st, _, _) = states(&buf, Options::IgnoreEndMagic.into());
    assert!(st.iter().any(|s| s == "stopping"), "the stop had begun");
    let _ = std::fs::remove_file(rec);
    let _ = std::fs::remove_file(cfg);
}
