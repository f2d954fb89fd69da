//! The operator socket: a Unix domain socket (mode 0660) served by one tokio runtime on a
//! thread of its own, never the loop's. One JSON request per line, one JSON reply per line
//! (`quartet ctl` is the client):
//!
//! ```text
//! {"cmd": "status"}                      → state, times, error, the motion and whether it moves
//! {"cmd": "move", "file": "square.toml"} → checked like `check-trajectory`, then followed
//!                                          ("replace": true while another motion moves)
//! {"cmd": "hold"}                        → hold where the reference is
//! {"cmd": "controller", "name": "gpc"}   → switch the controller, bumpless
//! {"cmd": "projection", "on": true}      → the PSD's reductive projection on or off
//! {"cmd": "stop"}                        → graceful stop (ramp-down, disable, exit)
//! {"cmd": "safe-stop"}                   → safe-stop at once
//! ```
//!
//! Replies are `{"ok": true, …}` or `{"ok": false, "error": "…"}`. The loop sees only
//! validated requests, through a lock-free ring ([`command`]), one per cycle; a request
//! that finds the ring full is refused ("busy"). Nothing a client sends reaches the loop
//! unchecked or can hold it: lines are at most [`MAX_LINE`] bytes, at most
//! [`MAX_CLIENTS`] clients at a time, a reply not taken within [`WRITE_TIMEOUT`] closes the
//! connection. Every request and its outcome is a note on the recording's `/events`.

pub mod command;

use std::cell::RefCell;
use std::io::Write;
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::SyncSender;
use std::sync::Arc;
use std::time::Duration;

use quartet_control::ControllerKind;
use quartet_model::trajectory::check::check;
use quartet_model::trajectory::file;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};
use serde_json::{json, Value};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};

use self::command::{Command, OperatorEnd};
use crate::config::{approach_plan, ApproachMode, DaemonConfig};
use crate::rt::{state_of, Progress};
use crate::safety::SafetyState;

/// The longest request line (bytes).
pub const MAX_LINE: usize = 64 * 1024;
/// Clients served at once.
pub const MAX_CLIENTS: usize = 16;
/// How long a reply waits for a client that does not read.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// Notes for the recording waiting at most (beyond: dropped, counted in the log).
pub const NOTES: usize = 1024;

/// A note for the recording's `/events`: a request and its outcome.
#[derive(Clone, Debug)]
pub struct Note {
    /// CLOCK_MONOTONIC ns.
    pub t_ns: u64,
    /// The loop's cycle then.
    pub k: u64,
    /// "operator: move square.toml: accepted (…)".
    pub text: String,
}

/// Why the socket could not be served.
#[derive(Debug, thiserror::Error)]
pub enum OperatorError {
    /// Another daemon answers on it.
    #[error("operator socket {0} is in use by another process")]
    InUse(String),
    /// Something that is not a socket is in the way.
    #[error("operator socket {0}: the path exists and is not a socket")]
    NotASocket(String),
    /// Binding, permissions, the runtime.
    #[error("operator socket {path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
}

/// The running server; [`Server::stop`] ends it and removes the socket.
pub struct Server {
    shutdown: Arc<tokio::sync::Notify>,
    done: std::sync::mpsc::Receiver<()>,
    path: PathBuf,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Ends the server within a second (a stuck thread is left behind, never waited on)
    /// and removes the socket file.
    pub fn stop(mut self) {
        self.shutdown.notify_one();
        if self.done.recv_timeout(Duration::from_secs(1)).is_ok() {
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

/// What the requests act on.
struct State {
    end: OperatorEnd,
    cfg: DaemonConfig,
    desc: Description,
    progress: Arc<Progress>,
    stop: &'static AtomicBool,
    notes: SyncSender<Note>,
    /// The motion the loop follows now, by name.
    motion: String,
    /// The controller it runs now.
    controller: ControllerKind,
    clients: usize,
}

/// What the server shares with the session: the loop's progress (for `status`), the
/// graceful-stop flag (`stop`), the recorder's notes.
pub struct Link {
    /// The loop's progress.
    pub progress: Arc<Progress>,
    /// Set to stop gracefully.
    pub stop: &'static AtomicBool,
    /// Notes for `/events`.
    pub notes: SyncSender<Note>,
}

/// Binds `path` (a stale socket left by a dead daemon is replaced; a live one or another
/// file is refused) and serves it on a thread of its own; `motion` names the trajectory
/// the run begins with.
pub fn start(
    path: &Path,
    cfg: &DaemonConfig,
    desc: &Description,
    motion: &str,
    end: OperatorEnd,
    link: Link,
) -> Result<Server, OperatorError> {
    let Link {
        progress,
        stop,
        notes,
    } = link;
    let name = path.display().to_string();
    let io = |source| OperatorError::Io {
        path: name.clone(),
        source,
    };
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        if !meta.file_type().is_socket() {
            return Err(OperatorError::NotASocket(name));
        }
        if std::os::unix::net::UnixStream::connect(path).is_ok() {
            return Err(OperatorError::InUse(name));
        }
        std::fs::remove_file(path).map_err(io)?;
    }
    let listener = std::os::unix::net::UnixListener::bind(path).map_err(io)?;
    // Owner and group: the operators' group of the deployment.
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660)).map_err(io)?;
    listener.set_nonblocking(true).map_err(io)?;
    let shutdown = Arc::new(tokio::sync::Notify::new());
    let (done_tx, done) = std::sync::mpsc::channel();
    let state = State {
        end,
        cfg: cfg.clone(),
        desc: desc.clone(),
        progress,
        stop,
        notes,
        motion: motion.to_string(),
        controller: cfg.controller,
        clients: 0,
    };
    let sd = shutdown.clone();
    let thread = std::thread::Builder::new()
        .name("quartet-operator".into())
        .spawn(move || {
            let rt = match tokio::runtime::Builder::new_current_thread()
                .enable_io()
                .enable_time()
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    let _ = writeln!(std::io::stderr(), "quartet: error: operator socket: {e}");
                    return;
                }
            };
            let local = tokio::task::LocalSet::new();
            local.block_on(&rt, serve(listener, state, sd));
            let _ = done_tx.send(());
        })
        .map_err(io)?;
    Ok(Server {
        shutdown,
        done,
        path: path.to_path_buf(),
        thread: Some(thread),
    })
}

