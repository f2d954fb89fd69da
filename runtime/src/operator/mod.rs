//! The operator socket: a Unix domain socket (mode 0660) served by one tokio runtime on a
//! thread of its own, never the loop's. One JSON request per line, one JSON reply per line
//! (`quartet ctl` is the client):
//!
//! ```text
//! {"cmd": "status"}                      → state, times, error, the motion and whether it moves
//! {"cmd": "move", "name": "square.toml", "text": "[[waypoint]]…"}
//!                                        → the trajectory's text (the client reads the file:
//!                                          the daemon opens no path a client names), checked
//!                                          like `check-trajectory`, then followed
//!                                          ("replace": true while another motion moves)
//! {"cmd": "hold"}                        → hold where the reference is
//! {"cmd": "controller", "name": "gpc"}   → switch the controller, bumpless
//! {"cmd": "projection", "on": true}      → the PSD's reductive projection on or off
//! {"cmd": "stop"}                        → graceful stop (ramp-down, disable, exit)
//! {"cmd": "safe-stop"}                   → safe-stop at once, also during a graceful stop
//! ```
//!
//! Replies are `{"ok": true, …}` or `{"ok": false, "error": "…"}`. A request is an object
//! of known keys, each at most once (a duplicate key is refused, never "the last wins").
//!
//! **Stop is always answered.** `stop` and `safe-stop` reach the loop through two flags it
//! reads every cycle, never through a ring that could be full; the thread that answers them
//! does no long work (a motion is parsed and checked on the checker's thread,
//! [`checker`], and a stop cancels that check); and whatever other clients do, a new
//! connection is served:
//! - at most [`MAX_CLIENTS`] connections are open (fewer where the process has few file
//!   descriptors); one more closes the connection that has been quiet longest (its last
//!   request, or its opening, the oldest), and a new connection's request is read before
//!   the next is accepted, so a client that connects and asks is never locked out by idle,
//!   slow or reconnecting ones;
//! - a connection that starts no request within [`IDLE_TIMEOUT`], or does not finish a
//!   request line within [`LINE_TIMEOUT`] of its first byte (slowloris), is closed;
//! - a line is at most [`MAX_LINE`] bytes; lines longer than [`SMALL_LINE`] (a move's text)
//!   share [`MAX_BUFFERED`] bytes across all connections, so memory has a bound;
//! - a reply not taken within [`WRITE_TIMEOUT`] closes the connection; after a line that is
//!   no request (not JSON, unknown or duplicate keys) the connection waits
//!   [`BAD_REQUEST_PAUSE`] before its next line is read, and every connection has its
//!   turn after each request;
//! - out of file descriptors, the accept loop closes the quietest connection and waits
//!   [`ACCEPT_BACKOFF`] instead of spinning.
//!
//! The loop sees only validated requests, through a lock-free ring ([`command`]), one per
//! cycle; a request that finds the ring full is refused ("busy"). Every request and its
//! outcome is a note on the recording's `/events`. The socket file is removed at the end
//! only if it is still the one this server bound (device and inode).

pub mod checker;
pub mod command;
mod conn;
mod request;

use std::io::Write;
use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::mpsc::SyncSender;
use std::sync::Arc;
use std::time::Duration;

use quartet_model::Description;

use self::command::OperatorEnd;
use crate::config::DaemonConfig;
use crate::rt::Progress;

