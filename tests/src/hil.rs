//! Processes of a HIL run on a SocketCAN interface: the emulated drives
//! (`quartet-plantsim`), the daemon (`quartet run`), a python-can node; killed on drop.

use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdout, Command, Output, Stdio};
use std::time::{Duration, Instant};

use quartet_dbc::transport::socketcan::SocketCanBus;
use quartet_dbc::transport::{Bus, Received};

use crate::bin_dir;

/// A child process, killed and reaped on drop.
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Proc {
    /// Sends a signal.
    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) of our own child.
        unsafe { libc::kill(self.0.id() as i32, sig) };
    }

    /// Waits up to `timeout` for the exit; None if it is still running.
    pub fn wait_for(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.0.try_wait().expect("try_wait") {
                return Some(s);
            }
            if t0.elapsed() > timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Starts `quartet-plantsim --iface IFACE ARGS…` and waits for the four power-up
/// heartbeats (the VM is slow to start a process).
pub fn start_plant(iface: &str, args: &[&str]) -> Proc {
    start_plant_with(iface, args, 4)
}

/// Like [`start_plant`], waiting for `heartbeats` power-up heartbeats (fewer when a drive
/// is external).
pub fn start_plant_with(iface: &str, args: &[&str], heartbeats_expected: usize) -> Proc {
    let mut listen = SocketCanBus::open(iface).expect("open the interface");
    let plant = Proc(
        Command::new(bin_dir().join("quartet-plantsim"))
            .args(["--iface", iface])
            .args(args)
            .stderr(Stdio::piped())
            .spawn()
            .expect("start quartet-plantsim"),
    );
    let t0 = Instant::now();
    let mut heartbeats = 0;
    while heartbeats < heartbeats_expected && t0.elapsed() < Duration::from_secs(30) {
        if let Some(Received::Frame(rx)) = listen.recv(Duration::from_millis(100)).unwrap() {
            heartbeats += (0x701..=0x704).contains(&rx.frame.id()) as usize;
        }
    }
    assert_eq!(
        heartbeats, heartbeats_expected,
        "the drives announce themselves on {iface}"
    );
    plant
}

/// Ends the plant with SIGTERM; asserts exit 0 and returns its stderr (the summary).
pub fn stop_plant(mut plant: Proc) -> String {
    plant.signal(libc::SIGTERM);
    let status = plant
        .wait_for(Duration::from_secs(30))
        .expect("plantsim exits");
    let mut err = String::new();
    if let Some(mut e) = plant.0.stderr.take() {
        let _ = std::io::Read::read_to_string(&mut e, &mut err);
    }
    assert!(status.success(), "quartet-plantsim exit {status}: {err}");
    err
}

/// `quartet ARGS…` to completion.
pub fn quartet(args: &[&str]) -> Output {
    Command::new(bin_dir().join("quartet"))
        .args(args)
        .output()
        .expect("run quartet")
}

/// `quartet ARGS…` in the background.
pub fn spawn_quartet(args: &[&str]) -> Proc {
    Proc(
        Command::new(bin_dir().join("quartet"))
            .args(args)
            .stderr(Stdio::piped())
            .spawn()
            .expect("start quartet"),
    )
}

/// `$QUARTET_PY tests/python/SCRIPT ARGS…` (python3 when unset).
fn python_command(script: &str, args: &[&str]) -> Command {
    let py = std::env::var("QUARTET_PY").unwrap_or_else(|_| "python3".into());
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("python");
    let mut c = Command::new(py);
    c.arg(dir.join(script)).args(args);
    c
}

/// A Python script of tests/python whose stdout is read line by line.
pub fn python(script: &str, args: &[&str]) -> (Proc, BufReader<ChildStdout>) {
    let mut child = python_command(script, args)
        .stdout(Stdio::piped())
        .spawn()
        .expect("start python");
    let out = BufReader::new(child.stdout.take().unwrap());
    (Proc(child), out)
}

/// A Python script of tests/python to completion.
pub fn python_output(script: &str, args: &[&str]) -> Output {
    python_command(script, args).output().expect("run python")
}

/// The next line of a child's stdout.
pub fn line(r: &mut BufReader<ChildStdout>) -> String {
    let mut s = String::new();
    r.read_line(&mut s).expect("read a line");
    s.trim_end().to_string()
}
