//! `quartet campaign`: a grid's points run as lockstep demos, each exported with its
//! campaign point in its identity; run again, nothing runs; grown, only the new points run;
//! a point that fails is named and the others go on; a signal stops it within a bound and
//! the next run goes on where it stopped; a bad grid is one line and exit 2.
//!
//! The runs are `quartet demo`s: the test needs the `quartet` binary beside quartet-fleet
//! (`cargo build -p quartet`, which `cargo nextest run --workspace` does).

mod common;
use common::{dataset_files, fleet_bin, parquet_files, quartet_bin, text};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

fn campaign(grid: &Path, ds: &Path, extra: &[&str]) -> std::process::Output {
    campaign_with(&quartet_bin(), grid, ds, extra, Duration::from_secs(300))
}

/// `quartet campaign` running its points with `quartet`, waited for at most `limit`.
fn campaign_with(
    quartet: &Path,
    grid: &Path,
    ds: &Path,
    extra: &[&str],
    limit: Duration,
) -> std::process::Output {
    let mut cmd = Command::new(fleet_bin());
    cmd.arg("campaign")
        .arg(grid)
        .arg("--dataset")
        .arg(ds)
        .arg("--quartet")
        .arg(quartet)
        .args(extra);
    quartet_testkit::run("campaign", cmd, limit)
}

/// The runs rows: campaign point → (controller, rig, version, commit).
fn runs(ds: &Path) -> BTreeMap<String, (String, String)> {
    let rows = quartet_fleet::campaign::run::done_points(ds, "t", "", "");
    assert!(rows.is_ok());
    let mut out = BTreeMap::new();
    let mut files = Vec::new();
    parquet_files(&ds.join("runs"), &mut files);
    for f in files {
        use arrow_array::{Array, StringArray};
        let r = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(
            std::fs::File::open(&f).unwrap(),
        )
        .unwrap()
        .build()
        .unwrap();
        for b in r {
            let b = b.unwrap();
            let col = |n: &str| {
                b.column_by_name(n)
                    .unwrap()
                    .as_any()
                    .downcast_ref::<StringArray>()
                    .unwrap()
                    .clone()
            };
            let (p, c) = (col("campaign_point"), col("controller"));
            let rig = f
                .to_string_lossy()
                .split("rig=")
                .nth(1)
                .and_then(|r| r.split('/').next())
                .unwrap()
                .to_string();
            for i in 0..b.num_rows() {
                assert!(p.is_valid(i), "a campaign's run has its point");
                out.insert(
                    p.value(i).to_string(),
                    (c.value(i).to_string(), rig.clone()),
                );
            }
        }
    }
    out
}

