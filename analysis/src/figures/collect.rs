//! What a recording's figures are drawn from, gathered cycle by cycle in two passes, so that
//! memory is that of the figures (a pixel column per bin, a bounded path, 50 histogram bins),
//! not of the recording: the first pass ([`PlanBuilder`]) finds the time range, the cycle
//! counts and the histograms' ranges; the second ([`Collector`]) bins every cycle into them.
//! A recording in memory takes the same two passes over its cycles.

use std::collections::{BTreeMap, BTreeSet};

use quartet_record::read::{Cycle, Recording, RUNNING};

use super::series::{Envelope, EnvelopeBuilder, Hist, Marker};
use crate::metrics::Counts;

/// Points kept of the x–y path for drawing (the extremes of each stride, in order).
pub const MAX_PATH_POINTS: usize = 4000;

/// Histogram bins.
pub const HIST_BINS: usize = 50;

/// A histogram's range: the smallest value, the largest, and the value at the 99.9th
/// percentile's place (where the bins end, so that one outlier does not flatten the rest).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HistPlan {
    /// Finite values.
    pub n: u64,
    /// Smallest.
    pub first: f64,
    /// Largest.
    pub last: f64,
    /// The value of rank ⌊0.999 n⌋ + 1 (1-based).
    pub hi: f64,
}

/// What the first pass finds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Plan {
    /// Running cycles.
    pub running: usize,
    /// Their time range (s since Running began).
    pub t_range: (f64, f64),
    /// Wake-up lateness (µs).
    pub lateness: HistPlan,
    /// Compute time (µs).
    pub compute: HistPlan,
}

impl Plan {
    /// The time range covering this run's and `other`'s: one axis for a comparison.
    pub fn span_with(&self, other: &Plan) -> (f64, f64) {
        (
            self.t_range.0.min(other.t_range.0),
            self.t_range.1.max(other.t_range.1),
        )
    }
}

/// The first pass.
#[derive(Default)]
pub struct PlanBuilder {
    running: usize,
    t: (f64, f64),
    late: Counts,
    comp: Counts,
}

impl PlanBuilder {
    /// A new first pass.
    pub fn new() -> Self {
        PlanBuilder {
            t: (f64::INFINITY, f64::NEG_INFINITY),
            ..Default::default()
        }
    }

    /// The next cycle, in order.
    pub fn push(&mut self, c: &Cycle) {
        if c.state == RUNNING {
            self.running += 1;
            self.t = (self.t.0.min(c.t_run_s), self.t.1.max(c.t_run_s));
        }
        self.late.push(c.lateness_us);
        self.comp.push(c.compute_us);
    }

    /// The plan.
    pub fn finish(self) -> Plan {
        let hist = |c: &Counts| {
            let n = c.len();
            match (c.at_rank(1), c.at_rank(n)) {
                (Some(first), Some(last)) => HistPlan {
                    n,
                    first,
                    last,
                    hi: c
                        .at_rank(((n as f64 * 0.999) as u64).min(n - 1) + 1)
                        .unwrap_or(last),
                },
                _ => HistPlan::default(),
            }
        };
        let (lo, hi) = self.t;
        Plan {
            running: self.running,
            t_range: if lo.is_finite() && hi > lo {
                (lo, hi)
            } else {
                (0.0, 1.0)
            },
            lateness: hist(&self.late),
            compute: hist(&self.comp),
        }
    }
}

/// A path kept to at most [`MAX_PATH_POINTS`]: of each stride of points, the lowest and the
/// highest in y, in their order along it (spikes survive, a path stays a path).
#[derive(Clone, Debug)]
pub struct PathBuilder {
    stride: usize,
    chunk: Vec<(f64, f64)>,
    out: Vec<(f64, f64)>,
}

impl PathBuilder {
    /// For a path of `n` points.
    pub fn new(n: usize) -> Self {
        PathBuilder {
            stride: n.div_ceil(MAX_PATH_POINTS).max(1),
            chunk: Vec::new(),
            out: Vec::new(),
        }
    }

    /// The next point.
    pub fn push(&mut self, p: (f64, f64)) {
        if self.stride == 1 {
            self.out.push(p);
            return;
        }
        self.chunk.push(p);
        if self.chunk.len() == self.stride {
            self.flush();
        }
    }

    fn flush(&mut self) {
        let c = std::mem::take(&mut self.chunk);
        if c.is_empty() {
            return;
        }
        let by_y = |a: &(usize, &(f64, f64)), b: &(usize, &(f64, f64))| a.1 .1.total_cmp(&b.1 .1);
        let lo = c.iter().enumerate().min_by(by_y).map_or(0, |(i, _)| i);
        let hi = c.iter().enumerate().max_by(by_y).map_or(0, |(i, _)| i);
        self.out.extend([c[lo.min(hi)], c[lo.max(hi)]]);
    }

