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
}

impl Percentiles {
    /// Nearest rank: the ⌈q·n⌉-th smallest value.
    pub fn of(mut v: Vec<f64>) -> Self {
        v.retain(|x| x.is_finite());
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n == 0 {
            return Percentiles::default();
        }
        let q = |q: f64| v[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        Percentiles {
            n: n as u64,
            p50: q(0.5),
            p99: q(0.99),
            p999: q(0.999),
            max: v[n - 1],
            mean: v.iter().sum::<f64>() / n as f64,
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
    let running: Vec<_> = rec.cycles.iter().filter(|c| c.state == RUNNING).collect();
    let err = |axis: usize, scale: f64| -> Vec<f64> {
        running
            .iter()
            .map(|c| (c.x_ref[axis] - c.x_est[axis]) * scale)
            .collect()
    };
    let ex = err(0, 1e3);
    let ey = err(1, 1e3);
    let epos: Vec<f64> = ex.iter().zip(&ey).map(|(a, b)| a.hypot(*b)).collect();
    let tracking = Tracking {
        x_mm: ErrorStats::of(&ex),
        y_mm: ErrorStats::of(&ey),
        psi_mrad: ErrorStats::of(&err(2, 1e3)),
        position_mm: ErrorStats::of(&epos),
        path_lag_max_s: running.iter().map(|c| c.path_lag_s).fold(0.0, f64::max),
        path_lag_final_s: running.last().map_or(0.0, |c| c.path_lag_s),
    };
    let drives = (0..4)
        .map(|i| DriveMetrics {
            node: i as u8 + 1,
            current_cmd_a: Stats::of(running.iter().map(|c| c.i_cmd[i])),
            current_meas_a: Stats::of(running.iter().map(|c| c.fb_current[i])),
            torque_nm: Stats::of(running.iter().map(|c| c.u[i])),
            feedback_missing_cycles: rec
                .cycles
                .iter()
                .filter(|c| c.k > 0 && c.state != STOPPED && !c.fb_fresh[i])
                .count() as u64,
        })
        .collect();
    let motor_load = running
        .iter()
        .map(|c| c.u.iter().map(|u| u * u).sum::<f64>() * period_s)
        .sum();
    let un = Stats::of(running.iter().map(|c| c.unproductive_norm));
    let unproductive = Unproductive {
        mean_nm: un.mean,
        rms_nm: un.rms,
        max_nm: un.max_abs,
        final_nm: running.last().map_or(0.0, |c| c.unproductive_norm),
    };
    let ages: Vec<f64> = rec
        .cycles
        .iter()
        .flat_map(|c| (0..4).filter(|i| c.fb_fresh[*i]).map(|i| c.age_us[i]))
        .collect();
    let timing = Timing {
        lateness_us: Percentiles::of(rec.cycles.iter().map(|c| c.lateness_us).collect()),
        compute_us: Percentiles::of(rec.cycles.iter().map(|c| c.compute_us).collect()),
        feedback_age_us: Percentiles::of(ages),
        overruns: rec.cycles.iter().filter(|c| c.overrun).count() as u64,
    };
    let span_s = rec.cycles.len() as f64 * period_s;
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
    bus.implausible = implausible_load(bus.load_percent, rec.cycles.len(), period_s);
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
    let last_state = rec
        .cycles
        .last()
        .and_then(|c| STATES.get(c.state as usize))
        .copied()
        .unwrap_or("");
    Metrics {
        schema: 1,
        file: rec.recovery.clone(),
        run: RunInfo {
            controller: rec.metadata.get("controller").cloned().unwrap_or_default(),
            version: rec.metadata.get("version").cloned().unwrap_or_default(),
            period_s,
            cycles: rec.cycles.len() as u64,
            running_cycles: running.len() as u64,
            running_s: running.len() as f64 * period_s,
            final_state: last_state.into(),
            identity: rec.identity.clone(),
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

#[cfg(test)]
mod tests {
    use super::*;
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
