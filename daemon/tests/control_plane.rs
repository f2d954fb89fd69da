//! The control plane under a hostile round (issue 29): stop and safe-stop are answered
//! whatever other clients do, a checked motion is a safe motion, and the daemon touches no
//! file it should not. One test per finding; each failed on 2e70867.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use quartet_testkit::Proc;

mod common;
use common::{ctl, dir, s, status, wait_for};

/// `quartet demo --lockstep --socket SOCK` with `args` more, holding where the robot stands.
fn demo(sock: &Path, args: &[&str]) -> Proc {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args(["demo", "--lockstep", "--socket", s(sock)])
        .args(args);
    let p = Proc::spawn("quartet demo --socket", cmd);
    wait_for(sock, "running", |st| st.starts_with("state running"));
    p
}

/// `ctl` with its wall time.
fn timed(sock: &Path, args: &[&str]) -> (std::process::Output, Duration) {
    let t = Instant::now();
    let o = ctl(sock, args);
    (o, t.elapsed())
}

/// `bytes` sent on a connection of its own, and the first line that comes back within
/// `timeout` (empty if none).
fn first_line(sock: &Path, bytes: &[u8], timeout: Duration) -> String {
    let mut c = UnixStream::connect(sock).unwrap();
    c.set_read_timeout(Some(timeout)).unwrap();
    let _ = c.write_all(bytes);
    let mut line = String::new();
    let _ = BufReader::new(&mut c).read_line(&mut line);
    line
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn safe_stop_is_answered_with_every_place_taken_by_idle_and_half_sent_clients() {
    // Finding 1: 16 idle clients locked everyone out ("16 clients already: try again").
    let d = dir("idle");
    let sock = d.join("ctl.sock");
    let p = demo(&sock, &[]);
    let mut held = Vec::new();
    for i in 0..100 {
        let mut c = UnixStream::connect(&sock).unwrap();
        if i % 2 == 1 {
            c.write_all(b"{\"cmd\": \"sta").unwrap(); // never finished
        }
        held.push(c);
    }
    std::thread::sleep(Duration::from_millis(100)); // every one older than the grace
    let (o, took) = timed(&sock, &["safe-stop"]);
    assert!(o.status.success(), "{}", stderr(&o));
    eprintln!("safe-stop answered in {took:?} with 100 idle and half-sent clients held");
    let out = p.finish("its exit after the safe-stop", Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("safe-stop requested by the operator"),
        "{}",
        stderr(&out)
    );
    drop(held);
}

#[test]
fn an_idle_and_a_slow_client_are_closed_with_the_reason() {
    let d = dir("timeouts");
    let sock = d.join("ctl.sock");
    let _p = demo(&sock, &[]);
    // Slowloris: a byte a quarter second; the line's 2 s run out first.
    let mut slow = UnixStream::connect(&sock).unwrap();
    slow.set_read_timeout(Some(Duration::from_secs(15)))
        .unwrap();
    let t = Instant::now();
    let reply = std::thread::spawn({
        let mut r = slow.try_clone().unwrap();
        move || {
            let mut line = String::new();
            let _ = BufReader::new(&mut r).read_line(&mut line);
            line
        }
    });
    for b in b"{\"cmd\": \"status\"" {
        if slow.write_all(&[*b]).is_err() {
            break;
        }
        std::thread::sleep(Duration::from_millis(250));
    }
    let line = reply.join().unwrap();
    assert!(
        line.contains("a request line not complete within 2 s of its first byte"),
        "{line}"
    );
    assert!(t.elapsed() < Duration::from_secs(5), "{:?}", t.elapsed());
    // Idle: closed after 10 s with a word.
    let line = first_line(&sock, b"", Duration::from_secs(20));
    assert!(line.contains("no request for 10 s: closed"), "{line}");
}

#[test]
fn a_motion_lasting_a_million_million_seconds_is_refused_and_a_long_check_holds_no_stop() {
    // Finding 2: the check of t_s = 1e12 wedged the operator thread; every later request,
    // safe-stop included, got "no reply within 5 s".
    let d = dir("long");
    let sock = d.join("ctl.sock");
    let p = demo(&sock, &[]);
    let waypoints = |end: &str| {
        format!(
            "[[waypoint]]\nt_s = 0\nx_mm = 250\ny_mm = 250\npsi_deg = 90\n\
             [[waypoint]]\nt_s = {end}\nx_mm = 251\ny_mm = 250\npsi_deg = 90\n"
        )
    };
    for end in ["1e12", "1e300"] {
        let f = d.join(format!("far-{end}.toml"));
        std::fs::write(&f, waypoints(end)).unwrap();
        let (o, took) = timed(&sock, &["move", s(&f)]);
        assert_eq!(o.status.code(), Some(1));
        assert!(
            stderr(&o).contains("longer than safety.max_trajectory_s = 3600 s"),
            "{}",
            stderr(&o)
        );
        assert!(took < Duration::from_secs(5), "{took:?}");
    }
    // An hour, the most allowed: its check runs on the checker's thread for seconds …
    let hour = d.join("hour.toml");
    std::fs::write(&hour, waypoints("3590.0")).unwrap();
    let mover = {
        let (sock, hour) = (sock.clone(), hour.clone());
        std::thread::spawn(move || ctl(&sock, &["move", s(&hour)]))
    };
    std::thread::sleep(Duration::from_millis(500));
    // … while status and safe-stop are answered at once, and the stop cancels the check.
    let (o, took_status) = timed(&sock, &["status"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (o, took) = timed(&sock, &["safe-stop"]);
    assert!(o.status.success(), "{}", stderr(&o));
    eprintln!("status in {took_status:?} and safe-stop in {took:?} during an hour's check");
    let moved = mover.join().unwrap();
    assert_eq!(moved.status.code(), Some(1));
    let why = stderr(&moved);
    assert!(
        why.contains("the check was cancelled at") || why.contains("the loop is safe-stop"),
        "{why}"
    );
    let out = p.finish("its exit", Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(1));
}

#[test]
fn a_fifo_blocks_nothing_and_the_daemon_opens_no_path_a_client_names() {
    // Finding 3: a FIFO named *.csv blocked the operator thread in open(); so did
    // check-trajectory, check-config and analyze. Finding 8: the daemon opened any path a
    // client named and echoed its first line.
    let d = dir("fifo");
    let fifo = d.join("motion.csv");
    let c = std::ffi::CString::new(s(&fifo)).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let mcap = d.join("run.mcap");
    let c = std::ffi::CString::new(s(&mcap)).unwrap();
    // SAFETY: as above.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let cfg = d.join("fifo.toml");
    std::fs::write(&cfg, "trajectory = \"motion.csv\"\n").unwrap();
    let q = |args: &[&str]| {
        quartet_testkit::run_program(env!("CARGO_BIN_EXE_quartet"), args, Duration::from_secs(20))
    };
    for (args, want) in [
        (
            vec!["check-trajectory", s(&fifo)],
            "is a FIFO (named pipe), not a regular file",
        ),
        (
            vec!["check-config", s(&cfg)],
            "is a FIFO (named pipe), not a regular file",
        ),
        (
            vec!["analyze", s(&mcap)],
            "is a FIFO (named pipe), not a recording",
        ),
    ] {
        let t = Instant::now();
        let o = q(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(want), "{args:?}: {}", stderr(&o));
        assert!(t.elapsed() < Duration::from_secs(10), "{args:?}");
    }
    let sock = d.join("ctl.sock");
    let _p = demo(&sock, &[]);
    let o = ctl(&sock, &["move", s(&fifo)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is a FIFO (named pipe), not a regular file"));
    // A client naming a file: refused without a look at it.
    let line = first_line(
        &sock,
        b"{\"cmd\": \"move\", \"file\": \"/etc/shadow\"}\n",
        Duration::from_secs(5),
    );
    assert!(
        line.contains("\\\"file\\\" is not read: the daemon opens no path a client names"),
        "{line}"
    );
    assert!(!line.contains("root:"), "{line}");
    // A CSV's refusal names its line and column, never quotes it (it goes to /events).
    let secret = d.join("secret.csv");
    std::fs::write(&secret, "root:x:0:0:secret\n").unwrap();
    let o = ctl(&sock, &["move", s(&secret)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("line 1 is not the header"),
        "{}",
        stderr(&o)
    );
    assert!(!stderr(&o).contains("root:x"), "{}", stderr(&o));
}

#[test]
fn safe_stop_cuts_a_graceful_ramp_short() {
    // Finding 4: safe-stop was refused during a ramp ("the loop is stopping: nothing more
    // to do") for all of ramp_down_s while current still flowed. On the wall clock, with
    // the other triggers relaxed (this machine stalls now and then), a 10 s ramp.
    let d = dir("ramp");
    let sock = d.join("ctl.sock");
    let cfg = d.join("slow-stop.toml");
    std::fs::write(
        &cfg,
        "[safety]\nramp_down_s = 10.0\nfeedback_missing_cycles = 1000\noverrun_limit = 63\n\
         overrun_window_cycles = 1\nmax_tracking_error_mm = 1000.0\nenable_timeout_s = 30.0\n\
         stall_limit_ms = 100\n",
    )
    .unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args([
        "demo",
        "--duration",
        "1000",
        "--socket",
        s(&sock),
        "--config",
        s(&cfg),
    ]);
    let p = Proc::spawn("quartet demo (wall clock)", cmd);
    wait_for(&sock, "running", |st| st.starts_with("state running"));
    assert!(ctl(&sock, &["stop"]).status.success());
    wait_for(&sock, "stopping", |st| st.starts_with("state stopping"));
    let t = Instant::now();
    let (o, took) = timed(&sock, &["safe-stop"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).starts_with("accepted"),
        "{:?}",
        o
    );
    let out = p.finish("its exit after the safe-stop", Duration::from_secs(9));
    eprintln!(
        "safe-stop answered in {took:?} during a 10 s ramp; the process ended {:?} after it",
        t.elapsed()
    );
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("stopping -> safe-stop: safe-stop requested by the operator"));
}

/// `quartet demo --lockstep --socket` with at most `nofile` file descriptors.
fn demo_with_descriptors(sock: &Path, nofile: u64) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args(["demo", "--lockstep", "--socket", s(sock)]);
    // SAFETY: between fork and exec only setrlimit, async-signal-safe.
    unsafe {
        cmd.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: nofile,
                rlim_max: nofile,
            };
            libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
            Ok(())
        });
    }
    cmd
}

/// The CPU time (s) of the process's thread named `name` so far.
fn thread_cpu_s(pid: u32, name: &str) -> f64 {
    for t in std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .flatten()
    {
        let stat = std::fs::read_to_string(t.path().join("stat")).unwrap_or_default();
        let (Some(a), Some(b)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        if &stat[a + 1..b] != name {
            continue;
        }
        let f: Vec<&str> = stat[b + 2..].split(' ').collect();
        let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
        // SAFETY: sysconf reads a system value.
        return ticks / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    }
    panic!("no thread {name} in process {pid}")
}

#[test]
fn too_few_file_descriptors_refuse_the_start_and_a_full_table_never_spins() {
    // Finding 5: with ulimit -n 6..9 the socket failed (a tokio panic at 7 and 8) and the
    // daemon enabled the drives anyway; at 20 with 12 held connections the accept loop spun
    // at half a CPU.
    let d = dir("nofile");
    for n in [7, 9, 20] {
        let sock = d.join(format!("ctl-{n}.sock"));
        let o = quartet_testkit::run(
            "quartet demo with few descriptors",
            demo_with_descriptors(&sock, n),
            Duration::from_secs(30),
        );
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "ulimit -n {n}: {err}");
        assert!(
            err.contains("file descriptors free of"),
            "ulimit -n {n}: {err}"
        );
        assert!(
            !err.contains("-> enabling"),
            "ulimit -n {n}: the drives were enabled: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
        assert!(!sock.exists(), "ulimit -n {n}: the socket was left behind");
    }
    // Enough to start, few enough that 200 clients exceed them: the quietest are closed to
    // make room, nothing spins, and stop is still answered.
    let sock = d.join("ctl-80.sock");
    let p = Proc::spawn(
        "quartet demo with 80 descriptors",
        demo_with_descriptors(&sock, 80),
    );
    wait_for(&sock, "running", |st| st.starts_with("state running"));
    let held: Vec<UnixStream> = (0..200)
        .filter_map(|_| UnixStream::connect(&sock).ok())
        .collect();
    std::thread::sleep(Duration::from_millis(200));
    let before = thread_cpu_s(p.id(), "quartet-operato");
    std::thread::sleep(Duration::from_secs(2));
    let used = thread_cpu_s(p.id(), "quartet-operato") - before;
    assert!(
        used < 0.2,
        "the operator thread used {used:.2} s of CPU in 2 s"
    );
    let (o, took) = timed(&sock, &["safe-stop"]);
    assert!(o.status.success(), "{}", stderr(&o));
    eprintln!(
        "{} of 200 clients connected; operator thread {used:.3} s of CPU in 2 s; safe-stop in {took:?}",
        held.len()
    );
    let _ = p.finish("its exit", Duration::from_secs(30));
}

#[test]
fn bounded_reads_refuse_devices_and_files_beyond_their_kind() {
    // Finding 9: a .csv link to /dev/zero grew the daemon 0.5 GB/s; check-trajectory and
    // analyze of /dev/zero only stopped when allocation failed; a 62 MB TOML peaked at 2.6 GB.
    let d = dir("bounded");
    let zero = d.join("zero.csv");
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    let big = d.join("big.toml");
    let one = "[[waypoint]]\nt_s = 1\nx_mm = 250\ny_mm = 250\npsi_deg = 90\n";
    std::fs::write(&big, one.repeat((1 << 20) / one.len() + 1)).unwrap();
    let q = |args: &[&str]| {
        quartet_testkit::run_program(env!("CARGO_BIN_EXE_quartet"), args, Duration::from_secs(20))
    };
    for (args, want) in [
        (
            vec!["check-trajectory", s(&zero)],
            "is a character device, not a regular file",
        ),
        (
            vec!["analyze", "/dev/zero"],
            "is a character device, not a recording",
        ),
        (
            vec!["check-trajectory", s(&big)],
            "more than the 1048576 a trajectory file may have",
        ),
    ] {
        let o = q(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(want), "{args:?}: {}", stderr(&o));
    }
    let sock = d.join("ctl.sock");
    let _p = demo(&sock, &[]);
    for f in [&zero, &big] {
        let o = ctl(&sock, &["move", s(f)]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    }
    // A line beyond the request bound is refused as it arrives, not taken into memory.
    let line = first_line(&sock, &vec![b' '; 9 << 20], Duration::from_secs(10));
    assert!(line.contains("request longer than 8388608 bytes"), "{line}");
    assert!(status(&sock).starts_with("state running"));
}

#[test]
fn the_socket_is_removed_at_exit_only_if_it_is_still_ours() {
    // Finding 11: on exit the daemon deleted whatever was at its socket path; a start-up
    // failure after binding left a stale socket.
    let d = dir("ours");
    let sock = d.join("ctl.sock");
    // A regular file put in its place while it runs stays.
    let mut a = demo(&sock, &[]);
    std::fs::remove_file(&sock).unwrap();
    std::fs::write(&sock, "someone's file").unwrap();
    a.signal(libc::SIGTERM);
    let _ = a.finish("its exit", Duration::from_secs(30));
    assert_eq!(std::fs::read_to_string(&sock).unwrap(), "someone's file");
    std::fs::remove_file(&sock).unwrap();
    // A's socket unlinked, B bound there: A's exit leaves B's socket, which answers.
    let mut a = demo(&sock, &[]);
    std::fs::remove_file(&sock).unwrap();
    let mut b = demo(&sock, &[]);
    a.signal(libc::SIGTERM);
    let _ = a.finish("A's exit", Duration::from_secs(30));
    assert!(
        status(&sock).starts_with("state running"),
        "B no longer answers"
    );
    b.signal(libc::SIGTERM);
    let _ = b.finish("B's exit", Duration::from_secs(30));
    assert!(!sock.exists());
    // A start-up failure after the socket was bound (the recording cannot be created).
    let o = quartet_testkit::run_program(
        env!("CARGO_BIN_EXE_quartet"),
        &[
            "demo",
            "--lockstep",
            "--socket",
            s(&sock),
            "--record",
            "/nonexistent/dir/run.mcap",
        ],
        Duration::from_secs(30),
    );
    assert_ne!(o.status.code(), Some(0));
    assert!(
        stderr(&o).contains("cannot create recording"),
        "{}",
        stderr(&o)
    );
    assert!(!sock.exists(), "a failed start left its socket");
}

#[test]
fn recordings_are_created_exclusively() {
    // Finding 12: two runs with one --record both said "recording …" and one file existed;
    // --record through a dangling link created its target; --force overwrote X.partial.
    let d = dir("excl");
    // A short lockstep demo recording to `rec`, `more` flags after.
    let record_to = |rec: &Path, more: &[&str]| {
        let mut args = vec![
            "demo",
            "--lockstep",
            "--duration",
            "0.2",
            "--record",
            s(rec),
        ];
        args.extend_from_slice(more);
        quartet_testkit::run_program(
            env!("CARGO_BIN_EXE_quartet"),
            &args,
            Duration::from_secs(60),
        )
    };
    let link = d.join("link.mcap");
    let target = d.join("elsewhere.mcap");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let o = record_to(&link, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("exists: it is never overwritten"),
        "{}",
        stderr(&o)
    );
    assert!(!target.exists(), "the link's target was created");
    let rec = d.join("run.mcap");
    std::fs::write(&rec, "an earlier run").unwrap();
    let partial = d.join("run.mcap.partial");
    std::fs::write(&partial, "another run's partial").unwrap();
    let o = record_to(&rec, &["--force"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(&partial).unwrap(),
        "another run's partial"
    );
    assert_eq!(std::fs::read_to_string(&rec).unwrap(), "an earlier run");
    // Two runs started together: one records, the other is refused.
    let two = d.join("two.mcap");
    let runs: Vec<_> = (0..2)
        .map(|_| {
            let two = two.clone();
            std::thread::spawn(move || {
                quartet_testkit::run_program(
                    env!("CARGO_BIN_EXE_quartet"),
                    &[
                        "demo",
                        "--lockstep",
                        "--duration",
                        "0.5",
                        "--record",
                        two.to_str().unwrap(),
                    ],
                    Duration::from_secs(60),
                )
            })
        })
        .map(|t| t.join().unwrap())
        .collect();
    let ok = runs.iter().filter(|o| o.status.success()).count();
    assert_eq!(ok, 1, "{:?}", runs.iter().map(stderr).collect::<Vec<_>>());
    let r = quartet_record::read::read(&two, Default::default()).unwrap();
    assert!(r.recovery.complete);
}

#[test]
fn duplicate_keys_are_refused_not_the_last_one_taken() {
    // Finding 15: {"cmd":"status","cmd":"stop"} stopped the daemon.
    let d = dir("dup");
    let sock = d.join("ctl.sock");
    let _p = demo(&sock, &[]);
    let line = first_line(
        &sock,
        b"{\"cmd\":\"status\",\"cmd\":\"stop\"}\n",
        Duration::from_secs(5),
    );
    assert!(line.contains("duplicate field `cmd`"), "{line}");
    std::thread::sleep(Duration::from_millis(300));
    assert!(status(&sock).starts_with("state running"));
    // ctl says a permission problem as one.
    let mut perm = std::fs::metadata(&sock).unwrap().permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perm, 0o000);
    std::fs::set_permissions(&sock, perm).unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args(["ctl", "--socket", s(&sock), "status"]);
    // SAFETY: between fork and exec only setuid, async-signal-safe (root drops to nobody).
    unsafe {
        cmd.pre_exec(|| {
            if libc::geteuid() == 0 {
                libc::setuid(65534);
            }
            Ok(())
        });
    }
    let o = quartet_testkit::run("ctl as another user", cmd, Duration::from_secs(10));
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("permission denied on"),
        "{}",
        stderr(&o)
    );
}
