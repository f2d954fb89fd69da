//! `quartet fleet DIR`: the standard reports over a dataset on the embedded engine
//! (Apache DataFusion), and ad-hoc SQL. The reports are SQL ([`sql`]) that Spark runs
//! unchanged (`fleet/spark/`).

pub mod engine;
pub mod output;
pub mod sql;

use std::io::Write;
use std::path::{Path, PathBuf};

use datafusion::arrow::array::{Array, AsArray};
use datafusion::arrow::datatypes::Float64Type;
use datafusion::arrow::record_batch::RecordBatch;

pub use engine::{Fleet, QueryError, RunsFilter};
use output::Format;

/// The most rows a report's figure draws series for (rigs).
const MAX_SERIES: usize = 8;

/// The reports.
#[derive(Clone, Debug)]
pub enum Report {
    /// The runs, oldest first.
    Runs,
    /// Every KPI by controller × rig × version.
    Kpi,
    /// A KPI by rig and day; `drives`: each drive's health by rig and day instead.
    Trend {
        /// The KPI (one of [`sql::KPIS`]).
        kpi: String,
        /// The drives' health.
        drives: bool,
        /// Draw it (`FILE.png` or `FILE.svg`; both are written beside each other).
        plot: Option<PathBuf>,
    },
    /// A KPI of the candidate's runs against the baseline's, per (controller, trajectory).
    Regress {
        /// The baseline's runs: a version, a commit's prefix, or a campaign.
        baseline: String,
        /// The candidate's.
        candidate: String,
        /// The KPI.
        kpi: String,
        /// The largest ratio of the medians that passes.
        max_ratio: f64,
    },
    /// Lateness and compute time of every cycle by host, kernel and timing mode.
    Lateness,
    /// Position error of every running cycle by controller and trajectory.
    Errors,
    /// A read-only SQL query over `runs`, `cycles`, `events`, `frames`, `kpi_runs`,
    /// `drive_runs`.
    Sql(String),
}

/// A report's SQL, its placeholders but `runs_filter` (applied to the views) replaced.
pub fn report_sql(r: &Report, runs_filter: &str) -> Result<String, QueryError> {
    let kpi_ok = |k: &str| {
        sql::KPIS
            .iter()
            .find(|x| x.name == k)
            .map(|x| x.name)
            .ok_or_else(|| {
                let names: Vec<&str> = sql::KPIS.iter().map(|k| k.name).collect();
                QueryError::Engine(format!("--kpi: one of {}, got {k:?}", names.join(", ")))
            })
    };
    let vars = |extra: &[(&str, &str)]| {
        let mut v = vec![("runs_filter", runs_filter)];
        v.extend_from_slice(extra);
        v.into_iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect::<Vec<_>>()
    };
    let (text, vars) = match r {
        Report::Runs => (sql::runs_report(), vars(&[])),
        Report::Kpi => (sql::kpi_report(), vars(&[])),
        Report::Trend { drives: true, .. } => (sql::drives_report(), vars(&[])),
        Report::Trend { kpi, .. } => (sql::trend_report(), vars(&[("kpi", kpi_ok(kpi)?)])),
        Report::Regress {
            baseline,
            candidate,
            kpi,
            ..
        } => (
            sql::regress_report(),
            vars(&[
                ("kpi", kpi_ok(kpi)?),
                ("baseline", engine::checked_value("--baseline", baseline)?),
                (
                    "candidate",
                    engine::checked_value("--candidate", candidate)?,
                ),
            ]),
        ),
        Report::Lateness => (sql::lateness_report(), vars(&[])),
        Report::Errors => (sql::errors_report(), vars(&[])),
        Report::Sql(q) => (q.clone(), Vec::new()),
    };
    let pairs: Vec<(&str, &str)> = vars.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
    Ok(sql::substitute(&text, &pairs))
}

/// How a report is run and shown.
#[derive(Clone, Debug)]
pub struct Options {
    /// The dataset.
    pub dataset: PathBuf,
    /// Which runs.
    pub filter: RunsFilter,
    /// How its rows are written.
    pub format: Format,
    /// Rows a table shows at most (0: all).
    pub limit: usize,
    /// The engine's threads.
    pub threads: usize,
    /// The engine's memory pool (MiB).
    pub memory_limit_mib: usize,
    /// The longest the report may take: past it, it is stopped with
    /// [`QueryError::TimeLimit`].
    pub time_limit: std::time::Duration,
}

