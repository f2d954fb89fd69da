//! The figures of a recording, as PNG and SVG, rendered with plotters and an embedded font
//! (DejaVu Sans, no system font libraries): the drives' torques in the paper's 2 × 2
//! layout (u4 u3 / u1 u2), the measured currents against their limit, the unproductive
//! sum-channel part (Fig. 8 style, for a PSD run), the x–y path, reference against
//! estimate per axis, the tracking error (its norm and per axis), the timing histograms,
//! and two recordings overlaid (Fig. 9 style). Dense series are drawn as per-pixel min/max
//! envelopes with their mean ([`draw`]); the motion's start, the operator's requests and the
//! safety transitions as markers ([`markers`]).

pub mod draw;
pub mod markers;

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::prelude::*;

use quartet_record::read::{Cycle, Recording, RUNNING};

use draw::{chart, envelope, histogram, plot_columns, Chart, Envelope, Marker};

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

const SIZE: (u32, u32) = (900, 600);
fn font() {
    REGISTER.call_once(|| {
        // The bytes are a valid TrueType font (checked by the figures test).
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Why a figure could not be made.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// The plotting library refused (its error, as it prints it).
    #[error("drawing: {0}")]
    Draw(String),
    /// The image file could not be written.
    #[error("cannot write {}: {cause}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// What failed.
        cause: String,
    },
}

type Res = Result<(), FigureError>;

fn err<E: std::fmt::Debug>(e: E) -> FigureError {
    FigureError::Draw(format!("{e:?}"))
}

/// Writes an 8-bit RGB image as PNG (plotters draws into the buffer; the `png` crate
/// encodes it, without the whole `image` crate behind plotters' own encoder).
fn write_png(path: &Path, (w, h): (u32, u32), rgb: &[u8]) -> Res {
    let failed = |cause: String| FigureError::Write {
        path: path.to_path_buf(),
        cause,
    };
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Best);
        enc.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
        let mut w = enc.write_header().map_err(|e| failed(e.to_string()))?;
        w.write_image_data(rgb).map_err(|e| failed(e.to_string()))?;
        w.finish().map_err(|e| failed(e.to_string()))?;
    }
    write_file(path, bytes.as_slice())
}

/// Writes a figure's file: replaced atomically, a link at its name replaced, never followed.
fn write_file(path: &Path, bytes: &[u8]) -> Res {
    quartet_files::replace(path, bytes, "figure").map_err(|e| FigureError::Write {
        path: path.to_path_buf(),
        cause: e.to_string(),
    })
}

/// Draws on a PNG and an SVG target with the same code.
macro_rules! both {
    ($dir:expr, $name:expr, $size:expr, |$area:ident| $body:expr) => {{
        let png = $dir.join(format!("{}.png", $name));
        {
            let mut rgb = vec![0u8; $size.0 as usize * $size.1 as usize * 3];
            {
                let $area = BitMapBackend::with_buffer(&mut rgb, $size).into_drawing_area();
                $area.fill(&WHITE).map_err(err)?;
                $body?;
                $area.present().map_err(err)?;
            }
            write_png(&png, $size, &rgb)?;
        }
        let svg = $dir.join(format!("{}.svg", $name));
        {
            let mut text = String::new();
            {
                let $area = SVGBackend::with_string(&mut text, $size).into_drawing_area();
                $area.fill(&WHITE).map_err(err)?;
                $body?;
                $area.present().map_err(err)?;
            }
            write_file(&svg, text.as_bytes())?;
        }
        vec![png, svg]
    }};
}

/// Points kept of the x–y path for drawing (the extremes of each stride, in order).
pub const MAX_PATH_POINTS: usize = 4000;

fn decimate(points: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    let stride = points.len().div_ceil(MAX_PATH_POINTS).max(1);
    if stride == 1 {
        return points;
    }
    points
        .chunks(stride)
        .flat_map(|c| {
            let by_y =
                |a: &(usize, &(f64, f64)), b: &(usize, &(f64, f64))| a.1 .1.total_cmp(&b.1 .1);
            let lo = c.iter().enumerate().min_by(by_y).map_or(0, |(i, _)| i);
            let hi = c.iter().enumerate().max_by(by_y).map_or(0, |(i, _)| i);
            [c[lo.min(hi)], c[lo.max(hi)]]
        })
        .collect()
}

