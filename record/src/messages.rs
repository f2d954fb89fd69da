//! What a record becomes on the topics of a recording — and of the live view, which serves
//! the same topics with the same schemas: the topic list with its JSON schemas, and the
//! messages of one record. Written once, here, for both.

use serde_json::{json, Value};

use crate::state::SafetyState;
use crate::types::{CycleRecord, Dir, Record};

/// The topics, in the order a recording registers them (its channel ids 1..=7).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Topic {
    /// `/can/rx`: every frame received.
    Rx,
    /// `/can/tx`: every frame sent.
    Tx,
    /// `/drive/feedback`: the four drives, per cycle.
    Feedback,
    /// `/control/state`: reference, estimate, errors, u, h, sum channels, GPC cost.
    State,
    /// `/loop/timing`: lateness, compute time, feedback ages.
    Timing,
    /// `/events`: transitions and notes (`foxglove.Log`).
    Events,
    /// `/session/summary`: the daemon's totals, once at the end.
    Summary,
}

impl Topic {
    /// Every topic, in registration order.
    pub const ALL: [Topic; 7] = [
        Topic::Rx,
        Topic::Tx,
        Topic::Feedback,
        Topic::State,
        Topic::Timing,
        Topic::Events,
        Topic::Summary,
    ];

    /// The topic's name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Rx => "/can/rx",
            Topic::Tx => "/can/tx",
            Topic::Feedback => "/drive/feedback",
            Topic::State => "/control/state",
            Topic::Timing => "/loop/timing",
            Topic::Events => "/events",
            Topic::Summary => "/session/summary",
        }
    }

    /// Its schema: (name, JSON schema); `/can/rx` and `/can/tx` share one.
    pub fn schema(self) -> (&'static str, Vec<u8>) {
        match self {
            Topic::Rx | Topic::Tx => (
                "quartet.CanFrame",
                schema(
                    json!({"k": num(), "t_ns": num(), "id": num(), "extended": {"type": "boolean"}, "dlc": num(), "data": {"type": "string", "description": "payload, hex"}}),
                ),
            ),
            Topic::Feedback => (
                "quartet.DriveFeedback",
                schema(
                    json!({"k": num(), "drives": {"type": "array", "items": {"type": "object", "properties": {
                "node": num(), "counts": num(), "counts_raw": num(), "current_a": num(), "enabled": {"type": "boolean"},
                "watchdog": {"type": "boolean"}, "overcurrent": {"type": "boolean"}, "fault": {"type": "boolean"},
                "fresh": {"type": "boolean"}, "age_us": num()}}}}),
                ),
            ),
            Topic::State => (
                "quartet.ControlState",
                schema(
                    json!({"k": num(), "t_run_s": num(), "state": {"type": "string"}, "reference": pose(), "estimate": pose(),
                "velocity": pose(), "error": pose(), "error_mm": num(), "q1_error_rad": nums(4), "u_nm": nums(4), "i_cmd_a": nums(4),
                "h": nums(3), "sum_nm": nums(4), "unproductive_nm": nums(4), "unproductive_norm_nm": num(), "gpc_cost": num()}),
                ),
            ),
            Topic::Timing => (
                "quartet.LoopTiming",
                schema(
                    json!({"k": num(), "lateness_us": num(), "compute_us": num(), "overrun": {"type": "boolean"}, "feedback_age_us": nums(4)}),
                ),
            ),
            Topic::Events => (
                "foxglove.Log",
                schema(
                    json!({"timestamp": {"type": "object", "properties": {"sec": num(), "nsec": num()}}, "level": num(),
                "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"}, "line": num(),
                "k": num(), "from": {"type": "string"}, "to": {"type": "string"}, "fault": {"type": "boolean"}}),
                ),
            ),
            Topic::Summary => (
                "quartet.SessionSummary",
                schema(
                    json!({"state": {"type": "string"}, "reason": {"type": "string"}, "fault": {"type": "boolean"},
                "cycles": num(), "feedback_ok": num(), "feedback_missing": nums(4),
                "feedback_missing_after_stall": nums(4), "crc_errors": nums(4),
                "counter_errors": nums(4), "foreign": num(), "bus_events": num(), "tx_dropped": num(),
                "stalls": num(), "longest_stall_us": num(),
                "late_wakeups": num(), "overruns": num(), "skipped_periods": num(), "records_dropped": num()}),
                ),
            ),
        }
    }
}