async fn serve(
    listener: std::os::unix::net::UnixListener,
    state: State,
    shutdown: Arc<tokio::sync::Notify>,
) {
    let listener = match tokio::net::UnixListener::from_std(listener) {
        Ok(l) => l,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "quartet: error: operator socket: {e}");
            return;
        }
    };
    let state = Rc::new(RefCell::new(state));
    loop {
        tokio::select! {
            _ = shutdown.notified() => return,
            accepted = listener.accept() => {
                let Ok((stream, _)) = accepted else { continue };
                let st = state.clone();
                tokio::task::spawn_local(async move { client(stream, st).await });
            }
        }
    }
}

async fn client(stream: tokio::net::UnixStream, state: Rc<RefCell<State>>) {
    let (r, mut w) = stream.into_split();
    let full = {
        let mut s = state.borrow_mut();
        s.clients += 1;
        s.clients > MAX_CLIENTS
    };
    if full {
        let _ = reply(
            &mut w,
            &error(&format!("{MAX_CLIENTS} clients already: try again")),
        )
        .await;
        state.borrow_mut().clients -= 1;
        return;
    }
    let mut r = BufReader::new(r);
    loop {
        let mut line = Vec::new();
        match (&mut r)
            .take(MAX_LINE as u64 + 1)
            .read_until(b'\n', &mut line)
            .await
        {
            Ok(0) | Err(_) => break,
            Ok(_) => {}
        }
        if line.len() > MAX_LINE {
            let _ = reply(
                &mut w,
                &error(&format!("request longer than {MAX_LINE} bytes")),
            )
            .await;
            break;
        }
        let answer = handle(&line, &mut state.borrow_mut());
        if !reply(&mut w, &answer).await {
            break;
        }
    }
    state.borrow_mut().clients -= 1;
}

/// Writes one reply line; false when the client does not take it in time.
async fn reply(w: &mut tokio::net::unix::OwnedWriteHalf, v: &Value) -> bool {
    let mut line = v.to_string();
    line.push('\n');
    matches!(
        tokio::time::timeout(WRITE_TIMEOUT, w.write_all(line.as_bytes())).await,
        Ok(Ok(()))
    )
}

fn error(why: &str) -> Value {
    json!({"ok": false, "error": why})
}

/// One request: its reply; the request and its outcome go to the recording.
fn handle(line: &[u8], s: &mut State) -> Value {
    // What the loop handed back is freed here, outside it.
    while s.end.retired.pop().is_ok() {}
    let (what, answer) = match serde_json::from_slice::<Value>(line) {
        Err(e) => (
            "(not JSON)".to_string(),
            error(&format!("not a JSON request: {e}")),
        ),
        Ok(req) => match req.get("cmd").and_then(Value::as_str) {
            None => (
                "(no cmd)".to_string(),
                error("a request is an object with \"cmd\": status, move, hold, controller, projection, stop or safe-stop"),
            ),
            Some(cmd) => (cmd.to_string(), request(cmd, &req, s)),
        },
    };
    let outcome = match answer.get("error").and_then(Value::as_str) {
        Some(e) => format!("refused: {e}"),
        None => "accepted".into(),
    };
    if what != "status" {
        let detail = match answer.get("motion").and_then(Value::as_str) {
            Some(m) if what == "move" => format!(" {m}"),
            _ => String::new(),
        };
        let _ = s.notes.try_send(Note {
            t_ns: quartet_dbc::transport::monotonic_ns(),
            k: s.progress.cycles.load(Ordering::Relaxed),
            text: format!("operator: {what}{detail}: {outcome}"),
        });
    }
    answer
}

