//! The standard reports as SQL that DataFusion, Spark and DuckDB run unchanged: the same
//! text (`fleet/sql/*.sql`, generated from here; a test keeps them equal), so that the
//! engines can only differ in how they compute it, never in what.
//!
//! Percentiles are linear interpolation between closest ranks (numpy's default, Spark's
//! `percentile`): for `n` values sorted, the rank `i = (n − 1) p` and the value
//! `v[⌊i⌋] + (v[⌈i⌉] − v[⌊i⌋]) (i − ⌊i⌋)`, written with `ROW_NUMBER()` over the values so that
//! each engine computes it in the same double arithmetic (`p` as `permille / 1000` of a
//! double: exact where `(n − 1) p` is an integer). Engine functions (`percentile_cont`,
//! `approx_percentile_cont`, `quantile_cont`) differ by engine in their rounding and are not
//! used.
//!
//! Placeholders, replaced by each engine's caller: `${runs_filter}` (a condition on `runs`'
//! columns, `TRUE` for all), `${kpi}` (a KPI's name), `${baseline}` and `${candidate}` (run
//! selectors: a version, a commit's prefix, or a campaign's name).

use std::fmt::Write as _;

/// A key performance indicator of a run: its name, the runs table's expression, its unit and
/// what it means. Every one is better lower.
pub struct Kpi {
    /// Its name in the reports.
    pub name: &'static str,
    /// SQL over a `runs` row.
    pub expr: &'static str,
    /// Its unit.
    pub unit: &'static str,
    /// What it is.
    pub doc: &'static str,
}

/// The KPIs, in the reports' order.
pub const KPIS: [Kpi; 7] = [
    Kpi {
        name: "rms_mm",
        expr: "tracking_position_mm_rms",
        unit: "mm",
        doc: "tracking: RMS of the position error over running cycles",
    },
    Kpi {
        name: "max_mm",
        expr: "tracking_position_mm_max_abs",
        unit: "mm",
        doc: "tracking: largest position error",
    },
    Kpi {
        name: "motor_load",
        expr: "motor_load_n2m2s",
        unit: "N² m² s",
        doc: "motor load ∫ Σ u² dt",
    },
    Kpi {
        name: "unproductive_rms",
        expr: "unproductive_rms_nm",
        unit: "N m",
        doc: "RMS of the torque the drives spend against each other",
    },
    Kpi {
        name: "lateness_p99",
        expr: "timing_lateness_us_p99",
        unit: "µs",
        doc: "wake-up lateness, the run's 99th percentile",
    },
    Kpi {
        name: "lateness_p999",
        expr: "timing_lateness_us_p999",
        unit: "µs",
        doc: "wake-up lateness, the run's 99.9th percentile",
    },
    Kpi {
        name: "feedback_missing",
        expr: "drives_1_feedback_missing_cycles + drives_2_feedback_missing_cycles \
               + drives_3_feedback_missing_cycles + drives_4_feedback_missing_cycles",
        unit: "cycles",
        doc: "answers missing: cycles without a drive's feedback, summed over the drives",
    },
];

/// The per-drive health figures of a run (`drives_N_…` of the runs table).
pub const DRIVE_HEALTH: [(&str, &str, &str); 4] = [
    ("hold_current_rms_a", "hold_current_meas_a_rms", "A"),
    ("i2t_peak", "i2t_peak", "1 = trip"),
    ("current_offset_a", "current_offset_a", "A"),
    ("feedback_missing", "feedback_missing_cycles", "cycles"),
];

/// The runs' identity columns every KPI row carries.
const ID_COLS: &str = "run_id, rig, date, start_utc, version, commit, campaign_name, controller, \
                       trajectory_name, trajectory_sha256, host, kernel";

