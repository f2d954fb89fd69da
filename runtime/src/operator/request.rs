//! The requests: parsed strictly (known keys, each once), answered at once or, for a move,
//! once the checker has checked it. `stop` and `safe-stop` are flags the loop reads every
//! cycle: never refused for a full ring, answered in every state.
//!
//! A request's note (what was asked and its outcome, for the recording's `/events`) is sent
//! before the request acts: the loop can only see a flag or a command after its note is in
//! the recorder's channel, so in the recording and on the live view a note comes before
//! every record its request caused. Its time is when the request was answered; the records
//! carry their cycle's wake-up, which precedes it when the request came between the loop's
//! wake-up and its reading of the requests (µs).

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
    let (answer, act) = immediate(&req, &mut s);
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
    if let Some(a) = act {
        s.act(a);
    }
    Answer::Now(answer)
}

/// What an accepted request does, once its note is sent.
enum Act {
    /// The graceful-stop flag set (and a check under way cancelled).
    Stop,
    /// The safe-stop flag set (and a check under way cancelled).
    SafeStop,
    /// A command into the loop's ring, for which a slot was free when it was answered.
    Push(Command),
}

impl State {
    /// Does what an accepted request asked. The flags are released: the loop reads them
    /// with acquire, so what this thread sent before (the note) is visible by then.
    fn act(&mut self, a: Act) {
        match a {
            Act::Stop => {
                self.stop.store(true, Ordering::Release);
                self.checker.cancel();
            }
            Act::SafeStop => {
                self.end.safe_stop.store(true, Ordering::Release);
                self.checker.cancel();
            }
            Act::Push(c) => {
                // Only this thread pushes, and a slot was free when the request was
                // answered (`room`): the push cannot find the ring full.
                let pushed = self.end.commands.push(c);
                debug_assert!(pushed.is_ok(), "the ring filled after it had room");
            }
        }
    }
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

/// A request answered now: its answer, and what it does once its note is sent.
fn immediate(req: &Request, s: &mut State) -> (Value, Option<Act>) {
    let (state, ..) = where_(s);
    match req.cmd.as_str() {
        "status" => return (status(s), None),
        // Flags the loop reads every cycle: answered in every state, never busy.
        "stop" => return (json!({"ok": true, "state": state.name()}), Some(Act::Stop)),
        "safe-stop" => {
            return (
                json!({"ok": true, "state": state.name()}),
                Some(Act::SafeStop),
            )
        }
        _ => {}
    }
    if over(state) {
        let why = format!("the loop is {}: nothing more to do", state.name());
        return (error(&why), None);
    }
    let pushed = match req.cmd.as_str() {
        "hold" => room(s).map(|()| {
            s.motion = "hold".into();
            (
                json!({"ok": true, "motion": "hold"}),
                Command::Hold(Box::new(Trajectory::hold_here())),
            )
        }),
        "controller" => controller(req, s),
        "projection" => projection(req, s),
        other => Err(error(&format!(
            "unknown request \"{}\": {COMMANDS}",
            printable(other, 64)
        ))),
    };
    match pushed {
        Ok((answer, c)) => (answer, Some(Act::Push(c))),
        Err(answer) => (answer, None),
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

/// A slot in the loop's ring for a command (wait-free); busy when the loop has not taken
/// the last ones.
fn room(s: &State) -> Result<(), Value> {
    if s.end.commands.slots() == 0 {
        return Err(error("busy: the loop has not taken the last requests yet"));
    }
    Ok(())
}

/// `controller`: the named controller, built here (outside the loop), swapped in by it.
fn controller(req: &Request, s: &mut State) -> Result<(Value, Command), Value> {
    let Some(kind) = req.name.as_deref().and_then(ControllerKind::parse) else {
        return Err(error("controller needs \"name\": psd, psd-projection, gpc, gpc-incremental or gpc-constrained"));
    };
    room(s)?;
    let c = s.cfg.controller(kind, &s.nominal);
    s.controller = kind;
    Ok((
        json!({"ok": true, "controller": kind.name()}),
        Command::Controller(Box::new(c), kind),
    ))
}

/// `projection`: the PSD's reductive projection on or off (the PSD only).
fn projection(req: &Request, s: &mut State) -> Result<(Value, Command), Value> {
    let Some(on) = req.on else {
        return Err(error("projection needs \"on\": true or false"));
    };
    if !matches!(
        s.controller,
        ControllerKind::Psd | ControllerKind::PsdProjection
    ) {
        return Err(error(&format!(
            "the projection belongs to the PSD; the controller is {}",
            s.controller.name()
        )));
    }
    room(s)?;
    s.controller = if on {
        ControllerKind::PsdProjection
    } else {
        ControllerKind::Psd
    };
    Ok((
        json!({"ok": true, "controller": s.controller.name(), "projection": on}),
        Command::Projection(on),
    ))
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
        let (answer, act) = match result {
            Err(why) => (error(&why), None),
            Ok(c) => match hand_over(&mut s, &name, c) {
                Ok((answer, c)) => (answer, Some(Act::Push(c))),
                Err(answer) => (answer, None),
            },
        };
        s.note("move", &format!(" {name}"), &answer);
        if let Some(a) = act {
            s.act(a);
        }
        answer
    }))
}

