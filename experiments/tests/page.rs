//! docs/experiments.md is experiments/page.md rendered from what the experiments give now
//! (HIL drives, the built-in robot and gains): a figure quoted on it that the program no
//! longer prints fails here.

use std::path::Path;

use quartet_control::ControlConfig;
use quartet_experiments::{page, run, Actuators, Experiment};
use quartet_model::Description;
use serde_json::{json, Value};

fn results() -> Value {
    let desc = Description::default_robot();
    let cfg = ControlConfig::default();
    let mut all = serde_json::Map::new();
    for (name, e) in [
        ("fig8", Experiment::Fig8),
        ("fig9", Experiment::Fig9),
        ("offset", Experiment::Offset),
        ("limits", Experiment::Limits),
    ] {
        let o = run(e, &desc, &cfg, Actuators::Hil).unwrap();
        all.insert(name.into(), o.summary);
    }
    json!(all)
}

#[test]
fn docs_experiments_md_is_the_template_rendered_from_the_programs_output() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let template = std::fs::read_to_string(root.join("page.md")).unwrap();
    let want = page::render(&template, &results()).unwrap_or_else(|e| panic!("{e}"));
    let path = root.join("../docs/experiments.md");
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        std::fs::write(&path, &want).unwrap();
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    if have != want {
        let line = have
            .lines()
            .zip(want.lines())
            .position(|(a, b)| a != b)
            .map_or(have.lines().count().min(want.lines().count()), |i| i);
        panic!(
            "docs/experiments.md differs from what the experiments give now, first at line {}:\n  page:    {}\n  program: {}\n(edit experiments/page.md, then UPDATE_SNAPSHOTS=1 cargo test -p quartet-experiments --test page)",
            line + 1,
            have.lines().nth(line).unwrap_or(""),
            want.lines().nth(line).unwrap_or("")
        );
    }
}

#[test]
fn every_claim_has_a_verdict() {
    let template =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("page.md")).unwrap();
    let table: Vec<&str> = template
        .split("## The paper's claims, reproduced")
        .nth(1)
        .unwrap()
        .split("\n## ")
        .next()
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| claim"))
        .collect();
    assert!(table.len() >= 6, "{table:?}");
    for row in table {
        assert!(
            row.rsplit(" | ").next().unwrap().contains("{{verdict "),
            "a claim without a verdict: {row}"
        );
    }
}
