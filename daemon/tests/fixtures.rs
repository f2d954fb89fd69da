//! Behaviour kept across refactorings, against recordings and results of an earlier main
//! (tests/fixtures/f082af7/): `quartet replay` reproduces every recorded command of each
//! controller's recording bit for bit, and `quartet experiment fig8|fig9|offset --json`
//! prints exactly what it printed then, with the controller tuning of then
//! (`control.toml`: the incremental GPC has been retuned since) and the ideal actuators of
//! then (`--actuators ideal`: the HIL drives are modelled since).

use std::path::PathBuf;
use std::time::Duration;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/f082af7")
}

fn quartet(args: &[&str]) -> std::process::Output {
    quartet_testkit::run_program(
        env!("CARGO_BIN_EXE_quartet"),
        args,
        Duration::from_secs(300),
    )
}

/// `quartet replay` of `rec` succeeds, reproduces every recorded command bit for bit, and
/// sends more than 1000 of them.
fn replays_bit_for_bit(rec: &std::path::Path) {
    let name = rec.display();
    let o = quartet(&["replay", rec.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{name}: {out}{err}");
    assert!(
        out.contains("identical: the recorded commands are reproduced bit for bit"),
        "{name}: {out}{err}"
    );
    // "replayed K cycles with C: N frames sent, N equal to the recording; …"
    let (sent, equal) = out
        .lines()
        .find_map(|l| {
            let (_, rest) = l.split_once(": ")?;
            let (sent, rest) = rest.split_once(" frames sent, ")?;
            let (equal, _) = rest.split_once(" equal to the recording")?;
            Some((sent.parse::<u64>().ok()?, equal.parse::<u64>().ok()?))
        })
        .unwrap_or_else(|| panic!("{name}: no counts in {out}"));
    assert!(sent == equal && sent > 1000, "{name}: {out}");
}

#[test]
fn replay_of_the_earlier_recordings_is_bit_for_bit() {
    for c in ["psd", "psd-projection", "gpc", "gpc-incremental"] {
        replays_bit_for_bit(&fixtures().join(format!("demo-{c}.mcap")));
    }
}

/// The recordings of the per-topic protobuf layout (2026-12-15 to 2026-12-18,
/// tests/fixtures/5fb7976/) read as they did: replay is bit for bit, and `quartet analyze`
/// gives the analysis of then, every figure to the last bit.
#[test]
fn the_per_topic_protobuf_recordings_replay_and_analyse_as_then() {
    let dir = fixtures().join("../5fb7976");
    for c in ["gpc", "psd-projection", "cia402-gpc"] {
        let rec = dir.join(format!("demo-{c}.mcap"));
        replays_bit_for_bit(&rec);
        let out = std::env::temp_dir().join(format!(
            "quartet-fixture-analysis-{c}-{}",
            std::process::id()
        ));
        let o = quartet(&[
            "analyze",
            rec.to_str().unwrap(),
            "--format",
            "json",
            "--no-figures",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "{c}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let now: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
        let then: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join(format!("analysis-{c}.json"))).unwrap())
                .unwrap();
        // Every figure of then, to the last bit (keys added since: checked below).
        assert!(
            printed_then(Some(&now), &then),
            "{c}: quartet analyze --format json: then {then}, now {now}"
        );
        // A recording of before identities has one derived from its content.
        let id = &now["run"]["identity"];
        let sha = quartet_record::identity::sha256_hex(&std::fs::read(&rec).unwrap());
        assert_eq!(id["derived"], true, "{c}: {id}");
        assert_eq!(id["run_id"].as_str().unwrap()[..8], sha[..8], "{c}: {id}");
        assert_eq!(id["rig"], "unknown", "{c}: {id}");
        let profile = if c.starts_with("cia402") {
            "cia402"
        } else {
            "quartet"
        };
        assert_eq!(id["profile"], profile, "{c}: {id}");
        let _ = std::fs::remove_dir_all(out);
    }
}

#[test]
fn experiments_print_what_they_printed_then() {
    // The folder is part of the output (the CSV paths): the one the fixtures were made with.
    let out = PathBuf::from("/tmp/quartet-experiment-fixture");
    let then_tuning = fixtures().join("control.toml");
    for e in ["fig8", "fig9", "offset"] {
        let o = quartet(&[
            "experiment",
            e,
            "--json",
            "--out",
            out.to_str().unwrap(),
            "--control",
            then_tuning.to_str().unwrap(),
            // The drives of then: ideal torque sources (the HIL drives' delay and current
            // loop are modelled since, and are the default).
            "--actuators",
            "ideal",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        // Every key printed then is printed now with the same value (to the last bit), at
        // every depth (keys added since, as fig9's hold ripple, are checked elsewhere), a
        // list as the start of today's; runs added since (the offset's pure paper form) are
        // checked elsewhere.
        let then: serde_json::Value =
            serde_json::from_slice(&std::fs::read(fixtures().join(format!("{e}.json"))).unwrap())
                .unwrap();
        let now: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        for (k, v) in then.as_object().unwrap() {
            assert!(
                printed_then(now.get(k), v),
                "quartet experiment {e} --json: {k}: then {v}, now {:?}",
                now.get(k)
            );
        }
    }
    let _ = std::fs::remove_dir_all(out);
}

/// `then` is in `now`: the same number, string or bool to the bit; every key of an object
/// with what it held then; a list as the start of today's.
fn printed_then(now: Option<&serde_json::Value>, then: &serde_json::Value) -> bool {
    use serde_json::Value;
    match (now, then) {
        (Some(Value::Object(n)), Value::Object(t)) => {
            t.iter().all(|(k, v)| printed_then(n.get(k), v))
        }
        (Some(Value::Array(n)), Value::Array(t)) => {
            n.len() >= t.len() && n.iter().zip(t).all(|(n, t)| printed_then(Some(n), t))
        }
        (n, t) => n == Some(t),
    }
}
