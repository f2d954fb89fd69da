//! `quartet fleet DIR`: the reports over a campaign's dataset on DataFusion, each figure
//! checked against the runs rows read here with the Parquet reader and the percentile
//! computed here (linear interpolation, numpy's default); `regress` on a planted regression
//! (a campaign at a worse λ and softer PSD gains) exits 1 naming the KPI and the pairs,
//! identical runs exit 0; a query that would write or create is refused; bad input is one
//! line and exit 2; the SQL Spark runs is the generated one.

mod common;
use common::{fleet_bin, parquet_files, quartet_bin, text};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

const BASE: &str = r#"
name = "base"
duration_s = 1.0
robot_seed = [1, 2, 3]
[grid]
controller = ["gpc", "psd-projection"]
"rig.name" = ["rig-a", "rig-b"]
"#;

/// The same grid at a worse λ (GPC: 3 × the default) and softer gains (PSD: a quarter):
/// every run tracks worse (GPC about 11 ×, PSD 4 × the RMS error), none safe-stops.
fn worse() -> String {
    BASE.replace("name = \"base\"", "name = \"worse\"")
        + "\"gpc.lambda_abs\" = [3e-4]\n\"psd.kp_nm_per_rad\" = [10.0]\n\"psd.ki_nm_per_rad_s\" = [15.0]\n"
}

/// A dataset of two campaigns of 12 runs each, made once for the tests of this file.
fn dataset() -> &'static Path {
    static DS: OnceLock<PathBuf> = OnceLock::new();
    DS.get_or_init(|| {
        let d = quartet_testkit::fresh_dir("fleet", "queries");
        let ds = d.join("ds");
        for (name, grid) in [("base", BASE.to_string()), ("worse", worse())] {
            let g = d.join(format!("{name}.toml"));
            std::fs::write(&g, grid).unwrap();
            let mut cmd = Command::new(fleet_bin());
            cmd.arg("campaign")
                .arg(&g)
                .arg("--dataset")
                .arg(&ds)
                .arg("--quartet")
                .arg(quartet_bin());
            let out = quartet_testkit::run("campaign", cmd, Duration::from_secs(300));
            assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
        }
        ds
    })
}

fn fleet(args: &[&str]) -> std::process::Output {
    let mut all = vec!["fleet", dataset().to_str().unwrap()];
    all.extend_from_slice(args);
    quartet_testkit::run_program(
        fleet_bin().to_str().unwrap(),
        &all,
        Duration::from_secs(120),
    )
}

