//! Drawing: dense time series as per-pixel min/max envelopes with their mean (as PlotJuggler
//! and Foxglove draw them), never as decimated fragments; paths as lines; markers for what
//! happened when; histograms with integer counts; ticks that fit their axis.

use plotters::coord::Shift;
use plotters::prelude::*;

pub use super::series::{envelope, Bin, Envelope, Hist, Marker, MarkerKind};
use super::{err, FigureError, Res};

/// The series' colours (matplotlib's first four).
pub const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// The colour of a marker of `kind`.
fn marker_color(kind: MarkerKind) -> RGBColor {
    match kind {
        MarkerKind::Motion => RGBColor(0, 128, 0),
        MarkerKind::Operator => RGBColor(110, 110, 110),
        MarkerKind::Safety => RGBColor(200, 0, 0),
    }
}

/// A chart of envelopes over time (or of lines, for a path).
pub struct Chart<'a> {
    /// Caption.
    pub title: &'a str,
    /// x axis.
    pub x_label: &'a str,
    /// y axis.
    pub y_label: &'a str,
    /// The series.
    pub series: &'a [&'a Envelope],
    /// Horizontal lines (value, label): limits.
    pub hlines: &'a [(f64, &'a str)],
    /// Vertical markers.
    pub markers: &'a [Marker],
    /// The quantity is never negative: the axis starts at 0.
    pub non_negative: bool,
}

/// Pixel columns the plot of a chart `width` px wide has (its label area and margins off).
pub fn plot_columns(width: u32) -> usize {
    (width as usize)
        .saturating_sub(LABEL_W + 2 * MARGIN)
        .max(10)
}

const LABEL_W: usize = 70;
/// About how wide a character of a 12 px label is (px).
const LABEL_PX_PER_CHAR: f64 = 6.5;
const MARGIN: usize = 10;

/// Tick text with as many decimals as the tick spacing needs (`span`: the axis length).
pub fn tick(v: f64, span: f64) -> String {
    let step = (span / 5.0).abs().max(1e-12);
    let decimals = (-step.log10().floor()).clamp(0.0, 6.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        "0".into() // no "-0.0"
    } else {
        s
    }
}

/// The y range of `series` and `hlines`, padded by 5 %; from 0 for a non-negative quantity.
fn y_range(c: &Chart) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in c.series {
        for b in &s.bins {
            lo = lo.min(b.min);
            hi = hi.max(b.max);
        }
    }
    for (v, _) in c.hlines {
        lo = lo.min(*v);
        hi = hi.max(*v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05)
        .max(hi.abs().max(lo.abs()) * 1e-3)
        .max(1e-9);
    let lo = if c.non_negative && lo >= 0.0 {
        0.0
    } else {
        lo - pad
    };
    (lo, hi + pad)
}

fn x_range(c: &Chart) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in c.series.iter().filter(|s| !s.bins.is_empty()) {
        lo = lo.min(s.range.0);
        hi = hi.max(s.range.1);
    }
    if !lo.is_finite() || hi <= lo {
        return (0.0, 1.0);
    }
    (lo, hi)
}

/// Draws `c` on `area`.
pub fn chart<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, c: &Chart) -> Res {
    let (x0, x1) = x_range(c);
    // A marker just after the series' end (the transition out of Running) widens the axis.
    let x1 = c
        .markers
        .iter()
        .map(|m| m.t)
        .filter(|t| *t > x1 && *t <= x1 + 0.02 * (x1 - x0))
        .fold(x1, f64::max);
    let (y0, y1) = y_range(c);
    let mut ch = axes(area, c.title, (x0, x1), (y0, y1), (c.x_label, c.y_label))?;
    limits(&mut ch, c, (x0, x1))?;
    markers(&mut ch, area, c, (x0, x1), (y0, y1))?;
    bands(&mut ch, c)?;
    if c.series.len() > 1 {
        legend(&mut ch)?;
    }
    Ok(())
}

type Plot<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// The horizontal limit lines, dashed, each with its label.
fn limits<DB: DrawingBackend>(ch: &mut Plot<DB>, c: &Chart, (x0, x1): (f64, f64)) -> Res {
    for (v, label) in c.hlines {
        let style = RGBColor(200, 120, 0).stroke_width(1);
        ch.draw_series(DashedLineSeries::new([(x0, *v), (x1, *v)], 6, 4, style))
            .map_err(err)?;
        ch.draw_series(std::iter::once(Text::new(
            label.to_string(),
            (x0, *v),
            ("sans-serif", 11).into_font().color(&RGBColor(160, 90, 0)),
        )))
        .map_err(err)?;
    }
    Ok(())
}

