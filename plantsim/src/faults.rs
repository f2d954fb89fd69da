//! Fault injection: what can go wrong between the drives and the daemon, seeded and
//! reproducible. From a TOML file (`--faults`) and command-line flags; every injection is
//! counted and summarised at exit.
//!
//! ```toml
//! drop_rx = 0.05            # frames to the drives lost (per drive: drop_rx_per_drive = [..])
//! drop_tx = 0.0             # frames from the drives lost
//! duplicate = 0.0           # frames from the drives sent twice
//! corrupt_crc = 0.0         # frames from the drives with a wrong CRC byte
//! extra_latency_us = 0.0    # added to every reply (real-time mode)
//! jitter_us = 0.0           # uniform 0..jitter added on top
//! [[stuck_encoder]]         # drive's encoder stops counting in [from_s, to_s)
//! drive = 2
//! from_s = 1.0
//! to_s = 1.5
//! [[encoder_glitch]]        # drive's count jumps by `counts` at at_s (and stays off)
//! drive = 1
//! at_s = 2.0
//! counts = 50
//! [[drive_fault]]           # drive enters Fault with this code at at_s
//! drive = 3
//! at_s = 3.0
//! code = "Overcurrent"
//! [[bus_silence]]           # nothing crosses the bus in [from_s, from_s + duration_s)
//! from_s = 4.0
//! duration_s = 0.05
//! [[heartbeat_loss]]        # drive's heartbeats lost in [from_s, from_s + duration_s),
//! drive = 2                 # everything else it sends arrives
//! from_s = 1.0
//! duration_s = 0.5
//! ```

use serde::Deserialize;

/// Fault codes by their DBC label.
pub fn fault_code_named(name: &str) -> Option<quartet_dbc::FaultCode> {
    use quartet_dbc::FaultCode::*;
    [
        NoFault,
        CommandWatchdog,
        Overcurrent,
        I2tOvertemperature,
        SupplyUndervoltage,
        SupplyOvervoltage,
        EncoderFault,
        CurrentSensorFault,
        InternalFault,
    ]
    .into_iter()
    .find(|c| c.label() == name)
}

/// An encoder that stops counting.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StuckEncoder {
    /// Drive 1..4.
    pub drive: u8,
    /// Start (s, simulated).
    pub from_s: f64,
    /// End (s).
    pub to_s: f64,
}

/// A miscount of the encoder.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EncoderGlitch {
    /// Drive 1..4.
    pub drive: u8,
    /// When (s).
    pub at_s: f64,
    /// Jump (counts, signed).
    pub counts: i64,
}

/// A drive fault.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DriveFault {
    /// Drive 1..4.
    pub drive: u8,
    /// When (s).
    pub at_s: f64,
    /// Fault code label of the DBC value table, e.g. "Overcurrent".
    pub code: String,
}

/// A window in which nothing crosses the bus.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BusSilence {
    /// Start (s).
    pub from_s: f64,
    /// Length (s).
    pub duration_s: f64,
}

/// A window in which one drive's heartbeats are lost (its other frames still arrive): a
/// heartbeat consumer's test.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HeartbeatLoss {
    /// Drive 1..4.
    pub drive: u8,
    /// Start (s).
    pub from_s: f64,
    /// Length (s).
    pub duration_s: f64,
}

