//! A query's rows for a terminal (an aligned table, numbers to 6 significant digits), as
//! CSV (RFC 4180) or as JSON lines (one object a row): the machine formats keep every
//! double to the bit (the shortest text that reads back the same).

use std::io::Write;

use datafusion::arrow::array::{Array, ArrayRef, AsArray};
use datafusion::arrow::datatypes::{DataType, Float64Type};
use datafusion::arrow::record_batch::RecordBatch;
use datafusion::arrow::util::display::{ArrayFormatter, FormatOptions};

/// How rows are written.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Format {
    /// An aligned table.
    Table,
    /// CSV with a header.
    Csv,
    /// A JSON object a line.
    Json,
}

/// One value as text: `None` for a null; doubles as the shortest text that reads back the
/// same (`table`: to 6 significant digits); `quoted`: a string for JSON.
fn cell(a: &ArrayRef, i: usize, table: bool) -> (Option<String>, bool) {
    if a.is_null(i) {
        return (None, false);
    }
    match a.data_type() {
        DataType::Float64 => {
            let x = a.as_primitive::<Float64Type>().value(i);
            if !x.is_finite() {
                return (None, false);
            }
            (Some(if table { sig6(x) } else { format!("{x:?}") }), false)
        }
        DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View => {
            let f = ArrayFormatter::try_new(a.as_ref(), &FormatOptions::default());
            (f.ok().map(|f| f.value(i).to_string()), true)
        }
        t => {
            let f = ArrayFormatter::try_new(a.as_ref(), &FormatOptions::default());
            let quoted = !(t.is_numeric() || *t == DataType::Boolean);
            (f.ok().map(|f| f.value(i).to_string()), quoted)
        }
    }
}

/// `x` to 6 significant digits, without an exponent between 1e-4 and 1e9.
pub fn sig6(x: f64) -> String {
    if x == 0.0 {
        return "0".into();
    }
    let mag = x.abs().log10().floor() as i32;
    if !(-4..9).contains(&mag) {
        return format!("{x:.5e}");
    }
    let decimals = (5 - mag).max(0) as usize;
    let s = format!("{x:.decimals$}");
    match s.contains('.') {
        true => s.trim_end_matches('0').trim_end_matches('.').to_string(),
        false => s,
    }
}

fn csv_field(s: &str) -> String {
    match s.contains([',', '"', '\n', '\r']) {
        true => format!("\"{}\"", s.replace('"', "\"\"")),
        false => s.to_string(),
    }
}

fn json_string(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

/// Writes the rows of `batches` to `out` in `format`; a table shows at most `limit` rows
/// (0: all) and says how many it left out. Returns the rows written.
pub fn write_rows(
    out: &mut dyn Write,
    batches: &[RecordBatch],
    format: Format,
    limit: usize,
) -> std::io::Result<usize> {
    let Some(first) = batches.first() else {
        if format == Format::Table {
            writeln!(out, "(no rows)")?;
        }
        return Ok(0);
    };
    let names: Vec<String> = first
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    let total: usize = batches.iter().map(|b| b.num_rows()).sum();
    match format {
        Format::Table => {
            let shown = if limit == 0 { total } else { total.min(limit) };
            let mut rows: Vec<Vec<(String, bool)>> = Vec::with_capacity(shown);
            'outer: for b in batches {
                for i in 0..b.num_rows() {
                    if rows.len() == shown {
                        break 'outer;
                    }
                    rows.push(
                        b.columns()
                            .iter()
                            .map(|a| {
                                let (v, quoted) = cell(a, i, true);
                                (v.unwrap_or_else(|| "—".into()), quoted)
                            })
                            .collect(),
                    );
                }
            }
            let widths: Vec<usize> = (0..names.len())
                .map(|c| {
                    rows.iter()
                        .map(|r| r[c].0.chars().count())
                        .chain([names[c].chars().count()])
                        .max()
                        .unwrap_or(0)
                })
                .collect();
            let line = |cells: Vec<(String, bool)>| {
                cells
                    .iter()
                    .zip(&widths)
                    .map(|((s, text), w)| match text {
                        true => format!("{s:<w$}"),
                        false => format!("{s:>w$}"),
                    })
                    .collect::<Vec<_>>()
                    .join("  ")
                    .trim_end()
                    .to_string()
            };
            writeln!(
                out,
                "{}",
                line(names.iter().map(|n| (n.clone(), true)).collect())
            )?;
            for r in rows {
                writeln!(out, "{}", line(r))?;
            }
            if shown < total {
                writeln!(
                    out,
                    "({} more rows: --limit 0 shows all, --csv or --json writes them)",
                    total - shown
                )?;
            }
            Ok(shown)
        }
        Format::Csv | Format::Json => {
            if format == Format::Csv {
                let header: Vec<String> = names.iter().map(|n| csv_field(n)).collect();
                writeln!(out, "{}", header.join(","))?;
            }
            for b in batches {
                write_batch(out, b, &names, format)?;
            }
            Ok(total)
        }
    }
}

/// One batch's rows as CSV (no header) or JSON lines.
pub fn write_batch(
    out: &mut dyn Write,
    b: &RecordBatch,
    names: &[String],
    format: Format,
) -> std::io::Result<()> {
    for i in 0..b.num_rows() {
        let cells: Vec<(Option<String>, bool)> =
            b.columns().iter().map(|a| cell(a, i, false)).collect();
        match format {
            Format::Csv => {
                let row: Vec<String> = cells
                    .into_iter()
                    .map(|(v, _)| v.map_or(String::new(), |v| csv_field(&v)))
                    .collect();
                writeln!(out, "{}", row.join(","))?;
            }
            _ => {
                let row: Vec<String> = names
                    .iter()
                    .zip(cells)
                    .map(|(n, (v, quoted))| {
                        let v = match (v, quoted) {
                            (None, _) => "null".to_string(),
                            (Some(v), true) => json_string(&v),
                            (Some(v), false) => v,
                        };
                        format!("{}:{v}", json_string(n))
                    })
                    .collect();
                writeln!(out, "{{{}}}", row.join(","))?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn six_significant_digits() {
        assert_eq!(sig6(0.045312345), "0.0453123");
        assert_eq!(sig6(1234.5678), "1234.57");
        assert_eq!(sig6(2.0), "2");
        assert_eq!(sig6(-0.5), "-0.5");
        assert_eq!(sig6(1e-7), "1.00000e-7");
        assert_eq!(sig6(0.0), "0");
    }
}
