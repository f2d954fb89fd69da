//! The connections: accepted at any load, each bounded in time and memory, the quietest
//! closed to make room (see the module above for the rules and their constants).

use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::sync::Arc;
use std::time::Instant;

use serde_json::Value;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::unix::OwnedWriteHalf;
use tokio::net::{UnixListener, UnixStream};

use super::request::{self, State};
use super::{
    ACCEPT_BACKOFF, BAD_REQUEST_PAUSE, IDLE_TIMEOUT, LINE_TIMEOUT, MAX_BUFFERED, MAX_LINE,
    SMALL_LINE, WRITE_TIMEOUT,
};

/// One open connection, as the table sees it.
struct Slot {
    id: u64,
    /// Its last request (or its opening).
    active: Rc<Cell<Instant>>,
    /// Waiting for a check: not closed to make room (one at a time).
    busy: Rc<Cell<bool>>,
    close: Rc<tokio::sync::Notify>,
}

/// The open connections and the memory their long lines hold.
#[derive(Default)]
struct Table {
    slots: Vec<Slot>,
    next: u64,
    /// Bytes of lines beyond SMALL_LINE held now.
    buffered: Rc<Cell<usize>>,
}

impl Table {
    /// A slot for a new connection, the quietest closed to make room at `capacity`: its
    /// task's ends, its id and its closing signal; `None` when every one is busy.
    fn admit(&mut self, capacity: usize) -> Option<(Conn, u64, Rc<tokio::sync::Notify>)> {
        if self.slots.len() >= capacity && !self.close_quietest() {
            return None;
        }
        let slot = Slot {
            id: self.next,
            active: Rc::new(Cell::new(Instant::now())),
            busy: Rc::new(Cell::new(false)),
            close: Rc::new(tokio::sync::Notify::new()),
        };
        self.next += 1;
        let conn = Conn {
            active: slot.active.clone(),
            busy: slot.busy.clone(),
            buffered: self.buffered.clone(),
        };
        let found = (conn, slot.id, slot.close.clone());
        self.slots.push(slot);
        Some(found)
    }

    /// Closes the connection quiet longest (its last request, or its opening, the oldest;
    /// not the one waiting for a check); false when none may be closed.
    fn close_quietest(&mut self) -> bool {
        let victim = self
            .slots
            .iter()
            .filter(|s| !s.busy.get())
            .min_by_key(|s| s.active.get());
        match victim {
            Some(s) => {
                s.close.notify_one();
                let id = s.id;
                self.slots.retain(|s| s.id != id);
                true
            }
            None => false,
        }
    }
}

/// Serves the listener until `shutdown`, at most `capacity` connections at a time.
pub(super) async fn serve(
    listener: UnixListener,
    state: State,
    capacity: usize,
    shutdown: Arc<tokio::sync::Notify>,
) {
    let state = Rc::new(RefCell::new(state));
    let table = Rc::new(RefCell::new(Table::default()));
    loop {
        let accepted = tokio::select! {
            _ = shutdown.notified() => break,
            a = listener.accept() => a,
        };
        let stream = match accepted {
            Ok((s, _)) => s,
            Err(e) => {
                // Out of file descriptors (EMFILE, ENFILE) or the like: make room and wait
                // a little, never spin.
                let closed = table.borrow_mut().close_quietest();
                if !closed {
                    super::say(&format!("operator socket: cannot accept: {e}"));
                }
                tokio::time::sleep(ACCEPT_BACKOFF).await;
                continue;
            }
        };
        let Some((conn, id, close)) = table.borrow_mut().admit(capacity) else {
            // Every connection is busy: this one is told so and closed.
            tokio::task::spawn_local(async move {
                let (_, mut w) = stream.into_split();
                let _ = reply(&mut w, &request::error("the socket is full: try again")).await;
            });
            continue;
        };
        let (st, tb) = (state.clone(), table.clone());
        tokio::task::spawn_local(async move {
            tokio::select! {
                _ = close.notified() => {}
                _ = conn.run(stream, &st) => {}
            }
            tb.borrow_mut().slots.retain(|s| s.id != id);
        });
        // Let the new connection read what it sent before the next accept: a client that
        // connects and asks (`quartet ctl safe-stop`) is answered before a flood of further
        // connections could make it the quietest.
        tokio::task::yield_now().await;
    }
    // A move being checked is cancelled, and its client told so before the end (at most
    // END_GRACE): a client that asked is answered, also when the daemon is ending.
    state.borrow().shutdown();
    let waiting = async {
        while table.borrow().slots.iter().any(|s| s.busy.get()) {
            tokio::time::sleep(std::time::Duration::from_millis(5)).await;
        }
        // Its reply written.
        tokio::task::yield_now().await;
    };
    let _ = tokio::time::timeout(END_GRACE, waiting).await;
}

/// How long the end waits for the answer of a move being checked.
const END_GRACE: std::time::Duration = std::time::Duration::from_millis(500);

