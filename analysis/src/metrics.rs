//! The metrics of one recording, with stable JSON keys (`schema` 1). Definitions, so that
//! anyone can recompute them (`tests/python/check_analysis.py` does):
//! - *running cycles*: cycles whose recorded state is `running`;
//! - tracking error e = reference − estimate per axis (x, y in mm; ψ in mrad) and the
//!   position error ‖(eₓ, e_y)‖ (mm), over running cycles: RMS √(Σe²/n), max |e|, the
//!   last running cycle's value; where the reference was time-scaled, the time its path
//!   fell behind (s), at most and at the end;
//! - per drive, over running cycles: commanded and measured current (A) and torque (N m):
//!   mean, RMS, max |·|;
//! - motor load ∫Σuᵢ² dt = Σ over running cycles of Σuᵢ² · T (N² m² s), T the loop period;
//! - unproductive part ‖(I − P)S‖ of the sum channels (N m, eq. 9), over running cycles;
//! - timing over all cycles: percentiles by nearest rank (the ⌈q·n⌉-th smallest value);
//!   feedback age over fresh samples only; missing feedback: cycles after the first that
//!   are not `stopped` in which a drive's feedback did not answer the last command;
//! - bus: frames and bit times per identifier (stuff bits counted from the content),
//!   load = Σ bits / (cycles · T · bit rate), CRC errors and frames the DBC does not
//!   accept among the received frames.

use quartet_model::thermal::Thermal;
use serde::Serialize;

use super::truth::TruthSummary;
use quartet_record::read::{Dir, Recording, RUNNING, STATES, STOPPED};

/// Mean, RMS, max |·| of a series.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Stats {
    /// Mean.
    pub mean: f64,
    /// Root mean square.
    pub rms: f64,
    /// Largest magnitude.
    pub max_abs: f64,
}

impl Stats {
    /// Of a whole series: what [`RunningStats`] must give to the bit (a test).
    #[cfg(test)]
    fn of(v: impl Iterator<Item = f64>) -> Self {
        let (mut n, mut s, mut s2, mut m) = (0usize, 0.0, 0.0, 0.0f64);
        for x in v {
            n += 1;
            s += x;
            s2 += x * x;
            m = m.max(x.abs());
        }
        let n = n.max(1) as f64;
        Stats {
            mean: s / n,
            rms: (s2 / n).sqrt(),
            max_abs: m,
        }
    }
}

/// RMS, max |·| and final value of an error.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Root mean square.
    pub rms: f64,
    /// Largest magnitude.
    pub max_abs: f64,
    /// At the last running cycle.
    #[serde(rename = "final")]
    pub last: f64,
}

impl ErrorStats {
    /// Of a whole series: what [`RunningStats`] must give to the bit (a test).
    #[cfg(test)]
    fn of(v: &[f64]) -> Self {
        let s = Stats::of(v.iter().copied());
        ErrorStats {
            rms: s.rms,
            max_abs: s.max_abs,
            last: v.last().copied().unwrap_or(0.0),
        }
    }
}

/// Percentiles.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Samples.
    pub n: u64,
    /// Median.
    pub p50: f64,
    /// 99 %.
    pub p99: f64,
    /// 99.9 %.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// Mean.
    pub mean: f64,
    /// The percentiles are the values themselves; false when the series had more distinct
    /// values than [`EXACT_VALUES`]: each is then the upper end of its bin, at most
    /// [`BIN_RESOLUTION`] above the value (relative), and the mean is summed in arrival order.
    pub exact: bool,
}

/// Distinct values a series keeps exactly before its percentiles are binned (memory: a few
/// tens of bytes each, per series).
pub const EXACT_VALUES: usize = 1 << 18;

/// Relative width of a bin once a series is binned: 2⁻¹⁰ (about 0.1 %).
pub const BIN_RESOLUTION: f64 = 1.0 / 1024.0;

