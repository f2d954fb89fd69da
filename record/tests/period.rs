//! The loop's period as a recording says it: written as metadata since 2026-12-22, and
//! read from the configuration held by recordings made before.

use std::collections::BTreeMap;
use std::path::Path;

use quartet_record::read::{read, ReadOptions, Recording};
use quartet_record::{Recorder, RunInfo};

fn with(meta: &[(&str, &str)]) -> Recording {
    let metadata: BTreeMap<String, String> = meta
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Recording {
        metadata,
        ..Recording::default()
    }
}

#[test]
fn a_new_recording_says_its_period_exactly() {
    let dir = quartet_testkit::fresh_dir("record", "period");
    let path = dir.join("p.mcap");
    let run = RunInfo {
        controller: "gpc",
        config_text: "",
        // The configuration says otherwise: the metadata key is what counts.
        effective_config: "[loop]\nperiod_us = 1000\n",
        robot_text: "",
        torque_per_amp: 0.4212,
        period_s: 0.0025,
        drives: "",
        trajectory: None,
        identity: &quartet_record::RunIdentity::blank(),
    };
    let w = Recorder::create(&path, &run, false).unwrap();
    w.finish(0).unwrap();
    let rec = read(&path, ReadOptions::default()).unwrap();
    assert_eq!(rec.metadata["loop_period_s"], "0.0025");
    assert_eq!(rec.period_s(), Some(0.0025));
}

#[test]
fn an_older_recording_gives_the_period_of_the_configuration_it_holds() {
    let effective = with(&[
        ("effective_config", "[loop]\nperiod_us = 2000\n"),
        ("config", ""),
    ]);
    assert_eq!(effective.period_s(), Some(0.002));
    // Before the effective configuration was recorded: the file's text, and the default
    // where it names no period.
    assert_eq!(
        with(&[("config", "[loop]\nperiod_us = 500\n")]).period_s(),
        Some(0.0005)
    );
    assert_eq!(
        with(&[("config", "controller = \"psd\"\n")]).period_s(),
        Some(0.001)
    );
    assert_eq!(with(&[]).period_s(), Some(0.001));
    // A fixture of main at f082af7, before the key.
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/f082af7/demo-gpc.mcap");
    let rec = read(&fixture, ReadOptions::default()).unwrap();
    assert!(!rec.metadata.contains_key("loop_period_s"));
    assert_eq!(rec.period_s(), Some(0.001));
}

#[test]
fn a_period_that_does_not_read_is_none_not_a_guess() {
    for meta in [
        [("loop_period_s", "0")],
        [("loop_period_s", "-0.001")],
        [("loop_period_s", "NaN")],
        [("loop_period_s", "1 ms")],
        [("config", "[loop\nperiod_us = 1000")],
        [("config", "[loop]\nperiod_us = \"fast\"\n")],
        [("config", "[loop]\nperiod_us = 0\n")],
    ] {
        assert_eq!(with(&meta).period_s(), None, "{meta:?}");
    }
}
