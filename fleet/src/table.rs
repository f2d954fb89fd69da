//! A table of [`Column`]s written as one Parquet file (zstd, row groups of
//! [`ROW_GROUP_ROWS`]), row by row, memory bounded by one batch and one row group: the
//! Arrow schema comes from the column table, plus the dataset's `schema_version`.

use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{
    BinaryBuilder, BooleanBuilder, Float64Builder, Int64Builder, StringBuilder, UInt16Builder,
    UInt64Builder,
};
use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::properties::WriterProperties;
use parquet::schema::types::ColumnPath;
use quartet_record::columns::{Column, Get};

/// The dataset's layout version, in every table's `schema_version` column.
/// 1: the first; 2 (2026-12-24): `runs` has the drives one column per drive and key
/// (`drives_3_i2t_peak`, was the JSON text `drives_json`) and the campaign columns.
pub const SCHEMA_VERSION: u16 = 2;

/// Rows a batch holds before it goes to the writer.
pub const BATCH_ROWS: usize = 8192;

/// Rows of a row group (what a reader skips or reads at once).
pub const ROW_GROUP_ROWS: usize = 65_536;

/// The Arrow type of a column.
pub fn arrow_type<T>(g: &Get<T>) -> DataType {
    match g {
        Get::U64(_) => DataType::UInt64,
        Get::I64(_) => DataType::Int64,
        Get::F64(_) => DataType::Float64,
        Get::Bool(_) => DataType::Boolean,
        Get::Str(_) => DataType::Utf8,
        Get::Bytes(_) => DataType::Binary,
    }
}

/// The writer's properties for `schema`: zstd level 3, row groups of [`ROW_GROUP_ROWS`];
/// doubles byte-stream-split (their bytes of like weight together: the recording's
/// single-precision poses and 16-bit torques leave whole bytes zero) and integers
/// delta-coded (cycle numbers and times rise steadily), neither dictionary-coded.
pub fn properties(schema: &Schema) -> WriterProperties {
    let mut b = WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(3).expect("a zstd level"),
        ))
        .set_max_row_group_size(ROW_GROUP_ROWS)
        .set_created_by(format!("quartet-fleet {}", env!("CARGO_PKG_VERSION")));
    for f in schema.fields() {
        let path = ColumnPath::from(f.name().as_str());
        let encoding = match f.data_type() {
            DataType::Float64 => Encoding::BYTE_STREAM_SPLIT,
            DataType::UInt64 | DataType::Int64 => Encoding::DELTA_BINARY_PACKED,
            _ => continue,
        };
        b = b
            .set_column_dictionary_enabled(path.clone(), false)
            .set_column_encoding(path, encoding);
    }
    b.build()
}

/// A builder of one column's batch.
pub enum Builder {
    /// uint64.
    U64(UInt64Builder),
    /// int64.
    I64(Int64Builder),
    /// float64 (NaN as null).
    F64(Float64Builder),
    /// bool.
    Bool(BooleanBuilder),
    /// string.
    Str(StringBuilder),
    /// binary.
    Bytes(BinaryBuilder),
}

impl Builder {
    /// An empty builder for `ty`.
    pub fn of(ty: &DataType) -> Builder {
        match ty {
            DataType::UInt64 => Builder::U64(UInt64Builder::with_capacity(BATCH_ROWS)),
            DataType::Int64 => Builder::I64(Int64Builder::with_capacity(BATCH_ROWS)),
            DataType::Float64 => Builder::F64(Float64Builder::with_capacity(BATCH_ROWS)),
            DataType::Boolean => Builder::Bool(BooleanBuilder::with_capacity(BATCH_ROWS)),
            DataType::Binary => Builder::Bytes(BinaryBuilder::new()),
            _ => Builder::Str(StringBuilder::new()),
        }
    }

    /// The batch so far, the builder emptied.
    pub fn finish(&mut self) -> ArrayRef {
        match self {
            Builder::U64(b) => Arc::new(b.finish()),
            Builder::I64(b) => Arc::new(b.finish()),
            Builder::F64(b) => Arc::new(b.finish()),
            Builder::Bool(b) => Arc::new(b.finish()),
            Builder::Str(b) => Arc::new(b.finish()),
            Builder::Bytes(b) => Arc::new(b.finish()),
        }
    }
}