impl Percentiles {
    /// Nearest rank: the ⌈q·n⌉-th smallest value.
    pub fn of(mut v: Vec<f64>) -> Self {
        v.retain(|x| x.is_finite());
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n == 0 {
            return Percentiles {
                exact: true,
                ..Percentiles::default()
            };
        }
        let q = |q: f64| v[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        Percentiles {
            n: n as u64,
            p50: q(0.5),
            p99: q(0.99),
            p999: q(0.999),
            max: v[n - 1],
            mean: v.iter().sum::<f64>() / n as f64,
            exact: true,
        }
    }
}

/// The run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RunInfo {
    /// Controller.
    pub controller: String,
    /// quartet version that recorded it.
    pub version: String,
    /// Loop period (s).
    pub period_s: f64,
    /// Cycles recovered.
    pub cycles: u64,
    /// Running cycles.
    pub running_cycles: u64,
    /// Running time (s).
    pub running_s: f64,
    /// State of the last cycle.
    pub final_state: String,
    /// Which run it is (recorded, or derived for a recording from before 2026-12-24).
    pub identity: quartet_record::RunIdentity,
    /// The controllers in the order they ran, each from its first cycle (the summary's;
    /// without one, the controller the run began with, from cycle 0).
    pub controllers: Vec<quartet_record::read::ControllerSpan>,
}

impl RunInfo {
    /// "gpc", or "gpc, then psd from cycle 3012" (the summary's words, when it has them).
    pub fn describe_controllers(
        &self,
        summary: Option<&quartet_record::read::SessionSummary>,
    ) -> String {
        summary
            .and_then(|s| s.describe_controllers())
            .unwrap_or_else(|| self.controller.clone())
    }
}

/// Tracking error over running cycles.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Tracking {
    /// x (mm).
    pub x_mm: ErrorStats,
    /// y (mm).
    pub y_mm: ErrorStats,
    /// ψ (mrad).
    pub psi_mrad: ErrorStats,
    /// ‖(eₓ, e_y)‖ (mm).
    pub position_mm: ErrorStats,
    /// Where `[time_scaling]` slowed the reference: how far its path time fell behind the
    /// trajectory's time at most (s), and in the last running cycle (0 without).
    pub path_lag_max_s: f64,
    /// The same in the last running cycle (s).
    pub path_lag_final_s: f64,
}

/// One drive.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DriveMetrics {
    /// Node 1..4.
    pub node: u8,
    /// Commanded current (A).
    pub current_cmd_a: Stats,
    /// Measured current (A).
    pub current_meas_a: Stats,
    /// Torque (N m).
    pub torque_nm: Stats,
    /// Cycles with missing feedback.
    pub feedback_missing_cycles: u64,
    /// Measured current while the reference stands still (A), over running cycles: a
    /// hold's current, what keeps the platform where it is (its drift over weeks is wear).
    pub hold_current_meas_a: Stats,
    /// Measured minus commanded current, mean over running cycles (A): the current
    /// loop's offset.
    pub current_offset_a: f64,
    /// The highest I²t thermal load of the run (1 = the drive trips;
    /// [`quartet_model::thermal`]) by the robot description's ratings, from the measured
    /// current; `None` when the recording has no robot description.
    pub i2t_peak: Option<f64>,
}

/// The unproductive part of the sum channels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Unproductive {
    /// Mean (N m).
    pub mean_nm: f64,
    /// RMS (N m).
    pub rms_nm: f64,
    /// Largest (N m).
    pub max_nm: f64,
    /// At the last running cycle (N m).
    pub final_nm: f64,
}

/// Deadline statistics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Timing {
    /// Wake-up lateness (µs).
    pub lateness_us: Percentiles,
    /// Wake → command sent (µs).
    pub compute_us: Percentiles,
    /// Feedback age at wake-up, fresh samples of all drives (µs).
    pub feedback_age_us: Percentiles,
    /// Cycles flagged as overruns.
    pub overruns: u64,
}