/// `--memory-limit` (MiB) unless told: well above what the standard reports hold over a
/// campaign of 12 M cycles (docs/measurements.md), well below this machine kind's memory.
pub const DEFAULT_MEMORY_LIMIT_MIB: usize = 4096;

/// The largest `--memory-limit` (MiB): 1 TiB.
pub const MAX_MEMORY_LIMIT_MIB: usize = 1 << 20;

/// The largest `--time-limit` (s): a week.
pub const MAX_TIME_LIMIT_S: f64 = 7.0 * 86400.0;

/// What a report found: its rows written, and for `regress` the pairs beyond the bound.
#[derive(Clone, Debug, Default)]
pub struct Outcome {
    /// Rows written.
    pub rows: usize,
    /// `regress`: the (controller, trajectory, ratio) beyond `max_ratio`.
    pub regressions: Vec<(String, String, f64)>,
    /// `regress`: pairs compared.
    pub pairs: usize,
    /// Figures written.
    pub figures: Vec<PathBuf>,
}

/// Runs `report` over the dataset, writing its rows to `out`.
pub fn run(report: &Report, opts: &Options, out: &mut dyn Write) -> Result<Outcome, QueryError> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(opts.threads.max(1))
        .enable_all()
        .build()
        .map_err(|e| QueryError::Engine(format!("the engine's threads: {e}")))?;
    let limit = opts.time_limit;
    let r = rt.block_on(async {
        tokio::time::timeout(limit, run_async(report, opts, out))
            .await
            .unwrap_or(Err(QueryError::TimeLimit(limit.as_secs_f64())))
    });
    // A query stopped at its limit may leave file reads on the blocking pool: not waited for.
    rt.shutdown_timeout(std::time::Duration::from_secs(2));
    r
}

async fn run_async(
    report: &Report,
    opts: &Options,
    out: &mut dyn Write,
) -> Result<Outcome, QueryError> {
    let io = |e: std::io::Error| QueryError::Engine(format!("writing the rows: {e}"));
    let filter = opts.filter.sql()?;
    let limits = engine::Limits {
        threads: opts.threads,
        memory_bytes: opts.memory_limit_mib << 20,
    };
    let fleet = Fleet::open(&opts.dataset, limits, &filter).await?;
    let text = report_sql(report, &filter)?;
    let mut outcome = Outcome::default();
    if let Report::Sql(_) = report {
        // Streamed: a query over every cycle need not fit in memory as text.
        use futures_util::StreamExt;
        let mut stream = fleet.query(&text).await?;
        let mut names: Option<Vec<String>> = None;
        let mut shown = Vec::new();
        let mut rows = 0;
        while let Some(b) = stream.next().await {
            let b = b?;
            match opts.format {
                Format::Table => {
                    // A table needs its widths: it holds what it shows (at most `limit` rows).
                    if opts.limit == 0 || rows < opts.limit {
                        shown.push(b.clone());
                    }
                    rows += b.num_rows();
                }
                f => {
                    let n = names.get_or_insert_with(|| {
                        b.schema()
                            .fields()
                            .iter()
                            .map(|x| x.name().clone())
                            .collect()
                    });
                    if rows == 0 && f == Format::Csv {
                        let header: Vec<String> = n.clone();
                        writeln!(out, "{}", header.join(",")).map_err(io)?;
                    }
                    output::write_batch(out, &b, n, f).map_err(io)?;
                    rows += b.num_rows();
                }
            }
        }
        if opts.format == Format::Table {
            let shown_rows =
                output::write_rows(out, &shown, Format::Table, opts.limit).map_err(io)?;
            let held: usize = shown.iter().map(|b| b.num_rows()).sum();
            if rows > held && held == shown_rows {
                writeln!(
                    out,
                    "({} more rows: --limit 0 shows all, --csv or --json writes them)",
                    rows - held
                )
                .map_err(io)?;
            }
        }
        outcome.rows = rows;
        return Ok(outcome);
    }
    let batches = fleet.report(&text).await?;
    outcome.rows = output::write_rows(out, &batches, opts.format, opts.limit).map_err(io)?;
    match report {
        Report::Regress { max_ratio, .. } => {
            for b in &batches {
                let c = b.column_by_name("controller");
                let t = b.column_by_name("trajectory");
                let r = b.column_by_name("ratio");
                let (Some(c), Some(t), Some(r)) = (c, t, r) else {
                    continue;
                };
                let text = |a: &dyn Array, i| {
                    datafusion::arrow::util::display::ArrayFormatter::try_new(
                        a,
                        &Default::default(),
                    )
                    .map(|f| f.value(i).to_string())
                    .unwrap_or_default()
                };
                let r = r.as_primitive::<Float64Type>();
                for i in 0..b.num_rows() {
                    outcome.pairs += 1;
                    let ratio = r.value(i);
                    if r.is_null(i) || !ratio.is_finite() || ratio > *max_ratio {
                        outcome
                            .regressions
                            .push((text(c.as_ref(), i), text(t.as_ref(), i), ratio));
                    }
                }
            }
        }
        Report::Trend {
            plot: Some(path),
            kpi,
            drives,
        } => {
            outcome.figures = plot_trend(path, &batches, kpi, *drives)?;
        }
        _ => {}
    }
    Ok(outcome)
}

