//! Recordings are sacred: never overwritten in place, never replacing an input. An existing
//! file at `--record` is refused (exit 2, one line, the file untouched); with `--force` it is
//! replaced only once the new recording is complete (a crash leaves the old one and a
//! readable `.partial` beside it); the recording being replayed is never replaced.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use quartet_testkit::{wait_until, Proc};

fn dir(name: &str) -> PathBuf {
    quartet_testkit::fresh_dir("recordings", name)
}

fn quartet(args: &[&str]) -> std::process::Output {
    quartet_testkit::run_program(
        env!("CARGO_BIN_EXE_quartet"),
        args,
        Duration::from_secs(120),
    )
}

fn one_line_error(o: &std::process::Output, needle: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("error: ") && err.contains(needle), "{err}");
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn an_existing_recording_is_refused_and_never_replaced_by_its_own_replay() {
    let d = dir("refuse");
    let rec = d.join("keep.mcap");
    let o = quartet(&["demo", "--lockstep", "--duration", "1", "--record", s(&rec)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let before = std::fs::read(&rec).unwrap();
    one_line_error(
        &quartet(&["demo", "--lockstep", "--duration", "1", "--record", s(&rec)]),
        "exists: a recording is never overwritten; choose another name, or --force to replace it",
    );
    let link = d.join("same-file.mcap");
    std::fs::hard_link(&rec, &link).unwrap();
    for (out, force) in [(&rec, false), (&rec, true), (&link, true)] {
        let mut args = vec!["replay", s(&rec), "--controller", "psd", "--record", s(out)];
        if force {
            args.push("--force");
        }
        one_line_error(&quartet(&args), "is the recording being read");
    }
    assert_eq!(
        std::fs::read(&rec).unwrap(),
        before,
        "the recording is untouched"
    );
    // A FIFO, a folder or a device is no place for a recording (it was "Illegal seek"
    // without the file's name): refused by name, with --force too.
    let fifo = d.join("pipe.mcap");
    let c = std::ffi::CString::new(s(&fifo)).unwrap();
    // SAFETY: a valid NUL-terminated path; mkfifo only creates the node.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    for target in [s(&fifo), s(&d), "/dev/null"] {
        one_line_error(
            &quartet(&[
                "demo",
                "--lockstep",
                "--duration",
                "1",
                "--force",
                "--record",
                target,
            ]),
            &format!("--record {target}: not a regular file"),
        );
    }
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn force_replaces_only_once_the_new_recording_is_complete() {
    let d = dir("force");
    let rec = d.join("run.mcap");
    std::fs::write(&rec, b"the old recording").unwrap();
    // Killed mid-run: the old file is intact, the new one readable as .partial.
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args([
        "demo",
        "--lockstep",
        "--duration",
        "100000",
        "--force",
        "--record",
        s(&rec),
    ]);
    let mut child = Proc::spawn("quartet demo", cmd);
    let part = d.join("run.mcap.partial");
    wait_until(
        "the .partial recording grows",
        Duration::from_secs(60),
        || std::fs::metadata(&part).map(|m| m.len()).unwrap_or(0) > 300_000,
    );
    child.signal(libc::SIGKILL);
    child.wait("exit after SIGKILL", Duration::from_secs(10));
    assert_eq!(std::fs::read(&rec).unwrap(), b"the old recording");
    let r = quartet_record::read::read(&part, Default::default()).unwrap();
    assert!(
        r.cycles.len() > 100,
        "{} cycles in the .partial file",
        r.cycles.len()
    );
    // Completed: it replaces the old file, and no .partial is left.
    std::fs::remove_file(&part).unwrap();
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--duration",
        "1",
        "--force",
        "--record",
        s(&rec),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!part.exists());
    let r = quartet_record::read::read(&rec, Default::default()).unwrap();
    assert!(r.recovery.complete && r.cycles.len() > 1000);
    let _ = std::fs::remove_dir_all(d);
}