/// The cycles drawn: Running's (as the metrics; a stop's cycles compute no reference).
fn drawn(rec: &Recording) -> impl Iterator<Item = &Cycle> {
    rec.cycles.iter().filter(|c| c.state == RUNNING)
}

/// The time range drawn (s since Running began).
fn t_range(rec: &Recording) -> (f64, f64) {
    let (lo, hi) = drawn(rec).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
        (lo.min(c.t_run_s), hi.max(c.t_run_s))
    });
    if lo.is_finite() && hi > lo {
        (lo, hi)
    } else {
        (0.0, 1.0)
    }
}

/// A quantity of the drawn cycles over time, binned into `n` columns.
fn env(rec: &Recording, label: &str, n: usize, f: impl Fn(&Cycle) -> f64) -> Envelope {
    let pts: Vec<(f64, f64)> = drawn(rec).map(|c| (c.t_run_s, f(c))).collect();
    envelope(label, &pts, t_range(rec), n)
}

/// The pixel columns of a panel's plot when a figure `width` px wide is split `cols` ways.
fn columns_of(width: u32, cols: u32) -> usize {
    plot_columns(width / cols)
}

/// Whether a PSD ran at any time (the unproductive part is its story; the GPC's
/// minimum-norm DEMUX has none).
fn a_psd_ran(rec: &Recording) -> bool {
    let named = |c: &str| c.starts_with("psd");
    rec.summary
        .as_ref()
        .is_some_and(|s| s.controllers.iter().any(|c| named(&c.controller)))
        || rec.metadata.get("controller").is_some_and(|c| named(c))
}

/// A 2 × 2 figure of one quantity per drive, in the paper's layout (u4 u3 / u1 u2); `what`
/// is the y axis, `#` standing for the drive's number.
fn per_drive(
    dir: &Path,
    name: &str,
    what: &str,
    envs: &[Envelope],
    hlines: &[(f64, &str)],
    markers: &[Marker],
) -> Result<Vec<PathBuf>, FigureError> {
    Ok(both!(dir, name, SIZE, |root| {
        let cells = root.split_evenly((2, 2));
        [3usize, 2, 0, 1]
            .iter()
            .zip(&cells)
            .try_for_each(|(&i, cell)| {
                chart(
                    cell,
                    &Chart {
                        title: &format!("drive {}", i + 1),
                        x_label: "t (s)",
                        y_label: &what.replace('#', &(i + 1).to_string()),
                        series: &[&envs[i]],
                        hlines,
                        markers,
                        non_negative: false,
                    },
                )
            })
    }))
}

/// Writes the figures of one recording into `dir`; returns the files written.
pub fn single(rec: &Recording, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    font();
    let marks = markers::of(rec);
    let mut out = drives(rec, dir, &marks)?;
    out.extend(tracking(rec, dir, &marks)?);
    out.extend(timing(rec, dir)?);
    Ok(out)
}