/// One identifier in one direction.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct IdRow {
    /// "rx" or "tx".
    pub dir: String,
    /// Identifier.
    pub id: u32,
    /// Extended frame format.
    pub extended: bool,
    /// DBC message name ("" if unknown).
    pub name: String,
    /// Frames.
    pub frames: u64,
    /// Frames per second of loop time.
    pub rate_hz: f64,
    /// Bit times.
    pub bits: u64,
    /// Bad CRC byte.
    pub crc_errors: u64,
    /// Not accepted by the DBC.
    pub foreign: u64,
}

/// Bus statistics.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct BusMetrics {
    /// Bit rate the load refers to (bit/s).
    pub bitrate: u32,
    /// Measured load (%).
    pub load_percent: f64,
    /// Frames received.
    pub rx_frames: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// Received frames with a bad CRC.
    pub rx_crc_errors: u64,
    /// Received frames the DBC does not accept.
    pub rx_foreign: u64,
    /// Per identifier.
    pub ids: Vec<IdRow>,
    /// Why the load cannot be right, when it cannot (see [`implausible_load`]).
    pub implausible: Option<String>,
}

/// The measured load is bits over the span of the recorded cycles (N cycles × T, T from
/// the recorded configuration): a bus cannot carry more than its bit rate, so a load over
/// 100 % says the span is wrong (cycles missing or out of order, or a period the loop did
/// not run at), never that the bus was that busy.
pub fn implausible_load(load_percent: f64, cycles: usize, period_s: f64) -> Option<String> {
    (load_percent > 100.0).then(|| {
        format!(
            "a load of {load_percent:.0} % cannot be (a bus carries at most its bit rate): the span it refers to, \
             {cycles} cycles × {:.0} µs, is not the time the frames took; cycles are missing or \
             out of order, or the loop did not run at the recorded period",
            period_s * 1e6
        )
    })
}

/// One transition.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Transition {
    /// The control cycle of the transition.
    pub k: u64,
    /// k · T (s).
    pub t_s: f64,
    /// The safety state left.
    pub from: String,
    /// The safety state entered.
    pub to: String,
    /// The logged message.
    pub message: String,
    /// A fault.
    pub fault: bool,
}

/// Everything, with stable keys.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Metrics {
    /// Key layout version.
    pub schema: u32,
    /// The file and how much of it was read.
    pub file: super::read::Recovery,
    /// The run.
    pub run: RunInfo,
    /// Tracking.
    pub tracking: Tracking,
    /// Drives 1..4.
    pub drives: Vec<DriveMetrics>,
    /// ∫Σuᵢ² dt (N² m² s).
    pub motor_load_n2m2s: f64,
    /// ‖(I − P)S‖.
    pub unproductive: Unproductive,
    /// Deadlines.
    pub timing: Timing,
    /// Bus.
    pub bus: BusMetrics,
    /// Safety-state timeline.
    pub safety: Vec<Transition>,
    /// The daemon's own totals (complete recordings).
    pub daemon_summary: Option<super::read::SessionSummary>,
    /// The plant's ground truth and what was injected (with `--truth`).
    pub truth: Option<TruthSummary>,
}

/// Computes the metrics.
pub fn compute(rec: &Recording, period_s: f64, truth: Option<TruthSummary>) -> Metrics {
    let mut acc = Accumulator::new(period_s).rated(rec.metadata.get("robot").map(String::as_str));
    for c in &rec.cycles {
        acc.push(c);
    }
    acc.finish(rec, truth)
}

/// Stats of a series as it comes: the same sums, in the same order, as `Stats::of` on the
/// whole series.
#[derive(Clone, Copy, Debug, Default)]
struct RunningStats {
    n: usize,
    s: f64,
    s2: f64,
    m: f64,
    last: f64,
}

impl RunningStats {
    fn push(&mut self, x: f64) {
        self.n += 1;
        self.s += x;
        self.s2 += x * x;
        self.m = self.m.max(x.abs());
        self.last = x;
    }

    fn stats(&self) -> Stats {
        let n = self.n.max(1) as f64;
        Stats {
            mean: self.s / n,
            rms: (self.s2 / n).sqrt(),
            max_abs: self.m,
        }
    }