/// The longest request line (bytes): a move's trajectory text, some 8 MiB of CSV.
pub const MAX_LINE: usize = 8 << 20;
/// Lines up to this long (bytes) are never refused for memory: every request but a move.
pub const SMALL_LINE: usize = 64 * 1024;
/// What all connections together may hold of lines longer than [`SMALL_LINE`] (bytes).
pub const MAX_BUFFERED: usize = 16 << 20;
/// Connections open at once at most.
pub const MAX_CLIENTS: usize = 64;
/// Below this many connections (for want of file descriptors) the socket does not start.
pub const MIN_CLIENTS: usize = 4;
/// File descriptors kept for the rest of the daemon (CAN sockets, recording, live view).
pub const FD_RESERVE: usize = 32;
/// A connection that starts no request for this long is closed.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(10);
/// A request line must be complete this long after its first byte.
pub const LINE_TIMEOUT: Duration = Duration::from_secs(2);
/// How long a reply waits for a client that does not read.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// A connection that sent something that is no request waits this long before its next
/// line is read: a flood of garbage cannot crowd out the requests of others.
pub const BAD_REQUEST_PAUSE: Duration = Duration::from_millis(10);
/// How long the accept loop waits after a failed accept (out of descriptors).
pub const ACCEPT_BACKOFF: Duration = Duration::from_millis(10);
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
    /// Not a path a socket can have.
    #[error("operator socket {path:?}: {why}")]
    BadPath {
        /// The path.
        path: String,
        /// Why.
        why: &'static str,
    },
    /// Too few file descriptors to serve it and run.
    #[error("operator socket {path}: {free} file descriptors free of {limit} (ulimit -n), it needs {need} with the daemon's own; raise ulimit -n")]
    Descriptors {
        /// The path.
        path: String,
        /// Free now.
        free: usize,
        /// RLIMIT_NOFILE.
        limit: usize,
        /// Needed.
        need: usize,
    },
    /// Binding, permissions, the runtime.
    #[error("operator socket {path}: {cause}")]
    Io {
        /// The path.
        path: String,
        /// The cause (in the message, not a `source`: said once).
        cause: std::io::Error,
    },
}

/// The running server; [`Server::stop`] (or dropping it) ends it and removes the socket
/// if it is still ours.
pub struct Server {
    shutdown: Arc<tokio::sync::Notify>,
    done: std::sync::mpsc::Receiver<()>,
    path: PathBuf,
    /// Device and inode of the socket bound.
    ours: (u64, u64),
    thread: Option<std::thread::JoinHandle<()>>,
    /// Connections served at once (what the file descriptors allow, at most MAX_CLIENTS).
    capacity: usize,
}

impl Server {
    /// Ends the server within a second (a stuck thread is left behind, never waited on)
    /// and removes the socket file if it is still the one bound here.
    pub fn stop(mut self) {
        self.end();
    }

    /// Connections it serves at once.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    fn end(&mut self) {
        let Some(t) = self.thread.take() else { return };
        self.shutdown.notify_one();
        if self.done.recv_timeout(Duration::from_secs(1)).is_ok() {
            let _ = t.join();
        }
        remove_if_ours(&self.path, self.ours);
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.end();
    }
}

/// Removes the socket at `path` only if it is the one with device and inode `ours`: a file
/// put there meanwhile, or another daemon's socket bound after ours was unlinked, stays.
fn remove_if_ours(path: &Path, ours: (u64, u64)) {
    if let Ok(m) = std::fs::symlink_metadata(path) {
        if m.file_type().is_socket() && (m.dev(), m.ino()) == ours {
            let _ = std::fs::remove_file(path);
        }
    }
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

/// Connections this process can serve with its file descriptors: the soft limit raised to
/// the hard one where it is lower, less those open and [`FD_RESERVE`], at most
/// [`MAX_CLIENTS`]; `Err((free, limit, need))` below [`MIN_CLIENTS`].
fn capacity() -> Result<usize, (usize, usize, usize)> {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the struct it is given.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) } != 0 {
        return Ok(MAX_CLIENTS);
    }
    let want = (lim.rlim_max).min(4096);
    if lim.rlim_cur < want {
        let raised = libc::rlimit {
            rlim_cur: want,
            rlim_max: lim.rlim_max,
        };
        // SAFETY: setrlimit reads the struct it is given.
        if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &raised) } == 0 {
            lim.rlim_cur = want;
        }
    }
    let limit = lim.rlim_cur as usize;
    let open = std::fs::read_dir("/proc/self/fd").map_or(0, |d| d.count());
    // The server's own: the listener, the runtime's epoll and its waker.
    let need = MIN_CLIENTS + FD_RESERVE + 3;
    let free = limit.saturating_sub(open);
    if free < need {
        return Err((free, limit, need));
    }
    Ok((free - FD_RESERVE - 3).min(MAX_CLIENTS))
}

