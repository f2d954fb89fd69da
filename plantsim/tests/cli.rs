//! `quartet-plantsim` as a user runs it: bad input gives one line and a non-zero exit.

use std::process::{Command, Output};
use std::time::Duration;

fn plantsim(args: &[&str]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet-plantsim"));
    cmd.args(args);
    quartet_testkit::run("quartet-plantsim", cmd, Duration::from_secs(60))
}

fn assert_error(o: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.starts_with("error: ") && err.contains(needle), "{err}");
}

fn temp(name: &str, text: &str) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!(
        "quartet-plantsim-test-{}-{name}",
        std::process::id()
    ));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn bad_input_is_one_clear_line() {
    let robot = temp("robot.toml", "[geometry]\nnonsense = 1\n");
    let faults = temp("faults.toml", "drop_everything = 1.0\n");
    let negative = temp("neg.toml", "drop_tx = -0.5\n");
    // A negative value is a value (not an unknown flag), refused for its range.
    assert_error(
        &plantsim(&["--iface", "vcan0", "--drop-rx", "-0.5"]),
        "drop_rx must be a probability in [0, 1], got -0.5",
    );
    assert_error(
        &plantsim(&["--iface", "vcan0", "--faults", "/dev/zero"]),
        "fault plan /dev/zero is a character device, not a regular file",
    );
    assert_error(
        &plantsim(&["--iface", "vcan0", "--robot", "/no/such/robot.toml"]),
        "cannot read robot description /no/such/robot.toml",
    );
    assert_error(
        &plantsim(&["--iface", "vcan0", "--robot", robot.to_str().unwrap()]),
        "robot description",
    );
    assert_error(
        &plantsim(&["--iface", "vcan0", "--faults", faults.to_str().unwrap()]),
        "unknown field `drop_everything`",
    );
    assert_error(
        &plantsim(&["--iface", "vcan0", "--faults", negative.to_str().unwrap()]),
        "drop_tx must be a probability in [0, 1], got -0.5",
    );
    assert_error(
        &plantsim(&["--iface", "vcan0", "--drop-rx=1.5"]),
        "drop_rx must be a probability in [0, 1], got 1.5",
    );
    assert_error(
        &plantsim(&["--iface", "vcan0", "--watchdog-ms=0"]),
        "--watchdog-ms must be positive",
    );
    assert_error(
        &plantsim(&[
            "--iface",
            "vcan0",
            "--profile",
            "cia402",
            "--node-ids",
            "1,2,2,4",
        ]),
        "--node-ids: node id 2 given twice",
    );
    assert_error(
        &plantsim(&[
            "--iface",
            "vcan0",
            "--profile",
            "cia402",
            "--node-ids",
            "1,2,3,200",
        ]),
        "--node-ids: node id 200 of drive 4: must be 1..=127",
    );
    assert_error(
        &plantsim(&[
            "--iface",
            "vcan0",
            "--profile",
            "cia402",
            "--external-drive",
            "2",
        ]),
        "--external-drive is for --profile quartet only",
    );
    // A robot whose encoders the native wire cannot carry (16000 lines × 4 × gear 20 =
    // 1 280 000 counts per joint revolution, the 20-bit EncoderCounts holds 1 048 576) is
    // refused as check-config refuses it; CiA 402's 32-bit position carries it.
    let default = include_str!("../../model/robots/default.toml");
    let fine = with_value(default, "encoder_lines = ", "16000");
    let wide = temp("wide.toml", &fine);
    assert_error(
        &plantsim(&["--iface", "vcan0", "--robot", wide.to_str().unwrap()]),
        "drives.encoder_lines = 16000 × 4 × drives.gear_ratio does not fit in the EncoderCounts signal of quartet.dbc: 1280000 counts per revolution; the 20-bit signal holds 1048576",
    );
    let o = plantsim(&[
        "--iface",
        "qtnope0",
        "--profile",
        "cia402",
        "--robot",
        wide.to_str().unwrap(),
    ]);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("EncoderCounts"));
    // Without SocketCAN in the kernel, or without the interface: said so, not an errno.
    let o = plantsim(&["--iface", "qtnope0"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        err.contains("this kernel has no SocketCAN support (AF_CAN)")
            || err.contains("interface qtnope0 does not exist"),
        "{err}"
    );
    for p in [robot, faults, negative, wide] {
        let _ = std::fs::remove_file(p);
    }
}

#[test]
fn help_explains_every_flag() {
    let o = plantsim(&["--help"]);
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    for flag in [
        "--iface",
        "--robot",
        "--mode",
        "--faults",
        "--seed",
        "--record",
        "--duration",
        "--drop-rx",
        "--corrupt-crc",
        "--watchdog-ms",
    ] {
        assert!(out.contains(flag), "--help lacks {flag}");
    }
}

/// `text` with the value after `key` (to the end of its line) replaced by `value`.
fn with_value(text: &str, key: &str, value: &str) -> String {
    let i = text
        .find(key)
        .unwrap_or_else(|| panic!("{key} in the text"))
        + key.len();
    let end = text[i..].find('\n').map_or(text.len(), |e| i + e);
    format!("{}{value}{}", &text[..i], &text[end..])
}