/// The drives' torques and currents, and the unproductive part where a PSD ran.
fn drives(rec: &Recording, dir: &Path, marks: &[Marker]) -> Result<Vec<PathBuf>, FigureError> {
    let mut out = Vec::new();
    let half = columns_of(SIZE.0, 2);
    let full = columns_of(SIZE.0, 1);
    let u: Vec<Envelope> = (0..4)
        .map(|i| env(rec, &format!("u{}", i + 1), half, |c| c.u[i]))
        .collect();
    out.extend(per_drive(dir, "torques", "u# (N m)", &u, &[], marks)?);
    let i_meas: Vec<Envelope> = (0..4)
        .map(|i| env(rec, &format!("i{}", i + 1), half, |c| c.fb_current[i]))
        .collect();
    let limit = quartet_record::read::current_limit_of(&rec.metadata);
    let (up, down) = (
        limit.map(|a| format!("+{a} A limit")),
        limit.map(|a| format!("−{a} A limit")),
    );
    let hl: Vec<(f64, &str)> = match (limit, &up, &down) {
        (Some(a), Some(u), Some(d)) => vec![(a, u.as_str()), (-a, d.as_str())],
        _ => vec![],
    };
    out.extend(per_drive(
        dir,
        "currents",
        "measured i# (A)",
        &i_meas,
        &hl,
        marks,
    )?);
    if a_psd_ran(rec) {
        let un = env(rec, "‖(I − P)S‖", full, |c| c.unproductive_norm);
        out.extend(both!(dir, "unproductive", SIZE, |root| chart(
            &root,
            &Chart {
                title: "Unproductive part of the sum channels",
                x_label: "t (s)",
                y_label: "N m",
                series: &[&un],
                hlines: &[],
                markers: marks,
                non_negative: true,
            }
        )));
    }
    Ok(out)
}

/// The path, reference against estimate, and the tracking error (norm and per axis).
fn tracking(rec: &Recording, dir: &Path, marks: &[Marker]) -> Result<Vec<PathBuf>, FigureError> {
    let mut out = Vec::new();
    let full = columns_of(SIZE.0, 1);
    let reference = decimate(
        drawn(rec)
            .map(|c| (c.x_ref[0] * 1e3, c.x_ref[1] * 1e3))
            .collect(),
    );
    let actual = decimate(
        drawn(rec)
            .map(|c| (c.x_est[0] * 1e3, c.x_est[1] * 1e3))
            .collect(),
    );
    out.extend(both!(dir, "path", (700, 700), |root| draw::path(
        &root,
        "Path in the x–y plane",
        &[("reference", &reference), ("estimate", &actual)]
    )));
    let axes: [Axis; 3] = [
        ("x", "mm", 1e3, 0),
        ("y", "mm", 1e3, 1),
        ("ψ", "deg", 180.0 / std::f64::consts::PI, 2),
    ];
    let refs: Vec<[Envelope; 2]> = axes
        .iter()
        .map(|&(_, _, s, j)| {
            [
                env(rec, "reference", full, |c| c.x_ref[j] * s),
                env(rec, "estimate", full, |c| c.x_est[j] * s),
            ]
        })
        .collect();
    out.extend(both!(dir, "reference", (900, 900), |root| {
        let rows = root.split_evenly((3, 1));
        rows.iter()
            .zip(&axes)
            .zip(&refs)
            .try_for_each(|((row, ax), r)| {
                chart(
                    row,
                    &Chart {
                        title: &format!("{}: reference and estimate", ax.0),
                        x_label: "t (s)",
                        y_label: &format!("{} ({})", ax.0, ax.1),
                        series: &[&r[0], &r[1]],
                        hlines: &[],
                        markers: marks,
                        non_negative: false,
                    },
                )
            })
    }));
    out.extend(errors(rec, dir, marks, &axes)?);
    Ok(out)
}

/// An axis of the pose: name, unit, scale from SI, index.
type Axis<'a> = (&'a str, &'a str, f64, usize);