/// Binds `path` (a stale socket left by a dead daemon is replaced; a live one or another
/// file is refused) and serves it on a thread of its own; `motion` names the trajectory
/// the run begins with. Everything the server needs (file descriptors, its runtime, its
/// threads) is in place when this returns `Ok`: a daemon whose socket cannot be served
/// never enables its drives.
pub fn start(
    path: &Path,
    cfg: &DaemonConfig,
    desc: &Description,
    motion: &str,
    end: OperatorEnd,
    link: Link,
) -> Result<Server, OperatorError> {
    let name = path.display().to_string();
    let io = |cause| OperatorError::Io {
        path: name.clone(),
        cause,
    };
    check_path(path)?;
    let capacity = capacity().map_err(|(free, limit, need)| OperatorError::Descriptors {
        path: name.clone(),
        free,
        limit,
        need,
    })?;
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
    let meta = std::fs::symlink_metadata(path).map_err(io)?;
    let ours = (meta.dev(), meta.ino());
    // From here on a failure removes the socket again.
    let cleanup = |e: OperatorError| {
        remove_if_ours(path, ours);
        e
    };
    // Owner and group: the operators' group of the deployment.
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660))
        .and_then(|()| listener.set_nonblocking(true))
        .map_err(|e| cleanup(io(e)))?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .map_err(|e| cleanup(io(e)))?;
    let listener = {
        let _in_runtime = rt.enter();
        tokio::net::UnixListener::from_std(listener).map_err(|e| cleanup(io(e)))?
    };
    let nominal = quartet_model::Robot::nominal(desc);
    let checker = checker::Checker::start(
        nominal.clone(),
        cfg.trajectory_limits(desc),
        cfg.approach.clone(),
        cfg.period_s(),
    )
    .map_err(|e| cleanup(io(e)))?;
    let state = request::State::new(end, cfg, nominal, motion, link, checker);
    let shutdown = Arc::new(tokio::sync::Notify::new());
    let (done_tx, done) = std::sync::mpsc::channel();
    let sd = shutdown.clone();
    let thread = std::thread::Builder::new()
        .name("quartet-operator".into())
        .spawn(move || {
            let local = tokio::task::LocalSet::new();
            local.block_on(&rt, conn::serve(listener, state, capacity, sd));
            let _ = done_tx.send(());
        })
        .map_err(|e| cleanup(io(e)))?;
    Ok(Server {
        shutdown,
        done,
        path: path.to_path_buf(),
        ours,
        thread: Some(thread),
        capacity,
    })
}

/// A path a Unix socket can be bound to: not empty, within `sun_path`'s 107 bytes.
fn check_path(path: &Path) -> Result<(), OperatorError> {
    let bad = |why| {
        Err(OperatorError::BadPath {
            path: path.display().to_string(),
            why,
        })
    };
    let n = path.as_os_str().len();
    if n == 0 {
        return bad("empty: give the socket's path");
    }
    if n > 107 {
        return bad("longer than the 107 bytes a Unix socket's path may have");
    }
    Ok(())
}

/// One line on stderr, never a panic.
fn say(text: &str) {
    let _ = writeln!(std::io::stderr(), "quartet: {text}");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The message with every cause under it, as `{:#}` prints an error chain.
    fn chain(e: &dyn std::error::Error) -> String {
        let mut text = e.to_string();
        let mut s = e.source();
        while let Some(c) = s {
            text += &format!(": {c}");
            s = c.source();
        }
        text
    }

    #[test]
    fn a_failing_socket_names_its_cause_once() {
        // Issue 29, finding 15: "Read-only file system (os error 30): Read-only file
        // system (os error 30)".
        let e = OperatorError::Io {
            path: "/ro/ctl.sock".into(),
            cause: std::io::Error::from_raw_os_error(libc::EROFS),
        };
        assert_eq!(
            chain(&e),
            "operator socket /ro/ctl.sock: Read-only file system (os error 30)"
        );
    }
}
