//! The per-cycle messages as generated from `proto/quartet.proto` (prost), and the
//! FileDescriptorSet a recording carries as their schema: a recording's and the live view's
//! [`Cycle`] ([`cycle_message`]), and the per-topic messages the recordings of 2026-12-15 to
//! 2026-12-18 hold (read on).
#![allow(missing_docs)] // documented in the .proto, whose comments prost copies

include!(concat!(env!("OUT_DIR"), "/quartet.rs"));

/// The FileDescriptorSet of `quartet.proto`: every per-cycle channel's schema data.
pub const DESCRIPTOR: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/quartet_descriptor.bin"));

use crate::messages::Topic;
use crate::types::{CycleRecord, Dir, FrameRecord};

/// How a topic is recorded and served live: its schema and its messages' encoding.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChannelSchema {
    /// The schema's name (`quartet.ControlState`; `foxglove.Log`).
    pub name: &'static str,
    /// `protobuf` (the data a FileDescriptorSet) or `jsonschema`.
    pub encoding: &'static str,
    /// The schema itself.
    pub data: Vec<u8>,
    /// The messages' encoding: `protobuf` or `json`.
    pub message_encoding: &'static str,
}

/// How a recording and the live view write a topic: `/control/state` as one [`Cycle`] a
/// control cycle, the rest as in the per-topic layout ([`channel_schema`]; the frame topics
/// only for frames no cycle record came to hold).
pub fn recording_schema(topic: Topic) -> ChannelSchema {
    match topic {
        Topic::State => ChannelSchema {
            name: "quartet.Cycle",
            encoding: "protobuf",
            data: DESCRIPTOR.to_vec(),
            message_encoding: "protobuf",
        },
        _ => channel_schema(topic),
    }
}

/// A topic in the per-topic layout that recordings had from 2026-12-15 to 2026-12-18 (and
/// the live view until then): the per-cycle topics in protobuf ([`DESCRIPTOR`]);
/// `/events` and `/session/summary`, a few messages a run, in JSON (the Log panel's
/// `foxglove.Log`).
pub fn channel_schema(topic: Topic) -> ChannelSchema {
    let pb = |name| ChannelSchema {
        name,
        encoding: "protobuf",
        data: DESCRIPTOR.to_vec(),
        message_encoding: "protobuf",
    };
    match topic {
        Topic::Rx | Topic::Tx => pb("quartet.CanFrames"),
        Topic::Feedback => pb("quartet.DriveFeedback"),
        Topic::State => pb("quartet.ControlState"),
        Topic::Timing => pb("quartet.LoopTiming"),
        Topic::Events | Topic::Summary => {
            let (name, data) = topic.json_schema().expect("a JSON topic");
            ChannelSchema {
                name,
                encoding: "jsonschema",
                data,
                message_encoding: "json",
            }
        }
    }
}

/// A recording's message of one cycle: the cycle record and the frames it took and sent
/// (`frames`, in the order the cycle met them; a frame of an earlier cycle, whose record
/// was lost, with its `cycles_before`).
pub fn cycle_message(c: &CycleRecord, frames: &[FrameRecord]) -> Cycle {
    // The frames' times from the cycle's planned wake-up.
    let planned = c.t_ns as i64;
    let frame = |f: &FrameRecord| Frame {
        dt_ns: f.t_ns as i64 - planned,
        id: f.frame.id(),
        extended: f.frame.is_extended(),
        data: f.frame.data().to_vec(),
        cycles_before: c.k.saturating_sub(f.k).min(u32::MAX as u64) as u32,
    };
    let rx: Vec<Frame> = frames
        .iter()
        .filter(|f| f.dir == Dir::Rx)
        .map(frame)
        .collect();
    let tx: Vec<Frame> = frames
        .iter()
        .filter(|f| f.dir == Dir::Tx)
        .map(frame)
        .collect();
    let drives = (0..4)
        .map(|i| {
            let s = c.fb_status[i];
            let node = i as u32 + 1;
            let age = c.fb_age_ns[i];
            // An age the frames give (a fresh drive's, from its frame) is left out.
            let given = c.fb_fresh[i] && age_from_frames(&rx, node) == Some(age as i64);
            CycleDrive {
                node,
                counts: c.fb_counts[i],
                current_ma: (c.fb_current[i] * 1e3).round() as i32,
                fresh: c.fb_fresh[i],
                enabled: s & 1 != 0,
                watchdog: s & 2 != 0,
                overcurrent: s & 4 != 0,
                fault: s & 8 != 0,
                age_us: (age != u64::MAX && !given)
                    .then(|| ((age + 500) / 1000).min(u32::MAX as u64) as u32),
            }
        })
        .collect();
    let err: [f64; 2] = std::array::from_fn(|i| c.x_ref[i] - c.x_est[i]);
    Cycle {
        k: c.k,
        state: c.state.name().to_string(),
        t_run_us: (c.t_run_s * 1e6).round().max(0.0) as u64,
        reference: Some(PoseF::of(&c.x_ref)),
        estimate: Some(PoseF::of(&c.x_est)),
        velocity: Some(PoseF::of16(&c.xdot_est)),
        error_mm: error_mm(&err),
        u_nm: c.u.map(sig16).to_vec(),
        h: c.h.map(sig16).to_vec(),
        sum_nm: c.sum.map(sig16).to_vec(),
        unproductive_norm_nm: sig16(norm(&c.unproductive)),
        gpc_cost: sig16(c.cost),
        path_lag_s: c.path_lag_s as f32,
        drives,
        lateness_ns: c.lateness_ns,
        compute_ns: c.compute_ns,
        overrun: c.overrun,
        rx,
        tx,
    }
}