/// Everything to inject.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct FaultPlan {
    /// Probability that a frame to the drives is lost (each drive independently).
    pub drop_rx: f64,
    /// Per-drive override of `drop_rx`.
    pub drop_rx_per_drive: Option<[f64; 4]>,
    /// Probability that a frame from a drive is lost.
    pub drop_tx: f64,
    /// Per-drive override of `drop_tx`.
    pub drop_tx_per_drive: Option<[f64; 4]>,
    /// Probability that a frame from a drive is sent twice.
    pub duplicate: f64,
    /// Probability that a frame from a drive carries a wrong CRC.
    pub corrupt_crc: f64,
    /// Extra reply latency (µs, real-time mode).
    pub extra_latency_us: f64,
    /// Uniform jitter on top (µs, real-time mode).
    pub jitter_us: f64,
    /// Stuck encoders.
    pub stuck_encoder: Vec<StuckEncoder>,
    /// Encoder glitches.
    pub encoder_glitch: Vec<EncoderGlitch>,
    /// Drive faults.
    pub drive_fault: Vec<DriveFault>,
    /// Bus silence windows.
    pub bus_silence: Vec<BusSilence>,
    /// Heartbeat loss windows.
    pub heartbeat_loss: Vec<HeartbeatLoss>,
}

/// A fault plan that cannot be used: the message names the key.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("fault plan: {0}")]
pub struct FaultError(pub String);

impl FaultPlan {
    /// Parses and validates a TOML fault plan.
    pub fn parse(text: &str) -> Result<Self, FaultError> {
        let plan: FaultPlan = toml::from_str(text)
            .map_err(|e| FaultError(quartet_model::description::toml_error_line(&e.to_string())))?;
        plan.validate()?;
        Ok(plan)
    }

    /// Checks probabilities, drives and times.
    pub fn validate(&self) -> Result<(), FaultError> {
        let prob = |k: &str, p: f64| {
            if (0.0..=1.0).contains(&p) {
                Ok(())
            } else {
                Err(FaultError(format!(
                    "{k} must be a probability in [0, 1], got {p}"
                )))
            }
        };
        prob("drop_rx", self.drop_rx)?;
        prob("drop_tx", self.drop_tx)?;
        prob("duplicate", self.duplicate)?;
        prob("corrupt_crc", self.corrupt_crc)?;
        for (k, v) in [
            ("drop_rx_per_drive", &self.drop_rx_per_drive),
            ("drop_tx_per_drive", &self.drop_tx_per_drive),
        ] {
            if let Some(ps) = v {
                for p in ps {
                    prob(k, *p)?;
                }
            }
        }
        for (k, v) in [
            ("extra_latency_us", self.extra_latency_us),
            ("jitter_us", self.jitter_us),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(FaultError(format!("{k} must be zero or positive, got {v}")));
            }
        }
        // An event at NaN, at infinity or before the start would never fire.
        let time = |k: &str, t: f64| {
            if t.is_finite() && t >= 0.0 {
                Ok(())
            } else {
                Err(FaultError(format!(
                    "{k} must be a time from the start on (s, finite, not negative), got {t}"
                )))
            }
        };
        let drive = |k: &str, d: u8| {
            if (1..=4).contains(&d) {
                Ok(())
            } else {
                Err(FaultError(format!("{k}.drive must be 1..4, got {d}")))
            }
        };
        for s in &self.stuck_encoder {
            drive("stuck_encoder", s.drive)?;
            time("stuck_encoder.from_s", s.from_s)?;
            time("stuck_encoder.to_s", s.to_s)?;
            if s.to_s <= s.from_s {
                return Err(FaultError(format!(
                    "stuck_encoder: to_s ({}) must be after from_s ({})",
                    s.to_s, s.from_s
                )));
            }
        }
        for g in &self.encoder_glitch {
            drive("encoder_glitch", g.drive)?;
            time("encoder_glitch.at_s", g.at_s)?;
        }
        for f in &self.drive_fault {
            drive("drive_fault", f.drive)?;
            time("drive_fault.at_s", f.at_s)?;
            if fault_code_named(&f.code).is_none() {
                return Err(FaultError(format!(
                    "drive_fault.code \"{}\" is not a fault code of quartet.dbc (e.g. Overcurrent, EncoderFault, InternalFault)",
                    f.code
                )));
            }
        }
        let length = |k: &str, d: f64| {
            if d.is_finite() && d > 0.0 {
                Ok(())
            } else {
                Err(FaultError(format!("{k} must be positive, got {d}")))
            }
        };
        for b in &self.bus_silence {
            time("bus_silence.from_s", b.from_s)?;
            length("bus_silence.duration_s", b.duration_s)?;
        }
        for h in &self.heartbeat_loss {
            drive("heartbeat_loss", h.drive)?;
            time("heartbeat_loss.from_s", h.from_s)?;
            length("heartbeat_loss.duration_s", h.duration_s)?;
        }
        Ok(())
    }

    /// Drop probability of frames to drive `i` (0-based).
    pub fn drop_rx_of(&self, i: usize) -> f64 {
        self.drop_rx_per_drive.map_or(self.drop_rx, |p| p[i])
    }

    /// Drop probability of frames from drive `i` (0-based).
    pub fn drop_tx_of(&self, i: usize) -> f64 {
        self.drop_tx_per_drive.map_or(self.drop_tx, |p| p[i])
    }

    /// Is the bus silent at `t`?
    pub fn silent(&self, t: f64) -> bool {
        self.bus_silence
            .iter()
            .any(|b| t >= b.from_s && t < b.from_s + b.duration_s)
    }

    /// Are drive `i`'s (0-based) heartbeats lost at `t`?
    pub fn heartbeat_lost(&self, i: usize, t: f64) -> bool {
        self.heartbeat_loss
            .iter()
            .any(|h| h.drive as usize == i + 1 && t >= h.from_s && t < h.from_s + h.duration_s)
    }

    /// Is drive `i`'s encoder stuck at `t`?
    pub fn stuck(&self, i: usize, t: f64) -> bool {
        self.stuck_encoder
            .iter()
            .any(|s| s.drive as usize == i + 1 && t >= s.from_s && t < s.to_s)
    }

    /// Sum of glitches of drive `i` up to `t`.
    pub fn glitch_offset(&self, i: usize, t: f64) -> i64 {
        self.encoder_glitch
            .iter()
            .filter(|g| g.drive as usize == i + 1 && t >= g.at_s)
            .map(|g| g.counts)
            .sum()
    }
}

