//! The figures of a recording, as PNG and SVG, rendered with plotters and an embedded font
//! (DejaVu Sans, no system font libraries): the drives' torques in the paper's 2 × 2
//! layout (u4 u3 / u1 u2), the unproductive sum-channel part (Fig. 8 style), the x–y path,
//! the tracking error, the timing histograms, and two recordings overlaid (Fig. 9 style).

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use quartet_record::read::{Recording, RUNNING};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

const SIZE: (u32, u32) = (900, 600);
const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

fn font() {
    REGISTER.call_once(|| {
        // The bytes are a valid TrueType font (checked by the figures test).
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// A plotted series.
pub struct Series {
    /// Legend.
    pub label: String,
    /// Points (decimated to at most [`MAX_POINTS`]).
    pub points: Vec<(f64, f64)>,
}

/// Points per series kept for drawing.
pub const MAX_POINTS: usize = 4000;

fn decimate(points: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    let stride = points.len().div_ceil(MAX_POINTS).max(1);
    if stride == 1 {
        return points;
    }
    // Keep the extremes of each stride, in their order along the series, so that spikes
    // survive and a path stays a path.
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

/// The running cycles as points `f(cycle)`, decimated.
fn series_xy(
    rec: &Recording,
    label: &str,
    f: impl Fn(&super::read::Cycle) -> (f64, f64),
) -> Series {
    Series {
        label: label.into(),
        points: decimate(
            rec.cycles
                .iter()
                .filter(|c| c.state == RUNNING)
                .map(f)
                .collect(),
        ),
    }
}

/// A quantity of the running cycles over their time since Running began.
fn series(rec: &Recording, label: &str, f: impl Fn(&super::read::Cycle) -> f64) -> Series {
    series_xy(rec, label, |c| (c.t_run_s, f(c)))
}

fn range(series: &[&Series], axis: usize) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for p in &s.points {
            let v = if axis == 0 { p.0 } else { p.1 };
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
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

fn lines<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[&Series],
    equal_aspect: bool,
) -> Res {
    let (mut x0, mut x1) = range(series, 0);
    let (mut y0, mut y1) = range(series, 1);
    if equal_aspect {
        let (w, h) = area.dim_in_pixel();
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let s = ((x1 - x0) / w as f64).max((y1 - y0) / h as f64);
        (x0, x1) = (cx - s * w as f64 / 2.0, cx + s * w as f64 / 2.0);
        (y0, y1) = (cy - s * h as f64 / 2.0, cy + s * h as f64 / 2.0);
    }
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    for (i, s) in series.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))
            .map_err(err)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    if series.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

fn histogram<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, title: &str, v: &[f64]) -> Res {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    // Up to the 99.9th percentile, so that one outlier does not flatten the rest.
    let hi = v
        .get((v.len() as f64 * 0.999) as usize)
        .or(v.last())
        .copied()
        .unwrap_or(1.0)
        .max(v.first().copied().unwrap_or(0.0) + 1e-3);
    let lo = v.first().copied().unwrap_or(0.0).min(hi - 1e-3);
    let bins = 60usize;
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0u64; bins];
    for x in &v {
        let b = (((x - lo) / w) as usize).min(bins - 1);
        counts[b] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(lo..hi, 0.0..top * 1.05)
        .map_err(err)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .x_desc("µs (to the 99.9th percentile)")
        .y_desc("cycles")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    chart
        .draw_series(counts.iter().enumerate().map(|(i, c)| {
            let x = lo + i as f64 * w;
            Rectangle::new([(x, 0.0), (x + w, *c as f64)], COLORS[0].filled())
        }))
        .map_err(err)?;
    Ok(())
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

/// Writes the figures of one recording into `dir`; returns the files written.
pub fn single(rec: &Recording, dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    font();
    let mut out = Vec::new();
    let u: Vec<Series> = (0..4)
        .map(|i| series(rec, &format!("u{}", i + 1), |c| c.u[i]))
        .collect();
    out.extend(both!(dir, "torques", SIZE, |root| {
        let cells = root.split_evenly((2, 2));
        // The paper's layout: u4 u3 on top, u1 u2 below.
        [3usize, 2, 0, 1]
            .iter()
            .zip(&cells)
            .try_for_each(|(&i, cell)| {
                lines(
                    cell,
                    &format!("drive {}", i + 1),
                    "t (s)",
                    &format!("u{} (N m)", i + 1),
                    &[&u[i]],
                    false,
                )
            })
    }));
    let un = series(rec, "‖(I − P)S‖", |c| c.unproductive_norm);
    out.extend(both!(dir, "unproductive", SIZE, |root| lines(
        &root,
        "Unproductive part of the sum channels",
        "t (s)",
        "N m",
        &[&un],
        false
    )));
    let reference = series_xy(rec, "reference", |c| (c.x_ref[0] * 1e3, c.x_ref[1] * 1e3));
    let actual = series_xy(rec, "estimate", |c| (c.x_est[0] * 1e3, c.x_est[1] * 1e3));
    out.extend(both!(dir, "path", (700, 700), |root| lines(
        &root,
        "Path in the x–y plane",
        "x (mm)",
        "y (mm)",
        &[&reference, &actual],
        true
    )));
    let e = error_series(rec, "position error");
    out.extend(both!(dir, "error", SIZE, |root| lines(
        &root,
        "Tracking error ‖reference − estimate‖ (x, y)",
        "t (s)",
        "mm",
        &[&e],
        false
    )));
    let late: Vec<f64> = rec.cycles.iter().map(|c| c.lateness_us).collect();
    let comp: Vec<f64> = rec.cycles.iter().map(|c| c.compute_us).collect();
    out.extend(both!(dir, "timing", (900, 400), |root| {
        let (a, b) = root.split_horizontally(450);
        histogram(&a, "Wake-up lateness", &late).and_then(|_| histogram(&b, "Compute time", &comp))
    }));
    Ok(out)
}

fn error_series(rec: &Recording, label: &str) -> Series {
    series(rec, label, |c| {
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
    let ea = error_series(a, &na);
    let eb = error_series(b, &nb);
    let norm =
        |r: &Recording, l: &str| series(r, l, |c| c.u.iter().map(|u| u * u).sum::<f64>().sqrt());
    let (ua, ub) = (norm(a, &na), norm(b, &nb));
    Ok(both!(dir, "comparison", (900, 800), |root| {
        let (top, bottom) = root.split_vertically(400);
        lines(
            &top,
            "Tracking error ‖reference − estimate‖ (x, y)",
            "t (s)",
            "mm",
            &[&ea, &eb],
            false,
        )
        .and_then(|_| {
            lines(
                &bottom,
                "Torque norm ‖u‖",
                "t (s)",
                "N m",
                &[&ua, &ub],
                false,
            )
        })
    }))
}