    fn error_stats(&self) -> ErrorStats {
        let s = self.stats();
        ErrorStats {
            rms: s.rms,
            max_abs: s.max_abs,
            last: if self.n == 0 { 0.0 } else { self.last },
        }
    }
}

/// Percentiles of a series as it comes: each finite value with its count, in
/// [`f64::total_cmp`] order, exact ([`Percentiles::of`]'s to the bit, the mean summed in
/// ascending order as there) for up to [`EXACT_VALUES`] distinct values; beyond, the values
/// are counted in bins of relative width [`BIN_RESOLUTION`] (the float's 10 leading mantissa
/// bits), so that memory stays bounded whatever the recording's length.
#[derive(Clone, Debug, Default)]
pub(crate) struct Counts {
    n: u64,
    values: std::collections::BTreeMap<i64, u64>,
    /// Low bits cleared from each key once binned (0: exact).
    shift: u32,
    /// The sum in arrival order (the mean once binned).
    sum: f64,
}

/// Mantissa bits a bin drops: 52 − 10.
const BIN_SHIFT: u32 = 42;

/// An `f64`'s place in [`f64::total_cmp`]'s order, as an integer.
fn total_key(x: f64) -> i64 {
    let b = x.to_bits() as i64;
    b ^ ((((b >> 63) as u64) >> 1) as i64)
}

fn of_key(k: i64) -> f64 {
    f64::from_bits((k ^ ((((k >> 63) as u64) >> 1) as i64)) as u64)
}

impl Counts {
    /// Finite values pushed.
    pub(crate) fn len(&self) -> u64 {
        self.n
    }

    /// The value of rank `r` (1-based, in [`f64::total_cmp`] order; a bin's upper end once
    /// binned); `None` outside 1..=len.
    pub(crate) fn at_rank(&self, r: u64) -> Option<f64> {
        if r == 0 || r > self.n {
            return None;
        }
        let mut seen = 0;
        for (&k, &c) in &self.values {
            seen += c;
            if seen >= r {
                return Some(self.value_of(k));
            }
        }
        None
    }

    pub(crate) fn push(&mut self, x: f64) {
        if !x.is_finite() {
            return;
        }
        if self.n == 0 {
            self.sum = -0.0; // as `Sum for f64` starts
        }
        self.n += 1;
        self.sum += x;
        *self.values.entry(total_key(x) >> self.shift).or_insert(0) += 1;
        if self.values.len() > EXACT_VALUES {
            self.bin();
        }
    }

    /// From exact values to bins (or to wider bins, should a series span more of them than
    /// [`EXACT_VALUES`]).
    fn bin(&mut self) {
        let to = if self.shift == 0 {
            BIN_SHIFT
        } else {
            self.shift + 4
        };
        let mut binned = std::collections::BTreeMap::new();
        for (k, c) in std::mem::take(&mut self.values) {
            *binned.entry((k << self.shift) >> to).or_insert(0) += c;
        }
        self.values = binned;
        self.shift = to;
    }

    /// The value a key stands for: itself, or its bin's upper end.
    fn value_of(&self, k: i64) -> f64 {
        if self.shift == 0 {
            of_key(k)
        } else {
            of_key((k << self.shift) | ((1i64 << self.shift) - 1))
        }
    }

    fn percentiles(&self) -> Percentiles {
        let n = self.n as usize;
        if n == 0 {
            return Percentiles {
                exact: true,
                ..Percentiles::default()
            };
        }
        let rank = |q: f64| ((q * n as f64).ceil() as usize).clamp(1, n) as u64;
        let wanted = [rank(0.5), rank(0.99), rank(0.999)];
        let mut found = [0.0; 3];
        // From -0.0, as `Sum for f64` starts.
        let (mut seen, mut sum, mut max) = (0u64, -0.0, 0.0);
        for (&k, &c) in &self.values {
            let v = self.value_of(k);
            for (w, f) in wanted.iter().zip(&mut found) {
                if seen < *w && *w <= seen + c {
                    *f = v;
                }
            }
            if self.shift == 0 {
                for _ in 0..c {
                    sum += v;
                }
            }
            seen += c;
            max = v;
        }
        Percentiles {
            n: n as u64,
            p50: found[0],
            p99: found[1],
            p999: found[2],
            max,
            mean: if self.shift == 0 { sum } else { self.sum } / n as f64,
            exact: self.shift == 0,
        }
    }
}

