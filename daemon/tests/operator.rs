//! The operator socket as an operator uses it: `quartet demo --socket` holds and waits,
//! `quartet ctl` asks for status, moves, holds and stops; bad requests and misbehaving
//! clients get an error or are dropped while the loop runs on; a socket in use is refused;
//! every request and its outcome is on the recording's `/events`.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;

use std::time::Duration;

use quartet_testkit::Proc;

mod common;
use common::{ctl, cycles, dir, s, status, wait_for};

const SQUARE: &str = "\
[[waypoint]]\nt_s = 0.2\nx_mm = 230\ny_mm = 230\npsi_deg = 90\n\
[[waypoint]]\nt_s = 0.8\nx_mm = 270\ny_mm = 230\npsi_deg = 95\n";

#[test]
fn a_demo_with_a_socket_holds_takes_moves_and_stops_when_told() {
    let d = dir("demo");
    let sock = d.join("ctl.sock");
    let rec = d.join("run.mcap");
    let square = d.join("square.toml");
    std::fs::write(&square, SQUARE).unwrap();
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args([
        "demo",
        "--lockstep",
        "--socket",
        s(&sock),
        "--record",
        s(&rec),
    ]);
    let demo = Proc::spawn("quartet demo --socket", cmd);
    // It holds where the robot stands, with no motion, until told.
    let st = wait_for(&sock, "running", |st| st.starts_with("state running"));
    assert!(
        st.contains("motion hold") && st.contains("(holding)"),
        "{st}"
    );
    let mode = std::fs::metadata(&sock).unwrap();
    use std::os::unix::fs::PermissionsExt;
    assert_eq!(mode.permissions().mode() & 0o777, 0o660);
    // A move: checked, accepted with its approach; a second while it moves is refused.
    let o = ctl(&sock, &["move", s(&square)]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        out.starts_with(&format!(
            "accepted: {} (approach 42.4 mm, 10.0°)",
            square.display()
        )),
        "{out}"
    );
    let st = status(&sock);
    assert!(st.contains("(moving)"), "{st}");
    let o = ctl(&sock, &["move", s(&square)]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.starts_with("refused: a motion is running ("), "{err}");
    // A trajectory beyond the limits is refused by name, and the motion goes on.
    let fast = d.join("fast.toml");
    std::fs::write(&fast, SQUARE.replace("0.8", "0.26")).unwrap();
    let o = ctl(&sock, &["move", s(&fast), "--replace"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("beyond the current limit 6.00 A"), "{err}");
    // Timed as the file writes it (the motion's own time, as check-trajectory says it),
    // not from the start of the approach before it.
    assert!(err.contains(": at t = 0.2"), "{err}");
    // Misbehaving clients: garbage, an endless line, one that never reads. The loop runs on.
    let before = cycles(&status(&sock));
    let mut g = UnixStream::connect(&sock).unwrap();
    g.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    g.write_all(b"garbage\n{\"cmd\": 7}\n").unwrap();
    let mut r = BufReader::new(g.try_clone().unwrap());
    let (mut a, mut b) = (String::new(), String::new());
    r.read_line(&mut a).unwrap();
    r.read_line(&mut b).unwrap();
    assert!(a.contains("not a JSON request"), "{a}");
    assert!(b.contains("a request is an object with"), "{b}");
    let mut long = UnixStream::connect(&sock).unwrap();
    long.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let _ = long.write_all(&vec![b'x'; 9 << 20]);
    let mut reply = String::new();
    BufReader::new(&long).read_line(&mut reply).unwrap();
    assert!(
        reply.contains("request longer than 8388608 bytes"),
        "{reply}"
    );
    let mut mute = UnixStream::connect(&sock).unwrap();
    for _ in 0..2000 {
        if mute.write_all(b"{\"cmd\":\"status\"}\n").is_err() {
            break; // the daemon gave up on a client that does not read
        }
    }
    let after = wait_for(&sock, "cycles to go on", |st| cycles(st) > before + 1000);
    // Held at the square's end once it is done; a hold; a graceful stop.
    let st = wait_for(&sock, "the motion's end", |st| st.contains("(holding)"));
    assert!(st.contains(&format!("motion {}", square.display())), "{st}");
    assert!(ctl(&sock, &["hold"]).status.success());
    // The controller and the projection, switched while holding.
    let o = ctl(&sock, &["projection", "on"]);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr),
        "refused: the projection belongs to the PSD; the controller is gpc\n"
    );
    let o = ctl(&sock, &["controller", "psd"]);
    assert_eq!(
        String::from_utf8_lossy(&o.stdout),
        "accepted: controller psd\n"
    );
    let o = ctl(&sock, &["projection", "on"]);
    assert_eq!(
        String::from_utf8_lossy(&o.stdout),
        "accepted: controller psd-projection\n"
    );
    let st = status(&sock);
    assert!(st.contains("controller psd-projection"), "{st}");
    assert!(ctl(&sock, &["stop"]).status.success());
    let o = demo.finish("its exit after ctl stop", Duration::from_secs(60));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("(stop requested)"), "{err}");
    // The results table names the controllers of the run, with the cycle of each switch.
    let first = err
        .lines()
        .find(|l| l.starts_with("controller "))
        .unwrap_or_else(|| panic!("no results table: {err}"));
    let switched = first
        .strip_prefix("controller gpc, then psd from cycle ")
        .and_then(|t| {
            let (k1, t) = t.split_once(", then psd-projection from cycle ")?;
            let (k2, t) = t.split_once(": ")?;
            Some((k1.parse::<u64>().ok()?, k2.parse::<u64>().ok()?, t))
        });
    assert!(
        matches!(switched, Some((k1, k2, t)) if k1 < k2 && t.starts_with("stopped after")),
        "{first}"
    );
    let (k1, k2, _) = switched.unwrap();
    assert!(!sock.exists(), "the socket is removed at exit");
    // Every request but status, with its outcome, is a note on /events.
    let r = quartet_record::read::read(
        &rec,
        quartet_record::read::ReadOptions {
            keep_frames: false,
            progress: None,
        },
    )
    .unwrap();
    // The recording's summary holds the same switches, and the analysis names them.
    let spans: Vec<(u64, &str)> = r
        .summary
        .as_ref()
        .expect("a complete run has its summary")
        .controllers
        .iter()
        .map(|c| (c.from_cycle, c.controller.as_str()))
        .collect();
    assert_eq!(spans, [(0, "gpc"), (k1, "psd"), (k2, "psd-projection")]);
    let out = d.join("analysis");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_quartet"))
        .args(["analyze", s(&rec), "--out", s(&out)])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let described = format!("gpc, then psd from cycle {k1}, then psd-projection from cycle {k2}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains(&format!("| controllers | {described} |")),
        "{report}"
    );
    assert!(report.contains("| trajectory | builtin:hold |"), "{report}");
    assert!(
        report
            .contains("| timing | lockstep (as fast as the drives answer: no real-time figure) |"),
        "{report}"
    );
    assert!(
        report.contains("## Deadlines (µs; lockstep: not real-time figures)"),
        "{report}"
    );
    assert!(String::from_utf8_lossy(&o.stdout).contains(&format!(": {described} — RMS error")));
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(
        m["run"]["controllers"],
        serde_json::json!([
            {"from_cycle": 0, "controller": "gpc"},
            {"from_cycle": k1, "controller": "psd"},
            {"from_cycle": k2, "controller": "psd-projection"},
        ])
    );
    assert_eq!(m["run"]["identity"]["mode"], "lockstep");
    let notes: Vec<&str> = r
        .events
        .iter()
        .filter(|e| e.message.starts_with("operator: "))
        .map(|e| e.message.as_str())
        .collect();
    let want_prefixes = [
        format!("operator: move {}: accepted", square.display()),
        "operator: move: refused: a motion is running".to_string(),
        format!(
            "operator: move {}: refused: {}: at t = ",
            fast.display(),
            fast.display()
        ),
        // The second bad request within a second is counted into a later note, not noted.
        "operator: (bad request): refused: not a JSON request".to_string(),
    ];
    for (n, want) in notes.iter().zip(&want_prefixes) {
        assert!(n.starts_with(want.as_str()), "{n} vs {want}: {notes:?}");
    }
    assert!(notes.contains(&"operator: hold: accepted"), "{notes:?}");
    assert!(
        notes.contains(&"operator: controller psd: accepted"),
        "{notes:?}"
    );
    assert!(
        notes.contains(&"operator: projection on: accepted"),
        "{notes:?}"
    );
    assert!(
        notes.contains(
            &"operator: projection on: refused: the projection belongs to the PSD; the controller is gpc"
        ),
        "{notes:?}"
    );
    assert_eq!(notes.last(), Some(&"operator: stop: accepted"), "{notes:?}");
    // The state transitions are still all there, untouched by the notes.
    let to: Vec<&str> = r
        .events
        .iter()
        .map(|e| e.to.as_str())
        .filter(|t| !t.is_empty())
        .collect();
    assert_eq!(to, ["enabling", "running", "stopping", "stopped"]);
    // Its replay says what it cannot do (the requests' cycles and trajectories are not
    // recorded), instead of comparing a run it cannot reproduce.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_quartet"))
        .args(["replay", s(&rec)])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("an operated run (4 operator requests changed its course, the first \"move {}: accepted\"): replaying operator requests is not implemented", square.display())),
        "{err}"
    );
    drop((g, long, mute, after));
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn a_socket_in_use_is_refused_a_stale_one_replaced_and_ctl_without_a_daemon_says_so() {
    let d = dir("inuse");
    let sock = d.join("ctl.sock");
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args(["demo", "--lockstep", "--socket", s(&sock)]);
    let mut first = Proc::spawn("first demo", cmd);
    wait_for(&sock, "running", |st| st.starts_with("state running"));
    let o = quartet_testkit::run_program(
        env!("CARGO_BIN_EXE_quartet"),
        &["demo", "--lockstep", "--socket", s(&sock)],
        Duration::from_secs(30),
    );
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).lines().last().unwrap(),
        format!(
            "error: operator socket {} is in use by another process",
            sock.display()
        )
    );
    first.signal(libc::SIGKILL);
    first.wait("exit after SIGKILL", Duration::from_secs(10));
    assert!(sock.exists(), "a killed daemon leaves its socket behind");
    let o = ctl(&sock, &["status"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no daemon answers on"));
    // A new daemon replaces the stale socket.
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args([
        "demo",
        "--lockstep",
        "--socket",
        s(&sock),
        "--duration",
        "2",
    ]);
    let second = Proc::spawn("second demo", cmd);
    let o = second.finish("its 2 s", Duration::from_secs(60));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A file that is no socket is never removed.
    std::fs::write(&sock, "precious").unwrap();
    let o = quartet_testkit::run_program(
        env!("CARGO_BIN_EXE_quartet"),
        &["demo", "--lockstep", "--socket", s(&sock)],
        Duration::from_secs(30),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("the path exists and is not a socket"));
    assert_eq!(std::fs::read_to_string(&sock).unwrap(), "precious");
    let _ = std::fs::remove_dir_all(d);
}

/// A move is checked as the loop will follow it, approach included: a fast approach
/// (`[approach] speed_mm_s = 500`) to a slow motion is refused by its currents.
#[test]
fn a_move_whose_approach_breaks_a_limit_is_refused() {
    let d = dir("approach");
    let sock = d.join("ctl.sock");
    let cfg = d.join("fast.toml");
    std::fs::write(
        &cfg,
        "[approach]\nspeed_mm_s = 500\nturn_deg_s = 360\n[safety]\ncurrent_limit_a = 2.0\n",
    )
    .unwrap();
    let square = d.join("square.toml");
    std::fs::write(&square, SQUARE).unwrap();
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args([
        "demo",
        "--lockstep",
        "--socket",
        s(&sock),
        "--config",
        s(&cfg),
    ]);
    let demo = Proc::spawn("quartet demo --socket", cmd);
    wait_for(&sock, "running", |st| st.starts_with("state running"));
    // The motion alone is within the limits.
    let o = quartet_testkit::run_program(
        env!("CARGO_BIN_EXE_quartet"),
        &["check-trajectory", s(&square), "--config", s(&cfg)],
        Duration::from_secs(30),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = ctl(&sock, &["move", s(&square)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("beyond the current limit 2.00 A")
            && err.contains("(during the approach from the pose held; t from its start)"),
        "{err}"
    );
    assert!(ctl(&sock, &["stop"]).status.success());
    assert!(demo
        .finish("exit", Duration::from_secs(60))
        .status
        .success());
    let _ = std::fs::remove_dir_all(d);
}
