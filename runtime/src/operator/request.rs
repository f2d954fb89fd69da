//! The requests: parsed strictly (known keys, each once), answered at once or, for a move,
//! once the checker has checked it. `stop` and `safe-stop` are flags the loop reads every
//! cycle: never refused for a full ring, answered in every state.

use std::cell::RefCell;
use std::future::Future;
use std::path::Path;
use std::pin::Pin;
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::SyncSender;
use std::sync::Arc;

use quartet_control::ControllerKind;
use quartet_model::trajectory::file::Format;
use quartet_model::trajectory::Trajectory;
use quartet_model::Robot;
use serde::Deserialize;
use serde_json::{json, Value};

use super::checker::{Checked, Checker, Job, CHECK_TIMEOUT};
use super::command::{Command, OperatorEnd};
use super::{Link, Note};
use crate::config::{ApproachMode, DaemonConfig};
use crate::rt::{state_of, Progress};
use crate::safety::SafetyState;

/// The longest motion name kept (characters); longer ones are cut.
pub const MAX_NAME: usize = 256;

/// What the requests act on.
pub(super) struct State {
    end: OperatorEnd,
    cfg: DaemonConfig,
    nominal: Robot,
    progress: Arc<Progress>,
    stop: &'static AtomicBool,
    notes: SyncSender<Note>,
    checker: Checker,
    /// The motion the loop follows now, by name.
    motion: String,
    /// The controller it runs now.
    controller: ControllerKind,
    /// Bad requests refused since the last note of them, and when that was: a flood of
    /// garbage is one note a second, not one per line (in the recording and the log).
    bad: (u64, Option<std::time::Instant>),
}

impl State {
    pub(super) fn new(
        end: OperatorEnd,
        cfg: &DaemonConfig,
        nominal: Robot,
        motion: &str,
        link: Link,
        checker: Checker,
    ) -> State {
        State {
            end,
            cfg: cfg.clone(),
            nominal,
            progress: link.progress,
            stop: link.stop,
            notes: link.notes,
            checker,
            motion: motion.to_string(),
            controller: cfg.controller,
            bad: (0, None),
        }
    }

    /// Notes a bad request: the first at once, then at most one note a second with the
    /// count since.
    fn note_bad(&mut self, answer: &Value) {
        self.bad.0 += 1;
        let due = self
            .bad
            .1
            .is_none_or(|t| t.elapsed() >= std::time::Duration::from_secs(1));
        if due {
            let what = match self.bad.0 {
                1 => "(bad request)".to_string(),
                n => format!("({n} bad requests, the last)"),
            };
            self.note(&what, "", answer);
            self.bad = (0, Some(std::time::Instant::now()));
        }
    }

    /// The server ends: a check under way is cancelled.
    pub(super) fn shutdown(&self) {
        self.checker.cancel();
    }

    fn note(&self, what: &str, detail: &str, answer: &Value) {
        if what == "status" {
            return;
        }
        let outcome = match answer.get("error").and_then(Value::as_str) {
            Some(e) => format!("refused: {e}"),
            None => "accepted".into(),
        };
        let _ = self.notes.try_send(Note {
            t_ns: quartet_rt::clock::monotonic_ns(),
            k: self.progress.cycles.load(Ordering::Relaxed),
            text: format!("operator: {what}{detail}: {outcome}"),
        });
    }
}

/// A request, as a client writes it: every key known, each at most once.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Request {
    cmd: String,
    /// The controller of `controller`; the motion's name of `move`.
    name: Option<String>,
    on: Option<bool>,
    replace: Option<bool>,
    /// The trajectory of `move`, as its file's text.
    text: Option<String>,
    /// Before: a path the daemon opened. Refused with a word on what to send instead.
    file: Option<serde::de::IgnoredAny>,
}

/// A reply now, or once a check is done.
pub(super) enum Answer {
    Now(Value),
    /// Not a request at all (not JSON, unknown or duplicate keys): its connection waits
    /// [`super::BAD_REQUEST_PAUSE`] before its next line is read.
    Bad(Value),
    Later(Pin<Box<dyn Future<Output = Value>>>),
}

pub(super) fn error(why: &str) -> Value {
    json!({"ok": false, "error": why})
}

const COMMANDS: &str = "status, move, hold, controller, projection, stop or safe-stop";