/// The drives' I²t loads and their peaks, by a rating.
#[derive(Clone, Debug)]
struct DrivesThermal {
    load: [Thermal; 4],
    peak: [f64; 4],
    /// The continuous current rating (A).
    continuous_a: f64,
    /// The thermal time constant (s).
    tau_s: f64,
}

/// The metrics of a recording gathered cycle by cycle ([`Accumulator::push`]), then
/// finished with what the recording holds beside its cycles ([`Accumulator::finish`]): what
/// [`compute`] does with a recording in memory, and a streamed read with one chunk at a time.
#[derive(Clone, Debug)]
pub struct Accumulator {
    period_s: f64,
    cycles: u64,
    running: u64,
    last_state: Option<u8>,
    /// x, y, ψ (mm, mm, mrad) and the position error (mm), over running cycles.
    errors: [RunningStats; 4],
    path_lag_max_s: f64,
    path_lag_final_s: f64,
    current_cmd: [RunningStats; 4],
    current_meas: [RunningStats; 4],
    torque: [RunningStats; 4],
    feedback_missing: [u64; 4],
    hold_meas: [RunningStats; 4],
    offset: [RunningStats; 4],
    last_ref: Option<[f64; 3]>,
    /// The drives' I²t, with the robot's ratings.
    thermal: Option<DrivesThermal>,
    motor_load: f64,
    unproductive: RunningStats,
    lateness: Counts,
    compute: Counts,
    ages: Counts,
    overruns: u64,
}

impl Accumulator {
    /// Nothing gathered yet, for a loop of `period_s`.
    pub fn new(period_s: f64) -> Self {
        Accumulator {
            period_s,
            cycles: 0,
            running: 0,
            last_state: None,
            errors: Default::default(),
            path_lag_max_s: 0.0,
            path_lag_final_s: 0.0,
            current_cmd: Default::default(),
            current_meas: Default::default(),
            torque: Default::default(),
            feedback_missing: [0; 4],
            hold_meas: Default::default(),
            offset: Default::default(),
            last_ref: None,
            thermal: None,
            motor_load: 0.0,
            unproductive: RunningStats::default(),
            lateness: Counts::default(),
            compute: Counts::default(),
            ages: Counts::default(),
            overruns: 0,
        }
    }

    /// For a recording of this metadata: its loop period (`None` when it says none) and its
    /// robot's drive ratings ([`Accumulator::rated`]).
    pub fn of_metadata(meta: &std::collections::BTreeMap<String, String>) -> Option<Self> {
        let period_s = quartet_record::read::period_of(meta)?;
        Some(Self::new(period_s).rated(meta.get("robot").map(String::as_str)))
    }

    /// With the drives' I²t by the ratings of the robot description `robot_text` (the
    /// recording's `robot` metadata); unchanged when it does not parse.
    pub fn rated(mut self, robot_text: Option<&str>) -> Self {
        let desc = robot_text.and_then(|t| quartet_model::description::Description::parse(t).ok());
        self.thermal = desc.map(|d| DrivesThermal {
            load: [Thermal::default(); 4],
            peak: [0.0; 4],
            continuous_a: d.drives.continuous_current_a,
            tau_s: d.drives.thermal_time_constant_s,
        });
        self
    }

