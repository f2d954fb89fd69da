//! The topic list, and what a record becomes on the topics in JSON: the live view's
//! encoding, the recording's for `/events` and `/session/summary`, and every topic's in
//! recordings before 2026-12-15 (whose per-cycle topics are protobuf since:
//! [`crate::proto`]). One serde struct per message kind, written by the recorder and the
//! live view and read by the reader ([`crate::read`]), and the JSON schemas generated from
//! those structs (`schemars`, their doc comments the fields' descriptions, as Foxglove shows
//! them). Fields are declared in alphabetical order: the JSON keys in the order recordings
//! have always had (the snapshot test below holds every byte). The fields the reader needs
//! are required (a message without them is skipped and counted); the others read with
//! defaults, as older recordings lack some of them.

use std::borrow::Cow;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::state::SafetyState;
use crate::types::{Dir, Record};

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

    /// The topics a recording (since 2026-12-18) and the live view carry, in the order
    /// their channels are registered: one [`Topic::State`] message a cycle holds the
    /// cycle's frames, so the frame topics stay empty unless a frame found no cycle record.
    pub const RECORDED: [Topic; 5] = [
        Topic::State,
        Topic::Events,
        Topic::Summary,
        Topic::Rx,
        Topic::Tx,
    ];

    /// The topic of the frames of one direction.
    pub fn of_frames(dir: Dir) -> Topic {
        match dir {
            Dir::Rx => Topic::Rx,
            Dir::Tx => Topic::Tx,
        }
    }

    /// The direction of a frame topic's frames (`None`: not a frame topic).
    pub fn frame_dir(self) -> Option<Dir> {
        match self {
            Topic::Rx => Some(Dir::Rx),
            Topic::Tx => Some(Dir::Tx),
            _ => None,
        }
    }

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

    /// Its JSON schema, for the topics written in JSON: (name, schema generated from the
    /// message's struct). `None` for the per-cycle topics, which are protobuf
    /// ([`crate::proto::channel_schema`]).
    pub fn json_schema(self) -> Option<(&'static str, Vec<u8>)> {
        match self {
            Topic::Events => Some(("foxglove.Log", schema::<LogMsg>())),
            Topic::Summary => Some(("quartet.SessionSummary", schema::<SessionSummary>())),
            Topic::Rx | Topic::Tx | Topic::Feedback | Topic::State | Topic::Timing => None,
        }
    }
}

/// The JSON schema of `T`, its nested types inlined (one self-contained object schema per
/// topic, as Foxglove reads them).
fn schema<T: JsonSchema>() -> Vec<u8> {
    let gen = schemars::generate::SchemaSettings::draft07()
        .with(|s| s.inline_subschemas = true)
        .into_generator();
    serde_json::to_vec(&gen.into_root_schema_for::<T>()).expect("a generated schema")
}

/// `/can/rx`, `/can/tx`: one CAN frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameMsg<'a> {
    /// Payload, hex.
    #[serde(borrow)]
    pub data: Cow<'a, str>,
    /// Data length code (bytes).
    #[serde(default)]
    pub dlc: u8,
    /// 29-bit identifier?
    pub extended: bool,
    /// Identifier.
    pub id: u32,
    /// The control cycle that took or sent it (0 in recordings before replay support).
    #[serde(default)]
    pub k: u64,
    /// CLOCK_MONOTONIC ns: the receive timestamp or the send time.
    pub t_ns: u64,
}

/// One drive's feedback in a cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DriveMsg {
    /// Age of the feedback when the cycle used it (µs; null: none this cycle).
    #[serde(default)]
    pub age_us: Option<f64>,
    /// Encoder counts, unwrapped.
    #[serde(default)]
    pub counts: i64,
    /// Encoder counts as on the wire (20 bits).
    #[serde(default)]
    pub counts_raw: u32,
    /// Motor current (A).
    pub current_a: f64,
    /// Status: enabled.
    #[serde(default)]
    pub enabled: bool,
    /// Status: fault.
    #[serde(default)]
    pub fault: bool,
    /// Feedback arrived this cycle.
    pub fresh: bool,
    /// Node 1..4.
    #[serde(default)]
    pub node: u8,
    /// Status: overcurrent.
    #[serde(default)]
    pub overcurrent: bool,
    /// Status: command watchdog tripped.
    #[serde(default)]
    pub watchdog: bool,
}