/// Days since 1970 of `YYYY-MM-DD`.
fn day_number(d: &str) -> Option<i64> {
    let y: i64 = d.get(0..4)?.parse().ok()?;
    let m: i64 = d.get(5..7)?.parse().ok()?;
    let day: i64 = d.get(8..10)?.parse().ok()?;
    // H. Hinnant's days_from_civil.
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    Some(era * 146_097 + doe - 719_468)
}

/// The trend's figure: one series per rig (and drive), the median with a band to the p90
/// (the drives: to the max).
fn plot_trend(
    path: &Path,
    batches: &[RecordBatch],
    kpi: &str,
    drives: bool,
) -> Result<Vec<PathBuf>, QueryError> {
    use quartet_analysis::figures::series::{Bin, Envelope};
    let fail = |e: String| QueryError::Engine(format!("{}: {e}", path.display()));
    // Per series: its label and (day, median, top of the band).
    type Points = Vec<(i64, f64, f64)>;
    let mut series: Vec<(String, Points)> = Vec::new();
    let text = |b: &RecordBatch, name: &str, i: usize| {
        b.column_by_name(name)
            .and_then(|a| {
                datafusion::arrow::util::display::ArrayFormatter::try_new(
                    a.as_ref(),
                    &Default::default(),
                )
                .ok()
                .map(|f| f.value(i).to_string())
            })
            .unwrap_or_default()
    };
    let num = |b: &RecordBatch, name: &str, i: usize| {
        b.column_by_name(name)
            .map(|a| a.as_primitive::<Float64Type>().value(i))
            .unwrap_or(f64::NAN)
    };
    for b in batches {
        for i in 0..b.num_rows() {
            let label = match drives {
                true if text(b, "figure", i) != "hold_current_rms_a" => continue,
                true => format!("{} drive {}", text(b, "rig", i), text(b, "drive", i)),
                false => text(b, "rig", i),
            };
            let Some(day) = day_number(&text(b, "date", i)) else {
                continue;
            };
            let (lo, hi) = (
                num(b, "q500", i),
                num(b, if drives { "max" } else { "q900" }, i),
            );
            match series.iter().position(|s| s.0 == label) {
                Some(j) => series[j].1.push((day, lo, hi)),
                None if series.len() < MAX_SERIES => series.push((label, vec![(day, lo, hi)])),
                None => {}
            }
        }
    }
    let first = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.0))
        .min()
        .unwrap_or(0);
    let last = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.0))
        .max()
        .unwrap_or(0);
    let envs: Vec<Envelope> = series
        .into_iter()
        .map(|(label, pts)| Envelope {
            label,
            range: (-0.5, (last - first) as f64 + 0.5),
            bins: pts
                .into_iter()
                .map(|(d, lo, hi)| Bin {
                    i: (d - first) as usize,
                    x: (d - first) as f64,
                    min: lo,
                    max: hi,
                    mean: lo,
                })
                .collect(),
        })
        .collect();
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .ok_or_else(|| fail("a file name for the figure".into()))?;
    let (title, y) = match drives {
        true => (
            "hold current RMS per drive (median, band to the max)".to_string(),
            "A".to_string(),
        ),
        false => {
            let k = sql::KPIS.iter().find(|k| k.name == kpi);
            (
                format!("{kpi} per rig (median, band to p90)"),
                k.map_or(String::new(), |k| k.unit.to_string()),
            )
        }
    };
    let start = first * 86_400 * 1_000_000_000;
    let x_label = format!(
        "days since {}",
        &quartet_record::identity::utc_rfc3339(start.max(0) as u64)[..10]
    );
    quartet_analysis::figures::series_figure(dir, stem, (&title, &x_label, &y), &envs)
        .map_err(|e| fail(e.to_string()))
}
