//! The figures' series as data, before any drawing: a dense series binned into pixel
//! columns (an envelope), a histogram's bins, the markers of what happened when.

/// One pixel column of an envelope: the samples in it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bin {
    /// Column index (0 at the left of the time range).
    pub i: usize,
    /// The column's centre (s).
    pub x: f64,
    /// Smallest value in it.
    pub min: f64,
    /// Largest value in it.
    pub max: f64,
    /// Their mean.
    pub mean: f64,
}

/// A dense series binned into pixel columns (empty columns: no sample there, a gap).
#[derive(Clone, Debug, PartialEq)]
pub struct Envelope {
    /// Legend.
    pub label: String,
    /// The time range binned (s).
    pub range: (f64, f64),
    /// The columns that hold samples, left to right.
    pub bins: Vec<Bin>,
}

/// Bins `points` (x, y) into `n` columns over `x0..=x1`; non-finite values are left out.
pub fn envelope(label: &str, points: &[(f64, f64)], range: (f64, f64), n: usize) -> Envelope {
    let mut e = EnvelopeBuilder::new(label, range, n);
    for &(x, y) in points {
        e.push(x, y);
    }
    e.finish()
}

/// Something that happened, drawn as a vertical line at its time.
#[derive(Clone, Debug, PartialEq)]
pub struct Marker {
    /// Time since Running began (s).
    pub t: f64,
    /// What (short).
    pub label: String,
    /// Its kind, which sets the colour.
    pub kind: MarkerKind,
}

/// What a marker marks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MarkerKind {
    /// The motion proper began (the start-up approach ended).
    Motion,
    /// An operator's request.
    Operator,
    /// A safety transition.
    Safety,
}

/// An envelope being binned: per column its min, max, sum and count.
#[derive(Clone, Debug)]
pub struct EnvelopeBuilder {
    label: String,
    range: (f64, f64),
    acc: Vec<(f64, f64, f64, u64)>,
}

impl EnvelopeBuilder {
    /// `n` columns over `range` (s).
    pub fn new(label: &str, range: (f64, f64), n: usize) -> Self {
        EnvelopeBuilder {
            label: label.into(),
            range,
            acc: vec![(f64::INFINITY, f64::NEG_INFINITY, 0.0, 0); n.max(1)],
        }
    }

    /// A sample (non-finite ones are left out).
    pub fn push(&mut self, x: f64, y: f64) {
        if !(x.is_finite() && y.is_finite()) {
            return;
        }
        let n = self.acc.len();
        let w = (self.range.1 - self.range.0).max(f64::MIN_POSITIVE) / n as f64;
        let i = (((x - self.range.0) / w) as usize).min(n - 1);
        let a = &mut self.acc[i];
        *a = (a.0.min(y), a.1.max(y), a.2 + y, a.3 + 1);
    }

    /// The envelope: the columns that hold samples.
    pub fn finish(self) -> Envelope {
        let n = self.acc.len();
        let w = (self.range.1 - self.range.0).max(f64::MIN_POSITIVE) / n as f64;
        let bins = self
            .acc
            .iter()
            .enumerate()
            .filter(|(_, a)| a.3 > 0)
            .map(|(i, &(min, max, sum, k))| Bin {
                i,
                x: self.range.0 + (i as f64 + 0.5) * w,
                min,
                max,
                mean: sum / k as f64,
            })
            .collect();
        Envelope {
            label: self.label,
            range: self.range,
            bins,
        }
    }
}

/// A histogram, binned.
#[derive(Clone, Debug, PartialEq)]
pub struct Hist {
    /// Every value was this one (µs): said, not drawn on an axis a millionth wide.
    pub single: Option<f64>,
    /// The bins' range (µs).
    pub range: (f64, f64),
    /// Counts per bin; `None` when there was no value.
    pub counts: Option<Vec<u64>>,
}