/// The view `kpi_runs`: one row per run and KPI (`kpi`, `value` as a double; nulls left
/// out), the runs of `${runs_filter}`.
pub fn kpi_runs() -> String {
    let mut o = String::new();
    for (i, k) in KPIS.iter().enumerate() {
        if i > 0 {
            o += "UNION ALL\n";
        }
        let _ = writeln!(
            o,
            "SELECT {ID_COLS}, '{}' AS kpi, CAST({} AS DOUBLE) AS value FROM runs WHERE ${{runs_filter}} AND {} IS NOT NULL",
            k.name,
            k.expr,
            k.expr.split(" + ").next().unwrap_or(k.expr)
        );
    }
    o
}

/// The view `drive_runs`: one row per run, drive and health figure (`figure`, `value`).
pub fn drive_runs() -> String {
    let mut o = String::new();
    let mut first = true;
    for d in 1..=4 {
        for (name, col, _) in DRIVE_HEALTH {
            if !first {
                o += "UNION ALL\n";
            }
            first = false;
            let _ = writeln!(
                o,
                "SELECT {ID_COLS}, {d} AS drive, '{name}' AS figure, CAST(drives_{d}_{col} AS DOUBLE) AS value FROM runs WHERE ${{runs_filter}} AND drives_{d}_{col} IS NOT NULL"
            );
        }
    }
    o
}

/// A quantile's column name: `p50` for 500 ‰, `p99_9` for 999 ‰.
pub fn quantile_name(permille: u32) -> String {
    match permille % 10 {
        0 => format!("p{}", permille / 10),
        d => format!("p{}_{d}", permille / 10),
    }
}

/// Quantiles of `value` in `source` by `groups`: `n`, `mean`, `max`, and a column for each
/// permille `P` ([`quantile_name`]: `p50`, `p99_9`), ordered by the groups.
///
/// The values are counted first (`GROUP BY value`: a cycle's lateness, recorded to the
/// nanosecond, repeats; 12 M cycles are a few hundred thousand distinct values) and ranked
/// by a running sum of the counts: the value of rank `r` is the one whose running sum first
/// reaches `r`, exactly what sorting every row would give, without sorting every row.
pub fn quantiles(source: &str, groups: &[&str], permille: &[u32]) -> String {
    let gs = match groups.is_empty() {
        true => String::new(),
        false => format!("{}, ", groups.join(", ")),
    };
    let counted = format!(
        "SELECT {gs}value, COUNT(*) AS c, SUM(value) AS sv FROM (\n{source}) v WHERE value IS NOT NULL GROUP BY {gs}value"
    );
    quantiles_of_counts(&counted, groups, permille)
}

/// [`quantiles`] of values already counted: `source` gives the groups, `value`, its count `c`
/// and their sum `sv`, a row per distinct value of a group.
pub fn quantiles_of_counts(source: &str, groups: &[&str], permille: &[u32]) -> String {
    let g = groups.join(", ");
    let (gs, part, group_by, order) = match groups.is_empty() {
        true => (String::new(), String::new(), String::new(), String::new()),
        false => (
            format!("{g}, "),
            format!("PARTITION BY {g} "),
            format!(" GROUP BY {g}"),
            format!(" ORDER BY {g}"),
        ),
    };
    let mut o = String::new();
    let _ = writeln!(o, "WITH d AS (\n{source}),");
    let _ = writeln!(
        o,
        "r AS (SELECT {gs}value, c, sv, SUM(c) OVER ({part}ORDER BY value ROWS BETWEEN UNBOUNDED PRECEDING AND CURRENT ROW) AS cum, SUM(c) OVER ({part}) AS n FROM d),"
    );
    let idx: Vec<String> = permille
        .iter()
        .map(|p| format!("CAST(n - 1 AS DOUBLE) * {p} / 1000 AS i{p}"))
        .collect();
    let _ = writeln!(
        o,
        "q AS (SELECT {gs}value, c, sv, cum, n, {} FROM r),",
        idx.join(", ")
    );
    let mut cols = vec![
        "MAX(n) AS n".to_string(),
        "SUM(sv) / MAX(n) AS mean".into(),
        "MAX(value) AS max".into(),
    ];
    // The value of 1-based rank `k`: the one with cum − c < k ≤ cum.
    let at = |k: String| format!("MAX(CASE WHEN cum - c < {k} AND {k} <= cum THEN value END)");
    for p in permille {
        cols.push(format!(
            "{} AS lo{p}, {} AS hi{p}, MAX(i{p} - FLOOR(i{p})) AS f{p}",
            at(format!("FLOOR(i{p}) + 1")),
            at(format!("CEIL(i{p}) + 1"))
        ));
    }
    let _ = writeln!(o, "s AS (SELECT {gs}{} FROM q{group_by})", cols.join(", "));
    let qs: Vec<String> = permille
        .iter()
        .map(|p| format!("lo{p} + (hi{p} - lo{p}) * f{p} AS {}", quantile_name(*p)))
        .collect();
    let _ = write!(
        o,
        "SELECT {gs}n, mean, max, {} FROM s{order}",
        qs.join(", ")
    );
    o
}