    /// The points kept.
    pub fn finish(mut self) -> Vec<(f64, f64)> {
        self.flush();
        self.out
    }
}

/// A histogram being counted into the bins of its plan.
#[derive(Clone, Debug)]
pub struct HistBuilder {
    single: Option<f64>,
    range: (f64, f64),
    counts: Option<Vec<u64>>,
}

impl HistBuilder {
    /// The bins of `p`.
    pub fn new(p: &HistPlan) -> Self {
        if p.n == 0 {
            return HistBuilder {
                single: None,
                range: (0.0, 1.0),
                counts: None,
            };
        }
        let (single, range) = if p.last - p.first < 1e-3 {
            (Some(p.first), (p.first - 0.5, p.first + 0.5))
        } else {
            (None, (p.first, p.hi.max(p.first + 1e-3)))
        };
        HistBuilder {
            single,
            range,
            counts: Some(vec![0; HIST_BINS]),
        }
    }

    /// A value (µs).
    pub fn push(&mut self, x: f64) {
        let (lo, hi) = self.range;
        if let Some(c) = &mut self.counts {
            if x.is_finite() && x <= hi {
                let w = (hi - lo) / HIST_BINS as f64;
                c[(((x - lo) / w) as usize).min(HIST_BINS - 1)] += 1;
            }
        }
    }

    /// The histogram.
    pub fn finish(self) -> Hist {
        Hist {
            single: self.single,
            range: self.range,
            counts: self.counts,
        }
    }
}

/// The cycles whose times the markers need, and those times as the second pass meets them:
/// for each, the last running cycle at or before it (cycle, time since Running began).
#[derive(Clone, Debug, Default)]
pub struct MarkerTimes {
    wanted: BTreeSet<u64>,
    last_running: Option<(u64, f64)>,
    found: BTreeMap<u64, (u64, f64)>,
}

impl MarkerTimes {
    /// For the cycles `wanted`.
    pub fn new(wanted: impl IntoIterator<Item = u64>) -> Self {
        MarkerTimes {
            wanted: wanted.into_iter().collect(),
            ..Default::default()
        }
    }

    /// The next cycle, in order.
    pub fn push(&mut self, c: &Cycle) {
        if c.state == RUNNING {
            self.last_running = Some((c.k, c.t_run_s));
        }
        if self.wanted.contains(&c.k) {
            if let Some(l) = self.last_running {
                self.found.insert(c.k, l);
            }
        }
    }

    /// For cycle `k`: the last running cycle at or before it.
    pub fn get(&self, k: u64) -> Option<(u64, f64)> {
        self.found.get(&k).copied()
    }
}

/// Everything one recording's figures are drawn from.
#[derive(Clone, Debug, PartialEq)]
pub struct Data {
    /// Torques per drive (N m).
    pub u: [Envelope; 4],
    /// Measured currents per drive (A).
    pub i: [Envelope; 4],
    /// The unproductive part's norm (N m).
    pub unproductive: Envelope,
    /// Reference and estimate of x, y (mm) and ψ (deg).
    pub refs: [[Envelope; 2]; 3],
    /// The position error's norm (mm).
    pub error: Envelope,
    /// The error per axis: x, y (mm), ψ (mrad).
    pub errors: [Envelope; 3],
    /// The path: reference and estimate (mm).
    pub path: [Vec<(f64, f64)>; 2],
    /// Wake-up lateness and compute time (µs).
    pub timing: [Hist; 2],
    /// What happened when.
    pub markers: Vec<Marker>,
    /// For a comparison: the position error and the torque norm over its common span.
    pub compare: Option<[Envelope; 2]>,
}

/// The position error's norm (mm).
pub fn position_error_mm(c: &Cycle) -> f64 {
    (c.x_ref[0] - c.x_est[0]).hypot(c.x_ref[1] - c.x_est[1]) * 1e3
}

/// The torque norm ‖u‖ (N m).
pub fn torque_norm(c: &Cycle) -> f64 {
    c.u.iter().map(|u| u * u).sum::<f64>().sqrt()
}

/// The second pass.
pub struct Collector {
    u: [EnvelopeBuilder; 4],
    i: [EnvelopeBuilder; 4],
    unproductive: EnvelopeBuilder,
    refs: [[EnvelopeBuilder; 2]; 3],
    error: EnvelopeBuilder,
    errors: [EnvelopeBuilder; 3],
    path: [PathBuilder; 2],
    timing: [HistBuilder; 2],
    times: MarkerTimes,
    compare: Option<[EnvelopeBuilder; 2]>,
}

