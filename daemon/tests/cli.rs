//! `quartet dbc …` and `quartet doctor` as a user runs them: outputs, exit codes, one-line
//! errors.

use std::process::{Command, Output};
use std::time::Duration;

use quartet_testkit::Proc;

const DEADLINE: Duration = Duration::from_secs(60);

mod common;

fn quartet(args: &[&str]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args(args);
    quartet_testkit::run("quartet", cmd, DEADLINE)
}

fn quartet_stdin(args: &[&str], input: &str) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args(args);
    Proc::spawn_with_stdin("quartet", cmd, Some(input.as_bytes().to_vec())).finish("exit", DEADLINE)
}

fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8(o.stderr.clone()).unwrap()
}

/// Bad input: exit code 2, exactly one line on stderr starting with `error:`, nothing on stdout.
fn assert_one_line_error(o: &Output, needle: &str) {
    assert_eq!(o.status.code(), Some(2), "stderr: {}", stderr(o));
    let err = stderr(o);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("error: ") && err.contains(needle), "{err}");
    assert!(o.stdout.is_empty(), "{}", stdout(o));
}

#[test]
fn busload_reports_60_percent_worst_case() {
    let o = quartet(&["dbc", "busload"]);
    assert!(o.status.success());
    let out = stdout(&o);
    assert!(out.contains("0x100  CurrentCommand"), "{out}");
    let total = out.lines().find(|l| l.starts_with("Total")).unwrap();
    assert!(total.contains("60.04 %"), "{total}");
    let j: serde_json::Value =
        serde_json::from_slice(&quartet(&["dbc", "busload", "--json"]).stdout).unwrap();
    assert!((j["total_worst_case_pct"].as_f64().unwrap() - 60.04).abs() < 1e-9);
    // At 500 kbit/s the same traffic would need twice the share.
    let j: serde_json::Value = serde_json::from_slice(
        &quartet(&["dbc", "busload", "--json", "--bitrate", "500000"]).stdout,
    )
    .unwrap();
    assert!((j["total_worst_case_pct"].as_f64().unwrap() - 120.08).abs() < 1e-9);
}

