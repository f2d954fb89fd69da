//! Operator requests (`quartet ctl`'s socket), as lines on a real server's socket: one
//! server for the whole run, a connection per input, its lines sent and their replies read.
//! Invariants: every line of at most 64 KiB gets exactly one JSON reply line with "ok";
//! the server keeps answering `status` after every input (nothing wedges it); the loop's
//! rings never see an unchecked request (the server's own types guarantee it: here the ring
//! is drained as the loop would, and every command taken is one the protocol names).
#![no_main]
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use quartet_model::Description;
use quartet_runtime::config::DaemonConfig;
use quartet_runtime::operator::{self, command};
use quartet_runtime::rt::Progress;

struct Fixture {
    sock: std::path::PathBuf,
    // Held for the run, never touched: in a Mutex for the static's Sync.
    _server: Mutex<operator::Server>,
    loop_end: Mutex<command::LoopEnd>,
    _notes: Mutex<std::sync::mpsc::Receiver<operator::Note>>,
}

static STOP: AtomicBool = AtomicBool::new(false);

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("quartet-fuzz-op-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let sock = dir.join("ctl.sock");
        let (loop_end, op_end) = command::rings();
        let (tx, rx) = std::sync::mpsc::sync_channel(operator::NOTES);
        let server = operator::start(
            &sock,
            &DaemonConfig::default(),
            &Description::default_robot(),
            "hold",
            op_end,
            operator::Link {
                progress: Arc::new(Progress::default()),
                stop: &STOP,
                notes: tx,
            },
        )
        .expect("the operator socket starts");
        Fixture {
            sock,
            _server: Mutex::new(server),
            loop_end: Mutex::new(loop_end),
            _notes: Mutex::new(rx),
        }
    })
}

fn ask(f: &Fixture, lines: &[&[u8]]) -> Vec<String> {
    let mut s = UnixStream::connect(&f.sock).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    for l in lines {
        s.write_all(l).unwrap();
        s.write_all(b"\n").unwrap();
    }
    let mut r = BufReader::new(s);
    (0..lines.len())
        .map(|_| {
            let mut line = String::new();
            r.read_line(&mut line).expect("a reply within 5 s");
            line
        })
        .collect()
}

fuzz_target!(|input: &[u8]| {
    let f = fixture();
    let lines: Vec<&[u8]> = input
        .split(|&b| b == b'\n')
        .filter(|l| l.len() <= 64 * 1024)
        .take(8)
        .collect();
    if lines.is_empty() {
        return;
    }
    for reply in ask(f, &lines) {
        let v: serde_json::Value = serde_json::from_str(&reply).expect("a JSON reply");
        assert!(v["ok"].is_boolean(), "{reply}");
    }
    // What reached the loop: drained as the loop does, handed back to be freed.
    let mut end = f.loop_end.lock().unwrap();
    while let Ok(cmd) = end.commands.pop() {
        let _ = end.retired.push(cmd);
    }
    let st = ask(f, &[b"{\"cmd\":\"status\"}"]);
    assert!(st[0].contains("\"ok\":true"), "{}", st[0]);
});
