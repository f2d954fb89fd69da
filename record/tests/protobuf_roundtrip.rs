//! A recording as the writer lays it out since 2026-12-18 (one protobuf `quartet.Cycle` a
//! cycle, its frames in it), read back by the reader: every frame, in cycle order, at its
//! time to the ns, every cycle's values at the precision `proto/quartet.proto` states,
//! frames whose cycle record was lost kept with their own cycle, and a file cut off while
//! the recorder was open still holding the frames of the chunks it had closed.

use std::path::PathBuf;
use std::time::Duration;

use quartet_dbc::CanFrame;
use quartet_record::read::{read, read_bytes, ReadOptions};
use quartet_record::{CycleRecord, Dir, FrameRecord, Record, Recorder, RunInfo, SafetyState};

fn tmp(name: &str) -> PathBuf {
    quartet_testkit::fresh_dir("record", name)
}

const RUN: RunInfo = RunInfo {
    controller: "gpc",
    config_text: "",
    effective_config: "[loop]\nperiod_us = 1000\n",
    robot_text: "",
    torque_per_amp: KT,
    period_s: 1e-3,
    drives: "",
    trajectory: None,
    identity: &quartet_record::RunIdentity::blank(),
};

/// Cycle k's frames as the loop records them: four answers received, one command sent.
fn frames(k: u64) -> Vec<FrameRecord> {
    let t0 = 1_000_000_000 + k * 1_000_000;
    let mut v: Vec<FrameRecord> = (0..4u8)
        .map(|i| FrameRecord {
            k,
            // Drive 1's answer before the wake-up, 120 µs before: the age the cycle
            // records (the message leaves it to the frame); the others after it.
            t_ns: if i == 0 {
                t0 - 120_000
            } else {
                t0 + 40_000 + i as u64 * 130_000
            },
            dir: Dir::Rx,
            frame: CanFrame::new(0x181 + i as u32, &[i, k as u8, (k >> 8) as u8, 7, 0, 0]).unwrap(),
        })
        .collect();
    v.push(FrameRecord {
        k,
        t_ns: t0 + 60_000,
        dir: Dir::Tx,
        frame: CanFrame::new(0x100, &[k as u8, 1, 2, 3, 4, 5, 6, 7]).unwrap(),
    });
    v
}

/// The drives' torque per ampere of [`RUN`] (N m/A).
const KT: f64 = 0.4;

/// The commanded currents at time `s` (A).
#[allow(non_snake_case)]
fn I_CMD(s: f64) -> [f64; 4] {
    [0.25 + s, -0.5, 0.75, -1.0 / 3.0]
}

fn cycle(k: u64) -> CycleRecord {
    let s = k as f64 * 1e-3;
    CycleRecord {
        k,
        t_ns: 1_000_000_000 + k * 1_000_000,
        t_run_s: s,
        state: SafetyState::Running,
        x_ref: [0.25 + 1e-5 * s.sin(), 0.3, 1.3962634015954636],
        x_est: [0.2500123 + s / 7.0, 0.2999876, 1.3962 - s / 3.0],
        u: I_CMD(s).map(|i| i * KT),
        i_cmd: I_CMD(s),
        fb_age_ns: [120_000, 230_500, u64::MAX, 1_000],
        fb_counts: [1000, -2000 - k as i64, 3000, -1],
        fb_current: [0.25, -0.5, 0.1, -0.335],
        fb_fresh: [true, true, false, true],
        fb_status: [1, 3, 5, 9],
        lateness_ns: -1_500 + k as i64,
        compute_ns: 61_250 + k,
        overrun: k == 7,
        ..CycleRecord::default()
    }
}

fn write(rec: &mut Recorder, cycles: std::ops::Range<u64>) {
    for k in cycles {
        for f in frames(k) {
            rec.write(&Record::Frame(f)).unwrap();
        }
        rec.write(&Record::Cycle(cycle(k))).unwrap();
    }
}

/// How both tests read: frames kept, no progress line.
const FRAMES_KEPT: ReadOptions = ReadOptions {
    keep_frames: true,
    progress: None,
};

