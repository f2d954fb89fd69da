//! The configuration reference: `docs/configuration.md` is the one generated from the
//! configuration's types, every key has a meaning, every number a unit, and every range it
//! states is the one `DaemonConfig::parse` holds at both ends.

use std::path::Path;

use quartet_runtime::config::DaemonConfig;
use quartet_runtime::config_reference::{keys, markdown, Key};

#[test]
fn the_reference_is_the_generated_one() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/configuration.md");
    let want = markdown();
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        std::fs::write(&path, &want).unwrap();
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "docs/configuration.md differs from the configuration's types: \
         UPDATE_SNAPSHOTS=1 cargo test -p quartet-runtime --test config_reference and review"
    );
}

#[test]
fn every_key_has_a_meaning_and_every_number_a_unit_or_says_it_counts() {
    let ks = keys();
    assert!(ks.len() >= 55, "{} keys", ks.len());
    for k in &ks {
        assert!(!k.meaning.is_empty(), "{}: no doc comment", k.dotted());
    }
    // A table's one key per table in the reference, in the file's names.
    for key in [
        "loop.period_us",
        "safety.current_limit_a",
        "drives.node_ids",
        "gpc.horizon",
        "rig.name",
        "controller",
    ] {
        assert!(ks.iter().any(|k| k.dotted() == key), "{key} missing");
    }
    let period = ks.iter().find(|k| k.dotted() == "loop.period_us").unwrap();
    assert_eq!(
        (period.unit.as_deref(), period.default.as_str()),
        (Some("µs"), "1000")
    );
    let limit = ks
        .iter()
        .find(|k| k.dotted() == "safety.current_limit_a")
        .unwrap();
    assert_eq!(
        (limit.unit.as_deref(), limit.default.as_str()),
        (Some("A"), "6.0")
    );
    let ctl = ks.iter().find(|k| k.dotted() == "controller").unwrap();
    assert_eq!(ctl.default, "\"gpc\"");
    assert!(ctl.kind.contains("`\"psd-projection\"`"), "{}", ctl.kind);
}

fn toml_for(k: &Key, v: f64) -> String {
    let value = if k.kind == "integer" {
        format!("{}", v as i64)
    } else {
        format!("{v:?}")
    };
    match &k.table {
        Some(t) => format!("[{t}]\n{} = {value}\n", k.name),
        None => format!("{} = {value}\n", k.name),
    }
}

#[test]
fn every_range_the_reference_states_is_the_one_the_daemon_holds() {
    let mut probed = 0;
    for k in keys() {
        let Some(r) = k.range else { continue };
        if k.kind != "integer" && k.kind != "number" {
            continue; // an array's range is its elements' (drives.node_ids)
        }
        let step = |x: f64| {
            if k.kind == "integer" {
                1.0
            } else {
                (x.abs() * 1e-6).max(1e-9)
            }
        };
        let inside = |v: f64| DaemonConfig::parse(&toml_for(&k, v));
        let refused = |v: f64, why: &str| {
            let e = inside(v).expect_err(&format!("{} = {v} accepted ({why})", k.dotted()));
            assert!(
                e.to_string().contains(&k.name),
                "{} = {v}: refused without naming the key: {e}",
                k.dotted()
            );
        };
        // Beyond either end: refused (a negative count is no TOML for an unsigned key).
        if !(k.kind == "integer" && r.lo - 1.0 < 0.0) {
            refused(r.lo - step(r.lo), "below the range");
        }
        refused(r.hi + step(r.hi), "above the range");
        if r.lo_inclusive {
            inside(r.lo).unwrap_or_else(|e| panic!("{} = {}: refused: {e}", k.dotted(), r.lo));
        } else {
            refused(r.lo, "the excluded lower end");
        }
        if r.hi_inclusive {
            inside(r.hi).unwrap_or_else(|e| panic!("{} = {}: refused: {e}", k.dotted(), r.hi));
        } else {
            refused(r.hi, "the excluded upper end");
        }
        probed += 1;
    }
    assert!(probed >= 20, "{probed} ranges probed");
}
