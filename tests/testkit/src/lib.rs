//! Every wait of a test has a deadline.
//!
//! A test that reads a child's line, waits for a child to exit or waits for a condition
//! does it through this crate: when the deadline passes, the test fails with what it was
//! waiting for, how long it waited and the tail of the child's stderr, and the child is
//! killed, so that a hang costs one test a bounded time instead of the whole suite.
//!
//! Buffers are bounded: a child's stderr keeps its last [`STDERR_LIMIT`] bytes, its stdout
//! at most [`STDOUT_LIMIT`] bytes (more fails the test: no test here expects that much).
//!
//! [`alloc`]: the counting allocator of the tests that prove a path allocates nothing.
#![deny(missing_docs)]

pub mod alloc;

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The most of a child's stderr kept (its tail), bytes.
pub const STDERR_LIMIT: usize = 4 << 20;
/// The most of a child's stdout a test may collect, bytes.
pub const STDOUT_LIMIT: usize = 64 << 20;
/// How much of the stderr tail a failure message shows, bytes.
const TAIL_SHOWN: usize = 4096;
/// Lines of stdout buffered between the reader thread and the test.
const STDOUT_LINES: usize = 1 << 16;
/// How long the output of a child that has exited may take to arrive (a grandchild may
/// still hold the pipe).
const DRAIN_GRACE: Duration = Duration::from_secs(5);

/// A child process of a test: stdout read line by line, stderr kept (its tail), both by
/// their own threads so that the child never blocks on a full pipe. Killed and reaped on
/// drop.
pub struct Proc {
    name: String,
    child: Child,
    stdout: Receiver<Vec<u8>>,
    stderr: Arc<Mutex<VecDeque<u8>>>,
    started: Instant,
}

impl Proc {
    /// Starts `cmd` with stdout and stderr piped (stdin from /dev/null); `name` names it in
    /// failure messages.
    pub fn spawn(name: &str, cmd: Command) -> Proc {
        Self::spawn_with_stdin(name, cmd, None)
    }

    /// Like [`Proc::spawn`], writing `input` to the child's stdin (then closing it) on a
    /// thread of its own.
    pub fn spawn_with_stdin(name: &str, mut cmd: Command, input: Option<Vec<u8>>) -> Proc {
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
        cmd.stdin(if input.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        });
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("{name}: cannot start {:?}: {e}", cmd.get_program()));
        if let (Some(data), Some(mut stdin)) = (input, child.stdin.take()) {
            // A child that exits without reading its input ends the write with EPIPE.
            std::thread::spawn(move || {
                let _ = stdin.write_all(&data);
            });
        }
        let (tx, stdout) = mpsc::sync_channel(STDOUT_LINES);
        let mut out = BufReader::new(child.stdout.take().expect("stdout is piped"));
        std::thread::spawn(move || loop {
            let mut line = Vec::new();
            match out.read_until(b'\n', &mut line) {
                Ok(0) | Err(_) => break,
                Ok(_) => {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            }
        });
        let stderr = Arc::new(Mutex::new(VecDeque::new()));
        let mut err = child.stderr.take().expect("stderr is piped");
        let tail = stderr.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 8192];
            while let Ok(n @ 1..) = err.read(&mut buf) {
                let mut t = tail.lock().unwrap();
                t.extend(&buf[..n]);
                let excess = t.len().saturating_sub(STDERR_LIMIT);
                t.drain(..excess);
            }
        });
        Proc {
            name: name.to_string(),
            child,
            stdout,
            stderr,
            started: Instant::now(),
        }
    }

    /// The child's process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// Sends signal `sig` to the child (a no-op once it has been reaped).
    pub fn signal(&mut self, sig: i32) {
        if let Ok(None) = self.child.try_wait() {
            // SAFETY: kill(2) of our own child, which has not been reaped (try_wait said
            // it is running), so its pid cannot have been reused.
            unsafe { libc::kill(self.child.id() as i32, sig) };
        }
    }

    /// Whether the child is still running.
    pub fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// What the child wrote to stderr so far (at most its last [`STDERR_LIMIT`] bytes).
    pub fn stderr(&self) -> String {
        let t = self.stderr.lock().unwrap();
        String::from_utf8_lossy(&t.iter().copied().collect::<Vec<u8>>()).into_owned()
    }

    /// Kills the child and fails the test: `what` was not there within `timeout`.
    fn fail(&mut self, what: &str, timeout: Duration, t0: Instant) -> ! {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let err = self.stderr();
        let cut = err.len().saturating_sub(TAIL_SHOWN);
        let cut = (cut..err.len())
            .find(|&i| err.is_char_boundary(i))
            .unwrap_or(err.len());
        panic!(
            "{}: {what}: not within {:.1} s (waited {:.1} s; the child ran {:.1} s and was killed); stderr tail:\n{}",
            self.name,
            timeout.as_secs_f64(),
            t0.elapsed().as_secs_f64(),
            self.started.elapsed().as_secs_f64(),
            &err[cut..]
        );
    }

    /// The next line of the child's stdout (without its line end), within `timeout`.
    pub fn line(&mut self, what: &str, timeout: Duration) -> String {
        let t0 = Instant::now();
        match self.stdout.recv_timeout(timeout) {
            Ok(l) => String::from_utf8_lossy(&l).trim_end().to_string(),
            Err(RecvTimeoutError::Timeout) => self.fail(what, timeout, t0),
            Err(RecvTimeoutError::Disconnected) => {
                let status = self.child.wait().ok();
                panic!(
                    "{}: {what}: stdout ended instead (exit {status:?}); stderr:\n{}",
                    self.name,
                    self.stderr()
                )
            }
        }
    }

    /// Waits up to `timeout` for the exit; `None` if the child is still running then
    /// (it goes on running).
    pub fn wait_for(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                return Some(s);
            }
            if t0.elapsed() >= timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits for the exit, failing the test (and killing the child) after `timeout`.
    pub fn wait(&mut self, what: &str, timeout: Duration) -> ExitStatus {
        let t0 = Instant::now();
        match self.wait_for(timeout) {
            Some(s) => s,
            None => self.fail(what, timeout, t0),
        }
    }

    /// Waits for the exit within `timeout` and returns everything the child wrote: the
    /// stdout not yet read by [`Proc::line`], and the stderr (its tail).
    pub fn finish(mut self, what: &str, timeout: Duration) -> Output {
        let t0 = Instant::now();
        let mut stdout = Vec::new();
        let status = loop {
            while take(&self.name, &self.stdout, &mut stdout, Duration::ZERO).is_ok() {}
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                break s;
            }
            if t0.elapsed() >= timeout {
                self.fail(what, timeout, t0);
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        // The pipes close at the exit (or when a grandchild holding them exits).
        let grace = Instant::now();
        loop {
            match take(
                &self.name,
                &self.stdout,
                &mut stdout,
                Duration::from_millis(50),
            ) {
                Ok(_) => {}
                Err(RecvTimeoutError::Disconnected) => break,
                Err(RecvTimeoutError::Timeout) if grace.elapsed() > DRAIN_GRACE => break,
                Err(RecvTimeoutError::Timeout) => {}
            }
        }
        // The stderr thread ends at the pipe's end; give it the same grace.
        while Arc::strong_count(&self.stderr) > 1 && grace.elapsed() < DRAIN_GRACE {
            std::thread::sleep(Duration::from_millis(5));
        }
        let stderr = self.stderr().into_bytes();
        Output {
            status,
            stdout,
            stderr,
        }
    }
}