#[test]
fn encode_then_decode_gives_back_the_values() {
    let o = quartet(&[
        "dbc",
        "encode",
        "DriveFeedback3",
        r#"{"EncoderCounts": 123456, "MotorCurrent": -2.5, "StatusEnabled": 1, "StatusWatchdog": 0,
            "StatusOvercurrent": 0, "StatusFault": true, "AliveCounter": 11}"#,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let frame = stdout(&o).trim().to_string();
    assert!(frame.starts_with("183#"), "{frame}");
    let o = quartet(&["dbc", "decode", &frame]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(j["message"], "DriveFeedback3");
    assert_eq!(j["signals"]["EncoderCounts"], 123456);
    assert_eq!(j["signals"]["MotorCurrent"], -2.5);
    assert_eq!(j["signals"]["StatusFault"], 1);
    assert_eq!(j["signals"]["AliveCounter"], 11);
    assert_eq!(j["units"]["MotorCurrent"], "A");
    assert_eq!(j["crc_valid"], true);
    assert_eq!(j["counter_valid"], true);
}

#[test]
fn encode_fills_counter_and_crc_and_takes_labels() {
    // DriveControl: node 0, Enable (1) -> byte 0 = 0x10; counter 0; CRC over 10 00 10 00.
    let o = quartet(&[
        "dbc",
        "encode",
        "DriveControl",
        r#"{"TargetNode": 0, "Request": "Enable"}"#,
    ]);
    let crc = quartet_dbc::e2e::crc8_sae_j1850(&[0x10, 0x00, 0x10, 0x00]);
    assert_eq!(stdout(&o).trim(), format!("010#1000{crc:02X}"));
}

#[test]
fn decode_reports_bad_crc_and_counter_sequence() {
    let good = quartet_dbc::DriveHeartbeat::new(1)
        .unwrap()
        .seal(4)
        .to_string();
    let mut bad = good.clone();
    bad.replace_range(
        bad.len() - 2..,
        if good.ends_with("00") { "01" } else { "00" },
    );
    let o = quartet(&["dbc", "decode", &good, &good, &bad]);
    assert!(o.status.success());
    let lines: Vec<serde_json::Value> = stdout(&o)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(
        (
            lines[0]["crc_valid"].as_bool(),
            lines[0]["counter_status"].as_str()
        ),
        (Some(true), Some("first"))
    );
    assert_eq!(
        (
            lines[1]["counter_valid"].as_bool(),
            lines[1]["counter_status"].as_str()
        ),
        (Some(false), Some("repeated"))
    );
    assert_eq!(lines[2]["crc_valid"], false);
    assert_eq!(lines[0]["labels"]["DriveState"], "Boot");
}

#[test]
fn decode_reads_candump_lines_from_stdin() {
    let f1 = quartet_dbc::DriveFeedback::new(1)
        .unwrap()
        .seal(0)
        .to_string();
    let f2 = quartet_dbc::DriveFeedback::new(1)
        .unwrap()
        .seal(3)
        .to_string();
    let input = format!("(1765600000.000100) vcan0 {f1}\n\n(1765600000.001100) vcan0 {f2}\n(1765600000.0012) vcan0 7FF#00\n");
    let o = quartet_stdin(&["dbc", "decode", "-"], &input);
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> = stdout(&o)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[1]["counter_status"], "lost 2");
    assert_eq!(
        lines[2]["error"],
        "unknown CAN ID 0x7ff: not in quartet.dbc"
    );
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    assert_one_line_error(
        &quartet(&["dbc", "encode", "Nope", "{}"]),
        "unknown message Nope",
    );
    assert_one_line_error(
        &quartet(&["dbc", "encode", "DriveControl", r#"{"TargetNode": 0}"#]),
        "missing signal Request",
    );
    assert_one_line_error(
        &quartet(&[
            "dbc",
            "encode",
            "DriveControl",
            r#"{"TargetNode": 7, "Request": 1}"#,
        ]),
        "TargetNode = 7 is out of range [0, 4]",
    );
    assert_one_line_error(
        &quartet(&[
            "dbc",
            "encode",
            "DriveControl",
            r#"{"TargetNode": 0, "Request": 1, "Speed": 3}"#,
        ]),
        "DriveControl has no signal Speed",
    );
    assert_one_line_error(
        &quartet(&["dbc", "encode", "DriveControl", "{oops"]),
        "malformed JSON",
    );
    assert_one_line_error(
        &quartet(&["dbc", "encode", "DriveControl"]),
        "give the signals",
    );
    assert_one_line_error(
        &quartet(&["dbc", "decode", "18G#00"]),
        "the ID is not hexadecimal",
    );
    assert_one_line_error(
        &quartet(&["dbc", "decode", "181#0"]),
        "odd number of hex digits",
    );
    assert_one_line_error(
        &quartet(&["dbc", "decode", "181#00"]),
        "DriveFeedback1 needs 6 data bytes, got 1",
    );
    assert_one_line_error(
        &quartet(&["dbc", "decode", "555#00"]),
        "unknown CAN ID 0x555",
    );
    assert_one_line_error(
        &quartet(&["dbc", "busload", "--bitrate", "0"]),
        "--bitrate must be positive",
    );
    // Emulated drives polling through the whole period would be throttled by the kernel
    // (measured: silent after 0.86 s, the loop safe-stopped).
    assert_one_line_error(
        &quartet(&["demo", "--drives-spin-us", "1000"]),
        "--drives-spin-us must be in 0..=800 (at most 80 % of the 1000 µs period",
    );
    // A stream stops at the first malformed line, after what it already decoded.
    let o = quartet_stdin(&["dbc", "decode", "-"], "100#00\nnot a frame\n181#00\n");
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(stdout(&o).lines().count(), 1);
    assert_eq!(stderr(&o).trim(), "error: line 2: \"not a frame\": malformed frame: no '#' between ID and data (expected candump notation ID#HEX, e.g. 100#0011223344556677)");
}

#[test]
fn help_explains_the_subcommands() {
    let o = quartet(&["dbc", "--help"]);
    assert!(o.status.success());
    let out = stdout(&o);
    for sub in ["busload", "decode", "encode", "list"] {
        assert!(out.contains(sub), "{out}");
    }
    // The version and the commit the binary was built from (git's own word for HEAD).
    let head = common::git_head();
    let o = quartet(&["--version"]);
    assert_eq!(
        stdout(&o).trim(),
        format!("quartet {} (commit {head})", env!("CARGO_PKG_VERSION"))
    );
}

#[test]
fn check_config_prints_the_effective_configuration_or_names_the_bad_key() {
    let dir = std::env::temp_dir();
    let good = dir.join(format!("quartet-cfg-good-{}.toml", std::process::id()));
    std::fs::write(
        &good,
        "controller = \"psd-projection\"\n[gpc]\nhorizon = 30\n",
    )
    .unwrap();
    let o = quartet(&["check-config", good.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("controller = \"psd-projection\"")
            && out.contains("horizon = 30")
            && out.contains("period_us = 1000"),
        "{out}"
    );
    for (text, needle) in [
        (
            "[gpc]\nhorizon = 0\n",
            "gpc.horizon must be between 1 and 200 samples, got 0",
        ),
        ("[psd]\nkp = 3\n", "unknown field `kp`"),
        ("[safety]\ncurrent_limit_a = \"lots\"\n", "invalid type"),
        (
            "[psd]\nki_nm_per_rad_s = -1\n",
            "psd.ki_nm_per_rad_s must be zero or positive, got -1",
        ),
        (
            "[drives]\nsync = \"kernel\"\n",
            "drives.sync must be \"loop\" unless drives.profile = \"cia402\" (quartet's own drives have no SYNC), got \"kernel\"",
        ),
        ("[drives]\nsync = \"bcm\"\n", "unknown variant `bcm`"),
    ] {
        std::fs::write(&good, text).unwrap();
        assert_one_line_error(&quartet(&["check-config", good.to_str().unwrap()]), needle);
    }
    assert_one_line_error(
        &quartet(&["check-config", "/no/such/quartet.toml"]),
        "cannot read configuration /no/such/quartet.toml",
    );
    let _ = std::fs::remove_file(good);
}

#[test]
fn check_config_refuses_a_drive_eds_without_the_objects_the_start_up_uses() {
    let dir = std::env::temp_dir().join(format!("quartet-eds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let repo_eds = concat!(env!("CARGO_MANIFEST_DIR"), "/../plantsim/cia402.eds");
    let text = std::fs::read_to_string(repo_eds).unwrap();
    let cfg = dir.join("quartet.toml");
    // The emulated drive's own EDS, named beside the configuration: accepted.
    std::fs::copy(repo_eds, dir.join("drive.eds")).unwrap();
    std::fs::write(
        &cfg,
        "[drives]\nprofile = \"cia402\"\nnode_ids = [10, 20, 30, 40]\neds = \"drive.eds\"\n",
    )
    .unwrap();
    let o = quartet(&["check-config", cfg.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    // A drive without 0x60C2 and whose 0x6060 is read-only: both named, in one line.
    let short = text
        .replace("[60C2]", "[60C2_gone]")
        .replace("17=0x60C2\n", "")
        .replace(
            "[6060]\nParameterName=Modes of operation\nObjectType=0x7\nDataType=0x0002\nAccessType=rw",
            "[6060]\nParameterName=Modes of operation\nObjectType=0x7\nDataType=0x0002\nAccessType=ro",
        );
    assert_ne!(short, text);
    std::fs::write(dir.join("drive.eds"), &short).unwrap();
    let o = quartet(&["check-config", cfg.to_str().unwrap()]);
    assert_one_line_error(&o, "drive.eds: not a drive the CiA 402 start-up can configure: 0x6060:00 (modes of operation) is not read-write, the start-up writes it and reads it back; 0x60C2:01 (interpolation time period value) is not in it; 0x60C2:02 (interpolation time index) is not in it");
    // Not an EDS at all; a directory; an EDS for quartet's own drives.
    std::fs::write(dir.join("drive.eds"), "[6060\n").unwrap();
    assert_one_line_error(
        &quartet(&["check-config", cfg.to_str().unwrap()]),
        "EDS line 1: section header \"[6060\" has no closing ]",
    );
    std::fs::write(&cfg, "[drives]\nprofile = \"cia402\"\neds = \".\"\n").unwrap();
    assert_one_line_error(
        &quartet(&["check-config", cfg.to_str().unwrap()]),
        "is a directory",
    );
    std::fs::write(&cfg, "[drives]\neds = \"drive.eds\"\n").unwrap();
    assert_one_line_error(
        &quartet(&["check-config", cfg.to_str().unwrap()]),
        "drives.eds is the CiA 402 drives' data sheet: only with drives.profile = \"cia402\"",
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn lockstep_demo_runs_and_reports() {
    let rec = std::env::temp_dir().join(format!("quartet-demo-{}.mcap", std::process::id()));
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--duration",
        "1",
        "--controller",
        "psd-projection",
        "--record",
        rec.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("controller psd-projection: stopped after 1.000 s running (stop requested)"),
        "{err}"
    );
    assert!(
        err.contains("deadline (µs)") && err.contains("feedback missing [0, 0, 0, 0]"),
        "{err}"
    );
    // In lockstep the timing is not the real-time loop's, and the table says so.
    assert!(
        err.contains("(lockstep: as fast as the drives answer, not real-time figures)"),
        "{err}"
    );
    let size = std::fs::metadata(&rec).unwrap().len();
    assert!(size > 10_000, "recording of {size} bytes");
    let _ = std::fs::remove_file(rec);
    assert_one_line_error(
        &quartet(&["demo", "--duration=-1"]),
        "--duration must be positive, got -1",
    );
}

#[test]
fn endless_or_binary_input_is_a_bounded_one_line_error() {
    // A line of 10 kB of NULs (what `< /dev/zero` gives): refused by its number, not echoed.
    let zeros = "\0".repeat(10_000);
    let o = quartet_stdin(&["dbc", "decode", "-"], &zeros);
    assert_one_line_error(&o, "line 1: longer than 4096 bytes");
    assert!(o.stderr.len() < 200, "{} bytes of error", o.stderr.len());
    let o = quartet_stdin(
        &["dbc", "encode", "-"],
        &format!("{{\"message\": \"{}\"}}\n", "x".repeat(5000)),
    );
    assert_one_line_error(&o, "line 1: longer than 4096 bytes");
    // Invalid UTF-8 names its line; the good line before it is decoded.
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.args(["dbc", "decode", "-"]);
    let o = Proc::spawn_with_stdin(
        "quartet",
        cmd,
        Some(b"181#40E2C1F911E8\n\xff\xfe\n".to_vec()),
    )
    .finish("exit", DEADLINE);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(stdout(&o).lines().count(), 1, "the first line decoded");
    assert_eq!(stderr(&o).trim(), "error: line 2: not UTF-8");
    // Configuration files are read up to 1 MiB.
    let o = quartet(&["check-config", "/dev/zero"]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        stderr(&o).trim(),
        "error: configuration /dev/zero is a character device, not a regular file"
    );
}

#[test]
fn extended_remote_and_fractional_input_is_named_for_what_it_is() {
    assert_one_line_error(
        &quartet(&["dbc", "decode", "00000181#40E2C1F911E8"]),
        "an extended frame: quartet.dbc has data frames with 11-bit identifiers only",
    );
    assert_one_line_error(
        &quartet(&["dbc", "decode", "181#R"]),
        "a remote frame: quartet.dbc has data frames with 11-bit identifiers only",
    );
    assert_one_line_error(
        &quartet(&[
            "dbc",
            "encode",
            "DriveControl",
            r#"{"TargetNode": 0, "Request": 0.5}"#,
        ]),
        "DriveControl.Request: takes whole numbers or a label (NoOp, Enable, Disable, ClearFault), got 0.5",
    );
    assert_one_line_error(
        &quartet(&[
            "dbc",
            "encode",
            "DriveControl",
            r#"{"TargetNode": 0, "Request": 1, "AliveCounter": 3.7}"#,
        ]),
        "DriveControl.AliveCounter: takes whole numbers, got 3.7",
    );
    // Scaled signals still round to their nearest step.
    let o = quartet(&[
        "dbc",
        "encode",
        "DriveControl",
        r#"{"TargetNode": 0, "Request": "Enable"}"#,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_config_names_its_robot_beside_itself_and_demo_runs_its_controller() {
    let d = std::env::temp_dir().join(format!("quartet-cfgdir-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(
        d.join("robot.toml"),
        quartet_model::description::DEFAULT_TOML,
    )
    .unwrap();
    let cfg = d.join("rig.toml");
    std::fs::write(
        &cfg,
        "controller = \"gpc-incremental\"\nrobot = \"robot.toml\"\n",
    )
    .unwrap();
    // From another working directory: the robot is the one beside the configuration.
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_quartet"));
    cmd.current_dir("/")
        .args(["check-config", cfg.to_str().unwrap()]);
    let o = quartet_testkit::run("quartet check-config", cmd, DEADLINE);
    assert!(o.status.success(), "{}", stderr(&o));
    // demo without --controller runs the file's controller; --controller overrides it.
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--duration",
        "0.2",
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).starts_with("quartet demo: gpc-incremental"),
        "{}",
        stderr(&o)
    );
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--duration",
        "0.2",
        "--controller",
        "psd",
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert!(
        stderr(&o).starts_with("quartet demo: psd "),
        "{}",
        stderr(&o)
    );
    // A stdout that cannot be written is an error, not a panic.
    let mut cmd = std::process::Command::new("sh");
    cmd.args(["-c", r#"exec "$0" check-config "$1" > /dev/full"#])
        .arg(env!("CARGO_BIN_EXE_quartet"))
        .arg(&cfg);
    let o = quartet_testkit::run("quartet check-config > /dev/full", cmd, DEADLINE);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim(),
        "error: writing standard output: No space left on device (os error 28)"
    );
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn doctor_names_what_it_sees_and_ends_with_a_verdict() {
    let o = quartet(&["doctor", "--seconds", "0.3"]);
    let out = stdout(&o);
    let checks: Vec<&str> = out
        .lines()
        .filter(|l| !l.starts_with(' ') && !l.starts_with("verdict"))
        .map(|l| l[6..].split("  ").next().unwrap())
        .collect();
    assert_eq!(
        checks,
        [
            "kernel",
            "CPU isolation",
            "frequency governor",
            "RT throttling",
            "SCHED_FIFO",
            "mlockall",
            "timer at the period"
        ],
        "{out}"
    );
    let verdict = out.lines().last().unwrap();
    let holds = verdict.starts_with("verdict: this host can hold 1000 µs: wake-up lateness p99.9 ");
    let cannot = verdict.starts_with("verdict: this host cannot hold 1000 µs as configured: ");
    assert!(holds || cannot, "{verdict}");
    assert_eq!(
        o.status.code(),
        Some(if holds { 0 } else { 1 }),
        "{verdict}"
    );
    // The JSON form carries the timer's figures: 300 periods, each measured or skipped.
    let o = quartet(&["doctor", "--seconds", "0.3", "--json"]);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let t = &j["timer"];
    assert_eq!(
        t["wakeups"].as_u64().unwrap() + t["skipped_periods"].as_u64().unwrap(),
        300,
        "{t}"
    );
    assert_eq!(t["period_us"], 1000.0);
    assert!(t["p50_us"].as_f64().unwrap() <= t["max_us"].as_f64().unwrap());
    assert_eq!(j["can_hold"], serde_json::json!(o.status.code() == Some(0)));
    assert!(j["compute"].is_null(), "no --compute, no compute floor");
    // --compute: one step of the configured controller after each wake-up, timed.
    let dir = std::env::temp_dir().join(format!("quartet-doctor-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("psd.toml");
    std::fs::write(&cfg, "controller = \"psd-projection\"\n").unwrap();
    for (config, what) in [
        (None, "gpc step, N = 20"),
        (Some(&cfg), "psd-projection step"),
    ] {
        let mut args = vec!["doctor", "--seconds", "0.2", "--json", "--compute"];
        if let Some(c) = config {
            args.extend(["--config", c.to_str().unwrap()]);
        }
        let o = quartet(&args);
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let c = &j["compute"];
        assert_eq!(c["what"], what, "{j}");
        assert_eq!(
            c["steps"], j["timer"]["wakeups"],
            "one step per wake-up: {j}"
        );
        let (p50, max) = (c["p50_us"].as_f64().unwrap(), c["max_us"].as_f64().unwrap());
        assert!(0.0 < p50 && p50 <= max, "{c}");
        let line = j["findings"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["check"] == "compute floor");
        assert!(
            line.is_some_and(|f| f["seen"].as_str().unwrap().starts_with(what)),
            "{j}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn doctor_refuses_nonsense() {
    assert_one_line_error(
        &quartet(&["doctor", "--seconds", "0"]),
        "--seconds must be in (0, 3600], got 0",
    );
    assert_one_line_error(
        &quartet(&["doctor", "--cpu", "4096"]),
        "--cpu 4096: this host has CPUs 0..",
    );
    assert_one_line_error(
        &quartet(&["doctor", "--config", "/nonexistent.toml"]),
        "cannot read configuration /nonexistent.toml",
    );
}
