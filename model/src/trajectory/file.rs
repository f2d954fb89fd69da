//! Trajectory files, in the units an operator writes (s, mm, degrees):
//!
//! - **TOML waypoints** (`.toml`), joined by the rest-to-rest motion law of Fig. 7:
//!   ```toml
//!   [[waypoint]]
//!   t_s = 0.5
//!   x_mm = 200.0
//!   y_mm = 200.0
//!   psi_deg = 80.0
//!   ```
//! - **CSV samples** (`.csv`) at any rate, joined by a cubic Hermite curve: a header line
//!   `t_s,x_mm,y_mm,psi_deg`, then one sample per line; `#` starts a comment line.
//!
//! Both hold at the first point before it and at the last after it. A CSV file is at most
//! [`MAX_FILE_BYTES`] and [`MAX_POINTS`] points, a waypoint file [`MAX_WAYPOINT_BYTES`]
//! (parsing TOML takes some forty times its text in memory); only a regular file is read.
//! Every error names the line or the waypoint.

use std::path::Path;

use serde::Deserialize;

use super::{Trajectory, TrajectoryError};
use crate::kinematics::Pose;

/// The largest trajectory file read (bytes): an hour of CSV samples at 1 kHz.
pub const MAX_FILE_BYTES: u64 = 64 << 20;
/// The largest waypoint file (bytes): some 15 000 waypoints. Waypoints are sparse by
/// nature; a dense motion is a CSV.
pub const MAX_WAYPOINT_BYTES: u64 = 1 << 20;
/// The most points a trajectory file may hold: an hour of samples at 1 kHz.
pub const MAX_POINTS: usize = 3_600_000;
/// The CSV header, naming the columns and their units.
pub const CSV_HEADER: &str = "t_s,x_mm,y_mm,psi_deg";

/// The two kinds of file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// TOML `[[waypoint]]` tables.
    Waypoints,
    /// CSV samples.
    Samples,
}

impl Format {
    /// The format a file name's extension says.
    pub fn of(path: &Path) -> Option<Format> {
        match path.extension()?.to_str()? {
            "toml" => Some(Format::Waypoints),
            "csv" => Some(Format::Samples),
            _ => None,
        }
    }

    /// The name a recording keeps it under.
    pub fn name(self) -> &'static str {
        match self {
            Format::Waypoints => "toml",
            Format::Samples => "csv",
        }
    }

    /// The format of a recorded name.
    pub fn named(name: &str) -> Option<Format> {
        [Format::Waypoints, Format::Samples]
            .into_iter()
            .find(|f| f.name() == name)
    }
}

/// Why a trajectory file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// Not readable, not a regular file, too large.
    #[error(transparent)]
    File(#[from] quartet_files::FileError),
    /// Neither `.toml` nor `.csv`.
    #[error("{path}: a trajectory file is .toml (waypoints) or .csv (samples)")]
    UnknownFormat {
        /// The file.
        path: String,
    },
    /// Its content: the message names the line or the waypoint.
    #[error("{path}: {why}")]
    Content {
        /// The file.
        path: String,
        /// What is wrong where.
        why: String,
    },
}

/// The largest file of a format (bytes).
pub fn max_bytes(format: Format) -> u64 {
    match format {
        Format::Waypoints => MAX_WAYPOINT_BYTES,
        Format::Samples => MAX_FILE_BYTES,
    }
}

/// Reads a trajectory file; returns the trajectory, its format and its text (which a
/// recording keeps, so that a replay follows the same motion).
pub fn read(path: &Path) -> Result<(Trajectory, Format, String), FileError> {
    let name = path.display().to_string();
    let format = Format::of(path).ok_or_else(|| FileError::UnknownFormat { path: name.clone() })?;
    let text = quartet_files::read_text(path, max_bytes(format), "trajectory file")?;
    let traj = parse(format, &text).map_err(|why| FileError::Content { path: name, why })?;
    Ok((traj, format, text))
}