/// One chunk of a child's stdout into `out`: without waiting when `wait` is zero.
fn take(
    name: &str,
    rx: &Receiver<Vec<u8>>,
    out: &mut Vec<u8>,
    wait: Duration,
) -> Result<(), RecvTimeoutError> {
    let line = if wait.is_zero() {
        rx.try_recv().map_err(|e| match e {
            TryRecvError::Empty => RecvTimeoutError::Timeout,
            TryRecvError::Disconnected => RecvTimeoutError::Disconnected,
        })
    } else {
        rx.recv_timeout(wait)
    }?;
    out.extend_from_slice(&line);
    assert!(
        out.len() <= STDOUT_LIMIT,
        "{name}: more than {STDOUT_LIMIT} bytes on stdout"
    );
    Ok(())
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs `cmd` to completion within `timeout` (`name` names it in failure messages).
pub fn run(name: &str, cmd: Command, timeout: Duration) -> Output {
    Proc::spawn(name, cmd).finish("exit", timeout)
}

/// An empty directory of this test process under the system's temporary directory:
/// `quartet-{suite}-{pid}-{name}`, emptied first (a test's leftovers from a crashed run of the
/// same pid never leak into the next). The folders of `suite` that processes which have ended
/// left behind are removed first ([`sweep`]): a test's folder stays for a look after the run,
/// until the suite's next run, and the temporary directory does not fill run after run.
pub fn fresh_dir(suite: &str, name: &str) -> std::path::PathBuf {
    let tmp = std::env::temp_dir();
    sweep(&tmp, suite);
    let d = tmp.join(format!("quartet-{suite}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("creating {}: {e}", d.display()));
    d
}

/// Removes the folders `quartet-{suite}-{pid}-…` in `tmp` whose process has ended (no
/// `/proc/{pid}`), and returns how many. Best effort: a folder another sweep removed first, or
/// that cannot be removed, is left to the next.
pub fn sweep(tmp: &std::path::Path, suite: &str) -> usize {
    let prefix = format!("quartet-{suite}-");
    let me = std::process::id();
    let Ok(entries) = std::fs::read_dir(tmp) else {
        return 0;
    };
    let mut removed = 0;
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(rest) = name.to_str().and_then(|n| n.strip_prefix(&prefix)) else {
            continue;
        };
        let Some(pid) = rest
            .split_once('-')
            .and_then(|(p, _)| p.parse::<u32>().ok())
        else {
            continue;
        };
        let ended = pid != me && !std::path::Path::new(&format!("/proc/{pid}")).exists();
        if ended && e.file_type().is_ok_and(|t| t.is_dir()) {
            removed += usize::from(std::fs::remove_dir_all(e.path()).is_ok());
        }
    }
    removed
}

/// Runs `program ARGS…` to completion within `timeout`, named after the program's file name
/// and its first argument in failure messages.
pub fn run_program(program: &str, args: &[&str], timeout: Duration) -> Output {
    let mut cmd = Command::new(program);
    cmd.args(args);
    let base = std::path::Path::new(program)
        .file_name()
        .map_or(program.into(), |f| f.to_string_lossy());
    let name = format!("{base} {}", args.first().copied().unwrap_or(""));
    run(&name, cmd, timeout)
}

/// Polls `ready` every 10 ms until it holds, failing the test with `what` after `timeout`.
pub fn wait_until(what: &str, timeout: Duration, mut ready: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ready() {
        assert!(
            t0.elapsed() < timeout,
            "{what}: not within {:.1} s",
            timeout.as_secs_f64()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str) -> Command {
        let mut c = Command::new("sh");
        c.args(["-c", script]);
        c
    }

    #[test]
    fn a_sweep_removes_the_folders_of_ended_processes_of_its_suite_only() {
        let tmp = fresh_dir("testkit", "sweep");
        let mut child = sh("exit 0").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let me = std::process::id();
        let made = [
            format!("quartet-s-{dead}-a"),  // ended: removed
            format!("quartet-s-{me}-b"),    // this process: kept
            "quartet-s-1-c".to_string(),    // init, running: kept
            format!("quartet-sx-{dead}-d"), // another suite: kept
            "quartet-s-pid-e".to_string(),  // not a pid: kept
        ];
        for m in &made {
            std::fs::create_dir_all(tmp.join(m).join("inner")).unwrap();
        }
        // A file of an ended process (not a folder of fresh_dir's): kept.
        std::fs::write(tmp.join(format!("quartet-s-{dead}-f.mcap")), b"x").unwrap();
        assert_eq!(sweep(&tmp, "s"), 1);
        let mut left: Vec<String> = std::fs::read_dir(&tmp)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        let mut want: Vec<String> = made[1..].to_vec();
        want.push(format!("quartet-s-{dead}-f.mcap"));
        want.sort();
        assert_eq!(left, want);
        assert_eq!(sweep(&tmp, "s"), 0);
    }

    #[test]
    fn output_and_status_of_a_finished_child() {
        let o = run(
            "sh",
            sh("printf 'a\\nb'; echo oops >&2; exit 3"),
            Duration::from_secs(10),
        );
        assert_eq!(o.status.code(), Some(3));
        assert_eq!(o.stdout, b"a\nb");
        assert_eq!(o.stderr, b"oops\n");
    }

    #[test]
    fn lines_then_the_rest() {
        let mut p = Proc::spawn("sh", sh("echo ready; echo rest; echo more"));
        assert_eq!(p.line("ready", Duration::from_secs(10)), "ready");
        let o = p.finish("exit", Duration::from_secs(10));
        assert_eq!(o.stdout, b"rest\nmore\n");
    }

    #[test]
    fn stdin_is_fed() {
        let o = Proc::spawn_with_stdin("cat", Command::new("cat"), Some(b"x\ny\n".to_vec()))
            .finish("exit", Duration::from_secs(10));
        assert_eq!(o.stdout, b"x\ny\n");
    }

    #[test]
    fn a_missing_line_fails_with_what_and_the_stderr_tail() {
        let r = std::panic::catch_unwind(|| {
            let mut p = Proc::spawn("sleeper", sh("echo starting >&2; exec sleep 30"));
            p.line("the ready line", Duration::from_millis(300))
        });
        let msg = *r.unwrap_err().downcast::<String>().unwrap();
        assert!(
            msg.starts_with("sleeper: the ready line: not within 0.3 s"),
            "{msg}"
        );
        assert!(msg.ends_with("stderr tail:\nstarting\n"), "{msg}");
    }

    #[test]
    fn a_child_that_does_not_exit_is_killed_at_the_deadline() {
        let t0 = Instant::now();
        let r = std::panic::catch_unwind(|| {
            Proc::spawn("sleeper", sh("exec sleep 30")).finish("exit", Duration::from_millis(300))
        });
        assert!(r.is_err());
        assert!(t0.elapsed() < Duration::from_secs(10));
    }

    #[test]
    fn stderr_keeps_its_tail_only() {
        // 5 MiB of 'x' and then a last line: the tail is kept, bounded.
        let o = run(
            "dd",
            sh("head -c 5242880 /dev/zero | tr '\\0' x >&2; echo END >&2"),
            Duration::from_secs(30),
        );
        assert_eq!(o.stderr.len(), STDERR_LIMIT);
        assert!(o.stderr.ends_with(b"xEND\n"));
    }

    #[test]
    fn wait_until_fails_with_what() {
        let r = std::panic::catch_unwind(|| {
            wait_until("the file", Duration::from_millis(200), || false)
        });
        let msg = *r.unwrap_err().downcast::<String>().unwrap();
        assert_eq!(msg, "the file: not within 0.2 s");
    }
}
