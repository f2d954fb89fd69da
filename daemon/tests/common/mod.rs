//! What the daemon's tests share: a scratch folder, `quartet ctl` against a socket,
//! waiting for a status, and the commit git says the tree is at.
#![allow(dead_code)] // each test file uses its own part

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

pub fn dir(name: &str) -> PathBuf {
    quartet_testkit::fresh_dir("op", name)
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// What git says HEAD is where the tests run (what the binary's build script recorded);
/// "unknown" outside a checkout.
pub fn git_head() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map_or("unknown".into(), |o| {
            String::from_utf8_lossy(&o.stdout).trim().to_string()
        })
}

pub fn ctl(sock: &Path, args: &[&str]) -> std::process::Output {
    let mut all = vec!["ctl", "--socket", s(sock)];
    all.extend_from_slice(args);
    quartet_testkit::run_program(env!("CARGO_BIN_EXE_quartet"), &all, Duration::from_secs(30))
}

pub fn status(sock: &Path) -> String {
    let o = ctl(sock, &["status"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The cycles a status reports.
pub fn cycles(st: &str) -> u64 {
    st.split("cycles ")
        .nth(1)
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

pub fn wait_for(sock: &Path, what: &str, f: impl Fn(&str) -> bool) -> String {
    let t0 = Instant::now();
    loop {
        if sock.exists() {
            let o = ctl(sock, &["status"]);
            let out = String::from_utf8_lossy(&o.stdout).into_owned();
            if o.status.success() && f(&out) {
                return out;
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "waited 60 s for {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}