/// The markers: a line at each one's time, its label beside it.
fn markers<DB: DrawingBackend>(
    ch: &mut Plot<DB>,
    area: &DrawingArea<DB, Shift>,
    c: &Chart,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Res {
    let ys = y1 - y0;
    for (row, m) in c.markers.iter().enumerate() {
        if m.t < x0 || m.t > x1 {
            continue;
        }
        let col = marker_color(m.kind);
        ch.draw_series(LineSeries::new([(m.t, y0), (m.t, y1)], col.stroke_width(1)))
            .map_err(err)?;
        // Labels in three rows from the top, so that neighbours do not overprint; right of
        // the line, or left of it where the plot ends before the label would.
        let y = y1 - ys * (0.03 + 0.05 * (row % 3) as f64);
        let text = format!(" {} ", m.label);
        let px_per_x = plot_columns(area.dim_in_pixel().0) as f64 / (x1 - x0);
        let width = text.chars().count() as f64 * LABEL_PX_PER_CHAR / px_per_x;
        let x = if m.t + width > x1 { m.t - width } else { m.t };
        ch.draw_series(std::iter::once(Text::new(
            text,
            (x, y),
            ("sans-serif", 12).into_font().color(&col),
        )))
        .map_err(err)?;
    }
    Ok(())
}

/// Each series: its min/max band per column, then its mean through it.
fn bands<DB: DrawingBackend>(ch: &mut Plot<DB>, c: &Chart) -> Res {
    for (k, s) in c.series.iter().enumerate() {
        let col = COLORS[k % COLORS.len()];
        for run in runs(&s.bins) {
            // The band between each column's min and max, then the mean through it.
            let band: Vec<(f64, f64)> = run
                .iter()
                .map(|b| (b.x, b.max))
                .chain(run.iter().rev().map(|b| (b.x, b.min)))
                .collect();
            ch.draw_series(std::iter::once(Polygon::new(band, col.mix(0.3).filled())))
                .map_err(err)?;
            ch.draw_series(std::iter::once(PathElement::new(
                run.iter().map(|b| (b.x, b.max)).collect::<Vec<_>>(),
                col.mix(0.45).stroke_width(1),
            )))
            .map_err(err)?;
            ch.draw_series(std::iter::once(PathElement::new(
                run.iter().map(|b| (b.x, b.min)).collect::<Vec<_>>(),
                col.mix(0.45).stroke_width(1),
            )))
            .map_err(err)?;
        }
        // A column alone (a day of a fleet's trend, a sample between gaps): its mean as a
        // dot and its range as a bar, which a band of one column would not show.
        for run in runs(&s.bins).filter(|r| r.len() == 1) {
            let b = &run[0];
            ch.draw_series(std::iter::once(PathElement::new(
                vec![(b.x, b.min), (b.x, b.max)],
                col.mix(0.6).stroke_width(3),
            )))
            .map_err(err)?;
            ch.draw_series(std::iter::once(Circle::new((b.x, b.mean), 4, col.filled())))
                .map_err(err)?;
        }
        let mut first = true;
        for run in runs(&s.bins) {
            let line = LineSeries::new(run.iter().map(|b| (b.x, b.mean)), col.stroke_width(2));
            let drawn = ch.draw_series(line).map_err(err)?;
            if std::mem::take(&mut first) {
                drawn.label(s.label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
            }
        }
    }
    Ok(())
}

/// The runs of adjacent columns (a gap in the samples is a gap in the drawing).
fn runs(bins: &[Bin]) -> impl Iterator<Item = &[Bin]> {
    bins.chunk_by(|a, b| b.i == a.i + 1)
}

/// A path in the plane (x, y in mm), equal aspect: lines, not envelopes.
pub fn path<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    lines: &[(&str, &[(f64, f64)])],
) -> Res {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (_, pts) in lines {
        for &(x, y) in pts.iter().filter(|p| p.0.is_finite() && p.1.is_finite()) {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let (w, h) = area.dim_in_pixel();
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let s = ((x1 - x0) / w as f64).max((y1 - y0) / h as f64).max(1e-9) * 1.1;
    let (x0, x1) = (cx - s * w as f64 / 2.0, cx + s * w as f64 / 2.0);
    let (y0, y1) = (cy - s * h as f64 / 2.0, cy + s * h as f64 / 2.0);
    let mut ch = axes(area, title, (x0, x1), (y0, y1), ("x (mm)", "y (mm)"))?;
    for (k, (label, pts)) in lines.iter().enumerate() {
        let col = COLORS[k % COLORS.len()];
        ch.draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(2)))
            .map_err(err)?
            .label(label.to_string())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
    }
    legend(&mut ch)
}

/// A chart's frame on `area`: its caption, the ranges, ticks that fit them, the axes' names.
fn axes<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    (x_label, y_label): (&str, &str),
) -> Result<Plot<'a, DB>, FigureError> {
    let mut ch = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 17))
        .margin(MARGIN as u32)
        .x_label_area_size(40)
        .y_label_area_size(LABEL_W as u32)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    let (xs, ys) = (x1 - x0, y1 - y0);
    ch.configure_mesh()
        .light_line_style(WHITE)
        .x_labels(6)
        .y_labels(6)
        .x_label_formatter(&|v| tick(*v, xs))
        .y_label_formatter(&|v| tick(*v, ys))
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    Ok(ch)
}