    /// The next cycle, in order.
    pub fn push(&mut self, c: &quartet_record::read::Cycle) {
        self.cycles += 1;
        self.last_state = Some(c.state);
        if c.state == RUNNING {
            self.running += 1;
            let e = |axis: usize| (c.x_ref[axis] - c.x_est[axis]) * 1e3;
            let (ex, ey) = (e(0), e(1));
            self.errors[0].push(ex);
            self.errors[1].push(ey);
            self.errors[2].push(e(2));
            self.errors[3].push(ex.hypot(ey));
            self.path_lag_max_s = self.path_lag_max_s.max(c.path_lag_s);
            self.path_lag_final_s = c.path_lag_s;
            let still = self.last_ref == Some(c.x_ref);
            for i in 0..4 {
                self.current_cmd[i].push(c.i_cmd[i]);
                self.current_meas[i].push(c.fb_current[i]);
                self.torque[i].push(c.u[i]);
                self.offset[i].push(c.fb_current[i] - c.i_cmd[i]);
                if still {
                    self.hold_meas[i].push(c.fb_current[i]);
                }
            }
            self.motor_load += c.u.iter().map(|u| u * u).sum::<f64>() * self.period_s;
            self.unproductive.push(c.unproductive_norm);
        }
        self.last_ref = Some(c.x_ref);
        if let Some(t) = &mut self.thermal {
            for i in 0..4 {
                t.load[i].step(c.fb_current[i], t.continuous_a, t.tau_s, self.period_s);
                t.peak[i] = t.peak[i].max(t.load[i].load);
            }
        }
        for i in 0..4 {
            if c.k > 0 && c.state != STOPPED && !c.fb_fresh[i] {
                self.feedback_missing[i] += 1;
            }
            if c.fb_fresh[i] {
                self.ages.push(c.age_us[i]);
            }
        }
        self.lateness.push(c.lateness_us);
        self.compute.push(c.compute_us);
        self.overruns += c.overrun as u64;
    }

    /// The metrics: the cycles gathered, and from `rec` (whose `cycles` may be empty: a
    /// streamed read) the metadata, identifiers, events, summary and recovery.
    pub fn finish(self, rec: &Recording, truth: Option<TruthSummary>) -> Metrics {
        let period_s = self.period_s;
        let tracking = Tracking {
            x_mm: self.errors[0].error_stats(),
            y_mm: self.errors[1].error_stats(),
            psi_mrad: self.errors[2].error_stats(),
            position_mm: self.errors[3].error_stats(),
            path_lag_max_s: self.path_lag_max_s,
            path_lag_final_s: self.path_lag_final_s,
        };
        let drives = (0..4)
            .map(|i| DriveMetrics {
                node: i as u8 + 1,
                current_cmd_a: self.current_cmd[i].stats(),
                current_meas_a: self.current_meas[i].stats(),
                torque_nm: self.torque[i].stats(),
                feedback_missing_cycles: self.feedback_missing[i],
                hold_current_meas_a: self.hold_meas[i].stats(),
                current_offset_a: self.offset[i].stats().mean,
                i2t_peak: self.thermal.as_ref().map(|t| t.peak[i]),
            })
            .collect();
        let un = self.unproductive.stats();
        let unproductive = Unproductive {
            mean_nm: un.mean,
            rms_nm: un.rms,
            max_nm: un.max_abs,
            final_nm: if self.unproductive.n == 0 {
                0.0
            } else {
                self.unproductive.last
            },
        };
        let timing = Timing {
            lateness_us: self.lateness.percentiles(),
            compute_us: self.compute.percentiles(),
            feedback_age_us: self.ages.percentiles(),
            overruns: self.overruns,
        };
        let n_cycles = self.cycles as usize;
        let running = self.running;
        let motor_load = self.motor_load;
        let last_state = self
            .last_state
            .and_then(|s| STATES.get(s as usize))
            .copied()
            .unwrap_or("");
        let (bus, safety) = bus_and_safety(rec, n_cycles, period_s);
        Metrics {
            schema: 1,
            file: rec.recovery.clone(),
            run: RunInfo {
                controller: rec.metadata.get("controller").cloned().unwrap_or_default(),
                version: rec.metadata.get("version").cloned().unwrap_or_default(),
                period_s,
                cycles: n_cycles as u64,
                running_cycles: running,
                running_s: running as f64 * period_s,
                final_state: last_state.into(),
                identity: rec.identity.clone(),
                controllers: controllers_of(rec),
            },
            tracking,
            drives,
            motor_load_n2m2s: motor_load,
            unproductive,
            timing,
            bus,
            safety,
            daemon_summary: rec.summary.clone(),
            truth,
        }
    }
}