/// One request line: its answer; the request and its outcome go to the recording.
pub(super) fn handle(line: &[u8], state: &Rc<RefCell<State>>) -> Answer {
    let mut s = state.borrow_mut();
    // What the loop handed back is freed here, outside it.
    while s.end.retired.pop().is_ok() {}
    let req = match serde_json::from_slice::<Request>(line) {
        Ok(r) => r,
        Err(e) => {
            let why = match serde_json::from_slice::<Value>(line) {
                Err(_) => format!("not a JSON request: {e}"),
                Ok(_) => format!(
                    "a request is an object with \"cmd\" ({COMMANDS}) and that request's keys, each once: {e}"
                ),
            };
            let answer = error(&why);
            s.note_bad(&answer);
            return Answer::Bad(answer);
        }
    };
    if req.file.is_some() {
        let answer = error(
            "\"file\" is not read: the daemon opens no path a client names; send the trajectory's \"text\" and its \"name\" (quartet ctl move FILE does)",
        );
        s.note(&req.cmd, "", &answer);
        return Answer::Now(answer);
    }
    if req.cmd == "move" {
        drop(s);
        return motion(req, state);
    }
    let answer = immediate(&req, &mut s);
    // What was asked, accepted or not: "controller psd", "projection on".
    let detail = match req.cmd.as_str() {
        "controller" => req
            .name
            .as_deref()
            .map_or(String::new(), |n| format!(" {}", printable(n, MAX_NAME))),
        "projection" => match req.on {
            Some(true) => " on".into(),
            Some(false) => " off".into(),
            None => String::new(),
        },
        _ => String::new(),
    };
    s.note(&req.cmd, &detail, &answer);
    Answer::Now(answer)
}

/// The loop's state, time in its motion, the motion's end, and whether it moves.
fn where_(s: &State) -> (SafetyState, f64, f64, bool) {
    let p = &s.progress;
    let state = state_of(p.state.load(Ordering::Relaxed));
    let t = p.traj_time_us.load(Ordering::Relaxed) as f64 * 1e-6;
    let end = p.traj_end_us.load(Ordering::Relaxed) as f64 * 1e-6;
    let moving = state == SafetyState::Running && t < end && s.motion != "hold";
    (state, t, end, moving)
}

fn over(state: SafetyState) -> bool {
    matches!(
        state,
        SafetyState::Stopping | SafetyState::SafeStop | SafetyState::Stopped
    )
}

fn immediate(req: &Request, s: &mut State) -> Value {
    let (state, ..) = where_(s);
    match req.cmd.as_str() {
        "status" => return status(s),
        // Flags the loop reads every cycle: answered in every state, never busy.
        "stop" => {
            s.stop.store(true, Ordering::Relaxed);
            s.checker.cancel();
            return json!({"ok": true, "state": state.name()});
        }
        "safe-stop" => {
            s.end.safe_stop.store(true, Ordering::Relaxed);
            s.checker.cancel();
            return json!({"ok": true, "state": state.name()});
        }
        _ => {}
    }
    if over(state) {
        return error(&format!("the loop is {}: nothing more to do", state.name()));
    }
    match req.cmd.as_str() {
        "hold" => match send(s, Command::Hold(Box::new(Trajectory::hold_here()))) {
            Ok(()) => {
                s.motion = "hold".into();
                json!({"ok": true, "motion": "hold"})
            }
            Err(e) => e,
        },
        "controller" => controller(req, s),
        "projection" => projection(req, s),
        other => error(&format!(
            "unknown request \"{}\": {COMMANDS}",
            printable(other, 64)
        )),
    }
}

/// `status`: the loop's state, counters and motion as the progress counters have them.
fn status(s: &State) -> Value {
    let (state, t, end, moving) = where_(s);
    let p = &s.progress;
    json!({
        "ok": true,
        "state": state.name(),
        "cycles": p.cycles.load(Ordering::Relaxed),
        "run_time_s": p.run_time_us.load(Ordering::Relaxed) as f64 * 1e-6,
        "error_mm": p.error_um.load(Ordering::Relaxed) as f64 * 1e-3,
        "overruns": p.overruns.load(Ordering::Relaxed),
        "motion": s.motion,
        "motion_time_s": t,
        "motion_end_s": end,
        "moving": moving,
        "controller": s.controller.name(),
    })
}

/// A command into the loop's ring (wait-free); busy when the loop has not taken the last.
fn send(s: &mut State, c: Command) -> Result<(), Value> {
    s.end
        .commands
        .push(c)
        .map_err(|_| error("busy: the loop has not taken the last requests yet"))
}