/// `/drive/feedback`: the four drives in one cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FeedbackMsg {
    /// Drives 1..4.
    pub drives: [DriveMsg; 4],
    /// Cycle.
    pub k: u64,
}

/// A pose or its rate: x, y (m, m/s), ψ (rad, rad/s).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseMsg {
    /// ψ (rad).
    pub psi: f64,
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
}

impl PoseMsg {
    /// [x, y, ψ].
    pub fn arr(&self) -> [f64; 3] {
        [self.x, self.y, self.psi]
    }
}

/// `/control/state`: one cycle of the controller.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StateMsg<'a> {
    /// Reference − estimate.
    #[serde(default)]
    pub error: PoseMsg,
    /// ‖(x, y) of the error‖ (mm).
    #[serde(default)]
    pub error_mm: f64,
    /// The estimated pose.
    pub estimate: PoseMsg,
    /// GPC criterion value (0 for PSD).
    pub gpc_cost: f64,
    /// Generalized forces h = A u (N, N, N m).
    #[serde(default)]
    pub h: [f64; 3],
    /// Commanded currents (A).
    pub i_cmd_a: [f64; 4],
    /// Cycle.
    pub k: u64,
    /// Drive-angle errors (rad).
    #[serde(default)]
    pub q1_error_rad: [f64; 4],
    /// The reference pose.
    pub reference: PoseMsg,
    /// Safety state (`running`, `safe-stop`, …).
    #[serde(borrow)]
    pub state: Cow<'a, str>,
    /// PSD sum channels (N m).
    #[serde(default)]
    pub sum_nm: [f64; 4],
    /// Time in Running (s).
    pub t_run_s: f64,
    /// Drive torques before saturation (N m).
    pub u_nm: [f64; 4],
    /// Unproductive part of the sum channels, (I − P) S (N m).
    #[serde(default)]
    pub unproductive_nm: [f64; 4],
    /// Its norm (N m).
    pub unproductive_norm_nm: f64,
    /// The estimated velocity.
    #[serde(default)]
    pub velocity: PoseMsg,
}

/// `/loop/timing`: one cycle's deadline figures.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TimingMsg {
    /// Wake → send (µs).
    pub compute_us: f64,
    /// Per drive: the feedback's age when used (µs; null: none).
    pub feedback_age_us: [Option<f64>; 4],
    /// Cycle.
    pub k: u64,
    /// Wake-up after the period's start (µs).
    pub lateness_us: f64,
    /// The cycle missed its deadline.
    pub overrun: bool,
}

/// A `foxglove.Log` time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LogTime {
    /// Nanoseconds.
    pub nsec: u32,
    /// Seconds since the epoch.
    pub sec: u64,
}

/// `/events`: a transition or a note, as `foxglove.Log` (with quartet's fields).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LogMsg<'a> {
    /// A fault (safe-stop).
    #[serde(default)]
    pub fault: bool,
    /// foxglove.Log: source file (empty).
    #[serde(default, borrow)]
    pub file: Cow<'a, str>,
    /// The state left (transitions only).
    #[serde(default, borrow, skip_serializing_if = "Option::is_none")]
    pub from: Option<Cow<'a, str>>,
    /// Cycle.
    #[serde(default)]
    pub k: u64,
    /// foxglove.Log level: 2 info, 4 error.
    #[serde(default)]
    pub level: u8,
    /// foxglove.Log: source line (0).
    #[serde(default)]
    pub line: u32,
    /// "from -> to: reason", or the note.
    #[serde(borrow)]
    pub message: Cow<'a, str>,
    /// `quartet.safety`, or who noted it (`operator`).
    #[serde(default, borrow)]
    pub name: Cow<'a, str>,
    /// Wall-clock time.
    #[serde(default)]
    pub timestamp: LogTime,
    /// The state entered (transitions only).
    #[serde(default, borrow, skip_serializing_if = "Option::is_none")]
    pub to: Option<Cow<'a, str>>,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

