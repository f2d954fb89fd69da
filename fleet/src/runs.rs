//! The `runs` table: one row per recording, its identity and every key of its metrics.json
//! (`quartet analyze`'s [`Metrics`]), flattened: nested keys joined with `_`
//! (`tracking_x_mm_rms`), a fixed-size list of numbers one column per element
//! (`daemon_summary_crc_errors_1` … `_4`), a list of records as JSON text (`drives_json`,
//! `safety_json`, `bus_ids_json`). The columns and their types come from the `Metrics` type
//! itself (its serialization, every optional part present), so that a key added to
//! metrics.json is a column without a second list to keep.

use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use quartet_analysis::metrics::Metrics;
use quartet_record::read::SessionSummary;
use quartet_record::RunIdentity;
use serde_json::Value;

use crate::table::{Builder, TableError, SCHEMA_VERSION};

/// How a one-row file is written: every column one plain value, so no dictionary, no
/// statistics (min and max would repeat the value twice) and no compression (a zstd frame per
/// value is larger than the value): the runs file is mostly its footer.
fn one_row_properties() -> parquet::file::properties::WriterProperties {
    use parquet::file::properties::{EnabledStatistics, WriterProperties};
    WriterProperties::builder()
        .set_dictionary_enabled(false)
        .set_statistics_enabled(EnabledStatistics::None)
        .set_compression(parquet::basic::Compression::UNCOMPRESSED)
        .set_created_by(format!("quartet-fleet {}", env!("CARGO_PKG_VERSION")))
        .build()
}

/// A step of a path into the metrics' JSON.
#[derive(Clone, Debug, PartialEq)]
enum Seg {
    Key(String),
    Index(usize),
}

/// The kind of a leaf.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Leaf {
    U64,
    I64,
    F64,
    Bool,
    Str,
    /// A list of records, as JSON text.
    Json,
}

/// One column of the runs table.
#[derive(Clone, Debug)]
pub struct RunColumn {
    /// Its name.
    pub name: String,
    path: Vec<Seg>,
    leaf: Leaf,
    /// Where it comes from: `identity` or `metrics`.
    pub source: &'static str,
}

impl RunColumn {
    /// Its Arrow type.
    pub fn data_type(&self) -> DataType {
        match self.leaf {
            Leaf::U64 => DataType::UInt64,
            Leaf::I64 => DataType::Int64,
            Leaf::F64 => DataType::Float64,
            Leaf::Bool => DataType::Boolean,
            Leaf::Str | Leaf::Json => DataType::Utf8,
        }
    }

    /// The JSON key path it flattens (`tracking.x_mm.rms`, `drives`).
    pub fn key(&self) -> String {
        self.path
            .iter()
            .map(|s| match s {
                Seg::Key(k) => k.clone(),
                Seg::Index(i) => format!("[{i}]"),
            })
            .collect::<Vec<_>>()
            .join(".")
            .replace(".[", "[")
    }
}

/// Keys left out: of metrics.json the identity (columns of its own), the drives' ground
/// truth (no recording holds it), the summary's copy of the identity; of the identity the
/// rig (the partition `rig=` says it: a column of the same name would clash with it).
const LEFT_OUT: [&str; 4] = ["run.identity", "truth", "daemon_summary.identity", "rig"];

/// Lists of records of a fixed length, flattened one column per element and key
/// (`drives_3_i2t_peak`) rather than held as JSON text: what a query groups by drive.
const INDEXED: [&str; 1] = ["drives"];

