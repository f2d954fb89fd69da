//! The read records as table columns: one table of columns per kind ([`CYCLES`],
//! [`EVENTS`], [`FRAMES`]), each with its name (SI unit in the name), type, unit and
//! meaning, and how it is taken from the record. What `quartet export` writes as Parquet and
//! `docs/dataset.md` describes is this, in one place beside the records it reads.

use crate::read::{Cycle, Event, FrameRow, STATES};
use crate::Dir;

/// How a column's value is taken from a record of type `T`.
pub enum Get<T> {
    /// An unsigned integer.
    U64(fn(&T) -> u64),
    /// A signed integer.
    I64(fn(&T) -> i64),
    /// A double (NaN: not known, written as null).
    F64(fn(&T) -> f64),
    /// A flag.
    Bool(fn(&T) -> bool),
    /// Text.
    Str(for<'a> fn(&'a T) -> &'a str),
    /// Bytes.
    Bytes(for<'a> fn(&'a T) -> &'a [u8]),
}

/// One column.
pub struct Column<T> {
    /// Its name: lower case, the unit last (`x_ref_m`, `lateness_us`).
    pub name: &'static str,
    /// The unit, as the name ends (empty: none).
    pub unit: &'static str,
    /// What it holds.
    pub doc: &'static str,
    /// How it is taken.
    pub get: Get<T>,
}

impl<T> Get<T> {
    /// The type's name in the dataset's documentation.
    pub fn type_name(&self) -> &'static str {
        match self {
            Get::U64(_) => "uint64",
            Get::I64(_) => "int64",
            Get::F64(_) => "float64",
            Get::Bool(_) => "bool",
            Get::Str(_) => "string",
            Get::Bytes(_) => "binary",
        }
    }
}

macro_rules! col {
    ($name:literal, $unit:literal, $doc:literal, $kind:ident, $f:expr) => {
        Column {
            name: $name,
            unit: $unit,
            doc: $doc,
            get: Get::$kind($f),
        }
    };
}

fn state_name(c: &Cycle) -> &str {
    STATES.get(c.state as usize).copied().unwrap_or("unknown")
}