/// `/session/summary`: the daemon's totals, present in complete recordings.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SessionSummary {
    /// Bus-state events.
    pub bus_events: u64,
    /// Controller switches beyond those kept in `controllers`.
    #[serde(default, skip_serializing_if = "is_zero_u32")]
    pub controller_switches_not_kept: u32,
    /// The controllers in the order they ran, each from its first cycle (absent before
    /// 2026-12-24).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub controllers: Vec<ControllerSpan>,
    /// Per drive.
    pub counter_errors: [u64; 4],
    /// Per drive.
    pub crc_errors: [u64; 4],
    /// Cycles.
    pub cycles: u64,
    /// The reason is a fault.
    pub fault: bool,
    /// Per drive.
    pub feedback_missing: [u64; 4],
    /// Per drive: of those, after the loop's own lateness (absent before 2026-12).
    #[serde(default)]
    pub feedback_missing_after_stall: [u64; 4],
    /// Feedback frames accepted.
    pub feedback_ok: u64,
    /// Unknown/malformed frames.
    pub foreign: u64,
    /// Late wake-ups.
    pub late_wakeups: u64,
    /// The longest stall (µs; absent before 2026-12).
    #[serde(default)]
    pub longest_stall_us: u64,
    /// The first cycle of the start-up motion proper, after its approach (absent before
    /// 2026-12-24, and when it never began).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion_from_cycle: Option<u64>,
    /// Overruns.
    pub overruns: u64,
    /// Why it ended (`Reason::describe`).
    pub reason: String,
    /// Records dropped by the ring.
    pub records_dropped: u64,
    /// Frames the receive queue dropped unread (absent before 2026-12-18, and when none).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub rx_dropped: u64,
    /// Skipped periods.
    pub skipped_periods: u64,
    /// Wake-ups later than a period (absent before 2026-12).
    #[serde(default)]
    pub stalls: u64,
    /// The state the run ended in (`stopped`, or `safe-stop` if cut short).
    pub state: String,
    /// Transmit-queue drops.
    pub tx_dropped: u64,
    /// Which run this is (absent before 2026-12-24).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identity: Option<Box<crate::RunIdentity>>,
}

fn is_zero_u32(v: &u32) -> bool {
    *v == 0
}

/// A controller of a run, from a cycle on.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ControllerSpan {
    /// Its name (`gpc`, `psd-projection`, …).
    pub controller: String,
    /// The first cycle it computed.
    pub from_cycle: u64,
}

impl SessionSummary {
    /// "gpc", or "gpc, then psd from cycle 3012, then psd-projection from cycle 4100" (and
    /// how many more switches were not kept); `None` when the summary does not say.
    pub fn describe_controllers(&self) -> Option<String> {
        let (first, rest) = self.controllers.split_first()?;
        let mut s = first.controller.clone();
        for c in rest {
            s += &format!(", then {} from cycle {}", c.controller, c.from_cycle);
        }
        if self.controller_switches_not_kept > 0 {
            s += &format!(" (and {} more switches)", self.controller_switches_not_kept);
        }
        Some(s)
    }
}

/// One message of a topic written in JSON.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Msg<'a> {
    /// `/events`.
    Log(LogMsg<'a>),
    /// `/session/summary`.
    Summary(SessionSummary),
}

/// CLOCK_MONOTONIC ns as wall-clock ns (`epoch_offset_ns` = realtime − monotonic).
fn wall(t_mono_ns: u64, epoch_offset_ns: i128) -> u64 {
    (t_mono_ns as i128 + epoch_offset_ns).max(0) as u64
}