/// What was injected and what the drives rejected.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Injected {
    /// Frames to the drives dropped (per drive).
    pub dropped_rx: [u64; 4],
    /// Frames from the drives dropped.
    pub dropped_tx: [u64; 4],
    /// Frames duplicated.
    pub duplicated: u64,
    /// Frames sent with a corrupted CRC.
    pub corrupted: u64,
    /// Frames lost to bus silence (both directions).
    pub silenced: u64,
    /// Feedback frames with a stuck encoder.
    pub stuck_samples: u64,
    /// Encoder glitches applied.
    pub glitches: u64,
    /// Drive faults raised by the plan.
    pub drive_faults: u64,
    /// Heartbeats lost (per drive).
    pub heartbeats_lost: [u64; 4],
}

/// The fault plan in the course of a run: which of its timed faults and glitches have
/// happened, and the count of everything injected.
#[derive(Clone, Debug)]
pub struct Injector {
    /// The plan.
    pub plan: FaultPlan,
    faults_done: Vec<bool>,
    glitches_done: Vec<bool>,
    /// What was injected so far.
    pub injected: Injected,
}

impl Injector {
    /// Nothing happened yet.
    pub fn new(plan: FaultPlan) -> Self {
        Injector {
            faults_done: vec![false; plan.drive_fault.len()],
            glitches_done: vec![false; plan.encoder_glitch.len()],
            plan,
            injected: Injected::default(),
        }
    }

    /// The next planned drive fault due by `t` that has not happened (each once, in the
    /// plan's order): (drive index 0..3, code), counted as injected.
    pub fn next_due_fault(&mut self, t: f64) -> Option<(usize, quartet_dbc::FaultCode)> {
        let k = (0..self.plan.drive_fault.len())
            .find(|&k| !self.faults_done[k] && t >= self.plan.drive_fault[k].at_s)?;
        self.faults_done[k] = true;
        let f = &self.plan.drive_fault[k];
        self.injected.drive_faults += 1;
        Some((
            f.drive as usize - 1,
            fault_code_named(&f.code).expect("validated"),
        ))
    }