/// A move that passed its check, handed to the loop unless the loop is over or (with
/// `approach.mode = "refuse"`) it starts away from the pose held.
fn hand_over(s: &mut State, name: &str, c: Checked) -> Result<(Value, Command), Value> {
    let (st, ..) = where_(s);
    if over(st) {
        return Err(error(&format!(
            "the loop is {}: nothing more to do",
            st.name()
        )));
    }
    if s.cfg.approach.mode == ApproachMode::Refuse && c.approaches {
        return Err(error(&format!(
            "{name} starts {:.1} mm and {:.1}° from the pose held (approach.mode = \"refuse\")",
            c.approach_mm, c.approach_deg
        )));
    }
    room(s)?;
    s.motion = name.to_string();
    Ok((
        json!({"ok": true, "motion": name, "approach_mm": c.approach_mm, "approach_deg": c.approach_deg}),
        Command::Move(Box::new(c.traj)),
    ))
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc::{sync_channel, Receiver};
    use std::time::{Duration, Instant};

    use super::*;
    use crate::operator::command::{rings, LoopEnd, RING};
    use crate::operator::NOTES;
    use crate::rt::Progress;

    /// A server's requests over a loop's end of the rings, the notes' receiver and the
    /// graceful-stop flag.
    fn server() -> (
        Rc<RefCell<State>>,
        LoopEnd,
        Receiver<Note>,
        &'static AtomicBool,
    ) {
        let cfg = DaemonConfig::default();
        let desc = quartet_model::Description::default_robot();
        let nominal = Robot::nominal(&desc);
        let checker = Checker::start(
            nominal.clone(),
            cfg.trajectory_limits(&desc),
            cfg.approach.clone(),
            cfg.period_s(),
        )
        .unwrap();
        let (loop_end, end) = rings();
        let (notes, rx) = sync_channel(NOTES);
        let stop: &'static AtomicBool = Box::leak(Box::new(AtomicBool::new(false)));
        let link = Link {
            progress: Arc::new(Progress::default()),
            stop,
            notes,
        };
        let state = State::new(end, &cfg, nominal, "square.toml", link, checker);
        (Rc::new(RefCell::new(state)), loop_end, rx, stop)
    }

    /// Sends `request` while a thread plays the loop: it spins until it sees the request
    /// act (`acted`), then looks at once for its note. The note that was there then, and
    /// when the loop saw the request (CLOCK_MONOTONIC ns).
    fn seen_by_the_loop(
        request: &str,
        acted: impl FnMut(&mut LoopEnd, &AtomicBool) -> bool + Send + 'static,
    ) -> (Option<Note>, u64) {
        let (state, mut loop_end, rx, stop) = server();
        let mut acted = acted;
        let spinning = Arc::new(AtomicBool::new(false));
        let ready = spinning.clone();
        let the_loop = std::thread::spawn(move || {
            let deadline = Instant::now() + Duration::from_secs(10);
            ready.store(true, Ordering::Release);
            while !acted(&mut loop_end, stop) {
                assert!(Instant::now() < deadline, "the request never acted");
                std::hint::spin_loop();
            }
            let seen = quartet_rt::clock::monotonic_ns();
            (rx.try_recv().ok(), seen)
        });
        let deadline = Instant::now() + Duration::from_secs(10);
        while !spinning.load(Ordering::Acquire) {
            assert!(Instant::now() < deadline, "the loop's thread never started");
            std::thread::yield_now();
        }
        let answer = match handle(request.as_bytes(), &state) {
            Answer::Now(a) => a,
            _ => panic!("{request} is answered at once"),
        };
        assert_eq!(answer["ok"], true, "{answer}");
        the_loop.join().unwrap()
    }

    #[test]
    fn a_requests_note_is_sent_before_the_loop_can_see_it_act() {
        // Seen live and in recordings (sessions 21–22): "running -> stopping" before the
        // note of the stop that caused it, and an earlier time.
        let stopped = |_: &mut LoopEnd, stop: &AtomicBool| stop.load(Ordering::Acquire);
        let safe_stopped = |l: &mut LoopEnd, _: &AtomicBool| l.safe_stop.load(Ordering::Acquire);
        let popped = |l: &mut LoopEnd, _: &AtomicBool| l.commands.pop().is_ok();
        for (request, note, (got, seen)) in [
            (
                r#"{"cmd":"stop"}"#,
                "operator: stop: accepted",
                seen_by_the_loop(r#"{"cmd":"stop"}"#, stopped),
            ),
            (
                r#"{"cmd":"safe-stop"}"#,
                "operator: safe-stop: accepted",
                seen_by_the_loop(r#"{"cmd":"safe-stop"}"#, safe_stopped),
            ),
            (
                r#"{"cmd":"controller","name":"gpc"}"#,
                "operator: controller gpc: accepted",
                seen_by_the_loop(r#"{"cmd":"controller","name":"gpc"}"#, popped),
            ),
            (
                r#"{"cmd":"hold"}"#,
                "operator: hold: accepted",
                seen_by_the_loop(r#"{"cmd":"hold"}"#, popped),
            ),
        ] {
            let got = got.unwrap_or_else(|| panic!("{request}: no note when the loop saw it"));
            assert_eq!(got.text, note);
            assert!(
                got.t_ns <= seen,
                "{request}: noted at {} ns, seen at {seen} ns",
                got.t_ns
            );
        }
    }

    #[test]
    fn a_full_ring_refuses_before_anything_is_pushed_and_stop_still_acts() {
        let (state, mut loop_end, rx, stop) = server();
        let hold = br#"{"cmd":"hold"}"#;
        for _ in 0..RING {
            let Answer::Now(a) = handle(hold, &state) else {
                panic!()
            };
            assert_eq!(a["ok"], true, "{a}");
        }
        let Answer::Now(a) = handle(hold, &state) else {
            panic!()
        };
        assert_eq!(
            a["error"],
            "busy: the loop has not taken the last requests yet"
        );
        let Answer::Now(a) = handle(br#"{"cmd":"stop"}"#, &state) else {
            panic!()
        };
        assert_eq!(a["ok"], true, "{a}");
        assert!(stop.load(Ordering::Acquire));
        let notes: Vec<String> = rx.try_iter().map(|n| n.text).collect();
        assert_eq!(notes.len(), RING + 2);
        assert_eq!(
            notes[RING],
            "operator: hold: refused: busy: the loop has not taken the last requests yet"
        );
        assert_eq!(notes.last().unwrap(), "operator: stop: accepted");
        let mut n = 0;
        while loop_end.commands.pop().is_ok() {
            n += 1;
        }
        assert_eq!(n, RING, "only the accepted holds reached the loop");
    }
}