/// One row per control cycle.
pub const CYCLES: &[Column<Cycle>] = &[
    col!("k", "", "control cycle number", U64, |c| c.k),
    col!(
        "t_unix_ns",
        "ns",
        "log time of the cycle (CLOCK_REALTIME, ns since 1970)",
        U64,
        |c| c.log_time_ns
    ),
    col!("t_run_s", "s", "time since Running began", F64, |c| c
        .t_run_s),
    col!(
        "path_lag_s",
        "s",
        "how far the reference's path time lags the trajectory's (time scaling)",
        F64,
        |c| c.path_lag_s
    ),
    col!(
        "state",
        "",
        "the safety state: init, enabling, running, stopping, stopped, safe-stop",
        Str,
        state_name
    ),
    col!("x_ref_m", "m", "reference x", F64, |c| c.x_ref[0]),
    col!("y_ref_m", "m", "reference y", F64, |c| c.x_ref[1]),
    col!("psi_ref_rad", "rad", "reference ψ", F64, |c| c.x_ref[2]),
    col!("x_est_m", "m", "estimated x", F64, |c| c.x_est[0]),
    col!("y_est_m", "m", "estimated y", F64, |c| c.x_est[1]),
    col!("psi_est_rad", "rad", "estimated ψ", F64, |c| c.x_est[2]),
    col!(
        "e_x_m",
        "m",
        "tracking error x: reference − estimate",
        F64,
        |c| c.x_ref[0] - c.x_est[0]
    ),
    col!("e_y_m", "m", "tracking error y", F64, |c| c.x_ref[1]
        - c.x_est[1]),
    col!("e_psi_rad", "rad", "tracking error ψ", F64, |c| c.x_ref[2]
        - c.x_est[2]),
    col!(
        "u1_nm",
        "N m",
        "drive 1 torque commanded (at the joint)",
        F64,
        |c| c.u[0]
    ),
    col!("u2_nm", "N m", "drive 2 torque commanded", F64, |c| c.u[1]),
    col!("u3_nm", "N m", "drive 3 torque commanded", F64, |c| c.u[2]),
    col!("u4_nm", "N m", "drive 4 torque commanded", F64, |c| c.u[3]),
    col!("i_cmd1_a", "A", "drive 1 current commanded", F64, |c| c
        .i_cmd[0]),
    col!("i_cmd2_a", "A", "drive 2 current commanded", F64, |c| c
        .i_cmd[1]),
    col!("i_cmd3_a", "A", "drive 3 current commanded", F64, |c| c
        .i_cmd[2]),
    col!("i_cmd4_a", "A", "drive 4 current commanded", F64, |c| c
        .i_cmd[3]),
    col!(
        "i_meas1_a",
        "A",
        "drive 1 current measured (its feedback)",
        F64,
        |c| c.fb_current[0]
    ),
    col!("i_meas2_a", "A", "drive 2 current measured", F64, |c| c
        .fb_current[1]),
    col!("i_meas3_a", "A", "drive 3 current measured", F64, |c| c
        .fb_current[2]),
    col!("i_meas4_a", "A", "drive 4 current measured", F64, |c| c
        .fb_current[3]),
    col!(
        "fresh1",
        "",
        "drive 1's feedback answered the last command",
        Bool,
        |c| c.fb_fresh[0]
    ),
    col!(
        "fresh2",
        "",
        "drive 2's feedback answered the last command",
        Bool,
        |c| c.fb_fresh[1]
    ),
    col!(
        "fresh3",
        "",
        "drive 3's feedback answered the last command",
        Bool,
        |c| c.fb_fresh[2]
    ),
    col!(
        "fresh4",
        "",
        "drive 4's feedback answered the last command",
        Bool,
        |c| c.fb_fresh[3]
    ),
    col!(
        "counts1",
        "",
        "drive 1 encoder counts, unwrapped (4 × lines a motor revolution)",
        I64,
        |c| c.fb_counts[0]
    ),
    col!(
        "counts2",
        "",
        "drive 2 encoder counts, unwrapped",
        I64,
        |c| c.fb_counts[1]
    ),
    col!(
        "counts3",
        "",
        "drive 3 encoder counts, unwrapped",
        I64,
        |c| c.fb_counts[2]
    ),
    col!(
        "counts4",
        "",
        "drive 4 encoder counts, unwrapped",
        I64,
        |c| c.fb_counts[3]
    ),
    col!(
        "age1_us",
        "µs",
        "age of drive 1's feedback at the wake-up (null before the first)",
        F64,
        |c| c.age_us[0]
    ),
    col!("age2_us", "µs", "age of drive 2's feedback", F64, |c| c
        .age_us[1]),
    col!("age3_us", "µs", "age of drive 3's feedback", F64, |c| c
        .age_us[2]),
    col!("age4_us", "µs", "age of drive 4's feedback", F64, |c| c
        .age_us[3]),
    col!(
        "unproductive_norm_nm",
        "N m",
        "‖unproductive part of the sum channels‖ (the drives fighting)",
        F64,
        |c| c.unproductive_norm
    ),
    col!("gpc_cost", "", "the GPC criterion (0 for PSD)", F64, |c| c
        .cost),
    col!("lateness_us", "µs", "wake-up lateness", F64, |c| c
        .lateness_us),
    col!("compute_us", "µs", "wake-up to command sent", F64, |c| c
        .compute_us),
    col!("overrun", "", "the cycle overran its deadline", Bool, |c| c
        .overrun),
];