/// Why a table could not be written.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// Creating or writing the file.
    #[error("{0}")]
    File(String),
    /// Arrow or Parquet refused.
    #[error("parquet: {0}")]
    Parquet(#[from] parquet::errors::ParquetError),
    /// Arrow refused a batch.
    #[error("arrow: {0}")]
    Arrow(#[from] arrow_schema::ArrowError),
}

/// One Parquet file of rows of `T`.
pub struct TableWriter<T: 'static> {
    columns: &'static [Column<T>],
    schema: SchemaRef,
    builders: Vec<Builder>,
    version: UInt16Builder,
    rows_in_batch: usize,
    rows: u64,
    writer: ArrowWriter<File>,
}

/// The schema of a column table, `schema_version` first.
pub fn schema_of<T>(columns: &[Column<T>]) -> SchemaRef {
    let mut fields = vec![Field::new("schema_version", DataType::UInt16, false)];
    fields.extend(columns.iter().map(|c| {
        let nullable = matches!(c.get, Get::F64(_));
        Field::new(c.name, arrow_type(&c.get), nullable)
    }));
    Arc::new(Schema::new(fields))
}

impl<T: 'static> TableWriter<T> {
    /// A new file at `path` (created exclusively: never over another).
    pub fn create(path: &Path, columns: &'static [Column<T>]) -> Result<Self, TableError> {
        let file = quartet_files::create_new(path, "dataset file")
            .map_err(|e| TableError::File(e.to_string()))?;
        let schema = schema_of(columns);
        let writer = ArrowWriter::try_new(file, schema.clone(), Some(properties(&schema)))?;
        Ok(TableWriter {
            columns,
            builders: schema.fields()[1..]
                .iter()
                .map(|f| Builder::of(f.data_type()))
                .collect(),
            schema,
            version: UInt16Builder::with_capacity(BATCH_ROWS),
            rows_in_batch: 0,
            rows: 0,
            writer,
        })
    }

    /// One row.
    pub fn push(&mut self, row: &T) -> Result<(), TableError> {
        for (c, b) in self.columns.iter().zip(&mut self.builders) {
            match (&c.get, b) {
                (Get::U64(f), Builder::U64(b)) => b.append_value(f(row)),
                (Get::I64(f), Builder::I64(b)) => b.append_value(f(row)),
                (Get::F64(f), Builder::F64(b)) => {
                    let v = f(row);
                    b.append_option((!v.is_nan()).then_some(v))
                }
                (Get::Bool(f), Builder::Bool(b)) => b.append_value(f(row)),
                (Get::Str(f), Builder::Str(b)) => b.append_value(f(row)),
                (Get::Bytes(f), Builder::Bytes(b)) => b.append_value(f(row)),
                _ => unreachable!("builders are made from the columns' types"),
            }
        }
        self.version.append_value(SCHEMA_VERSION);
        self.rows_in_batch += 1;
        self.rows += 1;
        if self.rows_in_batch == BATCH_ROWS {
            self.flush_batch()?;
        }
        Ok(())
    }

    fn flush_batch(&mut self) -> Result<(), TableError> {
        if self.rows_in_batch == 0 {
            return Ok(());
        }
        let mut arrays: Vec<ArrayRef> = vec![Arc::new(self.version.finish())];
        arrays.extend(self.builders.iter_mut().map(Builder::finish));
        let batch = RecordBatch::try_new(self.schema.clone(), arrays)?;
        self.writer.write(&batch)?;
        self.rows_in_batch = 0;
        Ok(())
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The last batch written and the file closed and synced to the disk; its rows.
    pub fn finish(mut self) -> Result<u64, TableError> {
        self.flush_batch()?;
        let file = self.writer.into_inner()?;
        file.sync_all()
            .map_err(|e| TableError::File(format!("syncing the dataset file: {e}")))?;
        Ok(self.rows)
    }
}