fn leaves(v: &Value, path: &mut Vec<Seg>, out: &mut Vec<(Vec<Seg>, Leaf)>) {
    let dotted = path
        .iter()
        .filter_map(|s| match s {
            Seg::Key(k) => Some(k.as_str()),
            Seg::Index(_) => None,
        })
        .collect::<Vec<_>>()
        .join(".");
    if LEFT_OUT.contains(&dotted.as_str()) {
        return;
    }
    match v {
        Value::Object(m) => {
            for (k, v) in m {
                path.push(Seg::Key(k.clone()));
                leaves(v, path, out);
                path.pop();
            }
        }
        Value::Array(a)
            if !a.is_empty()
                && (INDEXED.contains(&dotted.as_str())
                    || a.iter().all(|x| !x.is_object() && !x.is_array())) =>
        {
            for (i, x) in a.iter().enumerate() {
                path.push(Seg::Index(i));
                leaves(x, path, out);
                path.pop();
            }
        }
        Value::Array(_) => out.push((path.clone(), Leaf::Json)),
        Value::Bool(_) => out.push((path.clone(), Leaf::Bool)),
        Value::String(_) | Value::Null => out.push((path.clone(), Leaf::Str)),
        Value::Number(n) if n.is_u64() => out.push((path.clone(), Leaf::U64)),
        Value::Number(n) if n.is_i64() => out.push((path.clone(), Leaf::I64)),
        Value::Number(_) => out.push((path.clone(), Leaf::F64)),
    }
}

fn name_of(path: &[Seg], leaf: Leaf) -> String {
    let mut name = path
        .iter()
        .map(|s| match s {
            Seg::Key(k) => k.clone(),
            Seg::Index(i) => (i + 1).to_string(),
        })
        .collect::<Vec<_>>()
        .join("_");
    if leaf == Leaf::Json {
        name.push_str("_json");
    }
    name
}

/// The runs table's columns: the identity's fields, then metrics.json's keys.
pub fn columns() -> Vec<RunColumn> {
    let mut out = Vec::new();
    let identity = RunIdentity {
        replay_of: Some(String::new()),
        campaign: Some(quartet_record::CampaignTag::default()),
        ..RunIdentity::default()
    };
    let template = Metrics {
        // Every optional key present, so that each has its column (a run without it: null).
        daemon_summary: Some(SessionSummary {
            controllers: vec![quartet_record::read::ControllerSpan::default()],
            controller_switches_not_kept: 1,
            motion_from_cycle: Some(0),
            ..SessionSummary::default()
        }),
        bus: quartet_analysis::metrics::BusMetrics {
            implausible: Some(String::new()),
            ..Default::default()
        },
        drives: vec![
            quartet_analysis::metrics::DriveMetrics {
                i2t_peak: Some(0.0),
                ..Default::default()
            };
            4
        ],
        ..Metrics::default()
    };
    for (v, source) in [
        (serde_json::to_value(identity), "identity"),
        (serde_json::to_value(template), "metrics"),
    ] {
        let mut found = Vec::new();
        leaves(
            &v.expect("plain data serializes"),
            &mut Vec::new(),
            &mut found,
        );
        out.extend(found.into_iter().map(|(path, leaf)| RunColumn {
            name: name_of(&path, leaf),
            path,
            leaf,
            source,
        }));
    }
    out
}

/// The runs table's schema, `schema_version` first (every column nullable: a number that is
/// not finite is written as null, as metrics.json writes it).
pub fn schema(columns: &[RunColumn]) -> SchemaRef {
    let mut fields = vec![Field::new("schema_version", DataType::UInt16, false)];
    fields.extend(
        columns
            .iter()
            .map(|c| Field::new(&c.name, c.data_type(), true)),
    );
    Arc::new(Schema::new(fields))
}

fn at<'a>(v: &'a Value, path: &[Seg]) -> Option<&'a Value> {
    path.iter().try_fold(v, |v, s| match s {
        Seg::Key(k) => v.get(k),
        Seg::Index(i) => v.get(i),
    })
}

