//! The live view: the recording's topics ([`Topic::RECORDED`]), with the recording's schemas
//! and encodings ([`quartet_record::proto::recording_schema`]), served over the Foxglove
//! WebSocket protocol (the `foxglove` crate) to the Foxglove app or any client of that
//! protocol: a Foxglove layout made on a recording works live. View only: control stays
//! on the operator socket.
//!
//! Fed by the recorder thread, which already takes every record off the loop's ring: the
//! loop never sees it. `/control/state` is decimated to `rate_hz` (every n-th cycle's
//! `quartet.Cycle`, with the frames that cycle took and sent, as in the file); events and
//! the summary go out whole. Loopback only unless the
//! caller allows another address. The server runs on a single-threaded tokio runtime of
//! its own thread.
//!
//! The SDK limits what it queues per client, not how many clients: the address served is a
//! gate of ours that passes at most [`MAX_CLIENTS`] connections at a time on to the SDK's
//! server (on an ephemeral loopback port) and closes any further one at once, so that the
//! live view's memory has a bound: clients × (backlog + the gate's two copy buffers).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use prost::Message as _;
use quartet_record::messages::{self, Topic};
use quartet_record::{proto, FrameRecord, Record};

/// Messages queued per client at most: past it the SDK's lossy send drops messages for a
/// client that does not keep up; the recorder thread never waits for one.
pub const BACKLOG: usize = 1024;

/// Frames held for the cycle record they belong to at most (a cycle takes and sends about
/// ten); frames beyond it are left out of the live view, never of the recording.
pub const PENDING_FRAMES: usize = 256;

/// Clients served at a time at most; one more is accepted and closed at once.
pub const MAX_CLIENTS: usize = 32;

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
    /// The runtime, the socket, the SDK.
    #[error("live view on {addr}: {why}")]
    Server {
        /// The address.
        addr: SocketAddr,
        /// The cause.
        why: String,
    },
}

/// A running live view.
pub struct LiveView {
    /// The SDK's context: the server holds it weakly, so it lives here.
    _ctx: Arc<Context>,
    server: Option<foxglove::WebSocketServerHandle>,
    channels: Vec<(Topic, Arc<RawChannel>)>,
    every: u64,
    epoch_offset_ns: i128,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
    port: u16,
    gate: Arc<Gate>,
    sent: u64,
    /// The frames of the next cycle to publish, until its record comes.
    pending: Vec<FrameRecord>,
}

/// What the gate counts.
#[derive(Default)]
struct Gate {
    active: std::sync::atomic::AtomicUsize,
    refused: std::sync::atomic::AtomicU64,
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
        let handle = rt.handle().clone();
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("quartet-live".into())
            .spawn(move || {
                let _ = rt.block_on(stopped);
            })
            .map_err(|e| fail(e.to_string()))?;
        let ctx = Context::new();
        let server = WebSocketServer::new()
            .name("quartet")
            .message_backlog_size(BACKLOG)
            .bind("127.0.0.1", 0)
            .context(&ctx)
            .tokio_runtime(&handle)
            .start_blocking()
            .map_err(|e| fail(e.to_string()))?;
        let inner = server.port();
        // The gate, bound here so that an address in use is an error now.
        let listener = std::net::TcpListener::bind(addr).map_err(|e| fail(e.to_string()))?;
        let port = listener
            .local_addr()
            .map_err(|e| fail(e.to_string()))?
            .port();
        listener
            .set_nonblocking(true)
            .map_err(|e| fail(e.to_string()))?;
        let listener = {
            let _in_runtime = handle.enter();
            tokio::net::TcpListener::from_std(listener).map_err(|e| fail(e.to_string()))?
        };
        let gate = Arc::new(Gate::default());
        handle.spawn(serve_gate(listener, inner, gate.clone()));
        let mut channels = Vec::new();
        for topic in Topic::RECORDED {
            let s = proto::recording_schema(topic);
            let ch = ChannelBuilder::new(topic.name())
                .message_encoding(s.message_encoding)
                .schema(Schema::new(s.name, s.encoding, s.data))
                .context(&ctx)
                .build_raw()
                .map_err(|e| fail(e.to_string()))?;
            channels.push((topic, ch));
        }
        Ok(LiveView {
            _ctx: ctx,
            server: Some(server),
            channels,
            every: ((max / rate_hz).round() as u64).max(1),
            epoch_offset_ns: quartet_record::realtime_offset_ns(),
            stop: Some(stop),
            thread: Some(thread),
            port,
            gate,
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
        use std::sync::atomic::Ordering::Relaxed;
        (
            self.gate.active.load(Relaxed),
            self.gate.refused.load(Relaxed),
        )
    }

    /// Messages sent to subscribers so far.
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
        let channels = &self.channels;
        let sent = &mut self.sent;
        let mut publish = |topic: Topic, t_ns: u64, bytes: &[u8]| {
            if let Some((_, ch)) = channels.iter().find(|(t, _)| *t == topic) {
                if ch.has_sinks() {
                    let log_time = (t_ns as i128 + epoch).max(0) as u64;
                    ch.log_with_meta(
                        bytes,
                        PartialMetadata {
                            log_time: Some(log_time),
                        },
                    );
                    *sent += 1;
                }
            }
        };
        // The recording's encodings: a cycle as `quartet.Cycle` with its frames (a frame of
        // an earlier published cycle whose record the ring lost with its `cycles_before`),
        // JSON for the events and the summary.
        match r {
            Record::Cycle(c) => {
                let data = proto::cycle_message(c, &self.pending).encode_to_vec();
                self.pending.clear();
                publish(Topic::State, c.t_ns, &data);
            }
            Record::Frame(_) => {}
            Record::Event(_) | Record::Summary(_) => {
                messages::messages(r, epoch, &mut |topic, t_ns, v| {
                    if let Ok(bytes) = serde_json::to_vec(&v) {
                        publish(topic, t_ns, &bytes);
                    }
                });
            }
        }
    }

    /// Stops the server (within a second) and its thread.
    pub fn stop(mut self) {
        if let Some(s) = self.server.take() {
            let h = s.stop();
            let (tx, rx) = std::sync::mpsc::channel();
            std::thread::spawn(move || {
                h.wait_blocking();
                let _ = tx.send(());
            });
            let _ = rx.recv_timeout(Duration::from_secs(1));
        }
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Accepts connections on the live view's address and passes each on to the SDK's server
/// on `inner` (loopback), [`MAX_CLIENTS`] at a time; one more is closed at once. Runs until
/// the runtime ends.
async fn serve_gate(listener: tokio::net::TcpListener, inner: u16, gate: Arc<Gate>) {
    use std::sync::atomic::Ordering::Relaxed;
    loop {
        let Ok((mut client, _)) = listener.accept().await else {
            // Out of descriptors or the like: try again shortly, never spin.
            tokio::time::sleep(Duration::from_millis(50)).await;
            continue;
        };
        if gate.active.load(Relaxed) >= MAX_CLIENTS {
            gate.refused.fetch_add(1, Relaxed);
            continue; // dropped: closed
        }
        gate.active.fetch_add(1, Relaxed);
        let gate = gate.clone();
        tokio::spawn(async move {
            if let Ok(mut server) = tokio::net::TcpStream::connect(("127.0.0.1", inner)).await {
                let _ = client.set_nodelay(true);
                let _ = server.set_nodelay(true);
                let _ = tokio::io::copy_bidirectional(&mut client, &mut server).await;
            }
            gate.active.fetch_sub(1, Relaxed);
        });
    }
}
