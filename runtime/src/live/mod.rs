//! The live view: the recording's topics ([`Topic::RECORDED`]), with the recording's schemas
//! and encodings ([`quartet_record::proto::recording_schema`]), served over the Foxglove
//! WebSocket protocol to the Foxglove app or any client of that protocol: a Foxglove layout
//! made on a recording works live. View only: control stays on the operator socket.
//!
//! Fed by the recorder thread, which already takes every record off the loop's ring: the
//! loop never sees it. `/control/state` is decimated to `rate_hz` (every n-th cycle's
//! `quartet.Cycle`, with the frames that cycle took and sent, as in the file); events and
//! the summary go out whole. Loopback only unless the caller allows another address.
//!
//! The server (`server`) is ours, on the protocol's published specification (ws-protocol
//! v1: `serverInfo`, `advertise`, `subscribe`/`unsubscribe`, binary message data), served
//! under both its names, `foxglove.websocket.v1` and the SDK's `foxglove.sdk.v1`. It
//! listens on the address asked and nowhere else (no inner port another local user could
//! reach), and every resource a client can make it hold has a stated bound:
//! - at most [`MAX_CLIENTS`] connections, handshakes included; one more is closed at once;
//! - a handshake completes within [`HANDSHAKE_TIMEOUT`] (and its request within the 64 KiB
//!   tungstenite allows);
//! - a message from a client is at most [`MAX_CLIENT_MESSAGE`] bytes (a subscription is a
//!   few hundred): a longer frame is refused by its header, before its payload is read;
//! - what waits to be sent to a client is at most [`QUEUE_BYTES`]; beyond it messages for
//!   that client are dropped (counted), never waited for;
//! - a client that takes nothing for [`WRITE_TIMEOUT`] is closed.
//!
//! So the view holds at most MAX_CLIENTS × (QUEUE_BYTES + the socket's buffers) for its
//! clients ([`MEMORY_BOUND`]), whatever they do.

mod server;

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering::Relaxed};
use std::sync::Arc;
use std::time::Duration;

use prost::Message as _;
use quartet_record::messages::{self, Topic};
use quartet_record::{proto, FrameRecord, Record};

/// Connections served at a time at most; one more is accepted and closed at once.
pub const MAX_CLIENTS: usize = 32;

/// Frames held for the cycle record they belong to at most (a cycle takes and sends about
/// ten); frames beyond it are left out of the live view, never of the recording.
pub const PENDING_FRAMES: usize = 256;

/// A WebSocket handshake must be complete this long after the connection.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);

/// The largest message a client may send (bytes).
pub const MAX_CLIENT_MESSAGE: usize = 64 * 1024;

/// What may wait to be sent to one client (bytes); beyond it, its messages are dropped.
pub const QUEUE_BYTES: usize = 1 << 20;

/// A client that takes no message for this long is closed.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(10);

/// The bound on what the view holds for its clients (bytes): their queues, their read
/// buffers (16 KiB), their largest message in flight, and the kernel's socket buffers they
/// fill (at most 4 MiB each way with Linux's default tcp_wmem/tcp_rmem maxima).
pub const MEMORY_BOUND: usize =
    MAX_CLIENTS * (QUEUE_BYTES + 16 * 1024 + MAX_CLIENT_MESSAGE + 8 * (1 << 20));

/// The subprotocols served: the specification's name, and the Foxglove SDK's newer one.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.websocket.v1", "foxglove.sdk.v1"];

/// Why the live view cannot be served.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// Not a loopback address, and remote access not allowed.
    #[error("--live {0}: not a loopback address; serving the robot's data to the network needs --live-allow-remote")]
    Remote(SocketAddr),
    /// A rate the loop's period cannot give.
    #[error("--live-rate-hz {rate}: must be in (0, {max}] (the loop's rate)")]
    Rate {
        /// Asked.
        rate: f64,
        /// The loop's rate.
        max: f64,
    },
    /// The runtime, the socket.
    #[error("live view on {addr}: {why}")]
    Server {
        /// The address.
        addr: SocketAddr,
        /// The cause.
        why: String,
    },
}

/// What the server counts.
#[derive(Default)]
pub(crate) struct Counts {
    active: AtomicUsize,
    refused: AtomicU64,
    dropped: AtomicU64,
}

/// A running live view.
pub struct LiveView {
    shared: Arc<server::Shared>,
    every: u64,
    epoch_offset_ns: i128,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
    port: u16,
    sent: u64,
    /// The frames of the next cycle to publish, until its record comes.
    pending: Vec<FrameRecord>,
}

/// A JSON message on `topic` at `log_time` (ns) to the clients that subscribe to it (nothing
/// is encoded for nobody); what was sent.
fn publish_json(
    shared: &server::Shared,
    topic: Topic,
    log_time: u64,
    v: &impl serde::Serialize,
) -> u64 {
    if !shared.wanted(topic) {
        return 0;
    }
    serde_json::to_vec(v).map_or(0, |bytes| shared.publish(topic, log_time, &bytes))
}

