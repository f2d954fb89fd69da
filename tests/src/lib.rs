//! Shared helpers of the end-to-end and vcan tests.

pub mod hil;

use std::path::PathBuf;

use quartet_dbc::e2e::AliveCounter;
use quartet_dbc::{
    CanFrame, CurrentCommand, CurrentEnable, DriveControl, MessageDef, Request, MESSAGES,
};
use serde_json::{json, Map, Value};

/// A small deterministic generator (xorshift64*), so that test data is reproducible
/// without a dependency.
pub struct Rng(u64);

impl Rng {
    /// A generator from a non-zero seed.
    pub fn new(seed: u64) -> Self {
        Rng(seed.max(1))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in lo..=hi.
    pub fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next_u64() % ((hi - lo) as u64 + 1)) as i64
    }
}

/// A frame of quartet.dbc with random in-range signal values, and what it carries in
/// physical units (the alive counter included, the CRC left out).
pub fn random_message_frame(
    m: &'static MessageDef,
    rng: &mut Rng,
    counter: u8,
) -> (CanFrame, Value) {
    let mut values = Map::new();
    let frame = m
        .encode_with(
            |s| {
                if s.is_e2e() {
                    return None;
                }
                let (lo, hi) = s.raw_limits();
                let rmin = (((s.min - s.offset) / s.factor).round() as i64).max(lo);
                let rmax = (((s.max - s.offset) / s.factor).round() as i64).min(hi);
                let phys = s.raw_to_phys(rng.range(rmin, rmax));
                values.insert(s.name.into(), json!(phys));
                Some(phys)
            },
            counter,
        )
        .expect("in-range values encode");
    values.insert("AliveCounter".into(), json!(counter & 0x0F));
    (
        frame,
        json!({"frame": frame.to_string(), "message": m.name, "signals": values}),
    )
}

/// `n` random frames of every message, interleaved message by message, with each
/// message's alive counter running from 0.
pub fn random_traffic(n: usize, seed: u64) -> Vec<(CanFrame, Value)> {
    let mut rng = Rng::new(seed);
    let mut out = Vec::new();
    for k in 0..n {
        for m in &MESSAGES {
            out.push(random_message_frame(m, &mut rng, k as u8));
        }
    }
    out
}

/// A plain controller node: builds command and control frames with their counters and CRCs.
#[derive(Default)]
pub struct ControllerNode {
    cmd: AliveCounter,
    ctl: AliveCounter,
}

impl ControllerNode {
    /// A CurrentCommand with these setpoints (A), every drive applying its setpoint.
    pub fn command(&mut self, currents: [f64; 4]) -> CanFrame {
        let mut c = CurrentCommand::new();
        for (i, a) in currents.iter().enumerate() {
            let n = i as u8 + 1;
            c.set_current_setpoint_a(n, *a)
                .unwrap()
                .set_current_enable(n, CurrentEnable::ApplySetpoint)
                .unwrap();
        }
        c.seal(self.cmd.next_value())
    }

    /// A DriveControl request to `node` (0 = all).
    pub fn control(&mut self, node: u8, r: Request) -> CanFrame {
        let mut c = DriveControl::new();
        c.set_target_node(node).unwrap().set_request(r);
        c.seal(self.ctl.next_value())
    }
}

/// Encoder counts as a receiver reads them: the sign-extended 20-bit value.
pub fn signed_counts(raw: u32) -> i64 {
    let r = raw as i64;
    if r >= 1 << 19 {
        r - (1 << 20)
    } else {
        r
    }
}

/// Where the workspace's binaries are: `$QUARTET_BIN_DIR`, or the folder above this test
/// executable (`target/<profile>/` when run by cargo).
pub fn bin_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("QUARTET_BIN_DIR") {
        return PathBuf::from(d);
    }
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent()
        .and_then(|p| p.parent())
        .expect("target/<profile>/deps/<test>")
        .to_path_buf()
}