/// The identifier of node `node`'s feedback: quartet.dbc's DriveFeedback1..4 and CiA 402's
/// TPDO1 (CiA 301: 0x180 + node-ID) alike.
pub const fn feedback_id(node: u32) -> u32 {
    0x180 + node
}

/// The age a cycle's frames give node `node`'s feedback (ns): the cycle's planned wake-up
/// less the time of the last frame in `rx` with its feedback identifier (`None`: no such
/// frame).
pub fn age_from_frames(rx: &[Frame], node: u32) -> Option<i64> {
    rx.iter()
        .rev()
        .find(|f| f.id == feedback_id(node) && !f.extended && f.cycles_before == 0)
        .map(|f| -f.dt_ns)
}

/// ‖(x, y) of the error‖ (mm).
fn error_mm(err: &[f64]) -> f32 {
    ((err[0] * err[0] + err[1] * err[1]).sqrt() * 1e3) as f32
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|v| v * v).sum::<f64>().sqrt()
}

impl From<&FrameRecord> for CanFrame {
    fn from(f: &FrameRecord) -> Self {
        CanFrame {
            t_ns: f.t_ns,
            k: f.k,
            id: f.frame.id(),
            extended: f.frame.is_extended(),
            data: f.frame.data().to_vec(),
        }
    }
}

impl Pose {
    #[cfg(test)] // the per-topic messages' encoder (tests)
    fn of(v: &[f64; 3]) -> Self {
        Pose {
            x: v[0],
            y: v[1],
            psi: v[2],
        }
    }

    /// [x, y, ψ].
    pub fn arr(&self) -> [f64; 3] {
        [self.x, self.y, self.psi]
    }
}

impl PoseF {
    fn of(v: &[f64; 3]) -> Self {
        PoseF {
            x: v[0] as f32,
            y: v[1] as f32,
            psi: v[2] as f32,
        }
    }

    /// With 16 significant bits ([`sig16`]).
    fn of16(v: &[f64; 3]) -> Self {
        PoseF {
            x: sig16(v[0]),
            y: sig16(v[1]),
            psi: sig16(v[2]),
        }
    }
}

/// `x` in single precision, rounded on to 16 significant bits (4.8 decimal digits,
/// relative step 2⁻¹⁵): a float whose lowest byte is zero, which the chunk compression
/// stores in a few bits. For the torques, forces, sum channels, velocities and the cost,
/// whose last digits are below what the rig resolves (a 5 mA current step is 2.1e-3 N m,
/// 16 bits of 0.6 N m are 9e-6).
pub fn sig16(x: f64) -> f32 {
    let f = x as f32;
    if !f.is_finite() {
        return f;
    }
    let r = f32::from_bits((f.to_bits() + 0x80) & !0xFF);
    if r.is_finite() {
        r
    } else {
        f
    }
}