impl LiveView {
    /// Serves the live view on `addr` at `rate_hz` of a loop of `period_s`.
    pub fn start(
        addr: SocketAddr,
        allow_remote: bool,
        rate_hz: f64,
        period_s: f64,
    ) -> Result<Self, LiveError> {
        if !addr.ip().is_loopback() && !allow_remote {
            return Err(LiveError::Remote(addr));
        }
        let max = 1.0 / period_s;
        if !(rate_hz > 0.0 && rate_hz <= max) {
            return Err(LiveError::Rate { rate: rate_hz, max });
        }
        let fail = |why: String| LiveError::Server { addr, why };
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| fail(e.to_string()))?;
        let listener = std::net::TcpListener::bind(addr).map_err(|e| fail(e.to_string()))?;
        let port = listener
            .local_addr()
            .map_err(|e| fail(e.to_string()))?
            .port();
        listener
            .set_nonblocking(true)
            .map_err(|e| fail(e.to_string()))?;
        let listener = {
            let _in_runtime = rt.enter();
            tokio::net::TcpListener::from_std(listener).map_err(|e| fail(e.to_string()))?
        };
        let shared = Arc::new(server::Shared::new(&Topic::RECORDED));
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let sh = shared.clone();
        let thread = std::thread::Builder::new()
            .name("quartet-live".into())
            .spawn(move || {
                rt.block_on(async move {
                    tokio::select! {
                        _ = stopped => {}
                        _ = server::serve(listener, sh) => {}
                    }
                });
                // Dropping the runtime ends every client's task.
            })
            .map_err(|e| fail(e.to_string()))?;
        Ok(LiveView {
            shared,
            every: ((max / rate_hz).round() as u64).max(1),
            epoch_offset_ns: quartet_record::realtime_offset_ns(),
            stop: Some(stop),
            thread: Some(thread),
            port,
            sent: 0,
            pending: Vec::with_capacity(PENDING_FRAMES),
        })
    }

    /// Log times from the recording's clock offset ([`Recorder::epoch_offset_ns`]), so that
    /// a live message and the file's of the same cycle are the same bytes at the same time.
    ///
    /// [`Recorder::epoch_offset_ns`]: quartet_record::Recorder::epoch_offset_ns
    pub fn use_clock_of(&mut self, recording: &quartet_record::Recorder) {
        self.epoch_offset_ns = recording.epoch_offset_ns();
    }

    /// The port it listens on (the one asked, or the one chosen for port 0).
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Clients connected now, and connections closed at once for being one too many.
    pub fn clients(&self) -> (usize, u64) {
        let c = &self.shared.counts;
        (c.active.load(Relaxed), c.refused.load(Relaxed))
    }

    /// Messages for clients dropped because their queue was full.
    pub fn dropped(&self) -> u64 {
        self.shared.counts.dropped.load(Relaxed)
    }

    /// Messages sent to subscribers so far (queued for them).
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Publishes what a record shows, decimated: a cycle's message (with its frames) only
    /// every n-th cycle.
    pub fn observe(&mut self, r: &Record) {
        let k = match r {
            Record::Cycle(c) => Some(c.k),
            Record::Frame(f) => Some(f.k),
            Record::Event(_) | Record::Summary(_) => None,
        };
        if k.is_some_and(|k| k % self.every != 0) {
            return;
        }
        if let Record::Frame(f) = r {
            // The loop records a cycle's frames before the cycle: they wait for it.
            if self.pending.len() < PENDING_FRAMES {
                self.pending.push(*f);
            }
            return;
        }
        let epoch = self.epoch_offset_ns;
        let shared = &self.shared;
        let sent = &mut self.sent;
        let log_time = |t_ns: u64| (t_ns as i128 + epoch).max(0) as u64;
        // The recording's encodings: a cycle as `quartet.Cycle` with its frames (a frame of
        // an earlier published cycle whose record the ring lost with its `cycles_before`),
        // JSON for the events and the summary.
        match r {
            Record::Cycle(c) => {
                if shared.wanted(Topic::State) {
                    let data = proto::cycle_message(c, &self.pending).encode_to_vec();
                    *sent += shared.publish(Topic::State, log_time(c.t_ns), &data);
                }
                self.pending.clear();
            }
            Record::Frame(_) => {}
            Record::Event(_) | Record::Summary(_) => {
                messages::messages(r, epoch, &mut |topic, t_ns, v| {
                    *sent += publish_json(shared, topic, log_time(t_ns), &v);
                });
            }
        }
    }

    /// Publishes a note on `/events` as the recording writes it ([`quartet_record::Recorder::note`]):
    /// `name` its source, `text` the note, at `t_ns` (CLOCK_MONOTONIC) in cycle `k`.
    pub fn note(&mut self, t_ns: u64, k: u64, name: &str, text: &str) {
        let v = messages::note(t_ns, k, name, text, self.epoch_offset_ns);
        let log_time = (t_ns as i128 + self.epoch_offset_ns).max(0) as u64;
        self.sent += publish_json(&self.shared, Topic::Events, log_time, &v);
    }

    /// Stops the server and its thread (within a second; a stuck thread is left behind).
    pub fn stop(mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let (tx, rx) = std::sync::mpsc::channel();
            std::thread::spawn(move || {
                let _ = t.join();
                let _ = tx.send(());
            });
            let _ = rx.recv_timeout(Duration::from_secs(1));
        }
    }
}