/// Parses the text of a trajectory file.
pub fn parse(format: Format, text: &str) -> Result<Trajectory, String> {
    if text.len() as u64 > max_bytes(format) {
        return Err(format!(
            "{} bytes, more than the {} a .{} trajectory may have",
            text.len(),
            max_bytes(format),
            format.name()
        ));
    }
    match format {
        Format::Waypoints => parse_waypoints(text),
        Format::Samples => parse_samples(text),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WaypointFile {
    #[serde(default)]
    waypoint: Vec<Waypoint>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Waypoint {
    t_s: f64,
    x_mm: f64,
    y_mm: f64,
    psi_deg: f64,
}

/// The text of a waypoint file (`.toml`) through `points` (s, pose in m and rad), in the
/// file's units; [`parse`] reads it back to the same points within a rounding of the unit
/// change.
pub fn waypoints_toml(points: &[(f64, Pose)]) -> String {
    points
        .iter()
        .map(|(t, x)| {
            format!(
                "[[waypoint]]\nt_s = {t}\nx_mm = {}\ny_mm = {}\npsi_deg = {}\n",
                x.x * 1e3,
                x.y * 1e3,
                x.z.to_degrees()
            )
        })
        .collect()
}

fn pose(x_mm: f64, y_mm: f64, psi_deg: f64) -> Pose {
    Pose::new(x_mm * 1e-3, y_mm * 1e-3, psi_deg.to_radians())
}

/// The message of a trajectory error, `what` naming its points (waypoint or line numbers).
fn describe(e: TrajectoryError, what: impl Fn(usize) -> String) -> String {
    match e {
        TrajectoryError::NotIncreasing { index, time_s } => {
            format!(
                "{}: t_s = {time_s} is not after the one before it",
                what(index)
            )
        }
        TrajectoryError::BadStart { time_s } => {
            format!("{}: t_s = {time_s}: times start at 0 or later", what(0))
        }
        e => e.to_string(),
    }
}

fn parse_waypoints(text: &str) -> Result<Trajectory, String> {
    let file: WaypointFile =
        toml::from_str(text).map_err(|e| crate::description::toml_error_line(&e.to_string()))?;
    if file.waypoint.len() > MAX_POINTS {
        return Err(format!("more than {MAX_POINTS} waypoints"));
    }
    let mut points = Vec::with_capacity(file.waypoint.len());
    for (i, w) in file.waypoint.iter().enumerate() {
        for (key, v) in [
            ("t_s", w.t_s),
            ("x_mm", w.x_mm),
            ("y_mm", w.y_mm),
            ("psi_deg", w.psi_deg),
        ] {
            if !v.is_finite() {
                return Err(format!(
                    "waypoint {}: {key} = {v} is not a finite number",
                    i + 1
                ));
            }
        }
        points.push((w.t_s, pose(w.x_mm, w.y_mm, w.psi_deg)));
    }
    if points.is_empty() {
        return Err("no [[waypoint]] table: a trajectory needs at least one".into());
    }
    Trajectory::new(points).map_err(|e| describe(e, |i| format!("waypoint {}", i + 1)))
}

fn parse_samples(text: &str) -> Result<Trajectory, String> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    // Errors name lines and columns, never quote the text: a file sent over the operator
    // socket may be anything, and its refusal goes into the recording.
    let (n, header): (usize, Vec<&str>) = match lines.next() {
        Some((n, l)) => (n, l.split(',').map(str::trim).collect()),
        None => return Err(format!("empty: the first line is the header {CSV_HEADER}")),
    };
    if header.join(",") != CSV_HEADER {
        return Err(format!(
            "line {n} is not the header; it must be {CSV_HEADER} (time in s, positions in mm, ψ in degrees)"
        ));
    }
    let mut points = Vec::new();
    let mut line_of = Vec::new();
    for (n, l) in lines {
        if points.len() == MAX_POINTS {
            return Err(format!("line {n}: more than {MAX_POINTS} samples"));
        }
        let v: Vec<f64> = l
            .split(',')
            .enumerate()
            .map(|(c, f)| {
                f.trim().parse::<f64>().map_err(|e| {
                    let key = CSV_HEADER.split(',').nth(c).unwrap_or("beyond the header");
                    format!(
                        "line {n}, column {} ({key}): {e} (expected {CSV_HEADER})",
                        c + 1
                    )
                })
            })
            .collect::<Result<_, _>>()?;
        if v.len() != 4 {
            return Err(format!(
                "line {n}: {} values, expected 4 ({CSV_HEADER})",
                v.len()
            ));
        }
        if let Some(bad) = v.iter().position(|x| !x.is_finite()) {
            let key = CSV_HEADER.split(',').nth(bad).unwrap_or("value");
            return Err(format!(
                "line {n}: {key} = {} is not a finite number",
                v[bad]
            ));
        }
        points.push((v[0], pose(v[1], v[2], v[3])));
        line_of.push(n);
    }
    if points.len() < 2 {
        return Err(format!(
            "{} sample(s): a sampled trajectory needs at least 2",
            points.len()
        ));
    }
    Trajectory::through_samples(points).map_err(|e| describe(e, |i| format!("line {}", line_of[i])))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn a_waypoint_file_written_reads_back_to_its_points() {
        let fig7 = Trajectory::fig7_faster(1.5);
        let text = waypoints_toml(fig7.waypoints());
        assert_eq!(text.matches("[[waypoint]]").count(), 5);
        let back = parse(Format::Waypoints, &text).unwrap();
        assert_eq!(back.waypoints().len(), 5);
        for ((t, x), (u, y)) in back.waypoints().iter().zip(fig7.waypoints()) {
            assert_eq!(t, u);
            assert!((x - y).norm() < 1e-15, "{x} against {y}");
        }
    }

    #[test]
    fn waypoints_in_mm_and_degrees_make_the_fig7_trajectory() {
        let text = "[[waypoint]]\nt_s = 0.5\nx_mm = 200\ny_mm = 200\npsi_deg = 80\n\
                    [[waypoint]]\nt_s = 1.5\nx_mm = 300\ny_mm = 210\npsi_deg = 95\n\
                    [[waypoint]]\nt_s = 2.5\nx_mm = 300\ny_mm = 300\npsi_deg = 100\n\
                    [[waypoint]]\nt_s = 3.5\nx_mm = 210\ny_mm = 300\npsi_deg = 85\n\
                    [[waypoint]]\nt_s = 4.5\nx_mm = 250\ny_mm = 250\npsi_deg = 90\n";
        let t = parse(Format::Waypoints, text).unwrap();
        let fig7 = Trajectory::fig7();
        for k in 0..5000 {
            let (a, b) = (t.sample(k as f64 * 1e-3), fig7.sample(k as f64 * 1e-3));
            assert!((a.x - b.x).norm() < 1e-15, "t = {k} ms");
            assert!((a.xdot - b.xdot).norm() < 1e-12);
        }
    }

    #[test]
    fn samples_are_passed_through_with_continuous_velocity_and_rest_at_the_ends() {
        // ψ = 90° + 10° sin(2π t) sampled every 10 ms for a second, x and y a line.
        let mut text = String::from("# a test\nt_s, x_mm, y_mm, psi_deg\n");
        for k in 0..=100 {
            let t = k as f64 * 0.01;
            let psi = 90.0 + 10.0 * (2.0 * std::f64::consts::PI * t).sin();
            text += &format!("{t},{},{},{psi}\n", 200.0 + 50.0 * t, 250.0);
        }
        let tr = parse(Format::Samples, &text).unwrap();
        // Through every sample exactly.
        for k in 0..=100 {
            let t = k as f64 * 0.01;
            let want = 90.0 + 10.0 * (2.0 * std::f64::consts::PI * t).sin();
            let got = tr.sample(t).x;
            assert!((got.z.to_degrees() - want).abs() < 1e-9, "t = {t}");
            assert!((got.x - (0.2 + 0.05 * t)).abs() < 1e-12);
        }
        // Between samples, close to the curve (h = 10 ms: the cubic's error is O(h³)).
        let mid = tr.sample(0.125);
        let want = 90.0 + 10.0 * (2.0 * std::f64::consts::PI * 0.125).sin();
        assert!(
            (mid.x.z.to_degrees() - want).abs() < 2e-3,
            "{}",
            mid.x.z.to_degrees()
        );
        // The velocity inside is the derivative's (3-point, O(h²)), continuous at samples.
        let v = tr.sample(0.5).xdot;
        assert!((v.x - 0.05).abs() < 1e-9);
        let dpsi = -20.0 * std::f64::consts::PI; // dψ/dt at 0.5 s (deg/s)
        assert!(
            (v.z.to_degrees() - dpsi).abs() < 0.1,
            "{}",
            v.z.to_degrees()
        );
        for k in 1..100 {
            let t = k as f64 * 0.01;
            let (a, b) = (tr.sample(t - 1e-9), tr.sample(t + 1e-9));
            assert!((a.xdot - b.xdot).norm() < 1e-6, "velocity jump at {t}");
        }
        // At rest at both ends, and held after the last sample.
        assert_eq!(tr.sample(0.0).xdot, Vector3::zeros());
        assert_eq!(tr.sample(1.0).xdot.norm(), 0.0);
        assert_eq!(tr.sample(7.0).x, tr.sample(1.0).x);
    }

    #[test]
    fn bad_files_name_the_line_or_the_waypoint() {
        let cases: [(Format, &str, &str); 10] = [
            (Format::Samples, "", "empty: the first line is the header t_s,x_mm,y_mm,psi_deg"),
            (
                Format::Samples,
                "t,x,y,psi\n0,1,2,3\n",
                "line 1 is not the header; it must be t_s,x_mm,y_mm,psi_deg (time in s, positions in mm, ψ in degrees)",
            ),
            (
                Format::Samples,
                "t_s,x_mm,y_mm,psi_deg\n0,200,200,90\n0.1,200,oops,90\n",
                "line 3, column 3 (y_mm): invalid float literal (expected t_s,x_mm,y_mm,psi_deg)",
            ),
            (
                Format::Samples,
                "t_s,x_mm,y_mm,psi_deg\n0,200,200,90\n0.1,200,200\n",
                "line 3: 3 values, expected 4 (t_s,x_mm,y_mm,psi_deg)",
            ),
            (
                Format::Samples,
                "t_s,x_mm,y_mm,psi_deg\n0,200,200,90\n\n# pause\n0,210,200,90\n",
                "line 5: t_s = 0 is not after the one before it",
            ),
            (
                Format::Samples,
                "t_s,x_mm,y_mm,psi_deg\n0,200,inf,90\n",
                "line 2: y_mm = inf is not a finite number",
            ),
            (
                Format::Samples,
                "t_s,x_mm,y_mm,psi_deg\n0,200,200,90\n",
                "1 sample(s): a sampled trajectory needs at least 2",
            ),
            (
                Format::Waypoints,
                "[[waypoint]]\nt_s = 1.0\nx_mm = 200\ny_mm = 200\npsi_deg = 90\n\
                 [[waypoint]]\nt_s = 0.5\nx_mm = 200\ny_mm = 200\npsi_deg = 90\n",
                "waypoint 2: t_s = 0.5 is not after the one before it",
            ),
            (
                Format::Waypoints,
                "[[waypoint]]\nt_s = -1.0\nx_mm = 200\ny_mm = 200\npsi_deg = 90\n",
                "waypoint 1: t_s = -1: times start at 0 or later",
            ),
            (Format::Waypoints, "", "no [[waypoint]] table: a trajectory needs at least one"),
        ];
        for (f, text, want) in cases {
            assert_eq!(parse(f, text).unwrap_err(), want, "{text}");
        }
        let e = parse(Format::Waypoints, "[[waypoint]]\nt_s = 1.0\nx = 200\n").unwrap_err();
        assert!(e.contains("unknown field `x`"), "{e}");
        let e = read(Path::new("/nonexistent/path.csv")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("cannot read trajectory file /nonexistent/path.csv: "),
            "{e}"
        );
        let e = read(Path::new("motion.json")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "motion.json: a trajectory file is .toml (waypoints) or .csv (samples)"
        );
    }
}