#[cfg(test)] // the per-topic messages' encoder (tests)
fn floats(v: &[f64]) -> Vec<f32> {
    v.iter().map(|x| *x as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::sample_cycle;
    use prost::Message as _;

    /// The three per-cycle messages of a cycle record as the recordings of 2026-12-15 to
    /// 2026-12-18 wrote them (`/drive/feedback`, `/control/state`, `/loop/timing`): what the
    /// snapshots below pin, so that those recordings keep reading.
    fn cycle(c: &CycleRecord) -> (DriveFeedback, ControlState, LoopTiming) {
        let drives = (0..4)
            .map(|i| {
                let s = c.fb_status[i];
                Drive {
                    node: i as u32 + 1,
                    counts: c.fb_counts[i],
                    current_a: c.fb_current[i] as f32,
                    fresh: c.fb_fresh[i],
                    enabled: s & 1 != 0,
                    watchdog: s & 2 != 0,
                    overcurrent: s & 4 != 0,
                    fault: s & 8 != 0,
                    age_us: (c.fb_age_ns[i] != u64::MAX)
                        .then(|| (c.fb_age_ns[i] as f64 * 1e-3) as f32),
                }
            })
            .collect();
        let err = std::array::from_fn(|i| c.x_ref[i] - c.x_est[i]);
        let state = ControlState {
            k: c.k,
            state: c.state.name().to_string(),
            t_run_s: c.t_run_s,
            reference: Some(Pose::of(&c.x_ref)),
            estimate: Some(Pose::of(&c.x_est)),
            velocity: Some(PoseF::of(&c.xdot_est)),
            error: Some(PoseF::of(&err)),
            error_mm: error_mm(&err),
            u_nm: c.u.to_vec(),
            i_cmd_a: floats(&c.i_cmd),
            h: floats(&c.h),
            sum_nm: floats(&c.sum),
            unproductive_nm: floats(&c.unproductive),
            q1_error_rad: floats(&c.q1_err),
            gpc_cost: c.cost as f32,
            unproductive_norm_nm: norm(&c.unproductive) as f32,
            path_lag_s: c.path_lag_s as f32,
        };
        let timing = LoopTiming {
            k: c.k,
            lateness_ns: c.lateness_ns,
            compute_ns: c.compute_ns,
            overrun: c.overrun,
        };
        (DriveFeedback { k: c.k, drives }, state, timing)
    }

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    /// The bytes of each per-topic message, to the byte: what the live view serves and
    /// recordings of 2026-12-15 to 2026-12-18 hold (a change of the .proto that moves a tag
    /// or a type shows here first).
    #[test]
    fn messages_are_the_bytes_recordings_hold() {
        let (feedback, state, timing) = cycle(&sample_cycle());
        assert_eq!(hex(&feedback.encode_to_vec()), SNAPSHOT_FEEDBACK);
        assert_eq!(hex(&state.encode_to_vec()), SNAPSHOT_STATE);
        assert_eq!(hex(&timing.encode_to_vec()), "082a10f8cf0218c2de03");
        let f = FrameRecord {
            k: 7,
            t_ns: 123,
            dir: Dir::Tx,
            frame: quartet_dbc::CanFrame::new(0x10, &[0x30, 0x00, 0xBD]).unwrap(),
        };
        let batch = CanFrames {
            frames: vec![CanFrame::from(&f)],
        };
        assert_eq!(hex(&batch.encode_to_vec()), "0a0b087b100718102a033000bd");
    }

    /// What a reader decodes: the doubles as the loop computed them, the floats rounded
    /// once, the integers exact, an unknown age absent.
    #[test]
    fn decoded_values_keep_the_stated_precision() {
        let c = sample_cycle();
        let (feedback, state, timing) = cycle(&c);
        let state = ControlState::decode(&state.encode_to_vec()[..]).unwrap();
        assert_eq!(state.reference.unwrap().arr(), c.x_ref);
        assert_eq!(state.estimate.unwrap().arr(), c.x_est);
        assert_eq!(state.u_nm, c.u);
        assert_eq!(state.t_run_s, c.t_run_s);
        assert_eq!(state.i_cmd_a, c.i_cmd.map(|v| v as f32));
        assert_eq!(state.h, c.h.map(|v| v as f32));
        assert_eq!(state.path_lag_s, c.path_lag_s as f32);
        let e = state.error.unwrap();
        assert_eq!(e.x, (c.x_ref[0] - c.x_est[0]) as f32);
        assert_eq!(state.error_mm, 0.01746568063375738_f64 as f32); // the JSON snapshot's
        assert_eq!(state.state, "running");
        let feedback = DriveFeedback::decode(&feedback.encode_to_vec()[..]).unwrap();
        let ages: Vec<_> = feedback.drives.iter().map(|d| d.age_us).collect();
        assert_eq!(ages, [Some(120.0), Some(230.5), None, Some(1.0)]);
        assert_eq!(feedback.drives[3].counts, -1);
        assert!(feedback.drives[3].fault && !feedback.drives[3].watchdog);
        assert!(feedback.drives[1].watchdog && feedback.drives[2].overcurrent);
        let timing = LoopTiming::decode(&timing.encode_to_vec()[..]).unwrap();
        assert_eq!((timing.lateness_ns, timing.compute_ns), (21_500, 61_250));
    }

    /// The bytes of a recording's message of a cycle, to the byte: what recordings since
    /// 2026-12-18 hold, and what a reader decodes from them: the floats rounded once, the
    /// currents in mA, the ages in µs, the frames' times back to the ns.
    #[test]
    fn a_cycle_is_the_bytes_recordings_hold_and_decodes_at_the_stated_precision() {
        let c = sample_cycle();
        let planned = c.t_ns;
        let frame = |k, t_ns, dir, id, data: &[u8]| FrameRecord {
            k,
            t_ns,
            dir,
            frame: quartet_dbc::CanFrame::new(id, data).unwrap(),
        };
        // Drive 1's frame is of cycle 41 (whose record was lost), drive 2's gives its age
        // (230.5 µs), the command is sent at the planned wake-up.
        let frames = [
            frame(41, planned - 900_000, Dir::Rx, 0x181, &[1, 2, 3, 4, 5, 6]),
            frame(
                42,
                planned - 230_500,
                Dir::Rx,
                0x182,
                &[7, 8, 9, 10, 11, 12],
            ),
            frame(
                42,
                planned,
                Dir::Tx,
                0x100,
                &[0x30, 0x00, 0xBD, 0, 0, 0, 0, 0x5A],
            ),
        ];
        let bytes = cycle_message(&c, &frames).encode_to_vec();
        assert_eq!(hex(&bytes), SNAPSHOT_CYCLE);
        let m = Cycle::decode(&bytes[..]).unwrap();
        let single = |v: [f64; 3]| v.map(|x| x as f32);
        let p = m.estimate.unwrap();
        assert_eq!([p.x, p.y, p.psi], single(c.x_est));
        assert_eq!(m.u_nm, c.u.map(sig16));
        assert_eq!(m.t_run_us, 41_000);
        let ma: Vec<_> = m.drives.iter().map(|d| d.current_ma).collect();
        assert_eq!(ma, [250, -500, 750, -1000]);
        // Drive 2's age is its frame's; drive 3 has none yet.
        let ages: Vec<_> = m.drives.iter().map(|d| d.age_us).collect();
        assert_eq!(ages, [Some(120), None, None, Some(1)]);
        assert_eq!(age_from_frames(&m.rx, 2), Some(230_500));
        assert_eq!(
            age_from_frames(&m.rx, 1),
            None,
            "a frame of the cycle before"
        );
        assert_eq!((m.lateness_ns, m.compute_ns), (21_500, 61_250));
        // The frames' times from the planned wake-up.
        let rx: Vec<_> =
            m.rx.iter()
                .map(|f| ((planned as i64 + f.dt_ns) as u64, f.cycles_before, f.id))
                .collect();
        assert_eq!(
            rx,
            [(planned - 900_000, 1, 0x181), (planned - 230_500, 0, 0x182)]
        );
        assert_eq!((m.tx[0].dt_ns, m.tx[0].data.len()), (0, 8));
    }

    /// A node's feedback identifier is its feedback message on both wires: quartet.dbc's
    /// DriveFeedbackN and cia402.dbc's DriveTpdoN (CiA 301's TPDO1 COB-ID).
    #[test]
    fn the_feedback_identifier_is_each_wire_s_feedback_message() {
        for node in 1..=4u32 {
            let id = feedback_id(node) as u16;
            let native = quartet_dbc::QUARTET.by_id(id).map(|m| m.name);
            let cia402 = quartet_dbc::cia402::PROTOCOL.by_id(id).map(|m| m.name);
            assert_eq!(native, Some(format!("DriveFeedback{node}").as_str()));
            assert_eq!(cia402, Some(format!("DriveTpdo{node}").as_str()));
        }
    }

    /// 16 significant bits: the lowest byte zero, the value within half a step (2⁻¹⁶ of
    /// itself) of the single-precision one, rounded to nearest; zero, infinities and NaN
    /// as they are.
    #[test]
    fn sixteen_significant_bits_round_to_nearest_and_zero_the_lowest_byte() {
        let mut x = 1.0e-6f64;
        while x < 1.0e6 {
            for v in [x, -x, x * 1.000_01, x * 0.999_99] {
                let r = sig16(v);
                assert_eq!(r.to_bits() & 0xFF, 0, "{v}");
                let f = v as f32;
                assert!(
                    ((r - f) / f).abs() <= 2f32.powi(-16),
                    "{v}: {r} against {f}"
                );
                // No other 16-bit value is nearer.
                let step = f32::from_bits((r.to_bits() & !0xFF) + 0x100) - r;
                assert!((r - f).abs() <= step.abs() / 2.0, "{v}: {r} against {f}");
            }
            x *= 1.37;
        }
        assert_eq!(sig16(0.0), 0.0);
        assert_eq!(sig16(f64::INFINITY), f32::INFINITY);
        assert!(sig16(f64::NAN).is_nan());
        assert_eq!(sig16(1.0), 1.0);
        assert_eq!(sig16(f64::from(f32::MAX)), f32::MAX); // would round to infinity
    }

    /// The descriptor every recording carries names the messages the writer encodes.
    #[test]
    fn the_descriptor_is_quartet_proto() {
        let set = prost_types::FileDescriptorSet::decode(DESCRIPTOR).unwrap();
        let file = &set.file[0];
        assert_eq!(file.package.as_deref(), Some("quartet"));
        let names: Vec<_> = file
            .message_type
            .iter()
            .filter_map(|m| m.name.as_deref())
            .collect();
        for want in [
            "Cycle",
            "CanFrames",
            "DriveFeedback",
            "ControlState",
            "LoopTiming",
        ] {
            assert!(names.contains(&want), "{want} in {names:?}");
        }
    }

    const SNAPSHOT_CYCLE: &str = "082a120772756e6e696e6720a8c0022a0f0dcdcc4c3e15cdcc4c3e1dc2b8b23f320f0d06d04c3e158dc94c3e1daeb6b23f3a0f0d00d7233c1500d7a3bc1d009c443b4530148f3c4a1000cdcc3d00cd4cbe009a993e00cdccbe520c0000c03f000020c000cd4c3c5a1000d7233c00d7a33c00c3f53c00d7233d650012033b6d00380634754260653b7a0e080110d00f18f4032001280148787a0e080210a01f18e7072001280130017a0c080310f02e18dc0b280138017a0f0804100118cf0f20012801400148018001f8cf028801c2de039a011108bfee6d108103220601020304050628019a010f08c7911c10820322060708090a0b0ca2010d10800222083000bd000000005a";
    const SNAPSHOT_FEEDBACK: &str = "082a1213080110d00f1d0000803e200128014d0000f0421215080210a01f1d000000bf2001280130014d00806643120e080310f02e1d0000403f280138011214080410011d000080bf2001280140014d0000803f";
    const SNAPSHOT_STATE: &str = "082a120772756e6e696e6719cba145b6f3fda43f221b099a9999999999c93f119a9999999999c93f198744e74a1857f63f2a1b095f1ca6c7009ac93f11fe81cd943199c93f199fcdaacfd556f63f320f0d0ad7233c150ad7a3bc1da69b443b3a0f0d195c4eb715980950371d79f684384530148f3c4a209a9999999999b93f9a9999999999c9bf333333333333d33f9a9999999999d9bf52100000803e000000bf0000403f000080bf5a0c0000c03f000020c0cdcc4c3c62100ad7233c0ad7a33c8fc2f53c0ad7233d6a106f12833a6f1283ba6f12833a6f1283ba721017b7d13817b751b952499d3917b7d1b97dbd37063485016f12033b8d014260653b";
}