    /// Counts the planned encoder glitches that began by `t` (each once).
    pub fn count_glitches(&mut self, t: f64) {
        for k in 0..self.plan.encoder_glitch.len() {
            if !self.glitches_done[k] && t >= self.plan.encoder_glitch[k].at_s {
                self.glitches_done[k] = true;
                self.injected.glitches += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_parse_and_bad_ones_name_the_key() {
        let p = FaultPlan::parse(
            "drop_rx = 0.05\n[[drive_fault]]\ndrive = 3\nat_s = 2.0\ncode = \"Overcurrent\"\n",
        )
        .unwrap();
        assert_eq!(p.drop_rx_of(2), 0.05);
        assert_eq!(p.drive_fault[0].drive, 3);
        assert_eq!(
            FaultPlan::parse("drop_rx = -0.1").unwrap_err().to_string(),
            "fault plan: drop_rx must be a probability in [0, 1], got -0.1"
        );
        assert!(FaultPlan::parse("drop_everything = 1")
            .unwrap_err()
            .to_string()
            .contains("unknown field `drop_everything`"));
        assert!(
            FaultPlan::parse("[[drive_fault]]\ndrive = 5\nat_s = 1\ncode = \"Overcurrent\"")
                .unwrap_err()
                .to_string()
                .contains("drive_fault.drive must be 1..4")
        );
        assert!(
            FaultPlan::parse("[[drive_fault]]\ndrive = 1\nat_s = 1\ncode = \"Meltdown\"")
                .unwrap_err()
                .to_string()
                .contains("not a fault code")
        );
        // Events that would never fire.
        for (plan, key) in [
            (
                "[[drive_fault]]\ndrive = 1\nat_s = nan\ncode = \"Overcurrent\"",
                "drive_fault.at_s",
            ),
            (
                "[[encoder_glitch]]\ndrive = 1\nat_s = -1.0\ncounts = 5",
                "encoder_glitch.at_s",
            ),
            (
                "[[stuck_encoder]]\ndrive = 1\nfrom_s = 0.5\nto_s = inf",
                "stuck_encoder.to_s",
            ),
            (
                "[[bus_silence]]\nfrom_s = -2.0\nduration_s = 1.0",
                "bus_silence.from_s",
            ),
        ] {
            let e = FaultPlan::parse(plan).unwrap_err().to_string();
            assert!(
                e.starts_with(&format!(
                    "fault plan: {key} must be a time from the start on"
                )),
                "{plan}: {e}"
            );
        }
        let s = FaultPlan::parse("[[bus_silence]]\nfrom_s = 1.0\nduration_s = 0.05").unwrap();
        assert!(s.silent(1.0) && s.silent(1.049) && !s.silent(1.05) && !s.silent(0.99));
        let h = FaultPlan::parse("[[heartbeat_loss]]\ndrive = 2\nfrom_s = 1.0\nduration_s = 0.5")
            .unwrap();
        assert!(h.heartbeat_lost(1, 1.0) && h.heartbeat_lost(1, 1.499));
        assert!(!h.heartbeat_lost(1, 1.5) && !h.heartbeat_lost(1, 0.99));
        assert!(!h.heartbeat_lost(0, 1.2), "drive 2 only");
        assert_eq!(
            FaultPlan::parse("[[heartbeat_loss]]\ndrive = 2\nfrom_s = 1.0\nduration_s = 0")
                .unwrap_err()
                .to_string(),
            "fault plan: heartbeat_loss.duration_s must be positive, got 0"
        );
        assert!(
            FaultPlan::parse("[[heartbeat_loss]]\ndrive = 0\nfrom_s = 1.0\nduration_s = 1")
                .unwrap_err()
                .to_string()
                .contains("heartbeat_loss.drive must be 1..4")
        );
    }
}
