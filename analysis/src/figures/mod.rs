//! The figures of a recording, as PNG and SVG, rendered with plotters and an embedded font
//! (DejaVu Sans, no system font libraries): the drives' torques in the paper's 2 × 2
//! layout (u4 u3 / u1 u2), the measured currents against their limit, the unproductive
//! sum-channel part (Fig. 8 style, for a PSD run), the x–y path, reference against
//! estimate per axis, the tracking error (its norm and per axis), the timing histograms,
//! and two recordings overlaid (Fig. 9 style). Dense series are drawn as per-pixel min/max
//! envelopes with their mean ([`draw`]); the motion's start, the operator's requests and the
//! safety transitions as markers ([`markers`]).

pub mod collect;
pub mod draw;
pub mod markers;
pub mod series;

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::prelude::*;

use quartet_record::read::Recording;

pub use collect::Data;
use draw::{chart, histogram, plot_columns, Chart, Envelope, Marker};

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

pub(crate) const SIZE: (u32, u32) = (900, 600);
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

/// The pixel columns of a panel's plot when a figure `width` px wide is split `cols` ways.
pub(crate) fn columns_of(width: u32, cols: u32) -> usize {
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

/// A figure of a few series over an axis of their own (a fleet's KPI over days: each bin's
/// band from its median to its p90, the median as its line), as `dir/NAME.png` and `.svg`;
/// returns the files written.
pub fn series_figure(
    dir: &Path,
    name: &str,
    (title, x_label, y_label): (&str, &str, &str),
    series: &[Envelope],
) -> Result<Vec<PathBuf>, FigureError> {
    font();
    let refs: Vec<&Envelope> = series.iter().collect();
    Ok(both!(dir, name, SIZE, |root| {
        chart(
            &root,
            &Chart {
                title,
                x_label,
                y_label,
                series: &refs,
                hlines: &[],
                markers: &[],
                non_negative: true,
            },
        )
    }))
}

/// The name a comparison gives a recording: its controller, else its path.
pub(crate) fn name_of(r: &Recording) -> String {
    r.metadata
        .get("controller")
        .cloned()
        .unwrap_or_else(|| r.path.display().to_string())
}

/// Writes the figures of one recording in memory into `dir`; returns the files written.
pub fn single(rec: &Recording, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    draw_single(&collect::data_of(rec, None), rec, dir)
}

/// Writes the figures of one recording from what its two passes gathered (`data`; `rec` for
/// its metadata, events and summary) into `dir`; returns the files written.
pub fn draw_single(data: &Data, rec: &Recording, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    font();
    let mut out = drives(data, rec, dir)?;
    out.extend(tracking(data, dir)?);
    out.extend(timing(data, rec, dir)?);
    Ok(out)
}

/// The drives' torques and currents, and the unproductive part where a PSD ran.
fn drives(data: &Data, rec: &Recording, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    let marks = &data.markers;
    let mut out = per_drive(dir, "torques", "u# (N m)", &data.u, &[], marks)?;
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
        &data.i,
        &hl,
        marks,
    )?);
    if a_psd_ran(rec) {
        out.extend(both!(dir, "unproductive", SIZE, |root| chart(
            &root,
            &Chart {
                title: "Unproductive part of the sum channels",
                x_label: "t (s)",
                y_label: "N m",
                series: &[&data.unproductive],
                hlines: &[],
                markers: marks,
                non_negative: true,
            }
        )));
    }
    Ok(out)
}

/// An axis of the pose: name, unit.
const AXES: [(&str, &str); 3] = [("x", "mm"), ("y", "mm"), ("ψ", "deg")];

/// The path, reference against estimate, and the tracking error (norm and per axis).
fn tracking(data: &Data, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    let marks = &data.markers;
    let mut out = both!(dir, "path", (700, 700), |root| draw::path(
        &root,
        "Path in the x–y plane",
        &[("reference", &data.path[0]), ("estimate", &data.path[1])]
    ));
    out.extend(both!(dir, "reference", (900, 900), |root| {
        let rows = root.split_evenly((3, 1));
        rows.iter()
            .zip(&AXES)
            .zip(&data.refs)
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
    out.extend(errors(data, dir)?);
    Ok(out)
}

/// The tracking error: its norm, and per axis.
fn errors(data: &Data, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    let marks = &data.markers;
    let mut out = both!(dir, "error", SIZE, |root| chart(
        &root,
        &Chart {
            title: "Tracking error ‖reference − estimate‖ (x, y)",
            x_label: "t (s)",
            y_label: "mm",
            series: &[&data.error],
            hlines: &[],
            markers: marks,
            non_negative: true,
        }
    ));
    out.extend(both!(dir, "error_axes", (900, 900), |root| {
        let rows = root.split_evenly((3, 1));
        let units = ["mm", "mm", "mrad"];
        rows.iter()
            .zip(&data.errors)
            .zip(units.iter().zip(&AXES))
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
fn timing(data: &Data, rec: &Recording, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    let (lt, ct) = if rec.identity.mode == "lockstep" {
        (
            "Wake-up lateness (lockstep)",
            "Compute time (lockstep: not real time)",
        )
    } else {
        ("Wake-up lateness", "Compute time")
    };
    Ok(both!(dir, "timing", (900, 400), |root| {
        let (a, b) = root.split_horizontally(450);
        histogram(&a, lt, &data.timing[0]).and_then(|_| histogram(&b, ct, &data.timing[1]))
    }))
}

/// Two recordings in memory overlaid (Fig. 9 style): tracking error and torque norm over time.
pub fn comparison(a: &Recording, b: &Recording, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    // Both over the longer run's time, so that one time axis serves both.
    let (pa, pb) = (collect::plan_of(a), collect::plan_of(b));
    let span = pa.span_with(&pb);
    draw_comparison(
        &collect::data_with(a, &pa, Some(span)),
        &collect::data_with(b, &pb, Some(span)),
        dir,
    )
}

/// Two recordings overlaid from what their second passes gathered over one span.
pub fn draw_comparison(a: &Data, b: &Data, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    font();
    let (Some([ea, ua]), Some([eb, ub])) = (&a.compare, &b.compare) else {
        return Err(FigureError::Draw(
            "a comparison needs both runs over one span".into(),
        ));
    };
    Ok(both!(dir, "comparison", (900, 800), |root| {
        let (top, bottom) = root.split_vertically(400);
        chart(
            &top,
            &Chart {
                title: "Tracking error ‖reference − estimate‖ (x, y)",
                x_label: "t (s)",
                y_label: "mm",
                series: &[ea, eb],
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
                    series: &[ua, ub],
                    hlines: &[],
                    markers: &[],
                    non_negative: true,
                },
            )
        })
    }))
}