/// `kpi`: every KPI by controller × rig × software version (its version and commit): n,
/// median, p90.
pub fn kpi_report() -> String {
    quantiles(
        "SELECT controller, rig, version, commit, kpi, value FROM kpi_runs",
        &["kpi", "controller", "rig", "version", "commit"],
        &[500, 900],
    )
}

/// `trend`: the KPI `${kpi}` by rig and day: n, median, p90.
pub fn trend_report() -> String {
    quantiles(
        "SELECT rig, date, value FROM kpi_runs WHERE kpi = '${kpi}'",
        &["rig", "date"],
        &[500, 900],
    )
}

/// `trend --drives`: each drive's health figures by rig and day: n, median, max.
pub fn drives_report() -> String {
    quantiles(
        "SELECT rig, drive, figure, date, value FROM drive_runs",
        &["rig", "drive", "figure", "date"],
        &[500],
    )
}

/// The cycles' `column` (a double) counted by run and value, as `figure`: the cycles are
/// read once and reduced before the join with the runs.
fn cycle_counts(figure: &str, column: &str, running_only: bool) -> String {
    format!(
        "SELECT run, '{figure}' AS figure, {column} AS value, COUNT(*) AS c, SUM({column}) AS sv FROM cycles{} GROUP BY run, {column}",
        if running_only { " WHERE state = 'running'" } else { "" }
    )
}

/// `lateness`: the wake-up lateness and the compute time of every cycle, by host, kernel
/// and how the loop was timed (`mode`: in lockstep no wake-up is late, the compute is):
/// n, p50, p99, p99.9, max (the cycles of the runs of `${runs_filter}`).
pub fn lateness_report() -> String {
    let groups = ["figure", "host", "kernel", "mode"];
    quantiles_of_counts(
        &format!(
            "SELECT figure, r.host AS host, r.kernel AS kernel, r.mode AS mode, value, SUM(c) AS c, SUM(sv) AS sv FROM (\n{}\nUNION ALL\n{}) k \
             JOIN (SELECT run, host, kernel, mode FROM runs WHERE ${{runs_filter}}) r ON k.run = r.run \
             WHERE value IS NOT NULL GROUP BY figure, r.host, r.kernel, r.mode, value",
            cycle_counts("lateness_us", "lateness_us", false),
            cycle_counts("compute_us", "compute_us", false)
        ),
        &groups,
        &[500, 990, 999],
    )
}

/// `errors`: the position error of every running cycle (mm), by controller and
/// trajectory: n, p50, p99, p99.9, max, across the runs of `${runs_filter}`.
pub fn errors_report() -> String {
    quantiles_of_counts(
        &format!(
            "SELECT r.controller AS controller, r.trajectory_name AS trajectory, value, SUM(c) AS c, SUM(sv) AS sv FROM (\n{}) k \
             JOIN (SELECT run, controller, trajectory_name FROM runs WHERE ${{runs_filter}}) r ON k.run = r.run \
             WHERE value IS NOT NULL GROUP BY r.controller, r.trajectory_name, value",
            cycle_counts(
                "position_error_mm",
                "SQRT(e_x_m * e_x_m + e_y_m * e_y_m) * 1000",
                true
            )
        ),
        &["controller", "trajectory"],
        &[500, 990, 999],
    )
}