/// The scale of each pose axis for the reference figure: mm, mm, deg.
const SCALE: [f64; 3] = [1e3, 1e3, 180.0 / std::f64::consts::PI];

impl Collector {
    /// For `rec` (its metadata, events and summary; the cycles come to [`push`](Self::push))
    /// by `plan`; with `compare`, the comparison's envelopes over that span too.
    pub fn new(rec: &Recording, plan: &Plan, compare: Option<(f64, f64)>) -> Self {
        let (half, full) = (
            super::columns_of(super::SIZE.0, 2),
            super::columns_of(super::SIZE.0, 1),
        );
        let t = plan.t_range;
        let e = |l: &str, n: usize| EnvelopeBuilder::new(l, t, n);
        Collector {
            u: std::array::from_fn(|k| e(&format!("u{}", k + 1), half)),
            i: std::array::from_fn(|k| e(&format!("i{}", k + 1), half)),
            unproductive: e("‖(I − P)S‖", full),
            refs: std::array::from_fn(|_| [e("reference", full), e("estimate", full)]),
            error: e("position error", full),
            errors: ["ex", "ey", "eψ"].map(|l| e(l, full)),
            path: [
                PathBuilder::new(plan.running),
                PathBuilder::new(plan.running),
            ],
            timing: [
                HistBuilder::new(&plan.lateness),
                HistBuilder::new(&plan.compute),
            ],
            times: MarkerTimes::new(super::markers::wanted(rec)),
            compare: compare.map(|span| {
                let n = super::columns_of(900, 1);
                let name = super::name_of(rec);
                [
                    EnvelopeBuilder::new(&name, span, n),
                    EnvelopeBuilder::new(&name, span, n),
                ]
            }),
        }
    }

    /// The next cycle, in order.
    pub fn push(&mut self, c: &Cycle) {
        self.times.push(c);
        self.timing[0].push(c.lateness_us);
        self.timing[1].push(c.compute_us);
        if c.state != RUNNING {
            return;
        }
        let t = c.t_run_s;
        for k in 0..4 {
            self.u[k].push(t, c.u[k]);
            self.i[k].push(t, c.fb_current[k]);
        }
        self.unproductive.push(t, c.unproductive_norm);
        for (j, r) in self.refs.iter_mut().enumerate() {
            r[0].push(t, c.x_ref[j] * SCALE[j]);
            r[1].push(t, c.x_est[j] * SCALE[j]);
        }
        self.error.push(t, position_error_mm(c));
        for (j, e) in self.errors.iter_mut().enumerate() {
            let s = if j == 2 { 1e3 } else { SCALE[j] }; // ψ's error in mrad
            e.push(t, (c.x_ref[j] - c.x_est[j]) * s);
        }
        self.path[0].push((c.x_ref[0] * 1e3, c.x_ref[1] * 1e3));
        self.path[1].push((c.x_est[0] * 1e3, c.x_est[1] * 1e3));
        if let Some([e, n]) = &mut self.compare {
            e.push(t, position_error_mm(c));
            n.push(t, torque_norm(c));
        }
    }

    /// What the figures are drawn from, the markers placed by `rec`'s events and summary.
    pub fn finish(self, rec: &Recording) -> Data {
        let times = self.times;
        Data {
            u: self.u.map(EnvelopeBuilder::finish),
            i: self.i.map(EnvelopeBuilder::finish),
            unproductive: self.unproductive.finish(),
            refs: self.refs.map(|r| r.map(EnvelopeBuilder::finish)),
            error: self.error.finish(),
            errors: self.errors.map(EnvelopeBuilder::finish),
            path: self.path.map(PathBuilder::finish),
            timing: self.timing.map(HistBuilder::finish),
            markers: super::markers::of(rec, &|k| times.get(k)),
            compare: self.compare.map(|c| c.map(EnvelopeBuilder::finish)),
        }
    }
}

/// The first pass over a recording in memory.
pub fn plan_of(rec: &Recording) -> Plan {
    let mut p = PlanBuilder::new();
    rec.cycles.iter().for_each(|c| p.push(c));
    p.finish()
}

/// The second pass over a recording in memory, by `plan`.
pub fn data_with(rec: &Recording, plan: &Plan, compare: Option<(f64, f64)>) -> Data {
    let mut c = Collector::new(rec, plan, compare);
    rec.cycles.iter().for_each(|cy| c.push(cy));
    c.finish(rec)
}

/// Both passes over a recording in memory.
pub fn data_of(rec: &Recording, compare: Option<(f64, f64)>) -> Data {
    data_with(rec, &plan_of(rec), compare)
}
