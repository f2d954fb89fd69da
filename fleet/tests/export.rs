//! `quartet-fleet export`: the tables a recording becomes, exported again without touching
//! other runs and to the same bytes, a recording cut short exported as far as it reads and
//! said so in its runs row, a foreign identity refused, a killed export leaving no run
//! half-written (and its staging folder to this machine's next export), the lock held only
//! to put a run in place, and docs/dataset.md the generated one.

use std::path::{Path, PathBuf};
use std::time::Duration;

use parquet::file::reader::{FileReader, SerializedFileReader};

mod common;
use common::dataset_files;

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures")
        .join(rel)
}

fn fleet(args: &[&str]) -> std::process::Output {
    quartet_testkit::run_program(
        env!("CARGO_BIN_EXE_quartet-fleet"),
        args,
        Duration::from_secs(120),
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn rows(bytes: &[u8]) -> i64 {
    let r = SerializedFileReader::new(bytes::Bytes::copy_from_slice(bytes)).unwrap();
    r.metadata().file_metadata().num_rows()
}

#[test]
fn a_run_exported_again_is_the_same_bytes_and_other_runs_are_untouched() {
    let d = quartet_testkit::fresh_dir("fleet", "again");
    let ds = d.join("ds");
    let a = fixture("f082af7/demo-gpc.mcap");
    let b = fixture("5fb7976/demo-cia402-gpc.mcap");
    let o = fleet(&["export", s(&a), s(&b), "--dataset", s(&ds), "--frames"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let first = dataset_files(&ds);
    // Four tables of two runs.
    assert_eq!(first.len(), 8, "{:?}", first.keys());
    let of = |table: &str, run_of: &Path| -> i64 {
        let sha = quartet_record::identity::sha256_hex(&std::fs::read(run_of).unwrap());
        let (_, bytes) = first
            .iter()
            .find(|(k, _)| {
                k.starts_with(&format!("{table}/")) && k.contains(&format!("run={}", &sha[..8]))
            })
            .unwrap_or_else(|| panic!("{table} of {}", run_of.display()));
        rows(bytes)
    };
    let rec = quartet_record::read::read(
        &a,
        quartet_record::read::ReadOptions {
            keep_frames: true,
            progress: None,
        },
    )
    .unwrap();
    assert_eq!(of("cycles", &a), rec.cycles.len() as i64);
    assert_eq!(of("frames", &a), rec.frames.len() as i64);
    assert_eq!(of("events", &a), rec.events.len() as i64);
    assert_eq!(of("runs", &a), 1);
    // Again, the first run only and without its frames: its files replaced (the same
    // bytes), its frames gone, the other run's files as they were.
    let o = fleet(&["export", s(&a), "--dataset", s(&ds)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && err.contains("replaced rig=unknown/date="),
        "{err}"
    );
    let again = dataset_files(&ds);
    let sha_a = quartet_record::identity::sha256_hex(&std::fs::read(&a).unwrap());
    for (k, v) in &first {
        let of_a = k.contains(&format!("run={}", &sha_a[..8]));
        match (of_a && k.starts_with("frames/"), again.get(k)) {
            (true, got) => assert!(
                got.is_none(),
                "{k}: frames of the run exported again without --frames"
            ),
            (false, Some(got)) => assert!(got == v, "{k} differs"),
            (false, None) => panic!("{k} is gone"),
        }
    }
    assert_eq!(again.len(), 7);
}

#[test]
fn a_recording_cut_short_exports_what_reads_and_says_so() {
    let d = quartet_testkit::fresh_dir("fleet", "cut");
    let src = std::fs::read(fixture("5fb7976/demo-gpc.mcap")).unwrap();
    let cut = d.join("cut.mcap");
    std::fs::write(&cut, &src[..src.len() / 2]).unwrap();
    let ds = d.join("ds");
    let o = fleet(&["export", s(&cut), "--dataset", s(&ds)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("; cut short or damaged: "), "{err}");
    let all = dataset_files(&ds);
    let runs = all.iter().find(|(k, _)| k.starts_with("runs/")).unwrap();
    let r = SerializedFileReader::new(bytes::Bytes::copy_from_slice(runs.1)).unwrap();
    let mut it = r.get_row_iter(None).unwrap();
    let row = it.next().unwrap().unwrap();
    let complete = row
        .get_column_iter()
        .find(|(name, _)| name.as_str() == "file_complete")
        .map(|(_, v)| v.to_string());
    assert_eq!(complete.as_deref(), Some("false"));
    let cycles = all.iter().find(|(k, _)| k.starts_with("cycles/")).unwrap();
    let read = quartet_record::read::read(&cut, Default::default()).unwrap();
    assert_eq!(rows(cycles.1), read.cycles.len() as i64);
    assert!(read.cycles.len() > 100);
}

#[test]
fn bad_input_is_one_line_and_exit_2_and_the_dataset_keeps_its_runs() {
    let d = quartet_testkit::fresh_dir("fleet", "bad");
    let ds = d.join("ds");
    let good = fixture("f082af7/demo-psd.mcap");
    assert!(fleet(&["export", s(&good), "--dataset", s(&ds)])
        .status
        .success());
    let before = dataset_files(&ds);
    for (arg, needle) in [
        ("/no/such.mcap", "cannot read /no/such.mcap"),
        ("/dev/zero", "is a character device, not a recording"),
        (env!("CARGO_MANIFEST_DIR"), "is a directory"),
    ] {
        let o = fleet(&["export", arg, "--dataset", s(&ds)]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{arg}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.starts_with("error: ") && err.contains(needle),
            "{arg}: {err}"
        );
    }
    assert!(
        dataset_files(&ds) == before,
        "a failed export touched the dataset"
    );
}

#[test]
fn a_recording_whose_identity_cannot_name_a_partition_is_refused() {
    // A recording whose metadata says rig "../../etc": written with that identity.
    let d = quartet_testkit::fresh_dir("fleet", "foreign");
    let path = d.join("foreign.mcap");
    write_recording(&path, "../../etc", 0);
    let ds = d.join("ds");
    let o = fleet(&["export", s(&path), "--dataset", s(&ds)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("rig \"../../etc\" cannot name a partition of the dataset"),
        "{err}"
    );
    assert!(dataset_files(&ds).is_empty());
    assert!(!d.join("etc").exists());
}

#[test]
fn a_killed_export_leaves_no_run_half_written() {
    // A longer recording (copies of one) exported while killed at several moments: after
    // each kill every file of the dataset reads whole, and a run has either its runs row
    // and all its tables or no runs row.
    let d = quartet_testkit::fresh_dir("fleet", "kill");
    let ds = d.join("ds");
    let src = d.join("long.mcap");
    write_recording(&src, "bench-1", 120_000);
    let t0 = std::time::Instant::now();
    let o = fleet(&[
        "export",
        s(&src),
        "--dataset",
        s(&d.join("whole")),
        "--frames",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let whole_ms = t0.elapsed().as_millis() as u64;
    // Kills spread over the export's own time.
    let mut interrupted = 0;
    for delay_ms in [
        whole_ms / 10,
        whole_ms / 3,
        whole_ms * 2 / 3,
        whole_ms * 9 / 10,
    ] {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_quartet-fleet"))
            .args(["export", s(&src), "--dataset", s(&ds), "--frames"])
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill();
        let _ = child.wait();
        let staged = std::fs::read_dir(ds.join(".staging")).map_or(0, |d| d.count());
        interrupted += (staged > 0) as u32;
        let all = dataset_files(&ds);
        for (k, v) in &all {
            assert!(rows(v) >= 0, "{k} does not read");
        }
        let runs: Vec<&String> = all.keys().filter(|k| k.starts_with("runs/")).collect();
        for r in runs {
            let part = r.trim_start_matches("runs/");
            for t in ["cycles", "events", "frames"] {
                assert!(
                    all.contains_key(&format!("{t}/{part}")),
                    "{t} of {part} missing after a kill at {delay_ms} ms"
                );
            }
        }
    }
    assert!(
        interrupted >= 2,
        "only {interrupted} kills fell inside an export"
    );
    // The next export cleans up after the killed ones, and after this machine's only: an
    // export of another machine into a shared dataset may be under way in its folder (no
    // pid is above 2^22, so neither planted folder's process runs here).
    let host = quartet_rt::host::host_name();
    let ours = format!("999999999-0@{host}");
    let theirs = format!("999999999-0@not-{host}");
    for f in [&ours, &theirs] {
        std::fs::create_dir_all(ds.join(".staging").join(f).join("cycles")).unwrap();
    }
    assert!(fleet(&["export", s(&src), "--dataset", s(&ds)])
        .status
        .success());
    let staging: Vec<String> = std::fs::read_dir(ds.join(".staging"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(staging, [theirs]);
}

#[test]
fn an_export_stages_its_run_while_another_holds_the_lock_and_places_it_after() {
    // The lock is for putting runs in place: with it held (here, by the test), an export
    // writes its whole staging folder, its runs row last, and waits to place them.
    let d = quartet_testkit::fresh_dir("fleet", "lock");
    let ds = d.join("ds");
    std::fs::create_dir_all(&ds).unwrap();
    let held = std::fs::File::create(ds.join(".lock")).unwrap();
    held.lock().unwrap();
    let rec = fixture("f082af7/demo-gpc.mcap");
    let (ds2, rec2) = (ds.clone(), rec.clone());
    let export = std::thread::spawn(move || {
        quartet_fleet::export::export(&rec2, &ds2, quartet_fleet::export::ExportOptions::default())
    });
    let staged_runs_row = || {
        std::fs::read_dir(ds.join(".staging")).is_ok_and(|stages| {
            stages
                .flatten()
                .any(|st| st.path().join("runs/part-0.parquet").is_file())
        })
    };
    let t0 = std::time::Instant::now();
    while !staged_runs_row() {
        assert!(
            !export.is_finished(),
            "the export ended while the lock was held"
        );
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no staged runs row within 60 s"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(50));
    assert!(!export.is_finished(), "placed without the lock");
    assert!(
        dataset_files(&ds).is_empty(),
        "a run in place while the lock was held"
    );
    held.unlock().unwrap();
    let done = export
        .join()
        .unwrap()
        .expect("the export, once the lock was free");
    assert!(!done.replaced);
    let files = dataset_files(&ds);
    let tables: Vec<&str> = files.keys().map(|k| k.split('/').next().unwrap()).collect();
    assert_eq!(tables, ["cycles", "events", "runs"], "{:?}", files.keys());
}

/// A recording of rig `rig` with `n` cycles of running and a frame each way a cycle.
fn write_recording(path: &Path, rig: &str, n: u64) {
    use quartet_record::{CycleRecord, Dir, FrameRecord, Record, SafetyState};
    let id = quartet_record::RunIdentity {
        run_id: quartet_record::identity::new_run_id(1_798_000_000_000),
        rig: rig.into(),
        start_utc: "2026-12-24T00:00:00.000Z".into(),
        ..quartet_record::RunIdentity::default()
    };
    let run = quartet_record::RunInfo {
        controller: "gpc",
        config_text: "",
        effective_config: "[loop]\nperiod_us = 1000\n",
        robot_text: "",
        torque_per_amp: 0.42,
        period_s: 1e-3,
        drives: "",
        trajectory: None,
        identity: &id,
    };
    let mut w = quartet_record::Recorder::create(path, &run, false).unwrap();
    for k in 0..n {
        let t_ns = 1_000_000_000 + k * 1_000_000;
        let s = k as f64 * 1e-3;
        for (dir, id) in [(Dir::Rx, 0x181), (Dir::Tx, 0x100)] {
            let frame = quartet_can::CanFrame::new(id, &[k as u8, 1, 2, 3, 4, 5]).unwrap();
            w.write(&Record::Frame(FrameRecord {
                k,
                t_ns,
                dir,
                frame,
            }))
            .unwrap();
        }
        let c = CycleRecord {
            k,
            t_ns,
            t_run_s: s,
            state: SafetyState::Running,
            x_ref: [0.25 + 1e-2 * s.sin(), 0.3, 1.39],
            x_est: [0.25 + 1e-2 * s.sin() + 1e-5, 0.3, 1.39],
            ..CycleRecord::default()
        };
        w.write(&Record::Cycle(c)).unwrap();
    }
    w.finish(0).unwrap();
}

#[test]
fn docs_dataset_md_is_the_generated_one() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/dataset.md");
    let want = quartet_fleet::docs::dataset_md();
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        std::fs::write(&path, &want).unwrap();
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "docs/dataset.md differs from the column tables: UPDATE_SNAPSHOTS=1 cargo test -p quartet-fleet docs and review"
    );
}