fn schema(props: Value) -> Vec<u8> {
    serde_json::to_vec(&json!({"type": "object", "properties": props})).expect("static schema")
}

fn num() -> Value {
    json!({"type": "number"})
}

fn nums(n: usize) -> Value {
    json!({"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n})
}

fn pose() -> Value {
    json!({"type": "object", "properties": {"x": num(), "y": num(), "psi": num()}})
}

/// CLOCK_MONOTONIC ns as wall-clock ns (`epoch_offset_ns` = realtime − monotonic).
fn wall(t_mono_ns: u64, epoch_offset_ns: i128) -> u64 {
    (t_mono_ns as i128 + epoch_offset_ns).max(0) as u64
}

/// The messages of one record: (topic, CLOCK_MONOTONIC ns, message), in order.
pub fn messages(r: &Record, epoch_offset_ns: i128, out: &mut impl FnMut(Topic, u64, Value)) {
    match r {
        Record::Frame(f) => {
            let hex: String = f.frame.data().iter().map(|b| format!("{b:02X}")).collect();
            let v = json!({"k": f.k, "t_ns": f.t_ns, "id": f.frame.id(), "extended": f.frame.is_extended(), "dlc": f.frame.len(), "data": hex});
            let topic = if f.dir == Dir::Rx {
                Topic::Rx
            } else {
                Topic::Tx
            };
            out(topic, f.t_ns, v)
        }
        Record::Event(e) => {
            let t = wall(e.t_ns, epoch_offset_ns);
            let level = if e.to == SafetyState::SafeStop { 4 } else { 2 };
            let v = json!({"timestamp": {"sec": t / 1_000_000_000, "nsec": t % 1_000_000_000}, "level": level,
                "message": format!("{} -> {}: {}", e.from.name(), e.to.name(), e.reason.describe()),
                "name": "quartet.safety", "file": "", "line": 0, "k": e.k, "from": e.from.name(), "to": e.to.name(),
                "fault": e.reason.is_fault()});
            out(Topic::Events, e.t_ns, v)
        }
        Record::Cycle(c) => cycle(c, out),
        Record::Summary(m) => {
            let b = &m.bridge;
            let v = json!({"state": m.state.name(), "reason": m.reason.describe(), "fault": m.reason.is_fault(),
                "cycles": b.cycles, "feedback_ok": b.feedback_ok, "feedback_missing": b.feedback_missing,
                "feedback_missing_after_stall": b.feedback_missing_after_stall,
                "crc_errors": b.crc_errors, "counter_errors": b.counter_errors, "foreign": b.foreign,
                "bus_events": b.bus_events, "tx_dropped": b.tx_dropped,
                "stalls": b.stalls, "longest_stall_us": b.longest_stall_us, "late_wakeups": m.late_wakeups,
                "overruns": m.overruns, "skipped_periods": m.skipped_periods, "records_dropped": m.records_dropped});
            out(Topic::Summary, m.t_ns, v)
        }
    }
}

/// A note on `/events` that is no transition (no `from`/`to`): an operator's request and
/// its outcome, in cycle `k`.
pub fn note(t_ns: u64, k: u64, name: &str, text: &str, epoch_offset_ns: i128) -> Value {
    let t = wall(t_ns, epoch_offset_ns);
    json!({"timestamp": {"sec": t / 1_000_000_000, "nsec": t % 1_000_000_000}, "level": 2,
        "message": text, "name": name, "file": "", "line": 0, "k": k, "fault": false})
}

fn cycle(c: &CycleRecord, out: &mut impl FnMut(Topic, u64, Value)) {
    let drives: Vec<Value> = (0..4)
        .map(|i| {
            let s = c.fb_status[i];
            json!({"node": i + 1, "counts": c.fb_counts[i], "counts_raw": c.fb_counts_raw[i], "current_a": c.fb_current[i],
                "enabled": s & 1 != 0, "watchdog": s & 2 != 0, "overcurrent": s & 4 != 0, "fault": s & 8 != 0,
                "fresh": c.fb_fresh[i], "age_us": if c.fb_age_ns[i] == u64::MAX { Value::Null } else { json!(c.fb_age_ns[i] as f64 * 1e-3) }})
        })
        .collect();
    out(Topic::Feedback, c.t_ns, json!({"k": c.k, "drives": drives}));
    let p = |v: &[f64; 3]| json!({"x": v[0], "y": v[1], "psi": v[2]});
    let err = [
        c.x_ref[0] - c.x_est[0],
        c.x_ref[1] - c.x_est[1],
        c.x_ref[2] - c.x_est[2],
    ];
    let un: f64 = c.unproductive.iter().map(|v| v * v).sum::<f64>().sqrt();
    let v = json!({"k": c.k, "t_run_s": c.t_run_s, "state": c.state.name(), "reference": p(&c.x_ref), "estimate": p(&c.x_est),
        "velocity": p(&c.xdot_est), "error": p(&err), "error_mm": (err[0] * err[0] + err[1] * err[1]).sqrt() * 1e3,
        "q1_error_rad": c.q1_err, "u_nm": c.u, "i_cmd_a": c.i_cmd, "h": c.h, "sum_nm": c.sum, "unproductive_nm": c.unproductive,
        "unproductive_norm_nm": un, "gpc_cost": c.cost});
    out(Topic::State, c.t_ns, v);
    let ages: Vec<Value> = c
        .fb_age_ns
        .iter()
        .map(|a| {
            if *a == u64::MAX {
                Value::Null
            } else {
                json!(*a as f64 * 1e-3)
            }
        })
        .collect();
    let v = json!({"k": c.k, "lateness_us": c.lateness_ns as f64 * 1e-3, "compute_us": c.compute_ns as f64 * 1e-3, "overrun": c.overrun, "feedback_age_us": ages});
    out(Topic::Timing, c.t_ns, v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::Reason;
    use crate::types::{BridgeStats, EventRecord, FrameRecord, SummaryRecord};
    use quartet_dbc::CanFrame;

    fn all(r: &Record) -> Vec<(Topic, u64, String)> {
        let mut v = Vec::new();
        messages(r, 1_000_000_000_000, &mut |t, ns, m| {
            v.push((t, ns, serde_json::to_string(&m).unwrap()))
        });
        v
    }

    /// The messages of each record kind, to the byte: what recordings have always held
    /// (key order and number formatting included), so that readers of old files and of
    /// new ones see the same thing.
    #[test]
    fn messages_are_the_bytes_recordings_hold() {
        let cyc = CycleRecord {
            k: 42,
            t_ns: 5_000_000_123,
            t_run_s: 0.041,
            state: SafetyState::Running,
            x_ref: [0.2, 0.2, 1.3962634015954636],
            x_est: [0.2000123, 0.1999876, 1.3962],
            xdot_est: [0.01, -0.02, 0.003],
            q1_err: [1e-4, -2e-4, 3e-4, -4e-4],
            u: [0.1, -0.2, 0.3, -0.4],
            i_cmd: [0.25, -0.5, 0.75, -1.0],
            h: [1.5, -2.5, 0.0125],
            sum: [0.01, 0.02, 0.03, 0.04],
            unproductive: [0.001, -0.001, 0.001, -0.001],
            cost: 1.25e-7,
            fb_counts_raw: [1000, 2000, 3000, 1048575],
            fb_counts: [1000, 2000, 3000, -1],
            fb_current: [0.25, -0.5, 0.75, -1.0],
            fb_status: [1, 3, 5, 9],
            fb_fresh: [true, true, false, true],
            fb_age_ns: [120_000, 230_500, u64::MAX, 1_000],
            lateness_ns: 21_500,
            compute_ns: 61_250,
            overrun: false,
        };
        let got = all(&Record::Cycle(cyc));
        assert_eq!(got.len(), 3);
        assert_eq!((got[0].0, got[0].1), (Topic::Feedback, 5_000_000_123));
        assert_eq!(
            got[0].2,
            r#"{"drives":[{"age_us":120.0,"counts":1000,"counts_raw":1000,"current_a":0.25,"enabled":true,"fault":false,"fresh":true,"node":1,"overcurrent":false,"watchdog":false},{"age_us":230.5,"counts":2000,"counts_raw":2000,"current_a":-0.5,"enabled":true,"fault":false,"fresh":true,"node":2,"overcurrent":false,"watchdog":true},{"age_us":null,"counts":3000,"counts_raw":3000,"current_a":0.75,"enabled":true,"fault":false,"fresh":false,"node":3,"overcurrent":true,"watchdog":false},{"age_us":1.0,"counts":-1,"counts_raw":1048575,"current_a":-1.0,"enabled":true,"fault":true,"fresh":true,"node":4,"overcurrent":false,"watchdog":false}],"k":42}"#
        );
        assert_eq!(
            (got[1].0, got[1].2.as_str()),
            (Topic::State, SNAPSHOT_STATE)
        );

        assert_eq!(got[2].0, Topic::Timing);
        assert_eq!(
            got[2].2,
            r#"{"compute_us":61.25,"feedback_age_us":[120.0,230.5,null,1.0],"k":42,"lateness_us":21.5,"overrun":false}"#
        );
        let frame = Record::Frame(FrameRecord {
            k: 7,
            t_ns: 123,
            dir: Dir::Tx,
            frame: CanFrame::new(0x10, &[0x30, 0x00, 0xBD]).unwrap(),
        });
        assert_eq!(
            all(&frame),
            vec![(
                Topic::Tx,
                123,
                r#"{"data":"3000BD","dlc":3,"extended":false,"id":16,"k":7,"t_ns":123}"#
                    .to_string()
            )]
        );
        let ev = Record::Event(EventRecord {
            k: 9,
            t_ns: 2_500_000_000,
            from: SafetyState::Running,
            to: SafetyState::SafeStop,
            reason: Reason::FeedbackMissing {
                drive: 2,
                cycles: 4,
            },
        });
        assert_eq!(all(&ev)[0].2, SNAPSHOT_EVENT);
        let sum = Record::Summary(SummaryRecord {
            t_ns: 3,
            bridge: BridgeStats {
                cycles: 6102,
                feedback_ok: 24000,
                feedback_missing: [1, 2, 3, 4],
                feedback_missing_after_stall: [0, 1, 0, 1],
                crc_errors: [0, 0, 1, 0],
                counter_errors: [0, 0, 0, 2],
                foreign: 5,
                bus_events: 6,
                tx_dropped: 7,
                stalls: 8,
                longest_stall_us: 1400,
            },
            state: SafetyState::Stopped,
            reason: Reason::StopRequested,
            late_wakeups: 9,
            overruns: 10,
            skipped_periods: 11,
            records_dropped: 12,
        });
        assert_eq!(all(&sum)[0].2, SNAPSHOT_SUMMARY);
        let n = note(
            2_500_000_000,
            9,
            "operator",
            "move a.toml: accepted",
            1_000_000_000_000,
        );
        assert_eq!(serde_json::to_string(&n).unwrap(), SNAPSHOT_NOTE);
    }

    const SNAPSHOT_STATE: &str = r#"{"error":{"psi":0.00006340159546347479,"x":-0.000012299999999992872,"y":0.000012400000000023503},"error_mm":0.01746568063375738,"estimate":{"psi":1.3962,"x":0.2000123,"y":0.1999876},"gpc_cost":1.25e-7,"h":[1.5,-2.5,0.0125],"i_cmd_a":[0.25,-0.5,0.75,-1.0],"k":42,"q1_error_rad":[0.0001,-0.0002,0.0003,-0.0004],"reference":{"psi":1.3962634015954636,"x":0.2,"y":0.2},"state":"running","sum_nm":[0.01,0.02,0.03,0.04],"t_run_s":0.041,"u_nm":[0.1,-0.2,0.3,-0.4],"unproductive_nm":[0.001,-0.001,0.001,-0.001],"unproductive_norm_nm":0.002,"velocity":{"psi":0.003,"x":0.01,"y":-0.02}}"#;
    const SNAPSHOT_EVENT: &str = r#"{"fault":true,"file":"","from":"running","k":9,"level":4,"line":0,"message":"running -> safe-stop: feedback missing from drive 2 for 4 cycles","name":"quartet.safety","timestamp":{"nsec":500000000,"sec":1002},"to":"safe-stop"}"#;
    const SNAPSHOT_SUMMARY: &str = r#"{"bus_events":6,"counter_errors":[0,0,0,2],"crc_errors":[0,0,1,0],"cycles":6102,"fault":false,"feedback_missing":[1,2,3,4],"feedback_missing_after_stall":[0,1,0,1],"feedback_ok":24000,"foreign":5,"late_wakeups":9,"longest_stall_us":1400,"overruns":10,"reason":"stop requested","records_dropped":12,"skipped_periods":11,"stalls":8,"state":"stopped","tx_dropped":7}"#;
    const SNAPSHOT_NOTE: &str = r#"{"fault":false,"file":"","k":9,"level":2,"line":0,"message":"move a.toml: accepted","name":"operator","timestamp":{"nsec":500000000,"sec":1002}}"#;
}