/// The grid's points as `--list` prints them: key → label.
fn points(grid: &Path) -> BTreeMap<String, String> {
    let out = quartet_testkit::run_program(
        fleet_bin().to_str().unwrap(),
        &["campaign", grid.to_str().unwrap(), "--list"],
        Duration::from_secs(30),
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    text(&out.stdout)
        .lines()
        .map(|l| {
            let (k, label) = l.split_once(' ').unwrap();
            (k.to_string(), label.to_string())
        })
        .collect()
}

const GRID: &str = r#"
name = "t"
duration_s = 0.5
[grid]
controller = ["gpc", "psd-projection"]
"rig.name" = ["rig-a", "rig-b"]
"#;

#[test]
fn every_point_runs_once_and_a_grown_grid_runs_only_its_new_points() {
    let d = quartet_testkit::fresh_dir("fleet", "campaign-grid");
    let (grid, ds) = (d.join("grid.toml"), d.join("ds"));
    std::fs::write(&grid, GRID).unwrap();
    let out = campaign(&grid, &ds, &["--jobs", "2"]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("campaign t: 4/4 runs (0 skipped, 0 ended early, 0 failed), 0 running"),
        "{err}"
    );
    let want = points(&grid);
    let got = runs(&ds);
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>()
    );
    for (k, (controller, rig)) in &got {
        let label = &want[k];
        assert!(
            label.contains(&format!("controller=\"{controller}\"")),
            "{label}"
        );
        assert!(label.contains(&format!("rig.name=\"{rig}\"")), "{label}");
    }
    // Each run's recording and log kept beside its configuration.
    let kept: BTreeSet<String> = std::fs::read_dir(ds.join("_campaign/t"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(kept.iter().filter(|n| n.ends_with(".mcap")).count(), 4);
    assert_eq!(kept.iter().filter(|n| n.ends_with(".log")).count(), 4);

    // Again: every point is there, nothing runs, the dataset is the same bytes.
    let before = dataset_files(&ds);
    let out = campaign(&grid, &ds, &["--jobs", "2"]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(err.contains("4/4 runs (4 skipped,"), "{err}");
    assert_eq!(dataset_files(&ds), before);

    // A third controller: two new points, the four old ones skipped.
    std::fs::write(
        &grid,
        GRID.replace(r#""psd-projection"]"#, r#""psd-projection", "psd"]"#),
    )
    .unwrap();
    let out = campaign(&grid, &ds, &["--jobs", "1"]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("6/6 runs (4 skipped, 0 ended early, 0 failed)"),
        "{err}"
    );
    let got = runs(&ds);
    assert_eq!(got.len(), 6);
    assert_eq!(got.values().filter(|(c, _)| c == "psd").count(), 2);
}

#[test]
fn a_failing_point_is_named_and_the_others_run() {
    let d = quartet_testkit::fresh_dir("fleet", "campaign-fail");
    let (grid, ds) = (d.join("grid.toml"), d.join("ds"));
    std::fs::write(
        &grid,
        "name = \"t\"\nduration_s = 0.5\n[grid]\ntrajectory = [\"missing.toml\"]\n",
    )
    .unwrap();
    let out = campaign(&grid, &ds, &[]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("1/1 runs (0 skipped, 0 ended early, 1 failed)"),
        "{err}"
    );
    let line = err.lines().find(|l| l.contains("failed ")).unwrap();
    assert!(
        line.contains("missing.toml") && line.contains("quartet demo exited 2"),
        "{line}"
    );
    assert!(runs(&ds).is_empty());

    // A good point beside the bad one: it runs and is exported, the bad one is named again.
    let square = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/examples/square.toml");
    std::fs::write(
        &grid,
        format!(
            "name = \"t\"\nduration_s = 0.5\n[grid]\ntrajectory = [\"missing.toml\", {:?}]\n",
            square.display().to_string()
        ),
    )
    .unwrap();
    let out = campaign(&grid, &ds, &["--jobs", "2"]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("2/2 runs (0 skipped, 0 ended early, 1 failed)"),
        "{err}"
    );
    assert_eq!(runs(&ds).len(), 1);
    // No quartet to run the points: one line, exit 2, before anything runs.
    let nowhere = Path::new("x");
    let out = campaign_with(
        Path::new("/nonexistent/quartet"),
        &grid,
        nowhere,
        &[],
        Duration::from_secs(30),
    );
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("/nonexistent/quartet") && err.lines().count() == 1,
        "{err}"
    );
    // A quartet that never answers --version: named within its bound (10 s), exit 2.
    let hung = d.join("hung-quartet");
    std::fs::write(&hung, "#!/bin/sh\nexec sleep 600\n").unwrap();
    std::fs::set_permissions(&hung, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let t0 = std::time::Instant::now();
    let out = campaign_with(&hung, &grid, nowhere, &[], Duration::from_secs(60));
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("no answer to --version within 10 s") && err.lines().count() == 1,
        "{err}"
    );
    assert!(t0.elapsed() < Duration::from_secs(20), "{:?}", t0.elapsed());
}

#[test]
fn a_bad_grid_is_one_line_and_exit_2() {
    let d = quartet_testkit::fresh_dir("fleet", "campaign-bad");
    let (grid, ds) = (d.join("grid.toml"), d.join("ds"));
    std::fs::write(&grid, "name = \"t\"\n[grid]\n\"gpc.horizonn\" = [10]\n").unwrap();
    let out = campaign(&grid, &ds, &[]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("grid.toml: the point gpc.horizonn=10 seed=1:") && err.contains("horizonn"),
        "{err}"
    );
    assert!(!ds.exists(), "nothing written for a refused grid");
    let out = campaign(&grid, &ds, &["--jobs", "0"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn a_signal_stops_the_runs_within_a_bound_and_the_next_run_goes_on() {
    let d = quartet_testkit::fresh_dir("fleet", "campaign-signal");
    let (grid, ds) = (d.join("grid.toml"), d.join("ds"));
    // Runs long enough to be caught running (a lockstep minute takes seconds).
    std::fs::write(&grid, "name = \"t\"\nduration_s = 600\nseed = [1, 2]\n").unwrap();
    let mut cmd = Command::new(fleet_bin());
    cmd.arg("campaign")
        .arg(&grid)
        .arg("--dataset")
        .arg(&ds)
        .arg("--quartet")
        .arg(quartet_bin())
        .args(["--jobs", "2"]);
    let mut p = quartet_testkit::Proc::spawn("campaign", cmd);
    let dir = ds.join("_campaign/t");
    quartet_testkit::wait_until("both runs recording", Duration::from_secs(60), || {
        std::fs::read_dir(&dir).is_ok_and(|rd| {
            rd.flatten()
                .filter(|e| e.file_name().to_string_lossy().ends_with(".mcap"))
                .count()
                == 2
        })
    });
    p.signal(libc::SIGTERM);
    let t0 = std::time::Instant::now();
    let status = p.wait("campaign after SIGTERM", Duration::from_secs(20));
    assert!(
        t0.elapsed() < Duration::from_secs(10),
        "stopped in {:?}",
        t0.elapsed()
    );
    assert_eq!(status.code(), Some(130), "{}", p.stderr());
    assert!(
        p.stderr().contains("stopped with 2 points left"),
        "{}",
        p.stderr()
    );
    assert!(
        runs(&ds).is_empty(),
        "an interrupted run is not in the dataset"
    );
    // The recordings the signal cut are kept (never removed, never overwritten).
    let mcaps = |dir: &Path| {
        std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().ends_with(".mcap"))
            .count()
    };
    assert_eq!(mcaps(&dir), 2);
    // Shorter runs now (another duration: other points) in the same folder.
    std::fs::write(&grid, "name = \"t\"\nduration_s = 0.5\nseed = [1, 2]\n").unwrap();
    let out = campaign(&grid, &ds, &[]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_eq!(runs(&ds).len(), 2);
    assert_eq!(mcaps(&dir), 4);
}