/// `controller`: the named controller, built here (outside the loop), swapped in by it.
fn controller(req: &Request, s: &mut State) -> Value {
    let Some(kind) = req.name.as_deref().and_then(ControllerKind::parse) else {
        return error("controller needs \"name\": psd, psd-projection, gpc, gpc-incremental or gpc-constrained");
    };
    let c = s.cfg.controller(kind, &s.nominal);
    match send(s, Command::Controller(Box::new(c), kind)) {
        Ok(()) => {
            s.controller = kind;
            json!({"ok": true, "controller": kind.name()})
        }
        Err(e) => e,
    }
}

/// `projection`: the PSD's reductive projection on or off (the PSD only).
fn projection(req: &Request, s: &mut State) -> Value {
    let Some(on) = req.on else {
        return error("projection needs \"on\": true or false");
    };
    if !matches!(
        s.controller,
        ControllerKind::Psd | ControllerKind::PsdProjection
    ) {
        return error(&format!(
            "the projection belongs to the PSD; the controller is {}",
            s.controller.name()
        ));
    }
    match send(s, Command::Projection(on)) {
        Ok(()) => {
            s.controller = if on {
                ControllerKind::PsdProjection
            } else {
                ControllerKind::Psd
            };
            json!({"ok": true, "controller": s.controller.name(), "projection": on})
        }
        Err(e) => e,
    }
}

/// `text` with control characters shown as `?`, at most `max` characters (a name from a
/// client goes into messages and the recording).
fn printable(text: &str, max: usize) -> String {
    let mut s: String = text
        .chars()
        .take(max)
        .map(|c| if c.is_control() { '?' } else { c })
        .collect();
    if text.chars().count() > max {
        s.push('…');
    }
    s
}

/// A move: refused at once, or checked on the checker's thread and then handed to the loop.
fn motion(req: Request, state: &Rc<RefCell<State>>) -> Answer {
    let s = state.borrow();
    let refuse = |why: String| {
        let answer = error(&why);
        s.note("move", "", &answer);
        Answer::Now(answer)
    };
    let (Some(text), Some(name)) = (req.text, req.name) else {
        return refuse(
            "move needs \"name\" (the trajectory's file name, .toml or .csv) and \"text\" (its content)"
                .into(),
        );
    };
    let name = printable(&name, MAX_NAME);
    let Some(format) = Format::of(Path::new(&name)) else {
        return refuse(format!(
            "{name}: a trajectory is .toml (waypoints) or .csv (samples)"
        ));
    };
    let (st, t, end, moving) = where_(&s);
    if over(st) {
        return refuse(format!("the loop is {}: nothing more to do", st.name()));
    }
    if moving && !req.replace.unwrap_or(false) {
        return refuse(format!(
            "a motion is running ({}, {t:.3} of {end:.3} s): wait for it, or replace it",
            s.motion
        ));
    }
    let (reply, answer) = tokio::sync::oneshot::channel();
    let job = Job {
        name: name.clone(),
        format,
        text,
        from: s.progress.x_ref(),
        running: st == SafetyState::Running,
        reply,
    };
    if let Err(job) = s.checker.submit(job) {
        drop(job);
        return refuse("busy: another motion is being checked: try again".into());
    }
    drop(s);
    let state = state.clone();
    Answer::Later(Box::pin(async move {
        let checked = tokio::time::timeout(CHECK_TIMEOUT, answer).await;
        let mut s = state.borrow_mut();
        let result = match checked {
            Ok(Ok(r)) => r,
            Ok(Err(_)) => Err(format!("{name}: the checker is gone")),
            Err(_) => {
                s.checker.cancel();
                Err(format!(
                    "{name}: the check took longer than {} s: given up",
                    CHECK_TIMEOUT.as_secs()
                ))
            }
        };
        let answer = match result {
            Err(why) => error(&why),
            Ok(c) => hand_over(&mut s, &name, c),
        };
        s.note("move", &format!(" {name}"), &answer);
        answer
    }))
}

/// A move that passed its check, handed to the loop unless the loop is over or (with
/// `approach.mode = "refuse"`) it starts away from the pose held.
fn hand_over(s: &mut State, name: &str, c: Checked) -> Value {
    let (st, ..) = where_(s);
    if over(st) {
        return error(&format!("the loop is {}: nothing more to do", st.name()));
    }
    if s.cfg.approach.mode == ApproachMode::Refuse && c.approaches {
        return error(&format!(
            "{name} starts {:.1} mm and {:.1}° from the pose held (approach.mode = \"refuse\")",
            c.approach_mm, c.approach_deg
        ));
    }
    match send(s, Command::Move(Box::new(c.traj))) {
        Ok(()) => {
            s.motion = name.to_string();
            json!({"ok": true, "motion": name, "approach_mm": c.approach_mm, "approach_deg": c.approach_deg})
        }
        Err(e) => e,
    }
}
