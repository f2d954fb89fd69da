//! Every recording says which run it is (issue 32, item 1): a run id (UUID v7), the rig, host
//! and kernel, the build's version and commit, hashes of the configuration, robot and
//! trajectory, controller, profile and start time, in the metadata and the
//! `/session/summary`; a replay's recording names the run it replayed.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use quartet_record::identity::{sha256_hex, utc_rfc3339, KEYS};
use quartet_record::read::{read, ReadOptions};

mod common;
use common::s;

fn quartet(args: &[&str]) -> std::process::Output {
    quartet_testkit::run_program(
        env!("CARGO_BIN_EXE_quartet"),
        args,
        Duration::from_secs(120),
    )
}

fn now_utc() -> String {
    let ns = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    utc_rfc3339(ns)
}

fn proc(file: &str) -> String {
    std::fs::read_to_string(file).unwrap().trim().to_string()
}

#[test]
fn a_recording_and_its_summary_say_which_run_it_is_and_a_replay_names_its_source() {
    let d = quartet_testkit::fresh_dir("identity", "run");
    let cfg = d.join("quartet.toml");
    let cfg_text = "controller = \"psd-projection\"\n[rig]\nname = \"bench-3\"\n";
    std::fs::write(&cfg, cfg_text).unwrap();
    let rec = d.join("run.mcap");
    let before = now_utc();
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--duration",
        "0.5",
        "--config",
        s(&cfg),
        "--record",
        s(&rec),
    ]);
    let after = now_utc();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = read(&rec, ReadOptions::default()).unwrap();
    let id = &r.identity;
    // UUID v7: 8-4-4-4-12 hex digits, version 7, its first 48 bits the start in ms.
    let groups: Vec<usize> = id.run_id.split('-').map(str::len).collect();
    assert_eq!(groups, [8, 4, 4, 4, 12], "{}", id.run_id);
    assert_eq!(&id.run_id[14..15], "7", "{}", id.run_id);
    assert!(!id.derived);
    assert_eq!(id.rig, "bench-3");
    assert_eq!(id.host, proc("/proc/sys/kernel/hostname"));
    assert_eq!(id.kernel, proc("/proc/sys/kernel/osrelease"));
    assert_eq!(id.version, env!("CARGO_PKG_VERSION"));
    assert_eq!(id.commit, common::git_head());
    assert_eq!(id.config_sha256, sha256_hex(cfg_text.as_bytes()));
    assert_eq!(
        id.robot_sha256,
        sha256_hex(quartet_model::description::DEFAULT_TOML.as_bytes())
    );
    assert_eq!(id.trajectory_sha256, "builtin:fig7");
    assert_eq!(
        (id.trajectory_name.as_str(), id.mode.as_str()),
        ("builtin:fig7", "lockstep")
    );
    assert_eq!(
        (id.controller.as_str(), id.profile.as_str()),
        ("psd-projection", "quartet")
    );
    assert!(
        before <= id.start_utc && id.start_utc <= after,
        "{before} <= {} <= {after}",
        id.start_utc
    );
    assert_eq!(id.replay_of, None);
    // Not a replay, not a campaign's run: those keys absent.
    let optional = ["replay_of", "campaign", "campaign_point"];
    for k in KEYS.iter().filter(|k| !optional.contains(k)) {
        assert!(r.metadata.contains_key(*k), "metadata has no {k}");
    }
    // The summary carries the same identity.
    let summary = r.summary.as_ref().expect("a complete run has its summary");
    assert_eq!(summary.identity.as_deref(), Some(id));

    // The replay's recording: a run of its own, on the same inputs, naming its source.
    let again = d.join("replay.mcap");
    let o = quartet(&["replay", s(&rec), "--record", s(&again)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rr = read(&again, ReadOptions::default()).unwrap();
    assert_eq!(rr.identity.replay_of.as_deref(), Some(id.run_id.as_str()));
    assert_ne!(rr.identity.run_id, id.run_id);
    assert_eq!(rr.identity.robot_sha256, id.robot_sha256);
    assert_eq!(rr.identity.trajectory_sha256, "builtin:fig7");
    assert_eq!(
        (
            rr.identity.trajectory_name.as_str(),
            rr.identity.mode.as_str()
        ),
        ("builtin:fig7", "replay")
    );
    assert_eq!(
        rr.identity.rig, "bench-3",
        "the recorded configuration's rig"
    );

    // Without [rig]: the host's name.
    let plain = d.join("plain.mcap");
    let o = quartet(&[
        "demo",
        "--lockstep",
        "--duration",
        "0.2",
        "--record",
        s(&plain),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let p = read(&plain, ReadOptions::default()).unwrap();
    assert_eq!(p.identity.rig, proc("/proc/sys/kernel/hostname"));
    assert_eq!(p.identity.controller, "gpc");
    assert!(
        p.identity.run_id > id.run_id,
        "time-ordered: {} {}",
        p.identity.run_id,
        id.run_id
    );
}

#[test]
fn a_bad_rig_name_is_refused_naming_the_key() {
    let d = quartet_testkit::fresh_dir("identity", "bad-rig");
    let cfg = d.join("quartet.toml");
    for name in ["", "a/b", ".hidden", "rig name", &"x".repeat(65)] {
        std::fs::write(&cfg, format!("[rig]\nname = {name:?}\n")).unwrap();
        let o = quartet(&["check-config", s(&cfg)]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name:?}: {err}");
        assert!(
            err.contains("rig.name must be 1 to 64 of A-Z a-z 0-9 . _ - (not starting with a dot)"),
            "{name:?}: {err}"
        );
    }
}