/// One row per lifecycle change or operator note (`/events`).
pub const EVENTS: &[Column<Event>] = &[
    col!("k", "", "the control cycle it happened in", U64, |e| e.k),
    col!(
        "from_state",
        "",
        "the state left (empty for a note)",
        Str,
        |e| e.from.as_str()
    ),
    col!(
        "to_state",
        "",
        "the state entered (empty for a note)",
        Str,
        |e| e.to.as_str()
    ),
    col!("message", "", "what happened and why", Str, |e| e
        .message
        .as_str()),
    col!("fault", "", "a fault (a safe-stop)", Bool, |e| e.fault),
];

fn dir_name(f: &FrameRow) -> &str {
    match f.dir {
        Dir::Rx => "rx",
        Dir::Tx => "tx",
    }
}

/// One row per CAN frame (only with `--frames`).
pub const FRAMES: &[Column<FrameRow>] = &[
    col!(
        "k",
        "",
        "the control cycle that took or sent it",
        U64,
        |f| f.k
    ),
    col!(
        "t_mono_ns",
        "ns",
        "its time (CLOCK_MONOTONIC of the run)",
        U64,
        |f| f.t_ns
    ),
    col!("dir", "", "rx (received) or tx (sent)", Str, dir_name),
    col!(
        "can_id",
        "",
        "the identifier (11 or 29 bits)",
        U64,
        |f| f.frame.id() as u64
    ),
    col!("extended", "", "a 29-bit identifier", Bool, |f| f
        .frame
        .is_extended()),
    col!("data", "", "the payload, 0 to 8 bytes", Bytes, |f| f
        .frame
        .data()),
];

#[cfg(test)]
mod tests {
    use super::*;

    fn check<T>(table: &[Column<T>]) {
        let mut names: Vec<&str> = table.iter().map(|c| c.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), table.len(), "a name twice");
        for c in table {
            assert!(
                c.name
                    .bytes()
                    .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_'),
                "{}",
                c.name
            );
            let suffix = match c.unit {
                "" => None,
                "N m" => Some("_nm"),
                "µs" => Some("_us"),
                u => Some(match u {
                    "m" => "_m",
                    "rad" => "_rad",
                    "s" => "_s",
                    "A" => "_a",
                    "ns" => "_ns",
                    other => panic!("unit {other} has no suffix"),
                }),
            };
            if let Some(s) = suffix {
                assert!(c.name.ends_with(s), "{} names its unit {}", c.name, c.unit);
            }
        }
    }

    #[test]
    fn every_column_names_its_unit_once() {
        check(CYCLES);
        check(EVENTS);
        check(FRAMES);
    }

    /// Every scalar of a cycle is a column: the cycle's fields (as Debug prints them) are
    /// the columns but the three errors, which are reference − estimate.
    #[test]
    fn every_field_of_a_cycle_is_a_column() {
        let text = format!("{:?}", Cycle::default());
        let scalars = text
            .split(|c: char| ",:[]{} ".contains(c))
            .filter(|t| matches!(*t, "0" | "0.0" | "false"))
            .count();
        let derived = ["e_x_m", "e_y_m", "e_psi_rad"];
        assert_eq!(scalars, CYCLES.len() - derived.len(), "{text}");
    }

    #[test]
    fn columns_take_what_the_record_holds() {
        let c = Cycle {
            k: 7,
            state: 2,
            x_ref: [0.25, 0.2, 1.5],
            x_est: [0.24, 0.2, 1.5],
            u: [0.1, 0.2, 0.3, 0.4],
            ..Cycle::default()
        };
        let get = |name: &str| CYCLES.iter().find(|col| col.name == name).unwrap();
        match (
            &get("e_x_m").get,
            &get("u3_nm").get,
            &get("state").get,
            &get("k").get,
        ) {
            (Get::F64(e), Get::F64(u), Get::Str(s), Get::U64(k)) => {
                assert_eq!(e(&c), 0.25 - 0.24);
                assert_eq!(u(&c), 0.3);
                assert_eq!(s(&c), "running");
                assert_eq!(k(&c), 7);
            }
            _ => panic!("types"),
        }
    }
}
