//! The dataset as tables of an embedded DataFusion engine: `runs`, `cycles`, `events` and
//! (where exported) `frames`, each a listing of its folder's Parquet files with the Hive
//! partitions `rig`, `date`, `run` as columns, under the schema this build writes (a file of
//! an older layout reads with nulls for the columns it lacks); the views `kpi_runs` and
//! `drive_runs` ([`super::sql`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use datafusion::arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use datafusion::arrow::record_batch::RecordBatch;
use datafusion::datasource::file_format::parquet::ParquetFormat;
use datafusion::datasource::listing::{
    ListingOptions, ListingTable, ListingTableConfig, ListingTableUrl,
};
use datafusion::execution::memory_pool::GreedyMemoryPool;
use datafusion::execution::runtime_env::RuntimeEnvBuilder;
use datafusion::execution::SendableRecordBatchStream;
use datafusion::prelude::{SQLOptions, SessionConfig, SessionContext};

use super::sql;

/// Why a query did not run.
#[derive(Debug, thiserror::Error)]
pub enum QueryError {
    /// The dataset's folder.
    #[error("{}: {why}", dir.display())]
    Dataset {
        /// The dataset.
        dir: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// The engine refused or failed the query.
    #[error("{0}")]
    Engine(String),
    /// The query had not ended within its time limit (s), and was stopped.
    #[error("no result within --time-limit {0} s (stopped)")]
    TimeLimit(f64),
    /// The query needed more memory than the engine's pool holds (what DataFusion says of
    /// the allocation that failed).
    #[error("the query needs more than --memory-limit (stopped): {0}")]
    Memory(String),
}

impl From<datafusion::error::DataFusionError> for QueryError {
    fn from(e: datafusion::error::DataFusionError) -> Self {
        // A full pool, however deep in a stream's chain of errors: the allocation that failed.
        if let datafusion::error::DataFusionError::ResourcesExhausted(why) = e.find_root() {
            let last = why
                .lines()
                .last()
                .unwrap_or("")
                .trim_start_matches("Error: ");
            return QueryError::Memory(last.to_string());
        }
        // DataFusion's messages carry a context chain on several lines: the first says it.
        let text = e.to_string();
        QueryError::Engine(text.lines().next().unwrap_or("").to_string())
    }
}

/// The tables and the columns of each one's files (the partitions come on top).
fn tables() -> Vec<(&'static str, SchemaRef)> {
    use quartet_record::columns::{CYCLES, EVENTS, FRAMES};
    let runs = crate::runs::schema(&crate::runs::columns());
    vec![
        ("runs", runs),
        ("cycles", crate::table::schema_of(CYCLES)),
        ("events", crate::table::schema_of(EVENTS)),
        ("frames", crate::table::schema_of(FRAMES)),
    ]
}

/// A dataset opened for queries.
pub struct Fleet {
    ctx: SessionContext,
    /// The tables found (a dataset exported without `--frames` has no `frames`).
    pub tables: Vec<&'static str>,
}

/// What the engine may hold and spill.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Partitions (the engine's threads).
    pub threads: usize,
    /// The memory pool (bytes) that the engine's operators (hash tables, sorts, aggregates)
    /// reserve from: one that cannot have more fails the query with [`QueryError::Memory`];
    /// sorts and aggregates spill to files first.
    pub memory_bytes: usize,
}

/// The most the spill files of a query may take (bytes), in the system's temporary folder.
pub const MAX_SPILL_BYTES: u64 = 100 << 30;

impl Fleet {
    /// Opens the dataset at `dir` (it must have a `runs` table) under `limits`, its views
    /// over the runs of `runs_filter` (a condition on `runs`, `TRUE` for all).
    pub async fn open(dir: &Path, limits: Limits, runs_filter: &str) -> Result<Fleet, QueryError> {
        let not = |why: String| QueryError::Dataset {
            dir: dir.to_path_buf(),
            why,
        };
        if !dir.join("runs").is_dir() {
            return Err(not(
                "not a dataset: no runs/ folder (make one with `quartet export` or `quartet campaign`)".into(),
            ));
        }
        let config = SessionConfig::new()
            .with_target_partitions(limits.threads.max(1))
            .with_information_schema(true);
        let runtime = RuntimeEnvBuilder::new()
            .with_memory_pool(Arc::new(GreedyMemoryPool::new(limits.memory_bytes)))
            .with_max_temp_directory_size(MAX_SPILL_BYTES)
            .build_arc()?;
        let ctx = SessionContext::new_with_config_rt(config, runtime);
        let mut found = Vec::new();
        for (name, schema) in tables() {
            let folder = dir.join(name);
            if !folder.is_dir() {
                continue;
            }
            let abs = std::path::absolute(&folder).map_err(|e| not(e.to_string()))?;
            let url = ListingTableUrl::parse(format!("{}/", abs.display()))
                .map_err(|e| not(e.to_string()))?;
            let partitions = ["rig", "date", "run"]
                .map(|p| (p.to_string(), DataType::Utf8))
                .to_vec();
            let opts = ListingOptions::new(Arc::new(ParquetFormat::default()))
                .with_file_extension(".parquet")
                .with_table_partition_cols(partitions)
                .with_collect_stat(false);
            let file_schema = Arc::new(Schema::new(
                schema
                    .fields()
                    .iter()
                    .map(|f| Field::new(f.name(), f.data_type().clone(), true))
                    .collect::<Vec<_>>(),
            ));
            let cfg = ListingTableConfig::new(url)
                .with_listing_options(opts)
                .with_schema(file_schema);
            let table = ListingTable::try_new(cfg)?;
            ctx.register_table(name, Arc::new(table))?;
            found.push(name);
        }
        let fleet = Fleet { ctx, tables: found };
        fleet.views(runs_filter).await?;
        Ok(fleet)
    }

