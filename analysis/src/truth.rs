//! The plant simulator's ground-truth log (`quartet-plantsim --truth F`, CSV): the drives'
//! state timeline and, for every drive that left `Enabled`, how long its true current took
//! to reach zero (|i| < 10 mA) — the fault-injection summary.

use std::path::Path;

use serde::Serialize;

/// A drive changed state.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DriveTransition {
    /// Simulated time (s).
    pub t_s: f64,
    /// Drive 1..4.
    pub drive: u8,
    /// The drive state left (`Disabled`, `Enabled`, `Fault`).
    pub from: String,
    /// The drive state entered.
    pub to: String,
    /// Until the true current was below 10 mA after leaving `Enabled` (ms); None if it
    /// never was before the log ended, or the transition did not leave `Enabled`.
    pub current_zero_after_ms: Option<f64>,
    /// Since the drive's last valid command (ms), when the log has the `cmdN_s` columns: a
    /// watchdog trip shows its reaction time here.
    pub since_last_command_ms: Option<f64>,
}

/// What the truth log shows.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TruthSummary {
    /// Samples.
    pub samples: u64,
    /// Simulated time covered (s).
    pub duration_s: f64,
    /// Largest true |current| per drive (A).
    pub max_abs_current_a: [f64; 4],
    /// Every state change.
    pub transitions: Vec<DriveTransition>,
}

/// One sample: time, true currents, drive states, last valid command times.
struct Row {
    t: f64,
    i: [f64; 4],
    state: [String; 4],
    cmd: [f64; 4],
}

/// Why a truth log cannot be summarised.
#[derive(Debug, thiserror::Error)]
pub enum TruthError {
    /// The file cannot be read.
    #[error("cannot read truth log {}: {cause}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What the OS said.
        cause: std::io::Error,
    },
    /// Its text is not a truth log.
    #[error("truth log {}: {why}", path.display())]
    Invalid {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong, and where.
        why: BadTruth,
    },
}

/// What is wrong with a truth log's text.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum BadTruth {
    /// No header line.
    #[error("empty")]
    Empty,
    /// A column the summary needs.
    #[error("no column {0}")]
    NoColumn(String),
    /// A line of the wrong width (not the last, which a kill may cut).
    #[error("line {line}: {fields} fields, expected {expected}")]
    Width {
        /// Line number (1: the header).
        line: usize,
        /// Fields found.
        fields: usize,
        /// The header's.
        expected: usize,
    },
    /// A field that should be a number.
    #[error("line {line}: {text:?} is not a number")]
    NotANumber {
        /// Line number.
        line: usize,
        /// The field.
        text: String,
    },
}

/// Reads and summarises a truth log.
pub fn summarise(path: &Path) -> Result<TruthSummary, TruthError> {
    let text = std::fs::read_to_string(path).map_err(|cause| TruthError::Io {
        path: path.to_path_buf(),
        cause,
    })?;
    summarise_text(&text).map_err(|why| TruthError::Invalid {
        path: path.to_path_buf(),
        why,
    })
}

/// Summarises CSV text.
pub fn summarise_text(text: &str) -> Result<TruthSummary, BadTruth> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or(BadTruth::Empty)?.split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| BadTruth::NoColumn(name.to_string()))
    };
    let t_col = col("t_s")?;
    let i_cols = [col("i1_a")?, col("i2_a")?, col("i3_a")?, col("i4_a")?];
    let s_cols = [
        col("state1")?,
        col("state2")?,
        col("state3")?,
        col("state4")?,
    ];
    let c_cols: Vec<Option<usize>> = (1..=4).map(|i| col(&format!("cmd{i}_s")).ok()).collect();
    let mut rows: Vec<Row> = Vec::new();
    for (n, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            // A log cut off by a kill ends in a partial line: keep what is whole.
            if n > 0 && line == text.lines().last().unwrap_or("") {
                break;
            }
            return Err(BadTruth::Width {
                line: n + 2,
                fields: f.len(),
                expected: header.len(),
            });
        }
        let num = |c: usize| {
            f[c].parse::<f64>().map_err(|_| BadTruth::NotANumber {
                line: n + 2,
                text: f[c].to_string(),
            })
        };
        rows.push(Row {
            t: num(t_col)?,
            i: [
                num(i_cols[0])?,
                num(i_cols[1])?,
                num(i_cols[2])?,
                num(i_cols[3])?,
            ],
            state: s_cols.map(|c| f[c].to_string()),
            cmd: std::array::from_fn(|d| {
                c_cols[d]
                    .and_then(|c| f[c].parse().ok())
                    .unwrap_or(f64::NAN)
            }),
        });
    }
    let mut s = TruthSummary {
        samples: rows.len() as u64,
        duration_s: match (rows.first(), rows.last()) {
            (Some(a), Some(b)) => b.t - a.t,
            _ => 0.0,
        },
        ..TruthSummary::default()
    };
    for (j, r) in rows.iter().enumerate() {
        for d in 0..4 {
            s.max_abs_current_a[d] = s.max_abs_current_a[d].max(r.i[d].abs());
            if j == 0 || rows[j - 1].state[d] == r.state[d] {
                continue;
            }
            let from = rows[j - 1].state[d].clone();
            let zero = if from == "Enabled" {
                rows[j..]
                    .iter()
                    .find(|q| q.i[d].abs() < 0.01)
                    .map(|q| (q.t - r.t) * 1e3)
            } else {
                None
            };
            s.transitions.push(DriveTransition {
                t_s: r.t,
                drive: d as u8 + 1,
                from,
                to: r.state[d].clone(),
                current_zero_after_ms: zero,
                since_last_command_ms: Some((r.t - r.cmd[d]) * 1e3).filter(|v| v.is_finite()),
            });
        }
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transitions_and_time_to_zero_current() {
        let mut t = String::from("t_s,x_m,y_m,psi_rad,q1_1_rad,q1_2_rad,q1_3_rad,q1_4_rad,i1_a,i2_a,i3_a,i4_a,sp1_a,sp2_a,sp3_a,sp4_a,state1,state2,state3,state4,cmd1_s,cmd2_s,cmd3_s,cmd4_s\n");
        for k in 0..10 {
            let ts = k as f64 * 0.001;
            let (st, i) = if k < 4 {
                ("Enabled", 1.0)
            } else {
                ("Fault", if k < 7 { 0.5 } else { 0.0 })
            };
            t += &format!(
                "{ts},0,0,0,0,0,0,0,{i},0,0,0,0,0,0,0,{st},Enabled,Enabled,Enabled,0.0005,0,0,0\n"
            );
        }
        t += "0.0100,0,0"; // cut off by a kill
        let s = summarise_text(&t).unwrap();
        assert_eq!(s.samples, 10);
        assert_eq!(s.transitions.len(), 1);
        let tr = &s.transitions[0];
        assert_eq!(
            (tr.drive, tr.from.as_str(), tr.to.as_str()),
            (1, "Enabled", "Fault")
        );
        assert!((tr.t_s - 0.004).abs() < 1e-12);
        assert!((tr.current_zero_after_ms.unwrap() - 3.0).abs() < 1e-9);
        assert!((tr.since_last_command_ms.unwrap() - 3.5).abs() < 1e-9);
        assert_eq!(s.max_abs_current_a, [1.0, 0.0, 0.0, 0.0]);
        assert!(summarise_text("t_s,x\n1,2\n")
            .unwrap_err()
            .to_string()
            .contains("no column i1_a"));
    }
}