/// A connection's task.
struct Conn {
    active: Rc<Cell<Instant>>,
    busy: Rc<Cell<bool>>,
    buffered: Rc<Cell<usize>>,
}

/// Why a line could not be read.
enum LineError {
    /// The client closed, or the socket failed.
    Closed,
    /// A reply to give before closing.
    Refuse(String),
}

impl Conn {
    async fn run(&self, stream: UnixStream, state: &Rc<RefCell<State>>) {
        let (r, mut w) = stream.into_split();
        let mut r = BufReader::with_capacity(8192, r);
        loop {
            let line = match self.read_line(&mut r).await {
                Ok(l) => l,
                Err(LineError::Closed) => return,
                Err(LineError::Refuse(why)) => {
                    let _ = reply(&mut w, &request::error(&why)).await;
                    return;
                }
            };
            self.active.set(Instant::now());
            let mut pause = false;
            let answer = match request::handle(&line.bytes, state) {
                request::Answer::Now(v) => v,
                request::Answer::Bad(v) => {
                    pause = true;
                    v
                }
                request::Answer::Later(pending) => {
                    self.busy.set(true);
                    let v = pending.await;
                    self.busy.set(false);
                    v
                }
            };
            drop(line);
            if !reply(&mut w, &answer).await {
                return;
            }
            // One request, then the others' turn: a client with a buffer full of lines
            // (already read, so no I/O to make it wait) cannot hold the thread, and one
            // that sends garbage waits before its next line is read.
            if pause {
                tokio::time::sleep(BAD_REQUEST_PAUSE).await;
            } else {
                tokio::task::yield_now().await;
            }
        }
    }

    /// One request line (without its newline): started within IDLE_TIMEOUT, complete
    /// within LINE_TIMEOUT of its first byte, at most MAX_LINE bytes, the part beyond
    /// SMALL_LINE within what all connections may hold.
    async fn read_line(
        &self,
        r: &mut BufReader<tokio::net::unix::OwnedReadHalf>,
    ) -> Result<Charged, LineError> {
        let first = tokio::time::timeout(IDLE_TIMEOUT, r.fill_buf()).await;
        match first {
            Err(_) => {
                return Err(LineError::Refuse(format!(
                    "no request for {} s: closed",
                    IDLE_TIMEOUT.as_secs()
                )))
            }
            Ok(Err(_)) => return Err(LineError::Closed),
            Ok(Ok([])) => return Err(LineError::Closed),
            Ok(Ok(_)) => {}
        }
        let deadline = tokio::time::Instant::now() + LINE_TIMEOUT;
        let mut line = Charged {
            bytes: Vec::new(),
            charged: 0,
            pool: self.buffered.clone(),
        };
        loop {
            let buf = match tokio::time::timeout_at(deadline, r.fill_buf()).await {
                Err(_) => {
                    return Err(LineError::Refuse(format!(
                        "a request line not complete within {} s of its first byte: closed",
                        LINE_TIMEOUT.as_secs()
                    )))
                }
                Ok(Err(_)) | Ok(Ok([])) => return Err(LineError::Closed),
                Ok(Ok(b)) => b,
            };
            let (take, done) = match buf.iter().position(|&b| b == b'\n') {
                Some(i) => (i, true),
                None => (buf.len(), false),
            };
            if line.bytes.len() + take > MAX_LINE {
                return Err(LineError::Refuse(format!(
                    "request longer than {MAX_LINE} bytes"
                )));
            }
            line.grow(&buf[..take])?;
            r.consume(take + done as usize);
            if done {
                return Ok(line);
            }
        }
    }
}

/// A line being read and handled, its bytes beyond SMALL_LINE charged to the shared pool
/// until it is dropped (after its reply).
struct Charged {
    bytes: Vec<u8>,
    charged: usize,
    pool: Rc<Cell<usize>>,
}

impl Charged {
    fn grow(&mut self, more: &[u8]) -> Result<(), LineError> {
        let after = self.bytes.len() + more.len();
        let need = after.saturating_sub(SMALL_LINE);
        if need > self.charged {
            let extra = need - self.charged;
            if self.pool.get() + extra > MAX_BUFFERED {
                return Err(LineError::Refuse(format!(
                    "busy: long requests in flight hold {} bytes already (at most {MAX_BUFFERED}): try again",
                    self.pool.get()
                )));
            }
            self.pool.set(self.pool.get() + extra);
            self.charged = need;
        }
        self.bytes.extend_from_slice(more);
        Ok(())
    }
}

impl Drop for Charged {
    fn drop(&mut self) {
        self.pool.set(self.pool.get() - self.charged);
    }
}

/// Writes one reply line; false when the client does not take it in time.
async fn reply(w: &mut OwnedWriteHalf, v: &Value) -> bool {
    let mut line = v.to_string();
    line.push('\n');
    matches!(
        tokio::time::timeout(WRITE_TIMEOUT, w.write_all(line.as_bytes())).await,
        Ok(Ok(()))
    )
}