fn request(cmd: &str, req: &Value, s: &mut State) -> Value {
    let p = &s.progress;
    let state = state_of(p.state.load(Ordering::Relaxed));
    let t = p.traj_time_us.load(Ordering::Relaxed) as f64 * 1e-6;
    let end = p.traj_end_us.load(Ordering::Relaxed) as f64 * 1e-6;
    let moving = state == SafetyState::Running && t < end && s.motion != "hold";
    if cmd == "status" {
        return json!({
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
        });
    }
    if matches!(
        state,
        SafetyState::Stopping | SafetyState::SafeStop | SafetyState::Stopped
    ) {
        return error(&format!("the loop is {}: nothing more to do", state.name()));
    }
    let send = |s: &mut State, c: Command| -> Result<(), Value> {
        s.end
            .commands
            .push(c)
            .map_err(|_| error("busy: the loop has not taken the last requests yet"))
    };
    match cmd {
        "stop" => {
            s.stop.store(true, Ordering::Relaxed);
            json!({"ok": true})
        }
        "safe-stop" => match send(s, Command::SafeStop) {
            Ok(()) => json!({"ok": true}),
            Err(e) => e,
        },
        "hold" => match send(s, Command::Hold(Box::new(Trajectory::hold_here()))) {
            Ok(()) => {
                s.motion = "hold".into();
                json!({"ok": true, "motion": "hold"})
            }
            Err(e) => e,
        },
        "move" => {
            let Some(path) = req.get("file").and_then(Value::as_str) else {
                return error("move needs \"file\": a .toml or .csv trajectory");
            };
            let replace = req.get("replace").and_then(Value::as_bool).unwrap_or(false);
            if moving && !replace {
                return error(&format!(
                    "a motion is running ({}, {t:.3} of {end:.3} s): wait for it, or replace it",
                    s.motion
                ));
            }
            let traj = match file::read(Path::new(path)) {
                Ok((t, _, _)) => t,
                Err(e) => return error(&e.to_string()),
            };
            // Checked as the loop will follow it: in Running with the approach from the
            // reference held (the loop plans the same one from there); before, the pose it
            // will hold is not known yet (the running safety watches that approach).
            let from = p.x_ref();
            let approach = (state == SafetyState::Running)
                .then(|| approach_plan(&s.cfg.approach, &from, &traj.start(), s.cfg.period_s()))
                .flatten();
            let mut planned = traj.clone();
            if let Some((_, _, dur)) = approach {
                planned.set_approach(from, dur);
            }
            if let Err(v) = check(
                &Robot::nominal(&s.desc),
                &planned,
                &s.cfg.trajectory_limits(&s.desc),
            ) {
                let during = if v.t_s < planned.approach_s() {
                    " (during the approach from the pose held)"
                } else {
                    ""
                };
                return error(&format!("{path}: {v}{during}"));
            }
            let a = &s.cfg.approach;
            let d = traj.start() - from;
            let (mm, deg) = (d.fixed_rows::<2>(0).norm() * 1e3, d.z.abs().to_degrees());
            if a.mode == ApproachMode::Refuse && approach.is_some() {
                return error(&format!(
                    "{path} starts {mm:.1} mm and {deg:.1}° from the pose held (approach.mode = \"refuse\")"
                ));
            }
            match send(s, Command::Move(Box::new(traj))) {
                Ok(()) => {
                    s.motion = path.to_string();
                    json!({"ok": true, "motion": path, "approach_mm": mm, "approach_deg": deg})
                }
                Err(e) => e,
            }
        }
        "controller" => {
            let Some(kind) = req
                .get("name")
                .and_then(Value::as_str)
                .and_then(ControllerKind::parse)
            else {
                return error("controller needs \"name\": psd, psd-projection, gpc, gpc-incremental or gpc-constrained");
            };
            let c = s.cfg.controller(kind, &Robot::nominal(&s.desc));
            match send(s, Command::Controller(Box::new(c))) {
                Ok(()) => {
                    s.controller = kind;
                    json!({"ok": true, "controller": kind.name()})
                }
                Err(e) => e,
            }
        }
        "projection" => {
            let Some(on) = req.get("on").and_then(Value::as_bool) else {
                return error("projection needs \"on\": true or false");
            };
            if !matches!(s.controller, ControllerKind::Psd | ControllerKind::PsdProjection) {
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
                    json!({"ok": true, "controller": s.controller.name()})
                }
                Err(e) => e,
            }
        }
        other => error(&format!(
            "unknown request \"{other}\": status, move, hold, controller, projection, stop or safe-stop"
        )),
    }
}
