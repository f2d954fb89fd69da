//! Trajectory files as a user gives them: `quartet check-trajectory`, `--trajectory` of
//! `demo` (and `run`: the same code path before the bus), the configuration's `trajectory`
//! beside it, and the replay of a run that followed one.

use std::path::{Path, PathBuf};
use std::time::Duration;

fn dir(name: &str) -> PathBuf {
    quartet_testkit::fresh_dir("traj", name)
}

fn quartet(args: &[&str]) -> std::process::Output {
    quartet_testkit::run_program(
        env!("CARGO_BIN_EXE_quartet"),
        args,
        Duration::from_secs(120),
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A square of 40 mm side around (250, 250) mm, turning ψ by ±5°, 0.6 s per side.
const SQUARE: &str = "\
[[waypoint]]\nt_s = 0.2\nx_mm = 230\ny_mm = 230\npsi_deg = 90\n\
[[waypoint]]\nt_s = 0.8\nx_mm = 270\ny_mm = 230\npsi_deg = 95\n\
[[waypoint]]\nt_s = 1.4\nx_mm = 270\ny_mm = 270\npsi_deg = 90\n\
[[waypoint]]\nt_s = 2.0\nx_mm = 230\ny_mm = 270\npsi_deg = 85\n";

/// A circle of 20 mm radius round (250, 250) mm sampled every 10 ms (as a CSV from another
/// tool would give it), from rest to rest: the angle follows 10τ³ − 15τ⁴ + 6τ⁵ over 1.5 s.
fn circle_csv() -> String {
    let mut t = String::from("t_s,x_mm,y_mm,psi_deg\n");
    for k in 0..=150 {
        let tau = k as f64 / 150.0;
        let a = 2.0 * std::f64::consts::PI * tau.powi(3) * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        t += &format!(
            "{:.3},{:.4},{:.4},90\n",
            k as f64 * 0.01,
            250.0 + 20.0 * a.cos(),
            250.0 + 20.0 * a.sin()
        );
    }
    t
}

#[test]
fn check_trajectory_reports_what_a_good_file_asks_and_refuses_a_bad_one_naming_time_pose_and_limit()
{
    let d = dir("check");
    let square = d.join("square.toml");
    std::fs::write(&square, SQUARE).unwrap();
    let o = quartet(&["check-trajectory", s(&square)]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        out.starts_with(&format!(
            "trajectory {}: 2001 samples over 2.000 s, every limit held\n",
            square.display()
        )),
        "{out}"
    );
    assert!(
        out.contains("peak current (A)") && out.contains("6.00"),
        "{out}"
    );
    // Where it starts, and the approach from where the emulated robot stands (Fig. 7's
    // start): 42.4 mm and 10° at the approach's default 20 mm/s and 20°/s.
    assert!(
        out.contains(
            "  starts at (230.0 mm, 230.0 mm, 90.0°); from where the emulated robot of quartet demo stands at power-up, (200.0 mm, 200.0 mm, 80.0°), an approach of 42.4 mm and 10.0° over "
        ),
        "{out}"
    );
    let circle = d.join("circle.csv");
    std::fs::write(&circle, circle_csv()).unwrap();
    let o = quartet(&["check-trajectory", s(&circle)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The square in a tenth of the time: beyond the current limit on the first side.
    let fast = d.join("fast.toml");
    std::fs::write(&fast, SQUARE.replace("0.8", "0.26")).unwrap();
    let o = quartet(&["check-trajectory", s(&fast)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    let prefix = format!("error: trajectory {}: at t = 0.2", fast.display());
    assert!(err.starts_with(&prefix), "{err}");
    assert!(err.contains("beyond the current limit 6.00 A"), "{err}");
    assert!(o.stdout.is_empty());
    // A tighter limit from a configuration refuses the square itself.
    let cfg = d.join("tight.toml");
    std::fs::write(&cfg, "[safety]\ncurrent_limit_a = 0.05\n").unwrap();
    let o = quartet(&["check-trajectory", s(&square), "--config", s(&cfg)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("beyond the current limit 0.05 A"));
    // A malformed file: the line, exit 2.
    let bad = d.join("bad.csv");
    std::fs::write(&bad, "t_s,x_mm,y_mm,psi_deg\n0,250,250,90\n0.1,250,250\n").unwrap();
    let o = quartet(&["check-trajectory", s(&bad)]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr),
        format!(
            "error: trajectory {}: line 3: 3 values, expected 4 (t_s,x_mm,y_mm,psi_deg)\n",
            bad.display()
        )
    );
    let _ = std::fs::remove_dir_all(d);
}

/// A user's motion away from where the robot stands runs to its last waypoint with the
/// defaults: the approach comes first, and the demo's default duration (the trajectory and
/// a hold) counts from the motion's start, so the run ends in the hold after the square,
/// not in the approach.
#[test]
fn a_motion_away_from_the_start_runs_to_its_end_with_the_defaults() {
    let d = dir("defaults");
    let square = d.join("square.toml");
    std::fs::write(&square, SQUARE).unwrap();
    let rec = d.join("square.mcap");
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--trajectory",
        s(&square),
        "--record",
        s(&rec),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains(&format!(
            "trajectory {}: its 2.0 s and a 1.5 s hold",
            square.display()
        )),
        "{err}"
    );
    assert!(err.contains("approach of "), "{err}");
    assert!(!err.contains("note: the run ended"), "{err}");
    let r = quartet_record::read::read(
        &rec,
        quartet_record::read::ReadOptions {
            keep_frames: false,
            progress: None,
        },
    )
    .unwrap();
    let running: Vec<_> = r
        .cycles
        .iter()
        .filter(|c| c.state == quartet_record::read::RUNNING)
        .collect();
    // The last waypoint (230, 270) mm, 85°, held for the hold's last cycles (the recorded
    // poses are single precision).
    let last = running.last().unwrap();
    let want = [0.230, 0.270, 85f64.to_radians()];
    for (got, want) in last.x_ref.iter().zip(want) {
        assert!((got - want).abs() < 1e-6, "{:?} vs {want:?}", last.x_ref);
    }
    // Running: the approach's check, the approach, the square's 2.0 s, the 1.5 s hold.
    let approach_s: f64 = err
        .split("to the trajectory's start over ")
        .nth(1)
        .and_then(|t| t.split(" s").next()?.parse().ok())
        .expect("the approach's duration");
    let check_s = (approach_s / 8.0 * 1e3).ceil() * 1e-3;
    let ran = running.len() as f64 * 1e-3;
    let expected = check_s + approach_s + 2.0 + 1.5;
    assert!(
        (ran - expected).abs() <= 2e-3,
        "{ran} s running, expected {expected} s: {err}"
    );
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn demo_follows_a_trajectory_file_and_its_replay_follows_it_too() {
    let d = dir("demo");
    let circle = d.join("circle.csv");
    std::fs::write(&circle, circle_csv()).unwrap();
    let rec = d.join("circle.mcap");
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--duration",
        "2",
        "--trajectory",
        s(&circle),
        "--record",
        s(&rec),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains(&format!("trajectory {}: 2.0 s of it", circle.display())),
        "{err}"
    );
    // Tracked: the circle's points are 20 mm from the centre, the error a fraction of a mm.
    let rms: f64 = err
        .lines()
        .find(|l| l.contains("tracking (observed)"))
        .and_then(|l| {
            l.split("RMS")
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .unwrap();
    assert!(rms < 0.5, "RMS {rms} mm: {err}");
    // The recording keeps the file: its replay follows the circle, bit for bit, even once
    // the file is gone.
    std::fs::remove_file(&circle).unwrap();
    let o = quartet(&["replay", s(&rec)]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success()
            && out.contains("identical: the recorded commands are reproduced bit for bit"),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // The same run on Fig. 7 is another motion: its commands differ.
    let fig7 = d.join("fig7.mcap");
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--duration",
        "2",
        "--record",
        s(&fig7),
    ]);
    assert!(o.status.success());
    let (a, b) = (std::fs::read(&rec).unwrap(), std::fs::read(&fig7).unwrap());
    assert_ne!(a.len(), 0);
    assert_ne!(a, b);
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn a_configuration_names_its_trajectory_beside_itself_and_a_bad_one_is_refused_before_anything_runs(
) {
    let d = dir("config");
    std::fs::write(d.join("square.toml"), SQUARE).unwrap();
    let cfg = d.join("quartet.toml");
    std::fs::write(&cfg, "trajectory = \"square.toml\"\n").unwrap();
    let o = quartet(&["check-config", s(&cfg)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--duration",
        "0.3",
        "--config",
        s(&cfg),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains(&format!("trajectory {}", d.join("square.toml").display())),
        "{err}"
    );
    // Out of the workspace: refused by check-config, demo and run alike, exit 2, and run
    // refuses before it opens the interface (which does not exist here).
    std::fs::write(
        d.join("square.toml"),
        SQUARE.replacen("x_mm = 230", "x_mm = 900", 1),
    )
    .unwrap();
    for args in [
        vec!["check-config", s(&cfg)],
        vec!["demo", "--lockstep", "--config", s(&cfg)],
        vec!["run", "--iface", "nocan0", "--config", s(&cfg)],
    ] {
        let o = quartet(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("unreachable"), "{args:?}: {err}");
        assert_eq!(
            err.lines().filter(|l| l.starts_with("error:")).count(),
            1,
            "{err}"
        );
    }
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn the_workspace_is_mapped_within_the_limits_and_a_bad_grid_is_refused() {
    let o = quartet(&["workspace", "--psi-deg", "80"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    let map: Vec<&str> = out
        .lines()
        .filter(|l| l.chars().all(|c| "#.o".contains(c)))
        .collect();
    assert_eq!(map.len(), 51, "{out}");
    assert!(map.iter().all(|l| l.len() == 51));
    // The demo's robot stands at (200 mm, 200 mm, 80°): column 20, row 20 from the bottom.
    assert_eq!(map[50 - 20].chars().nth(20), Some('o'), "{out}");
    assert!(out.contains("at power-up (o on the map)"), "{out}");
    // A tighter conditioning limit shrinks it.
    let d = dir("workspace");
    let cfg = d.join("tight.toml");
    std::fs::write(&cfg, "[safety]\nmax_scaled_condition = 2.0\n").unwrap();
    let tight = quartet(&["workspace", "--no-map", "--config", s(&cfg)]);
    let count = |o: &std::process::Output| -> usize {
        let t = String::from_utf8_lossy(&o.stdout).into_owned();
        t.split(": ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{t}"))
    };
    let all = quartet(&["workspace", "--no-map"]);
    assert!(
        count(&tight) < count(&all),
        "{} vs {}",
        count(&tight),
        count(&all)
    );
    for bad in [
        ["--step-mm", "0"],
        ["--step-mm", "0.001"],
        ["--psi-deg", "400"],
    ] {
        let o = quartet(&[&["workspace"][..], &bad[..]].concat());
        assert_eq!(o.status.code(), Some(2), "{bad:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.starts_with("error: --") && err.lines().count() == 1,
            "{err}"
        );
    }
}