/// Writes the one-row runs file of a recording at `path` (created exclusively).
pub fn write(path: &Path, identity: &RunIdentity, metrics: &Metrics) -> Result<(), TableError> {
    let cols = columns();
    let schema = schema(&cols);
    let values = [
        serde_json::to_value(identity).expect("plain data"),
        serde_json::to_value(metrics).expect("plain data"),
    ];
    let mut arrays: Vec<ArrayRef> = vec![Arc::new(arrow_array::UInt16Array::from(vec![
        SCHEMA_VERSION,
    ]))];
    for c in &cols {
        let v = at(&values[(c.source == "metrics") as usize], &c.path);
        let mut b = Builder::of(&c.data_type());
        match (&mut b, v) {
            (Builder::U64(b), Some(Value::Number(n))) => b.append_option(n.as_u64()),
            (Builder::I64(b), Some(Value::Number(n))) => b.append_option(n.as_i64()),
            (Builder::F64(b), Some(Value::Number(n))) => b.append_option(n.as_f64()),
            (Builder::Bool(b), Some(Value::Bool(x))) => b.append_value(*x),
            (Builder::Str(b), Some(Value::String(s))) if c.leaf == Leaf::Str => b.append_value(s),
            (Builder::Str(b), Some(v)) if c.leaf == Leaf::Json => b.append_value(v.to_string()),
            (Builder::U64(b), _) => b.append_null(),
            (Builder::I64(b), _) => b.append_null(),
            (Builder::F64(b), _) => b.append_null(),
            (Builder::Bool(b), _) => b.append_null(),
            (Builder::Str(b), _) => b.append_null(),
            (Builder::Bytes(b), _) => b.append_null(),
        }
        arrays.push(b.finish());
    }
    let batch = RecordBatch::try_new(schema.clone(), arrays)?;
    let file = quartet_files::create_new(path, "dataset file")
        .map_err(|e| TableError::File(e.to_string()))?;
    // Without the Arrow schema in the footer (base64 IPC of every field, half its size):
    // every reader rebuilds the same types from the Parquet schema, and a fleet's query
    // reads one footer per run.
    let opts = parquet::arrow::arrow_writer::ArrowWriterOptions::new()
        .with_properties(one_row_properties())
        .with_skip_arrow_metadata(true);
    let mut w = ArrowWriter::try_new_with_options(file, schema, opts)?;
    w.write(&batch)?;
    let file = w.into_inner()?;
    file.sync_all()
        .map_err(|e| TableError::File(format!("syncing the dataset file: {e}")))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_columns_are_metrics_json_flattened_once_each() {
        let cols = columns();
        let mut names: Vec<&str> = cols.iter().map(|c| c.name.as_str()).collect();
        let n = names.len();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), n, "a name twice");
        let get = |name: &str| {
            cols.iter()
                .find(|c| c.name == name)
                .unwrap_or_else(|| panic!("no column {name}"))
        };
        assert_eq!(get("run_id").source, "identity");
        assert_eq!(get("run_id").data_type(), DataType::Utf8);
        assert_eq!(get("derived").data_type(), DataType::Boolean);
        assert_eq!(get("tracking_x_mm_rms").key(), "tracking.x_mm.rms");
        assert_eq!(get("tracking_x_mm_rms").data_type(), DataType::Float64);
        assert_eq!(get("run_cycles").data_type(), DataType::UInt64);
        assert_eq!(get("timing_lateness_us_p99").data_type(), DataType::Float64);
        assert_eq!(get("daemon_summary_reason").data_type(), DataType::Utf8);
        assert_eq!(
            get("daemon_summary_crc_errors_4").key(),
            "daemon_summary.crc_errors[3]"
        );
        assert_eq!(get("drives_3_i2t_peak").data_type(), DataType::Float64);
        assert_eq!(get("drives_3_i2t_peak").key(), "drives[2].i2t_peak");
        assert_eq!(
            get("drives_4_hold_current_meas_a_rms").key(),
            "drives[3].hold_current_meas_a.rms"
        );
        assert_eq!(
            get("drives_1_feedback_missing_cycles").data_type(),
            DataType::UInt64
        );
        assert!(!names.contains(&"drives_json"));
        assert_eq!(get("bus_implausible").data_type(), DataType::Utf8);
        for left_out in [
            "run_identity_run_id",
            "truth",
            "daemon_summary_identity_run_id",
        ] {
            assert!(!names.contains(&left_out), "{left_out}");
        }
    }
}