    /// The views `kpi_runs` and `drive_runs` over the runs of `runs_filter`.
    async fn views(&self, runs_filter: &str) -> Result<(), QueryError> {
        for (view, text) in [
            ("kpi_runs", sql::kpi_runs()),
            ("drive_runs", sql::drive_runs()),
        ] {
            let text = sql::substitute(&text, &[("runs_filter", runs_filter)]);
            self.ctx
                .sql(&format!("CREATE VIEW {view} AS {text}"))
                .await?
                .collect()
                .await?;
        }
        Ok(())
    }

    /// Runs a report's SQL (ours) to its rows.
    pub async fn report(&self, text: &str) -> Result<Vec<RecordBatch>, QueryError> {
        Ok(self.ctx.sql(text).await?.collect().await?)
    }

    /// Runs a user's query: a read-only SELECT (no DDL, no DML, no statements: a query
    /// cannot create a table over another file or write one), its rows streamed.
    pub async fn query(&self, text: &str) -> Result<SendableRecordBatchStream, QueryError> {
        let opts = SQLOptions::new()
            .with_allow_ddl(false)
            .with_allow_dml(false)
            .with_allow_statements(false);
        let df = self.ctx.sql_with_options(text, opts).await?;
        Ok(df.execute_stream().await?)
    }
}

/// A filter value for a runs column: 1 to 64 of `A-Z a-z 0-9 . _ - :` (no quote can reach
/// the SQL).
pub fn checked_value<'a>(what: &str, v: &'a str) -> Result<&'a str, QueryError> {
    let ok = (1..=64).contains(&v.len())
        && v.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"._-:".contains(&b));
    match ok {
        true => Ok(v),
        false => Err(QueryError::Engine(format!(
            "{what}: 1 to 64 of A-Z a-z 0-9 . _ - :, got {v:?}"
        ))),
    }
}

/// What the runs of a report are: filters on the runs table.
#[derive(Clone, Debug, Default)]
pub struct RunsFilter {
    /// `rig = …`.
    pub rig: Option<String>,
    /// `controller = …`.
    pub controller: Option<String>,
    /// Started on or after this day (`YYYY-MM-DD`, UTC).
    pub since: Option<String>,
    /// A version, or a commit's prefix.
    pub version: Option<String>,
    /// A campaign's name.
    pub campaign: Option<String>,
}

impl RunsFilter {
    /// The condition (`TRUE` for all runs).
    pub fn sql(&self) -> Result<String, QueryError> {
        let mut c = Vec::new();
        if let Some(r) = &self.rig {
            c.push(format!("rig = '{}'", checked_value("--rig", r)?));
        }
        if let Some(x) = &self.controller {
            c.push(format!(
                "controller = '{}'",
                checked_value("--controller", x)?
            ));
        }
        if let Some(d) = &self.since {
            let b = d.as_bytes();
            let ok = b.len() == 10
                && b.iter().enumerate().all(|(i, ch)| match i {
                    4 | 7 => *ch == b'-',
                    _ => ch.is_ascii_digit(),
                });
            if !ok {
                return Err(QueryError::Engine(format!(
                    "--since: a day as YYYY-MM-DD, got {d:?}"
                )));
            }
            c.push(format!("date >= '{d}'"));
        }
        if let Some(v) = &self.version {
            let v = checked_value("--version", v)?;
            c.push(format!("(version = '{v}' OR commit LIKE '{v}%')"));
        }
        if let Some(x) = &self.campaign {
            c.push(format!(
                "campaign_name = '{}'",
                checked_value("--campaign", x)?
            ));
        }
        Ok(match c.is_empty() {
            true => "TRUE".into(),
            false => c.join(" AND "),
        })
    }
}