/// The series' names in a box.
fn legend<'a, DB: DrawingBackend + 'a>(ch: &mut Plot<'a, DB>) -> Res {
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(err)
}

/// A histogram (µs) up to its 99.9th percentile ([`Hist`]); counts are
/// integers. A quantity that is one value throughout (a lockstep run's lateness) is said in
/// the title instead of drawn on an axis a millionth of a µs wide.
pub fn histogram<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, title: &str, h: &Hist) -> Res {
    let Some(counts) = &h.counts else {
        return empty(area, &format!("{title}: no cycles"));
    };
    let caption = match h.single {
        Some(v) => format!("{title}: every cycle {v:.1} µs"),
        None => title.to_string(),
    };
    let (lo, hi) = h.range;
    let w = (hi - lo) / counts.len() as f64;
    let top = counts.iter().copied().max().unwrap_or(1).max(1);
    let mut ch = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 15))
        .margin(MARGIN as u32)
        .x_label_area_size(40)
        .y_label_area_size(LABEL_W as u32)
        .build_cartesian_2d(lo..hi, 0u64..top + top / 20 + 1)
        .map_err(err)?;
    let span = hi - lo;
    ch.configure_mesh()
        .light_line_style(WHITE)
        .x_labels(5)
        .y_labels(5)
        .x_label_formatter(&|x| tick(*x, span))
        .y_label_formatter(&|c| c.to_string())
        .x_desc("µs (to the 99.9th percentile)")
        .y_desc("cycles")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    ch.draw_series(counts.iter().enumerate().map(|(i, c)| {
        let x = lo + i as f64 * w;
        Rectangle::new([(x, 0), (x + w, *c)], COLORS[0].filled())
    }))
    .map_err(err)?;
    Ok(())
}

/// A panel that says why it has nothing to draw.
pub fn empty<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, text: &str) -> Res {
    let (w, h) = area.dim_in_pixel();
    area.draw(&Text::new(
        text.to_string(),
        (20, h as i32 / 2),
        ("sans-serif", 16).into_font(),
    ))
    .map_err(|e| FigureError::Draw(format!("{e:?} ({w} px)")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_envelope_keeps_every_columns_extremes_and_mean_and_its_gaps() {
        let pts: Vec<(f64, f64)> = (0..1000)
            .map(|i| (i as f64 * 1e-3, if i == 500 { 9.0 } else { (i % 2) as f64 }))
            .chain([(0.75, f64::NAN)])
            .collect();
        let e = envelope("u", &pts, (0.0, 0.999), 10);
        assert_eq!(e.bins.len(), 10);
        let b5 = e.bins[5];
        assert_eq!((b5.i, b5.min, b5.max), (5, 0.0, 9.0), "the spike survives");
        assert!((e.bins[0].mean - 0.5).abs() < 1e-12);
        // Samples in 0..0.3 and 0.7..1 only: two runs, the gap left open.
        let gappy: Vec<(f64, f64)> = pts
            .iter()
            .copied()
            .filter(|p| p.0 < 0.3 || p.0 >= 0.7)
            .collect();
        let g = envelope("u", &gappy, (0.0, 0.999), 10);
        let lens: Vec<usize> = runs(&g.bins).map(|r| r.len()).collect();
        assert_eq!(lens, [3, 3]);
    }

    #[test]
    fn ticks_have_the_decimals_their_spacing_needs_and_no_negative_zero() {
        assert_eq!(tick(1500.0, 4000.0), "1500");
        assert_eq!(tick(0.4, 1.0), "0.4");
        assert_eq!(tick(0.012, 0.05), "0.01");
        assert_eq!(tick(12.5, 0.5), "12.5");
        assert_eq!(tick(-0.0000001, 1.0), "0");
        assert_eq!(tick(-0.5, 2.0), "-0.5");
    }
}