fn json_rows(out: &std::process::Output) -> Vec<serde_json::Value> {
    assert!(out.status.success(), "{}", text(&out.stderr));
    text(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The runs rows as the Parquet reader reads them: (column → value) per run.
fn runs_rows(ds: &Path) -> Vec<BTreeMap<String, serde_json::Value>> {
    use arrow_array::{Array, BooleanArray, Float64Array, StringArray, UInt64Array};
    let mut files = Vec::new();
    parquet_files(&ds.join("runs"), &mut files);
    let mut rows = Vec::new();
    for f in files {
        let r = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(
            std::fs::File::open(&f).unwrap(),
        )
        .unwrap()
        .build()
        .unwrap();
        let rig = f
            .to_string_lossy()
            .split("rig=")
            .nth(1)
            .unwrap()
            .split('/')
            .next()
            .unwrap()
            .to_string();
        for b in r {
            let b = b.unwrap();
            for i in 0..b.num_rows() {
                let mut row = BTreeMap::new();
                row.insert("rig".to_string(), serde_json::json!(rig));
                for (field, col) in b.schema().fields().iter().zip(b.columns()) {
                    let a = col.as_any();
                    let v = if col.is_null(i) {
                        serde_json::Value::Null
                    } else if let Some(x) = a.downcast_ref::<Float64Array>() {
                        serde_json::json!(x.value(i))
                    } else if let Some(x) = a.downcast_ref::<UInt64Array>() {
                        serde_json::json!(x.value(i))
                    } else if let Some(x) = a.downcast_ref::<StringArray>() {
                        serde_json::json!(x.value(i))
                    } else if let Some(x) = a.downcast_ref::<BooleanArray>() {
                        serde_json::json!(x.value(i))
                    } else {
                        continue;
                    };
                    row.insert(field.name().clone(), v);
                }
                rows.push(row);
            }
        }
    }
    rows
}

/// Linear interpolation between closest ranks (numpy's default).
fn quantile(mut v: Vec<f64>, permille: u32) -> f64 {
    v.sort_by(f64::total_cmp);
    let i = (v.len() - 1) as f64 * permille as f64 / 1000.0;
    let (lo, hi) = (v[i.floor() as usize], v[i.ceil() as usize]);
    lo + (hi - lo) * (i - i.floor())
}

#[test]
fn kpi_figures_equal_the_runs_rows_percentiles() {
    let rows = runs_rows(dataset());
    assert_eq!(rows.len(), 24);
    let got = json_rows(&fleet(&["kpi", "--json"]));
    // 7 KPIs × 2 controllers × 2 rigs × 1 version.
    assert_eq!(got.len(), 7 * 2 * 2, "{got:?}");
    let mut checked = 0;
    for g in &got {
        let (kpi, controller, rig) = (
            g["kpi"].as_str().unwrap(),
            g["controller"].as_str().unwrap(),
            g["rig"].as_str().unwrap(),
        );
        let k = quartet_fleet::query::sql::KPIS
            .iter()
            .find(|k| k.name == kpi)
            .unwrap();
        let values: Vec<f64> = rows
            .iter()
            .filter(|r| r["controller"] == controller && r["rig"] == rig)
            .map(|r| {
                k.expr
                    .split(" + ")
                    .map(|c| r[c.trim()].as_f64().unwrap())
                    .sum::<f64>()
            })
            .collect();
        assert_eq!(g["n"].as_u64(), Some(values.len() as u64), "{g}");
        for (col, p) in [("p50", 500), ("p90", 900)] {
            let want = quantile(values.clone(), p);
            let have = g[col].as_f64().unwrap();
            assert!(
                (have - want).abs() <= 1e-12 * want.abs(),
                "{kpi} {controller} {rig} {col}: {have} != {want}"
            );
            checked += 1;
        }
        let max = values.iter().cloned().fold(f64::MIN, f64::max);
        assert_eq!(g["max"].as_f64(), Some(max), "{g}");
    }
    assert_eq!(checked, 56);
}

#[test]
fn a_planted_regression_exits_1_naming_the_kpi_and_the_pairs() {
    let out = fleet(&["regress", "--baseline", "base", "--candidate", "worse"]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    for c in ["gpc", "psd-projection"] {
        assert!(
            err.lines()
                .any(|l| l.starts_with("regression: rms_mm of worse is ")
                    && l.contains(&format!("for {c} on builtin:fig7"))),
            "{err}"
        );
    }
    assert!(
        err.contains("regress: 2 of 2 pairs beyond 1.1 in rms_mm"),
        "{err}"
    );
    // The same runs on both sides: ratio 1, exit 0.
    let out = fleet(&[
        "regress",
        "--baseline",
        "base",
        "--candidate",
        "base",
        "--json",
    ]);
    let rows = json_rows(&out);
    assert_eq!(rows.len(), 2);
    assert!(
        rows.iter()
            .all(|r| r["ratio"] == 1.0 && r["baseline_n"] == 6),
        "{rows:?}"
    );
    // Missing feedback is 0 on both sides: no change, a pass.
    let out = fleet(&[
        "regress",
        "--baseline",
        "base",
        "--candidate",
        "worse",
        "--kpi",
        "feedback_missing",
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(json_rows(&out)
        .iter()
        .all(|r| r["ratio"] == 1.0 && r["baseline_median"] == 0.0));
    // No pair in common: exit 2, said.
    let out = fleet(&["regress", "--baseline", "base", "--candidate", "nosuch"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("no (controller, trajectory) pair"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn runs_trend_and_filters() {
    let all = json_rows(&fleet(&["runs", "--json"]));
    assert_eq!(all.len(), 24);
    let a = json_rows(&fleet(&[
        "runs",
        "--json",
        "--rig",
        "rig-a",
        "--controller",
        "gpc",
    ]));
    assert_eq!(a.len(), 6);
    assert!(a
        .iter()
        .all(|r| r["rig"] == "rig-a" && r["controller"] == "gpc"));
    let c = json_rows(&fleet(&[
        "runs",
        "--json",
        "--campaign",
        "worse",
        "--since",
        "2000-01-01",
    ]));
    assert_eq!(c.len(), 12);
    let none = json_rows(&fleet(&["runs", "--json", "--since", "2999-01-01"]));
    assert!(none.is_empty());
    // Trend: one day here, the median of its rig's rms_mm.
    let d = quartet_testkit::fresh_dir("fleet", "trend");
    let plot = d.join("trend.png");
    let t = fleet(&[
        "trend",
        "--json",
        "--plot",
        plot.to_str().unwrap(),
        "--campaign",
        "base",
    ]);
    let rows = json_rows(&t);
    assert_eq!(rows.len(), 2, "{rows:?}");
    let runs = runs_rows(dataset());
    for r in &rows {
        let v: Vec<f64> = runs
            .iter()
            .filter(|x| x["rig"] == r["rig"] && x["campaign_name"] == "base")
            .map(|x| x["tracking_position_mm_rms"].as_f64().unwrap())
            .collect();
        assert_eq!(r["p50"].as_f64(), Some(quantile(v, 500)), "{r}");
    }
    let png = std::fs::read(&plot).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(std::fs::read_to_string(d.join("trend.svg"))
        .unwrap()
        .contains("rms_mm per rig"));
    // The drives' health: 4 figures × 4 drives × 2 rigs, one day.
    let h = json_rows(&fleet(&[
        "trend",
        "--drives",
        "--json",
        "--campaign",
        "base",
    ]));
    assert_eq!(h.len(), 4 * 4 * 2);
    let i2t: Vec<f64> = runs
        .iter()
        .filter(|x| x["rig"] == "rig-b" && x["campaign_name"] == "base")
        .map(|x| x["drives_3_i2t_peak"].as_f64().unwrap())
        .collect();
    let row = h
        .iter()
        .find(|r| r["rig"] == "rig-b" && r["drive"] == 3 && r["figure"] == "i2t_peak")
        .unwrap();
    assert_eq!(
        row["max"].as_f64(),
        Some(i2t.iter().cloned().fold(f64::MIN, f64::max))
    );
    assert!(i2t.iter().all(|x| *x > 0.0 && *x < 1.0), "{i2t:?}");
}

#[test]
fn cycle_reports_count_every_cycle() {
    let runs = runs_rows(dataset());
    let cycles: u64 = runs.iter().map(|r| r["run_cycles"].as_u64().unwrap()).sum();
    let l = json_rows(&fleet(&["lateness", "--json"]));
    let compute = l.iter().find(|r| r["figure"] == "compute_us").unwrap();
    assert_eq!(compute["n"].as_u64(), Some(cycles));
    assert_eq!(compute["mode"], "lockstep");
    let running: u64 = runs
        .iter()
        .map(|r| r["run_running_cycles"].as_u64().unwrap())
        .sum();
    let e = json_rows(&fleet(&["errors", "--json"]));
    assert_eq!(
        e.iter().map(|r| r["n"].as_u64().unwrap()).sum::<u64>(),
        running
    );
    // The SQL a user writes sees the same tables.
    let q = json_rows(&fleet(&[
        "--json",
        "--sql",
        "SELECT COUNT(*) AS n FROM cycles",
    ]));
    assert_eq!(q[0]["n"].as_u64(), Some(cycles));
}

#[test]
fn a_query_that_writes_or_creates_is_refused_and_bad_input_is_one_line() {
    let d = quartet_testkit::fresh_dir("fleet", "refused");
    let target = d.join("out.csv");
    for q in [
        format!("COPY (SELECT 1) TO '{}'", target.display()),
        "CREATE TABLE t AS SELECT 1".to_string(),
        format!(
            "CREATE EXTERNAL TABLE x STORED AS CSV LOCATION '{}'",
            d.display()
        ),
        "INSERT INTO runs SELECT * FROM runs".to_string(),
        "SET datafusion.execution.batch_size = 1".to_string(),
    ] {
        let out = fleet(&["--sql", &q]);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{q}: {err}");
        assert_eq!(err.lines().count(), 1, "{q}: {err}");
    }
    assert!(!target.exists());
    for (args, says) in [
        (
            vec!["trend", "--kpi", "speed"],
            "--kpi: one of rms_mm, max_mm",
        ),
        (vec!["runs", "--rig", "a'b"], "--rig: 1 to 64 of"),
        (
            vec!["runs", "--since", "yesterday"],
            "--since: a day as YYYY-MM-DD",
        ),
        (vec!["--sql", "SELEC 1"], "SQL"),
        (vec!["--sql", "SELECT * FROM nosuch"], "nosuch"),
        (
            vec!["kpi", "--time-limit", "0"],
            "--time-limit must be in (0, 604800] s",
        ),
        // Every triple of cycles (about 10^13 rows): stopped at its limit.
        (
            vec![
                "--sql",
                "SELECT count(*) FROM cycles a, cycles b, cycles c WHERE a.k + b.k = c.k",
                "--time-limit",
                "0.5",
            ],
            "no result within --time-limit 0.5 s (stopped)",
        ),
        (
            vec!["kpi", "--memory-limit", "0"],
            "--memory-limit must be in [1, 1048576] MiB, got 0",
        ),
        // A hash join's build side holds every column of every cycle (tens of MB here):
        // refused by a pool of 1 MiB.
        (
            vec![
                "--sql",
                "SELECT a.*, b.* FROM cycles a JOIN cycles b ON a.k = b.k AND a.run = b.run",
                "--memory-limit",
                "1",
            ],
            "the query needs more than --memory-limit (stopped): Failed to allocate additional",
        ),
    ] {
        let out = fleet(&args);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
    let out = quartet_testkit::run_program(
        fleet_bin().to_str().unwrap(),
        &["fleet", d.to_str().unwrap()],
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("not a dataset: no runs/ folder"),
        "{}",
        text(&out.stderr)
    );
}

/// docs/fleet.md states the engine's bounds as the program has them.
#[test]
fn the_fleet_page_states_the_engines_limits() {
    let page =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/fleet.md"))
            .unwrap();
    let page = page.split_whitespace().collect::<Vec<_>>().join(" ");
    for says in [
        format!(
            "`--memory-limit` MiB ({} MiB unless told)",
            quartet_fleet::query::DEFAULT_MEMORY_LIMIT_MIB
        ),
        format!(
            "(`TMPDIR`, at most {} GiB)",
            quartet_fleet::query::engine::MAX_SPILL_BYTES >> 30
        ),
    ] {
        assert!(page.contains(&says), "docs/fleet.md does not say {says:?}");
    }
}

#[test]
fn fleet_sql_holds_the_generated_queries() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("sql");
    for (name, want) in quartet_fleet::query::sql::files() {
        let path = dir.join(name);
        if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(&path, &want).unwrap();
        }
        let have = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            have == want,
            "{} is not the generated query: UPDATE_SNAPSHOTS=1 cargo test -p quartet-fleet --test fleet",
            path.display()
        );
    }
}