/// The run's controllers: the summary's, or the one it began with.
fn controllers_of(rec: &Recording) -> Vec<quartet_record::read::ControllerSpan> {
    match &rec.summary {
        Some(s) if !s.controllers.is_empty() => s.controllers.clone(),
        _ => rec
            .metadata
            .get("controller")
            .map(|c| quartet_record::read::ControllerSpan {
                from_cycle: 0,
                controller: c.clone(),
            })
            .into_iter()
            .collect(),
    }
}

/// The bus's figures from the identifiers' statistics over `n_cycles` of `period_s`, and
/// the safety transitions.
fn bus_and_safety(
    rec: &Recording,
    n_cycles: usize,
    period_s: f64,
) -> (BusMetrics, Vec<Transition>) {
    let span_s = n_cycles as f64 * period_s;
    let bitrate = quartet_dbc::BITRATE;
    let mut bus = BusMetrics {
        bitrate,
        ..BusMetrics::default()
    };
    let mut bits = 0u64;
    for ((dir, key), s) in &rec.ids {
        let id = key & 0x7FFF_FFFF;
        let extended = key >> 31 == 1;
        bits += s.bits;
        match dir {
            Dir::Rx => {
                bus.rx_frames += s.count;
                bus.rx_crc_errors += s.crc_errors;
                bus.rx_foreign += s.foreign;
            }
            Dir::Tx => bus.tx_frames += s.count,
        }
        let name = if extended {
            ""
        } else {
            // Named by the wire the run spoke (quartet.dbc or cia402.dbc).
            quartet_record::read::wire_of(&rec.metadata)
                .by_id(id as u16)
                .map_or("", |m| m.name)
        };
        bus.ids.push(IdRow {
            dir: dir.name().into(),
            id,
            extended,
            name: name.into(),
            frames: s.count,
            rate_hz: if span_s > 0.0 {
                s.count as f64 / span_s
            } else {
                0.0
            },
            bits: s.bits,
            crc_errors: s.crc_errors,
            foreign: s.foreign,
        });
    }
    bus.load_percent = if span_s > 0.0 {
        bits as f64 / (span_s * bitrate as f64) * 100.0
    } else {
        0.0
    };
    bus.implausible = implausible_load(bus.load_percent, n_cycles, period_s);
    let safety = rec
        .events
        .iter()
        .map(|e| Transition {
            k: e.k,
            t_s: e.k as f64 * period_s,
            from: e.from.clone(),
            to: e.to.clone(),
            message: e.message.clone(),
            fault: e.fault,
        })
        .collect();
    (bus, safety)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A series with repeats, negative zeros, NaN and infinities, as times come.
    fn series(seed: u64, n: usize) -> Vec<f64> {
        let mut x = seed;
        (0..n)
            .map(|i| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                match (x >> 60, i % 97) {
                    (_, 13) => f64::NAN,
                    (_, 41) => f64::INFINITY,
                    (_, 77) => -0.0,
                    (0..=5, _) => ((x >> 20) % 50) as f64 * 1e-3, // many repeats
                    _ => ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.3) * 1e3,
                }
            })
            .collect()
    }

    #[test]
    fn streamed_percentiles_and_stats_are_the_whole_series_to_the_bit() {
        for (seed, n) in [(1, 0), (2, 1), (3, 7), (4, 1000), (5, 100_003)] {
            let v = series(seed, n);
            let mut c = Counts::default();
            let mut r = RunningStats::default();
            for &x in &v {
                c.push(x);
                if x.is_finite() {
                    r.push(x);
                }
            }
            let whole = Percentiles::of(v.clone());
            let streamed = c.percentiles();
            let bits = |p: &Percentiles| [p.p50, p.p99, p.p999, p.max, p.mean].map(f64::to_bits);
            assert_eq!(streamed.n, whole.n, "seed {seed}");
            assert_eq!(
                bits(&streamed),
                bits(&whole),
                "seed {seed}: {streamed:?} vs {whole:?}"
            );
            let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
            let (a, b) = (r.stats(), Stats::of(finite.iter().copied()));
            assert_eq!(
                [a.mean, a.rms, a.max_abs].map(f64::to_bits),
                [b.mean, b.rms, b.max_abs].map(f64::to_bits)
            );
            assert_eq!(r.error_stats(), ErrorStats::of(&finite));
        }
    }
    #[test]
    fn beyond_its_bound_a_series_is_binned_within_the_stated_resolution() {
        // Whole nanoseconds as µs over four decades, more distinct values than kept exactly.
        let n = EXACT_VALUES * 3;
        let v: Vec<f64> = (0..n)
            .map(|i| {
                let x = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 24;
                (1 + x % 20_000_000) as f64 * 1e-3
            })
            .collect();
        let mut c = Counts::default();
        for &x in &v {
            c.push(x);
        }
        assert!(c.values.len() <= EXACT_VALUES, "{} bins", c.values.len());
        let (p, whole) = (c.percentiles(), Percentiles::of(v.clone()));
        assert!(!p.exact && whole.exact);
        assert_eq!(p.n, whole.n);
        for (got, want) in [
            (p.p50, whole.p50),
            (p.p99, whole.p99),
            (p.p999, whole.p999),
            (p.max, whole.max),
        ] {
            // The bin's upper end: never below the value, at most the resolution above.
            assert!(
                got >= want && got <= want * (1.0 + BIN_RESOLUTION),
                "{got} vs {want}"
            );
        }
        assert!(
            (p.mean - whole.mean).abs() <= whole.mean * 1e-12,
            "{} vs {}",
            p.mean,
            whole.mean
        );
        // Negative values and zero bin in order too.
        let mut d = Counts::default();
        for i in 0..(EXACT_VALUES + 10) {
            d.push(i as f64 * 1e-3 - 50.0);
        }
        let q = d.percentiles();
        assert!(!q.exact && q.p50 >= (EXACT_VALUES / 2) as f64 * 1e-3 - 50.0 - 1e-3);
    }

    use quartet_record::read::{read, ReadOptions};

    fn fixture() -> Recording {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/fixtures/f082af7/demo-gpc.mcap"
        );
        read(std::path::Path::new(path), ReadOptions::default()).unwrap()
    }

    #[test]
    fn a_plausible_load_is_not_flagged() {
        let m = compute(&fixture(), 1e-3, None);
        assert!(
            m.bus.load_percent > 30.0 && m.bus.load_percent < 100.0,
            "{}",
            m.bus.load_percent
        );
        assert_eq!(m.bus.implausible, None);
    }

    #[test]
    fn a_load_over_the_bit_rate_is_flagged_in_the_metrics_and_the_report() {
        // The frames of 1102 cycles over the span of 50: what a file with cycles missing or
        // out of order gives.
        let mut rec = fixture();
        rec.cycles.truncate(50);
        let m = compute(&rec, 1e-3, None);
        assert!(m.bus.load_percent > 500.0, "{}", m.bus.load_percent);
        let w = m.bus.implausible.as_deref().unwrap();
        assert!(
            w.starts_with(&format!("a load of {:.0} % cannot be", m.bus.load_percent)),
            "{w}"
        );
        assert!(w.contains("50 cycles × 1000 µs"), "{w}");
        assert!(crate::report::markdown(&m, &[]).contains(" — IMPLAUSIBLE: a load of"));
        // Just at the bit rate is possible; just above is not.
        assert_eq!(implausible_load(100.0, 10, 1e-3), None);
        assert!(implausible_load(100.01, 10, 1e-3).is_some());
    }
}
