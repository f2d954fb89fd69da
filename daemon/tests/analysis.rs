//! `quartet analyze` and `quartet replay` on lockstep demo recordings: the metrics agree
//! with what the daemon computed in the loop, the figures are real images, replay
//! reproduces the recorded commands bit for bit for every controller and names the first
//! cycle that differs, a truncated recording is analysed with a warning.

use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

use quartet_model::Description;
use quartet_record::read::{read, Dir, ReadOptions};
use quartet_runtime::replay::replay;
use serde_json::Value;

fn quartet(args: &[&str]) -> Output {
    quartet_testkit::run_program(
        env!("CARGO_BIN_EXE_quartet"),
        args,
        Duration::from_secs(300),
    )
}

fn tmp(name: &str) -> PathBuf {
    quartet_testkit::fresh_dir("analysis", name)
}

/// `quartet replay` of `rec` (a run of `what`) succeeds and reproduces every recorded
/// command bit for bit; returns what it printed.
fn replays_bit_for_bit(rec: &Path, what: &str) -> String {
    let o = quartet(&["replay", rec.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success()
            && out.contains("identical: the recorded commands are reproduced bit for bit"),
        "{what}: {out} {}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

/// A lockstep demo recording; returns its path and the daemon's results table.
fn demo(dir: &Path, controller: &str, seconds: &str) -> (PathBuf, String) {
    let rec = dir.join(format!("{controller}.mcap"));
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--controller",
        controller,
        "--duration",
        seconds,
        "--record",
        rec.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "demo failed: {err}");
    (rec, err)
}

fn metrics(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap()
}

/// `quartet analyze ARGS… --out OUT --format json` must succeed; its metrics.
fn analyze_json(args: &[&str], out: &Path) -> Value {
    let mut all = vec!["analyze"];
    all.extend(args);
    all.extend(["--out", out.to_str().unwrap(), "--format", "json"]);
    let o = quartet(&all);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    metrics(out)
}

/// The number after `key` in the daemon's table.
fn table_value(table: &str, key: &str) -> f64 {
    let rest = &table[table
        .find(key)
        .unwrap_or_else(|| panic!("{key} in {table}"))
        + key.len()..];
    rest.split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn analyze_agrees_with_the_daemon_and_draws_real_figures() {
    let d = tmp("agree");
    let (rec, table) = demo(&d, "gpc", "2");
    let out = d.join("out");
    let o = quartet(&[
        "analyze",
        rec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = metrics(&out);
    // The daemon's in-loop figures (printed to 4 decimals) and the offline ones agree.
    let pos = &m["tracking"]["position_mm"];
    assert!((pos["rms"].as_f64().unwrap() - table_value(&table, "RMS")).abs() <= 5e-5);
    assert!((pos["max_abs"].as_f64().unwrap() - table_value(&table, "max")).abs() <= 5e-5);
    assert!(
        (m["motor_load_n2m2s"].as_f64().unwrap() - table_value(&table, "motor load")).abs() <= 5e-5
    );
    assert_eq!(m["schema"], 1);
    assert_eq!(m["run"]["controller"], "gpc");
    assert_eq!(m["run"]["running_cycles"], 2000);
    assert_eq!(m["run"]["final_state"], "stopped");
    assert_eq!(m["file"]["complete"], true);
    let cycles = m["run"]["cycles"].as_u64().unwrap();
    let states: Vec<&str> = m["safety"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["to"].as_str().unwrap())
        .collect();
    assert_eq!(states, ["enabling", "running", "stopping", "stopped"]);
    // Every cycle but the last (stopped) commands; every command is answered by all four.
    let ids = m["bus"]["ids"].as_array().unwrap();
    let frames = |dir: &str, id: u64| {
        ids.iter()
            .find(|r| r["dir"] == dir && r["id"] == id)
            .map_or(0, |r| r["frames"].as_u64().unwrap())
    };
    assert_eq!(frames("tx", 0x100), cycles - 1);
    for id in 0x181..=0x184 {
        assert_eq!(frames("rx", id), cycles - 1, "feedback {id:#x}");
    }
    assert_eq!(m["bus"]["rx_crc_errors"], 0);
    assert_eq!(m["bus"]["rx_foreign"], 0);
    let load = m["bus"]["load_percent"].as_f64().unwrap();
    assert!(
        (45.0..60.04).contains(&load),
        "load {load} % vs worst case 60.04 %"
    );
    let s = &m["daemon_summary"];
    assert_eq!(s["cycles"].as_u64().unwrap(), cycles);
    assert_eq!(s["feedback_ok"].as_u64().unwrap(), 4 * (cycles - 1));
    for d in m["drives"].as_array().unwrap() {
        assert_eq!(d["feedback_missing_cycles"], 0);
        assert!(d["torque_nm"]["max_abs"].as_f64().unwrap() > 0.01);
    }
    // Figures: PNG with the right size, SVG with the embedded text.
    for (name, w, h) in [
        ("torques", 900, 600),
        ("currents", 900, 600),
        ("path", 700, 700),
        ("reference", 900, 900),
        ("error", 900, 600),
        ("error_axes", 900, 900),
        ("timing", 900, 400),
    ] {
        let png = std::fs::read(out.join(format!("{name}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{name}");
        let dim = |i: usize| u32::from_be_bytes(png[i..i + 4].try_into().unwrap());
        assert_eq!((dim(16), dim(20)), (w, h), "{name}.png size");
        let svg = std::fs::read_to_string(out.join(format!("{name}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"), "{name}.svg");
    }
    // A GPC run has no unproductive part to draw (its DEMUX is minimum-norm).
    assert!(!out.join("unproductive.png").exists());
    let torques = std::fs::read_to_string(out.join("torques.svg")).unwrap();
    for t in ["drive 4", "drive 3", "drive 1", "drive 2"] {
        assert!(torques.contains(t), "{t}");
    }
    // u4 is drawn top left, u1 bottom left (the paper's layout).
    assert!(torques.find("drive 4").unwrap() < torques.find("drive 1").unwrap());
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("## Tracking error (running)"));
    assert!(report.contains("![torques.png](torques.png)"));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn replay_reproduces_every_controller_bit_for_bit_and_what_if_differs() {
    let d = tmp("replay");
    for c in ["psd", "psd-projection", "gpc", "gpc-incremental"] {
        let (rec, _) = demo(&d, c, "1");
        let out = replays_bit_for_bit(&rec, c);
        assert!(out.contains(&format!("with {c}:")), "{out}");
    }
    // What if PSD+projection had run on the GPC's measurements?
    let rec = d.join("gpc.mcap");
    let what_if = d.join("whatif.mcap");
    let o = quartet(&[
        "replay",
        rec.to_str().unwrap(),
        "--controller",
        "psd-projection",
        "--record",
        what_if.to_str().unwrap(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{out}");
    let nums: Vec<u64> = out
        .split([' ', ','])
        .filter_map(|w| w.parse().ok())
        .collect();
    let (sent, equal) = (nums[1], nums[2]);
    assert!(
        equal < sent / 2,
        "a different controller commands differently: {out}"
    );
    let cmp = d.join("cmp");
    let o = quartet(&[
        "analyze",
        rec.to_str().unwrap(),
        what_if.to_str().unwrap(),
        "--out",
        cmp.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(metrics(&cmp)["run"]["controller"], "gpc");
    let second: Value =
        serde_json::from_str(&std::fs::read_to_string(cmp.join("metrics.2.json")).unwrap())
            .unwrap();
    assert_eq!(second["run"]["controller"], "psd-projection");
    assert!(std::fs::metadata(cmp.join("comparison.png")).unwrap().len() > 10_000);
    // The comparison's table: both runs' figures, their ratio; the same motion, no warning.
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning"));
    let report = std::fs::read_to_string(cmp.join("report.md")).unwrap();
    let rms = |m: &Value| m["tracking"]["position_mm"]["rms"].as_f64().unwrap();
    let row = format!(
        "| RMS error ‖(x, y)‖ | {:.4} mm | {:.4} mm | {:.2} |",
        rms(&metrics(&cmp)),
        rms(&second),
        rms(&second) / rms(&metrics(&cmp))
    );
    assert!(report.contains(&row), "{row} not in {report}");
    assert!(
        report.contains("| controllers | gpc | psd-projection |  |"),
        "{report}"
    );
    assert!(!report.contains("**Warning:**"), "{report}");
    // Two different motions: said on stderr and in the report.
    let square = d.join("square.toml");
    std::fs::write(
        &square,
        "[[waypoint]]\nt_s = 0\nx_mm = 250\ny_mm = 250\npsi_deg = 90\n\
         [[waypoint]]\nt_s = 0.5\nx_mm = 255\ny_mm = 250\npsi_deg = 90\n",
    )
    .unwrap();
    let other = d.join("square.mcap");
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--trajectory",
        square.to_str().unwrap(),
        "--record",
        other.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cmp2 = d.join("cmp2");
    let o = quartet(&[
        "analyze",
        rec.to_str().unwrap(),
        other.to_str().unwrap(),
        "--out",
        cmp2.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let want = format!(
        "the two runs followed different trajectories (builtin:fig7 and {}): the overlay and the table compare different motions",
        square.display()
    );
    assert!(
        String::from_utf8_lossy(&o.stderr).contains(&format!("warning: {want}\n")),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let report = std::fs::read_to_string(cmp2.join("report.md")).unwrap();
    assert!(
        report.contains(&format!("**Warning:** {want}.")),
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn replay_names_the_first_cycle_that_differs() {
    let d = tmp("differs");
    let (path, _) = demo(&d, "gpc", "1");
    let opts = ReadOptions {
        keep_frames: true,
        progress: None,
    };
    let rec = read(&path, opts).unwrap();
    let cfg = quartet_runtime::config::recorded_config(&rec).unwrap();
    let desc = Description::parse(&rec.metadata["robot"]).unwrap();
    let clean = replay(&rec, &cfg, &desc, None).unwrap();
    assert_eq!(clean.first_difference, None);
    assert_eq!(clean.frames_equal, clean.frames_sent);
    // A recorded command altered at cycle 500: the check points at exactly that frame.
    let mut tampered = rec.clone();
    let i = tampered
        .frames
        .iter()
        .position(|f| f.k == 500 && f.dir == Dir::Tx && f.frame.id() == 0x100)
        .unwrap();
    let mut data = tampered.frames[i].frame.data().to_vec();
    data[0] ^= 1;
    tampered.frames[i].frame = quartet_dbc::CanFrame::new(0x100, &data).unwrap();
    let r = replay(&tampered, &cfg, &desc, None).unwrap();
    let diff = r.first_difference.unwrap();
    assert_eq!((diff.k, diff.index), (500, 0));
    assert_eq!(diff.replayed, Some(rec.frames[i].frame));
    assert_eq!(r.frames_equal, r.frames_sent - 1);
    // A feedback frame altered at cycle 800 (its CRC no longer matches: rejected, so the
    // bridge sees drive 2 as missing) changes the commands from then on, not before.
    let mut fb = rec.clone();
    let j = fb
        .frames
        .iter()
        .position(|f| f.k == 800 && f.dir == Dir::Rx && f.frame.id() == 0x182)
        .unwrap();
    let mut data = fb.frames[j].frame.data().to_vec();
    data[1] ^= 0x10;
    fb.frames[j].frame = quartet_dbc::CanFrame::new(0x182, &data).unwrap();
    let diff = replay(&fb, &cfg, &desc, None)
        .unwrap()
        .first_difference
        .unwrap();
    assert_eq!(diff.k, 800);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_truncated_recording_is_analysed_with_a_warning() {
    let d = tmp("truncated");
    let (rec, _) = demo(&d, "psd-projection", "2");
    let bytes = std::fs::read(&rec).unwrap();
    let cut = d.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let out = d.join("out");
    let o = quartet(&[
        "analyze",
        cut.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--format",
        "json",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("warning:") && err.contains("is truncated: recovered"),
        "{err}"
    );
    let m = metrics(&out);
    assert_eq!(m["file"]["complete"], false);
    assert!(m["file"]["error"]
        .as_str()
        .unwrap()
        .contains("ends inside a record"));
    let cycles = m["run"]["cycles"].as_u64().unwrap();
    assert!((500..2000).contains(&cycles), "{cycles} cycles recovered");
    assert!(m["daemon_summary"].is_null());
    assert!(!out.join("report.md").exists(), "json: metrics only");
    // Replay checks what is there.
    let o = quartet(&["replay", cut.to_str().unwrap()]);
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && s.contains("identical as far as the truncated recording goes"),
        "{s}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    let d = tmp("bad");
    let text = d.join("notes.txt");
    std::fs::write(&text, "not a recording\n").unwrap();
    let empty = d.join("empty.mcap");
    std::fs::write(&empty, "").unwrap();
    for (args, msg) in [
        (
            vec!["analyze", d.to_str().unwrap()],
            "is a directory, not a recording",
        ),
        (
            vec!["analyze", empty.to_str().unwrap()],
            "is not an MCAP file",
        ),
        (
            vec!["analyze", "/nonexistent/run.mcap"],
            "cannot read /nonexistent/run.mcap",
        ),
        (
            vec!["analyze", text.to_str().unwrap()],
            "is not an MCAP file",
        ),
        (
            vec!["replay", text.to_str().unwrap()],
            "is not an MCAP file",
        ),
    ] {
        let o = quartet(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(msg), "{err}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_truth_log_adds_the_drives_timeline_and_a_bad_one_is_named() {
    let d = tmp("truth");
    let (rec, _) = demo(&d, "gpc", "0.5");
    let csv = d.join("truth.csv");
    let mut t = String::from("t_s,x_m,y_m,psi_rad,q1_1_rad,q1_2_rad,q1_3_rad,q1_4_rad,i1_a,i2_a,i3_a,i4_a,sp1_a,sp2_a,sp3_a,sp4_a,state1,state2,state3,state4,cmd1_s,cmd2_s,cmd3_s,cmd4_s\n");
    for k in 0..40 {
        let (st, i) = if k < 30 {
            ("Enabled", 0.4)
        } else {
            ("Fault", 0.0)
        };
        t += &format!("{},0,0,0,0,0,0,0,0,0,{i},0,0,0,0,0,Enabled,Enabled,{st},Enabled,0.009,0.029,0.009,0.029\n", k as f64 * 1e-3);
    }
    std::fs::write(&csv, t).unwrap();
    let out = d.join("out");
    let m = analyze_json(
        &[rec.to_str().unwrap(), "--truth", csv.to_str().unwrap()],
        &out,
    );
    let tr = &m["truth"]["transitions"][0];
    assert_eq!(
        (tr["drive"].as_u64(), tr["from"].as_str(), tr["to"].as_str()),
        (Some(3), Some("Enabled"), Some("Fault"))
    );
    assert!((tr["since_last_command_ms"].as_f64().unwrap() - 21.0).abs() < 1e-9);
    assert_eq!(m["truth"]["samples"], 40);
    std::fs::write(&csv, "t_s,x_m\n0,1\n").unwrap();
    let o = quartet(&[
        "analyze",
        rec.to_str().unwrap(),
        "--truth",
        csv.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        err.contains("no column i1_a") && err.lines().count() == 1,
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn experiment_recordings_are_analysed_with_the_experiments_own_figures() {
    let d = tmp("experiment");
    let o = quartet(&[
        "experiment",
        "fig9",
        "--record",
        "--json",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: Value = serde_json::from_slice(&o.stdout).unwrap();
    for c in ["psd", "psd-projection", "gpc", "gpc-incremental"] {
        let rec = d.join(format!("fig9-{c}.mcap"));
        let out = d.join(format!("out-{c}"));
        let m = analyze_json(&[rec.to_str().unwrap()], &out);
        assert_eq!(m["run"]["controller"], c);
        // The recording's precision (proto/quartet.proto): each coordinate of a pose rounded
        // once to single precision, within 2^-24 of itself, each torque to 16 significant
        // bits, within 2^-16 (+ 2^-24). The position error's components then move by at
        // most 2^-24 (|x_ref| + |x_est|) ≤ 2^-23 m (|x|, |y| < 1 m in this workspace), the
        // error by √2 times that, and so its RMS and its largest value (both 1-Lipschitz in
        // the largest difference); the motor load Σ u² Δt by a relative 2^-15 (+ its
        // square), bounded by 2^-14.
        let within = |a: &Value, b: &Value, abs: f64, rel: f64| {
            let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            let d = (a - b).abs();
            assert!(
                d <= abs + rel * a.abs().max(b.abs()),
                "{c}: {a} vs {b}: {d}"
            );
            d
        };
        let pos_mm = std::f64::consts::SQRT_2 * 2f64.powi(-23) * 1e3;
        let e = &summary[c];
        let d_rms = within(
            &m["tracking"]["position_mm"]["rms"],
            &e["rms_error_mm"],
            pos_mm,
            0.0,
        );
        let d_max = within(
            &m["tracking"]["position_mm"]["max_abs"],
            &e["max_error_mm"],
            pos_mm,
            0.0,
        );
        let d_load = within(
            &m["motor_load_n2m2s"],
            &e["motor_load"],
            0.0,
            2f64.powi(-14),
        );
        eprintln!("{c}: analysis against the experiment: RMS {d_rms:.2e} mm, max {d_max:.2e} mm, load {d_load:.2e}");
        assert_eq!(m["bus"]["rx_frames"], 0, "an experiment has no bus");
    }
    let o = quartet(&["replay", d.join("fig9-gpc.mcap").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("has no recorded frames to replay"));
    let _ = std::fs::remove_dir_all(&d);
}

/// The recording with one byte flipped in the middle of its `n`-th chunk record.
fn flipped(src: &Path, n: usize, dst: &Path) {
    let mut b = std::fs::read(src).unwrap();
    let (mut pos, mut seen) = (8, 0);
    while pos + 9 <= b.len() {
        let len = u64::from_le_bytes(b[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if b[pos] == 0x06 {
            if seen == n {
                b[pos + 9 + len / 2] ^= 0xFF;
                std::fs::write(dst, b).unwrap();
                return;
            }
            seen += 1;
        }
        pos += 9 + len;
    }
    panic!("{} has no chunk {n}", src.display());
}

#[test]
fn a_damaged_chunk_is_skipped_counted_and_the_rest_analysed() {
    // One flipped byte in one chunk of eleven (a 1 s recording of main at f082af7): the
    // other chunks are read on; analyze writes its report, says what was damaged and exits
    // 1; replay refuses (the cycles around the damage cannot be replayed).
    let d = tmp("damaged");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/f082af7/demo-gpc.mcap");
    for (chunk, at_least) in [(0, 1100), (1, 1000)] {
        let bad = d.join(format!("flip{chunk}.mcap"));
        flipped(&src, chunk, &bad);
        let out = d.join(format!("flip{chunk}.analysis"));
        let o = quartet(&[
            "analyze",
            bad.to_str().unwrap(),
            "--format",
            "json",
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "chunk {chunk}: {err}");
        assert!(
            err.contains("is damaged: 1 of 11 chunks could not be read to their end"),
            "{err}"
        );
        assert!(
            !err.contains("Backtrace") && !err.contains('\u{1b}'),
            "no decorated backtrace: {err}"
        );
        let m = metrics(&out);
        let cycles = m["run"]["cycles"].as_u64().unwrap();
        assert!(
            cycles >= at_least,
            "chunk {chunk}: {cycles} cycles analysed"
        );
        let o = quartet(&["replay", bad.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&o.stderr).contains("is damaged"));
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn on_cia402_drives_every_controller_tracks_as_on_the_native_ones_and_replays_bit_for_bit() {
    let d = tmp("cia402");
    for c in ["psd-projection", "gpc", "gpc-incremental"] {
        let native = d.join(format!("{c}-native.mcap"));
        let canopen = d.join(format!("{c}-cia402.mcap"));
        let mut rms = vec![];
        for (profile, rec) in [("quartet", &native), ("cia402", &canopen)] {
            let o = quartet(&[
                "demo",
                "--lockstep",
                "--profile",
                profile,
                "--controller",
                c,
                "--duration",
                "3",
                "--record",
                rec.to_str().unwrap(),
            ]);
            let err = String::from_utf8_lossy(&o.stderr).into_owned();
            assert!(o.status.success(), "{c} {profile}: {err}");
            assert!(
                err.contains("stopped after 3.000 s running (stop requested)"),
                "{err}"
            );
            assert!(
                err.contains("feedback missing [0, 0, 0, 0]"),
                "{c} {profile}: {err}"
            );
            rms.push(table_value(&err, "RMS"));
        }
        // The same trajectory through the same plant: target torques in ‰ of a rated
        // torque in whole mN m and 2 mA steps instead of 5 mA change the tracking by little.
        let ratio = rms[1] / rms[0];
        assert!(
            (0.9..=1.1).contains(&ratio),
            "{c}: RMS {:.4} mm on CiA 402, {:.4} mm native",
            rms[1],
            rms[0]
        );
        replays_bit_for_bit(&canopen, c);
        // What the drives reported at start-up is in the recording.
        let rec = read(
            &canopen,
            ReadOptions {
                keep_frames: true,
                progress: None,
            },
        )
        .unwrap();
        let drives = &rec.metadata["drives"];
        assert_eq!(
            drives.matches("rated_torque_mnm = 47").count(),
            4,
            "{drives}"
        );
        assert!(
            rec.metadata["dbc"].contains("TargetTorques"),
            "the CiA 402 DBC is recorded"
        );
        let tx = rec.frames.iter().filter(|f| f.dir == Dir::Tx);
        let ids: std::collections::BTreeSet<u32> = tx.map(|f| f.frame.id()).collect();
        assert!(
            ids.contains(&0x200) && ids.contains(&0x080),
            "RPDO and SYNC sent: {ids:x?}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn analyze_out_replaces_what_an_earlier_analysis_wrote_and_nothing_else() {
    let d = tmp("out");
    let (a, _) = demo(&d, "psd", "0.3");
    let (b, _) = demo(&d, "gpc", "0.3");
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    let out = d.join("out");
    let o = quartet(&["analyze", a, b, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "metrics.2.json",
        "recording2",
        "comparison.png",
        "report.md",
    ] {
        assert!(out.join(f).exists(), "{f} after the comparison");
    }
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    // The second analysis, of one recording: nothing of the comparison is left behind it.
    let o = quartet(&["analyze", b, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "metrics.2.json",
        "recording2",
        "comparison.png",
        "comparison.svg",
    ] {
        assert!(
            !out.join(f).exists(),
            "{f} is stale: left by the earlier run"
        );
    }
    assert_eq!(metrics(&out)["run"]["controller"], "gpc");
    assert!(std::fs::read_to_string(out.join("report.md"))
        .unwrap()
        .contains("gpc"));
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    // A folder of someone else's files is refused and left as it was.
    let other = d.join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("metrics.json"), "theirs").unwrap();
    let o = quartet(&["analyze", b, "--out", other.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("holds files that no quartet analysis wrote"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(other.join("metrics.json")).unwrap(),
        "theirs"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// A CiA 402 recording's frames are counted and named against cia402.dbc: its TPDOs carry
/// the native feedback frames' identifiers (0x181..0x184) but no CRC, and were counted as
/// CRC errors against quartet.dbc before.
#[test]
fn the_kernels_sync_asked_of_a_bus_without_a_kernel_falls_back_to_the_loops_with_a_warning() {
    // The embedded bus has no broadcast manager: the run goes on with the loop's SYNC after
    // every RPDO, as with sync = "loop", and says so at start and in its table.
    let d = tmp("kernel-sync-fallback");
    let cfg = d.join("kernel.toml");
    std::fs::write(&cfg, "[drives]\nprofile = \"cia402\"\nsync = \"kernel\"\n").unwrap();
    let rec = d.join("fallback.mcap");
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--config",
        cfg.to_str().unwrap(),
        "--duration",
        "1",
        "--record",
        rec.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    let warning = "drives.sync = \"kernel\": embedded:daemon has no kernel to send frames on its clock; the loop sends the SYNC";
    assert_eq!(
        err.matches(warning).count(),
        2,
        "said at start and in the table: {err}"
    );
    assert!(err.contains("feedback missing [0, 0, 0, 0]"), "{err}");
    assert!(!err.contains("phase to kernel SYNC"), "{err}");
    let r = read(
        &rec,
        ReadOptions {
            keep_frames: true,
            progress: None,
        },
    )
    .unwrap();
    // Every cycle sent the RPDO and then the SYNC …
    let mut per_cycle = std::collections::BTreeMap::<u64, Vec<u32>>::new();
    for f in r.frames.iter().filter(|f| f.dir == Dir::Tx) {
        per_cycle.entry(f.k).or_default().push(f.frame.id());
    }
    let cyclic: Vec<_> = per_cycle
        .values()
        .map(|ids| {
            ids.iter()
                .filter(|i| matches!(**i, 0x200 | 0x080))
                .copied()
                .collect::<Vec<_>>()
        })
        .collect();
    assert!(cyclic.len() > 1000, "{}", cyclic.len());
    let odd: Vec<_> = per_cycle
        .iter()
        .zip(&cyclic)
        .filter(|(_, c)| *c != &[0x200, 0x080])
        .map(|((k, ids), _)| (*k, ids.clone()))
        .collect();
    // … but the last, which disables the drives and ends the PDOs (NMT pre-operational).
    let last = *per_cycle.keys().last().unwrap();
    assert_eq!(odd, [(last, vec![0x601, 0x602, 0x603, 0x604, 0x000])]);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_cia402_recording_is_analysed_against_its_own_wire() {
    let dir = tmp("cia402");
    let rec = dir.join("cia402.mcap");
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--profile",
        "cia402",
        "--duration",
        "0.5",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = analyze_json(&[rec.to_str().unwrap()], &dir.join("out"));
    let bus = &m["bus"];
    assert_eq!(bus["rx_crc_errors"], 0, "{bus}");
    assert_eq!(bus["rx_foreign"], 0, "{bus}");
    let names: Vec<(&str, u64)> = bus["ids"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["name"].as_str().unwrap(), r["id"].as_u64().unwrap()))
        .collect();
    for (name, id) in [
        ("DriveTpdo1", 0x181),
        ("TargetTorques", 0x200),
        ("Sync", 0x80),
    ] {
        assert!(names.contains(&(name, id)), "{name}: {names:?}");
    }
    // A native recording still reads against quartet.dbc.
    let (native, _) = demo(&dir, "gpc", "0.2");
    let r = read(&native, ReadOptions::default()).unwrap();
    let fb = r.ids.get(&(Dir::Rx, 0x181)).unwrap();
    assert_eq!((fb.crc_errors, fb.foreign), (0, 0));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_time_scaled_run_is_analysed_with_the_time_its_path_gave_up() {
    // Fig. 7 at 1.5× with the drives limited to 0.6 A (the nominal inverse dynamics need
    // 0.72 A), the constrained GPC: refused on the loop's time; time-scaled, checked with
    // the need reported, run, and analysed with the time its path gave up.
    let d = tmp("time-scaling");
    let traj = d.join("fig7-fast.toml");
    let fig7 = quartet_model::trajectory::Trajectory::fig7_faster(1.5);
    let text = quartet_model::trajectory::file::waypoints_toml(fig7.waypoints());
    std::fs::write(&traj, text).unwrap();
    let config = |scaled: bool| {
        let cfg = d.join(format!("scaled-{scaled}.toml"));
        std::fs::write(
            &cfg,
            format!(
                "controller = \"gpc-constrained\"\n[safety]\ncurrent_limit_a = 0.6\n\
                 [time_scaling]\nenabled = {scaled}\n"
            ),
        )
        .unwrap();
        cfg
    };
    let demo = |scaled: bool| {
        let rec = d.join(format!("scaled-{scaled}.mcap"));
        let o = quartet(&[
            "demo",
            "--lockstep",
            "--duration",
            "4",
            "--trajectory",
            traj.to_str().unwrap(),
            "--config",
            config(scaled).to_str().unwrap(),
            "--record",
            rec.to_str().unwrap(),
        ]);
        (o, rec)
    };
    let (o, rec) = demo(false);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("beyond the current limit 0.60 A"), "{err}");
    assert!(!rec.exists(), "refused before anything is recorded");
    let o = quartet(&[
        "check-trajectory",
        traj.to_str().unwrap(),
        "--config",
        config(true).to_str().unwrap(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("0.60: beyond it the reference slows"), "{out}");
    let (o, rec) = demo(true);
    let table = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{table}");
    let out = d.join("out");
    let m = analyze_json(&[rec.to_str().unwrap()], &out);
    let t = &m["tracking"];
    let (max, last, rms) = (
        t["path_lag_max_s"].as_f64().unwrap(),
        t["path_lag_final_s"].as_f64().unwrap(),
        t["position_mm"]["rms"].as_f64().unwrap(),
    );
    eprintln!("lag {max} s ({last} at the end); RMS {rms} mm");
    // The lag grows while the rate is below 1 and never shrinks: its end is its largest.
    assert!(max > 1e-3 && max < 0.05 && last == max, "{max} {last}");
    // The daemon's own table says the same (in ms, to 0.1).
    let said = table_value(&table, "time scaling          the reference");
    assert!(
        (said - last * 1e3).abs() <= 0.05 + 1e-9,
        "{said} ms against {last} s"
    );
    // In one process the same motion on the loop's time: 0.152 mm RMS; time-scaled 0.071.
    assert!(rms < 0.1, "{rms} mm");
    // Within the limit (the commanded current is the recorded torque, 16 significant
    // bits, over the torque per ampere: 0.6 A within 2^-16 + 2^-24 of itself).
    let limit = 0.6 * (1.0 + 2f64.powi(-16) + 2f64.powi(-23));
    for d in m["drives"].as_array().unwrap() {
        assert!(
            d["current_cmd_a"]["max_abs"].as_f64().unwrap() <= limit,
            "{d}"
        );
    }
    let o = quartet(&[
        "analyze",
        rec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("path lag (time scaling)"), "{report}");
    // Replay rebuilds the path clock from the recorded configuration: every command again.
    replays_bit_for_bit(&rec, "time-scaled");
    let _ = std::fs::remove_dir_all(&d);
}