/// A run selector's condition: a version, a commit's prefix, or a campaign's name.
fn selector(which: &str) -> String {
    format!(
        "(version = '${{{which}}}' OR commit LIKE '${{{which}}}%' OR campaign_name = '${{{which}}}')"
    )
}

/// `candidate / b.p50`, where a baseline of 0 gives 1 for a candidate of 0 (no change) and
/// null otherwise (worse than perfect: no ratio, never a pass); the same in every engine
/// (a division by zero is infinite in one, null in another).
fn ratio(candidate: &str) -> String {
    format!(
        "CASE WHEN b.p50 = 0 THEN CASE WHEN {candidate} = 0 THEN CAST(1 AS DOUBLE) ELSE CAST(NULL AS DOUBLE) END ELSE {candidate} / b.p50 END"
    )
}

/// `regress`: the KPI `${kpi}` per (controller, trajectory) of the baseline's and the
/// candidate's runs: each side's n and median, the ratio of the medians, and the candidate's
/// p10 and p90 against the baseline's median (its spread).
pub fn regress_report() -> String {
    let side = |which: &str| {
        quantiles(
            &format!(
                "SELECT controller, trajectory_sha256, trajectory_name, value FROM kpi_runs WHERE kpi = '${{kpi}}' AND {}",
                selector(which)
            ),
            &["controller", "trajectory_sha256", "trajectory_name"],
            &[100, 500, 900],
        )
    };
    format!(
        "SELECT b.controller AS controller, b.trajectory_name AS trajectory, b.n AS baseline_n, c.n AS candidate_n, \
         b.p50 AS baseline_median, c.p50 AS candidate_median, {} AS ratio, \
         {} AS ratio_p10, {} AS ratio_p90\n\
         FROM ({}) b\nJOIN ({}) c ON b.controller = c.controller AND b.trajectory_sha256 = c.trajectory_sha256\n\
         ORDER BY controller, trajectory",
        ratio("c.p50"),
        ratio("c.p10"),
        ratio("c.p90"),
        side("baseline"),
        side("candidate")
    )
}

/// `runs`: the runs of `${runs_filter}`, oldest first.
pub fn runs_report() -> String {
    "SELECT start_utc, run_id, rig, host, version, commit, campaign_name AS campaign, \
     controller, trajectory_name AS trajectory, mode, CAST(run_running_s AS DOUBLE) AS running_s, \
     CAST(tracking_position_mm_rms AS DOUBLE) AS rms_mm, daemon_summary_reason AS reason, \
     daemon_summary_fault AS safe_stop, file_complete AS complete \
     FROM runs WHERE ${runs_filter} ORDER BY start_utc, run_id"
        .to_string()
}

/// The views and reports, as `fleet/sql/` holds them: (file name, text).
pub fn files() -> Vec<(&'static str, String)> {
    vec![
        ("kpi_runs.sql", kpi_runs()),
        ("drive_runs.sql", drive_runs()),
        ("runs.sql", runs_report()),
        ("kpi.sql", kpi_report()),
        ("trend.sql", trend_report()),
        ("drives.sql", drives_report()),
        ("lateness.sql", lateness_report()),
        ("errors.sql", errors_report()),
        ("regress.sql", regress_report()),
    ]
}

/// `text` with its placeholders replaced (`${name}` by each value of `vars`).
pub fn substitute(text: &str, vars: &[(&str, &str)]) -> String {
    let mut o = text.to_string();
    for (k, v) in vars {
        o = o.replace(&format!("${{{k}}}"), v);
    }
    o
}