#[test]
fn every_frame_and_cycle_reads_back_in_cycle_order() {
    let d = tmp("roundtrip");
    let path = d.join("run.mcap");
    let mut rec = Recorder::create(&path, &RUN, false).unwrap();
    write(&mut rec, 0..25);
    // 25 cycles × 3 messages, and the frames of each direction in 3 batches (10, 10, 5).
    // One message a cycle, the frames in them; the frame topics empty.
    let stats = rec.finish(0).unwrap();
    assert_eq!(stats.messages, 25);
    let r = read(&path, FRAMES_KEPT).unwrap();
    assert!(
        r.recovery.complete && !r.recovery.damaged(),
        "{:?}",
        r.recovery
    );
    let want: Vec<FrameRecord> = (0..25).flat_map(frames).collect();
    assert_frames(&r.frames, &want);
    assert_eq!(r.cycles.len(), 25);
    let single = |v: [f64; 3]| v.map(|x| x as f32 as f64);
    for c in &r.cycles {
        let w = cycle(c.k);
        // Physical quantities in single precision: the value rounded once.
        assert_eq!((c.x_ref, c.x_est), (single(w.x_ref), single(w.x_est)));
        // Torques with 16 significant bits.
        assert_eq!(c.u, w.u.map(|v| quartet_record::proto::sig16(v) as f64));
        // The commanded currents: the torques over the robot's torque constant.
        assert_eq!(c.i_cmd, c.u.map(|u| u / KT));
        assert!(c
            .i_cmd
            .iter()
            .zip(w.i_cmd)
            .all(|(a, b)| (a - b).abs() <= 2f64.powi(-16) * b.abs()));
        // Time in Running, to the µs.
        assert_eq!(c.t_run_s, (c.k * 1000) as f64 * 1e-6);
        // Measured currents in mA, the wire's 5 mA steps exact.
        assert_eq!(
            c.fb_current,
            [250.0, -500.0, 100.0, -335.0].map(|ma: f64| ma * 1e-3)
        );
        assert_eq!(c.fb_fresh, w.fb_fresh);
        // Integers exact: lateness and compute time in ns.
        assert_eq!(c.lateness_us, w.lateness_ns as f64 * 1e-3);
        assert_eq!(c.compute_us, w.compute_ns as f64 * 1e-3);
        assert_eq!(c.overrun, c.k == 7);
        // The feedback's age: drive 1's its frame's, the others' to the µs (230.5 rounds
        // up), absent for drive 3 (no feedback yet).
        assert_eq!(c.age_us[..2], [120.0, 231.0]);
        assert!(c.age_us[2].is_nan());
        assert_eq!(c.age_us[3], 1.0);
    }
}

/// The frames read are those written: cycle, time to the ns, direction, identifier and
/// payload, in order.
fn assert_frames(got: &[quartet_record::read::FrameRow], want: &[FrameRecord]) {
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert_eq!((g.k, g.t_ns, g.dir, g.frame), (w.k, w.t_ns, w.dir, w.frame));
    }
}

/// A cycle record the ring dropped: its frames travel with the next cycle's message and
/// read back as its own; frames after the last cycle record go to the frame topics'
/// batches at the end and read back too.
#[test]
fn frames_whose_cycle_record_was_lost_read_back_with_their_own_cycle() {
    let d = tmp("orphans");
    let path = d.join("run.mcap");
    let mut rec = Recorder::create(&path, &RUN, false).unwrap();
    write(&mut rec, 0..3);
    for f in frames(3) {
        rec.write(&Record::Frame(f)).unwrap(); // cycle 3's record lost
    }
    write(&mut rec, 4..6);
    for f in frames(6) {
        rec.write(&Record::Frame(f)).unwrap(); // the run ends before cycle 6's record
    }
    // Cycles 0, 1, 2, 4, 5 and the two batches of cycle 6's frames.
    assert_eq!(rec.finish(1).unwrap().messages, 5 + 2);
    let r = read(&path, FRAMES_KEPT).unwrap();
    assert!(
        r.recovery.complete && !r.recovery.damaged(),
        "{:?}",
        r.recovery
    );
    assert_eq!(
        r.cycles.iter().map(|c| c.k).collect::<Vec<_>>(),
        [0, 1, 2, 4, 5]
    );
    let want: Vec<FrameRecord> = (0..7).flat_map(frames).collect();
    assert_frames(&r.frames, &want);
}

#[test]
fn a_killed_recorder_leaves_the_frames_of_every_closed_chunk() {
    let d = tmp("killed");
    let path = d.join("run.mcap");
    let mut rec = Recorder::create(&path, &RUN, false).unwrap();
    write(&mut rec, 0..5);
    // 250 ms on, the next tick closes the chunk: the half-full batches go with it.
    std::thread::sleep(Duration::from_millis(260));
    rec.tick().unwrap();
    write(&mut rec, 5..8); // in the open chunk only: lost with the process
    let bytes = std::fs::read(&path).unwrap(); // what a SIGKILL leaves
    let r = read_bytes(&path, &bytes, FRAMES_KEPT).unwrap();
    assert!(!r.recovery.complete);
    assert_eq!(
        r.cycles.iter().map(|c| c.k).collect::<Vec<_>>(),
        [0, 1, 2, 3, 4]
    );
    let want: Vec<FrameRecord> = (0..5).flat_map(frames).collect();
    assert_eq!(
        r.frames.len(),
        want.len(),
        "every frame of the closed chunk"
    );
    assert!(r
        .frames
        .iter()
        .zip(&want)
        .all(|(g, w)| g.frame == w.frame && g.k == w.k));
    drop(rec);
}