fn log_time(t_ns: u64, epoch_offset_ns: i128) -> LogTime {
    let t = wall(t_ns, epoch_offset_ns);
    LogTime {
        nsec: (t % 1_000_000_000) as u32,
        sec: t / 1_000_000_000,
    }
}

/// The JSON messages of one record: (topic, CLOCK_MONOTONIC ns, message). Events and the
/// summary; a cycle's and a frame's messages are protobuf ([`crate::proto`]) and yield none
/// here.
pub fn messages(r: &Record, epoch_offset_ns: i128, out: &mut impl FnMut(Topic, u64, Msg<'_>)) {
    match r {
        Record::Frame(_) | Record::Cycle(_) => {}
        Record::Event(e) => {
            let m = LogMsg {
                fault: e.reason.is_fault(),
                file: Cow::Borrowed(""),
                from: Some(Cow::Borrowed(e.from.name())),
                k: e.k,
                level: if e.to == SafetyState::SafeStop { 4 } else { 2 },
                line: 0,
                message: Cow::Owned(format!(
                    "{} -> {}: {}",
                    e.from.name(),
                    e.to.name(),
                    e.reason.describe()
                )),
                name: Cow::Borrowed("quartet.safety"),
                timestamp: log_time(e.t_ns, epoch_offset_ns),
                to: Some(Cow::Borrowed(e.to.name())),
            };
            out(Topic::Events, e.t_ns, Msg::Log(m))
        }
        Record::Summary(m) => {
            let b = &m.bridge;
            let v = SessionSummary {
                bus_events: b.bus_events,
                counter_errors: b.counter_errors,
                crc_errors: b.crc_errors,
                cycles: b.cycles,
                fault: m.reason.is_fault(),
                feedback_missing: b.feedback_missing,
                feedback_missing_after_stall: b.feedback_missing_after_stall,
                feedback_ok: b.feedback_ok,
                foreign: b.foreign,
                late_wakeups: m.late_wakeups,
                longest_stall_us: b.longest_stall_us,
                overruns: m.overruns,
                reason: m.reason.describe(),
                records_dropped: m.records_dropped,
                rx_dropped: b.rx_dropped,
                skipped_periods: m.skipped_periods,
                stalls: b.stalls,
                state: m.state.name().to_string(),
                tx_dropped: b.tx_dropped,
                identity: None, // the recorder's to add
                controllers: controller_spans(&m.controllers),
                motion_from_cycle: m.motion_from_cycle,
                controller_switches_not_kept: m.controllers.more,
            };
            out(Topic::Summary, m.t_ns, Msg::Summary(v))
        }
    }
}

/// The spans of a summary record's controllers (none when it names no first controller:
/// a recording of a tool, not a run).
fn controller_spans(c: &crate::ControllerSpans) -> Vec<ControllerSpan> {
    if c.first.is_empty() {
        return Vec::new();
    }
    let n = c.n.min(crate::ControllerSpans::CAPACITY);
    std::iter::once((0, c.first))
        .chain(c.switches[..n].iter().copied())
        .map(|(k, name)| ControllerSpan {
            from_cycle: k,
            controller: name.to_string(),
        })
        .collect()
}

/// A note on `/events` that is no transition (no `from`/`to`): an operator's request and
/// its outcome, in cycle `k`.
pub fn note<'a>(
    t_ns: u64,
    k: u64,
    name: &'a str,
    text: &'a str,
    epoch_offset_ns: i128,
) -> LogMsg<'a> {
    LogMsg {
        fault: false,
        file: Cow::Borrowed(""),
        from: None,
        k,
        level: 2,
        line: 0,
        message: Cow::Borrowed(text),
        name: Cow::Borrowed(name),
        timestamp: log_time(t_ns, epoch_offset_ns),
        to: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::Reason;
    use crate::types::{BridgeStats, ControllerSpans, EventRecord, SummaryRecord};

    fn all(r: &Record) -> Vec<(Topic, u64, String)> {
        let mut v = Vec::new();
        messages(r, 1_000_000_000_000, &mut |t, ns, m| {
            v.push((t, ns, serde_json::to_string(&m).unwrap()))
        });
        v
    }

    /// The JSON messages of events and the summary, to the byte: what recordings have
    /// always held (key order and number formatting included). The per-cycle messages of
    /// recordings before 2026-12-15, as they held them: the reader's structs take every
    /// byte of them and give it back unchanged, with the values the writer put in.
    #[test]
    fn messages_are_the_bytes_recordings_hold() {
        let roundtrip = |json: &str| -> String {
            let v: serde_json::Value = serde_json::from_str(json).unwrap();
            let back = match v.get("drives") {
                Some(_) => {
                    serde_json::to_string(&serde_json::from_str::<FeedbackMsg>(json).unwrap())
                }
                None if v.get("gpc_cost").is_some() => {
                    serde_json::to_string(&serde_json::from_str::<StateMsg>(json).unwrap())
                }
                None if v.get("compute_us").is_some() => {
                    serde_json::to_string(&serde_json::from_str::<TimingMsg>(json).unwrap())
                }
                None => serde_json::to_string(&serde_json::from_str::<FrameMsg>(json).unwrap()),
            };
            back.unwrap()
        };
        for old in [
            SNAPSHOT_FEEDBACK,
            SNAPSHOT_STATE,
            SNAPSHOT_TIMING,
            SNAPSHOT_FRAME,
        ] {
            assert_eq!(roundtrip(old), old);
        }
        let c = crate::types::sample_cycle();
        let fb: FeedbackMsg = serde_json::from_str(SNAPSHOT_FEEDBACK).unwrap();
        assert_eq!(fb.drives.map(|d| d.counts), c.fb_counts);
        assert_eq!(fb.drives[2].age_us, None);
        let st: StateMsg = serde_json::from_str(SNAPSHOT_STATE).unwrap();
        assert_eq!((st.k, st.estimate.arr(), st.u_nm), (c.k, c.x_est, c.u));
        let tm: TimingMsg = serde_json::from_str(SNAPSHOT_TIMING).unwrap();
        assert_eq!(tm.compute_us, c.compute_ns as f64 * 1e-3);
        let fr: FrameMsg = serde_json::from_str(SNAPSHOT_FRAME).unwrap();
        assert_eq!((fr.id, fr.data.as_ref(), fr.k), (0x10, "3000BD", 7));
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
                rx_dropped: 13,
                stalls: 8,
                longest_stall_us: 1400,
            },
            state: SafetyState::Stopped,
            reason: Reason::StopRequested,
            late_wakeups: 9,
            overruns: 10,
            skipped_periods: 11,
            records_dropped: 12,
            controllers: ControllerSpans {
                first: "gpc",
                switches: [(3012, "psd"); ControllerSpans::CAPACITY],
                n: 1,
                more: 2,
            },
            motion_from_cycle: Some(500),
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

    /// Each JSON topic's generated schema names exactly the keys its messages carry (at
    /// the top level), with a description for each: what Foxglove offers to plot.
    #[test]
    fn schemas_describe_every_key_of_their_messages() {
        let keys = |json: &str| -> Vec<String> {
            let v: serde_json::Value = serde_json::from_str(json).unwrap();
            v.as_object().unwrap().keys().cloned().collect()
        };
        for (topic, sample) in [
            (Topic::Events, SNAPSHOT_EVENT),
            (Topic::Summary, SNAPSHOT_SUMMARY),
        ] {
            let (_, schema) = topic.json_schema().unwrap();
            let schema: serde_json::Value = serde_json::from_slice(&schema).unwrap();
            let props = schema["properties"].as_object().unwrap();
            let mut names: Vec<String> = props.keys().cloned().collect();
            names.sort();
            let mut want = keys(sample);
            if topic == Topic::Summary {
                // Added by the recorder, which knows the run (daemon/tests/identity.rs).
                want.push("identity".into());
                want.sort();
            }
            assert_eq!(names, want, "{}", topic.name());
            for (k, p) in props {
                assert!(
                    p["description"].is_string(),
                    "{}.{k} undescribed",
                    topic.name()
                );
            }
        }
        for topic in [
            Topic::Rx,
            Topic::Tx,
            Topic::Feedback,
            Topic::State,
            Topic::Timing,
        ] {
            assert!(topic.json_schema().is_none(), "{}: protobuf", topic.name());
        }
    }

    const SNAPSHOT_FEEDBACK: &str = r#"{"drives":[{"age_us":120.0,"counts":1000,"counts_raw":1000,"current_a":0.25,"enabled":true,"fault":false,"fresh":true,"node":1,"overcurrent":false,"watchdog":false},{"age_us":230.5,"counts":2000,"counts_raw":2000,"current_a":-0.5,"enabled":true,"fault":false,"fresh":true,"node":2,"overcurrent":false,"watchdog":true},{"age_us":null,"counts":3000,"counts_raw":3000,"current_a":0.75,"enabled":true,"fault":false,"fresh":false,"node":3,"overcurrent":true,"watchdog":false},{"age_us":1.0,"counts":-1,"counts_raw":1048575,"current_a":-1.0,"enabled":true,"fault":true,"fresh":true,"node":4,"overcurrent":false,"watchdog":false}],"k":42}"#;
    const SNAPSHOT_TIMING: &str = r#"{"compute_us":61.25,"feedback_age_us":[120.0,230.5,null,1.0],"k":42,"lateness_us":21.5,"overrun":false}"#;
    const SNAPSHOT_FRAME: &str =
        r#"{"data":"3000BD","dlc":3,"extended":false,"id":16,"k":7,"t_ns":123}"#;
    const SNAPSHOT_STATE: &str = r#"{"error":{"psi":0.00006340159546347479,"x":-0.000012299999999992872,"y":0.000012400000000023503},"error_mm":0.01746568063375738,"estimate":{"psi":1.3962,"x":0.2000123,"y":0.1999876},"gpc_cost":1.25e-7,"h":[1.5,-2.5,0.0125],"i_cmd_a":[0.25,-0.5,0.75,-1.0],"k":42,"q1_error_rad":[0.0001,-0.0002,0.0003,-0.0004],"reference":{"psi":1.3962634015954636,"x":0.2,"y":0.2},"state":"running","sum_nm":[0.01,0.02,0.03,0.04],"t_run_s":0.041,"u_nm":[0.1,-0.2,0.3,-0.4],"unproductive_nm":[0.001,-0.001,0.001,-0.001],"unproductive_norm_nm":0.002,"velocity":{"psi":0.003,"x":0.01,"y":-0.02}}"#;
    const SNAPSHOT_EVENT: &str = r#"{"fault":true,"file":"","from":"running","k":9,"level":4,"line":0,"message":"running -> safe-stop: feedback missing from drive 2 for 4 cycles","name":"quartet.safety","timestamp":{"nsec":500000000,"sec":1002},"to":"safe-stop"}"#;
    const SNAPSHOT_SUMMARY: &str = r#"{"bus_events":6,"controller_switches_not_kept":2,"controllers":[{"controller":"gpc","from_cycle":0},{"controller":"psd","from_cycle":3012}],"counter_errors":[0,0,0,2],"crc_errors":[0,0,1,0],"cycles":6102,"fault":false,"feedback_missing":[1,2,3,4],"feedback_missing_after_stall":[0,1,0,1],"feedback_ok":24000,"foreign":5,"late_wakeups":9,"longest_stall_us":1400,"motion_from_cycle":500,"overruns":10,"reason":"stop requested","records_dropped":12,"rx_dropped":13,"skipped_periods":11,"stalls":8,"state":"stopped","tx_dropped":7}"#;
    const SNAPSHOT_NOTE: &str = r#"{"fault":false,"file":"","k":9,"level":2,"line":0,"message":"move a.toml: accepted","name":"operator","timestamp":{"nsec":500000000,"sec":1002}}"#;
}