/// The tracking error: its norm, and per axis.
fn errors(
    rec: &Recording,
    dir: &Path,
    marks: &[Marker],
    axes: &[Axis],
) -> Result<Vec<PathBuf>, FigureError> {
    let mut out = Vec::new();
    let full = columns_of(SIZE.0, 1);
    let e = error_env(rec, "position error", full);
    out.extend(both!(dir, "error", SIZE, |root| chart(
        &root,
        &Chart {
            title: "Tracking error ‖reference − estimate‖ (x, y)",
            x_label: "t (s)",
            y_label: "mm",
            series: &[&e],
            hlines: &[],
            markers: marks,
            non_negative: true,
        }
    )));
    let errs: Vec<Envelope> = axes
        .iter()
        .map(|&(a, _, s, j)| {
            let s = if j == 2 { 1e3 } else { s }; // ψ's error in mrad
            env(rec, &format!("e{a}"), full, |c| {
                (c.x_ref[j] - c.x_est[j]) * s
            })
        })
        .collect();
    out.extend(both!(dir, "error_axes", (900, 900), |root| {
        let rows = root.split_evenly((3, 1));
        let units = ["mm", "mm", "mrad"];
        rows.iter()
            .zip(&errs)
            .zip(units.iter().zip(axes))
            .try_for_each(|((row, e), (u, ax))| {
                chart(
                    row,
                    &Chart {
                        title: &format!("{} error: reference − estimate", ax.0),
                        x_label: "t (s)",
                        y_label: &format!("e{} ({u})", ax.0),
                        series: &[e],
                        hlines: &[],
                        markers: marks,
                        non_negative: false,
                    },
                )
            })
    }));
    Ok(out)
}

/// The lateness and compute-time histograms (said to be lockstep's, where they are).
fn timing(rec: &Recording, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    let late: Vec<f64> = rec.cycles.iter().map(|c| c.lateness_us).collect();
    let comp: Vec<f64> = rec.cycles.iter().map(|c| c.compute_us).collect();
    let lockstep = rec.identity.mode == "lockstep";
    let (lt, ct) = if lockstep {
        (
            "Wake-up lateness (lockstep)",
            "Compute time (lockstep: not real time)",
        )
    } else {
        ("Wake-up lateness", "Compute time")
    };
    Ok(both!(dir, "timing", (900, 400), |root| {
        let (a, b) = root.split_horizontally(450);
        histogram(&a, lt, &late).and_then(|_| histogram(&b, ct, &comp))
    }))
}

fn error_env(rec: &Recording, label: &str, n: usize) -> Envelope {
    env(rec, label, n, |c| {
        (c.x_ref[0] - c.x_est[0]).hypot(c.x_ref[1] - c.x_est[1]) * 1e3
    })
}

/// Two recordings overlaid (Fig. 9 style): tracking error and torque norm over time.
pub fn comparison(a: &Recording, b: &Recording, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    font();
    let name = |r: &Recording| {
        r.metadata
            .get("controller")
            .cloned()
            .unwrap_or_else(|| r.path.display().to_string())
    };
    let (na, nb) = (name(a), name(b));
    let n = columns_of(900, 1);
    // Both over the longer run's time, so that one time axis serves both.
    let (ta, tb) = (t_range(a), t_range(b));
    let span = (ta.0.min(tb.0), ta.1.max(tb.1));
    let over = |r: &Recording, l: &str, f: &dyn Fn(&Cycle) -> f64| {
        let pts: Vec<(f64, f64)> = drawn(r).map(|c| (c.t_run_s, f(c))).collect();
        envelope(l, &pts, span, n)
    };
    let err = |c: &Cycle| (c.x_ref[0] - c.x_est[0]).hypot(c.x_ref[1] - c.x_est[1]) * 1e3;
    let norm = |c: &Cycle| c.u.iter().map(|u| u * u).sum::<f64>().sqrt();
    let (ea, eb) = (over(a, &na, &err), over(b, &nb, &err));
    let (ua, ub) = (over(a, &na, &norm), over(b, &nb, &norm));
    Ok(both!(dir, "comparison", (900, 800), |root| {
        let (top, bottom) = root.split_vertically(400);
        chart(
            &top,
            &Chart {
                title: "Tracking error ‖reference − estimate‖ (x, y)",
                x_label: "t (s)",
                y_label: "mm",
                series: &[&ea, &eb],
                hlines: &[],
                markers: &[],
                non_negative: true,
            },
        )
        .and_then(|_| {
            chart(
                &bottom,
                &Chart {
                    title: "Torque norm ‖u‖",
                    x_label: "t (s)",
                    y_label: "N m",
                    series: &[&ua, &ub],
                    hlines: &[],
                    markers: &[],
                    non_negative: true,
                },
            )
        })
    }))
}
