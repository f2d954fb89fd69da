//! The Foxglove WebSocket protocol, server side, as far as a view needs it (ws-protocol v1,
//! <https://github.com/foxglove/ws-protocol/blob/main/docs/spec.md>): on connection
//! `serverInfo` and one `advertise` of every channel; the client's `subscribe` and
//! `unsubscribe`; message data as binary frames (opcode 0x01, subscription id u32 LE, log
//! time u64 LE ns, payload). Other client operations are not served and ignored (the server
//! announces no capability that would invite them).

use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
use std::sync::{Arc, Mutex};

use base64::Engine as _;
use futures_util::{SinkExt, StreamExt};
use quartet_record::messages::Topic;
use quartet_record::proto;
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::Message;

use super::{
    Counts, HANDSHAKE_TIMEOUT, MAX_CLIENTS, MAX_CLIENT_MESSAGE, QUEUE_BYTES, SUBPROTOCOLS,
    WRITE_TIMEOUT,
};

/// A connected client, as the publisher sees it.
struct Client {
    id: u64,
    /// (channel id, subscription id).
    subs: Vec<(u32, u32)>,
    tx: tokio::sync::mpsc::UnboundedSender<Vec<u8>>,
    /// Bytes queued for it now.
    queued: Arc<AtomicUsize>,
}

/// What the recorder thread and the server share.
pub(crate) struct Shared {
    clients: Mutex<Vec<Client>>,
    pub(crate) counts: Counts,
    /// The `advertise` message, made once.
    advertise: String,
    /// Channel ids by topic (1-based, in the order advertised).
    topics: Vec<Topic>,
    next: std::sync::atomic::AtomicU64,
}

impl Shared {
    pub(crate) fn new(topics: &[Topic]) -> Shared {
        let channels: Vec<Value> = topics
            .iter()
            .enumerate()
            .map(|(i, &topic)| {
                let s = proto::recording_schema(topic);
                // Binary schema encodings go base64 in JSON (the specification's rule).
                let schema = if s.encoding == "protobuf" || s.encoding == "flatbuffer" {
                    base64::engine::general_purpose::STANDARD.encode(&s.data)
                } else {
                    String::from_utf8_lossy(&s.data).into_owned()
                };
                json!({
                    "id": i + 1,
                    "topic": topic.name(),
                    "encoding": s.message_encoding,
                    "schemaName": s.name,
                    "schemaEncoding": s.encoding,
                    "schema": schema,
                })
            })
            .collect();
        Shared {
            clients: Mutex::new(Vec::new()),
            counts: Counts::default(),
            advertise: json!({"op": "advertise", "channels": channels}).to_string(),
            topics: topics.to_vec(),
            next: Default::default(),
        }
    }

    fn channel(&self, topic: Topic) -> Option<u32> {
        self.topics
            .iter()
            .position(|&t| t == topic)
            .map(|i| i as u32 + 1)
    }

    /// Does any client subscribe to `topic`? (Nothing is encoded for nobody.)
    pub(crate) fn wanted(&self, topic: Topic) -> bool {
        let Some(ch) = self.channel(topic) else {
            return false;
        };
        self.clients
            .lock()
            .is_ok_and(|c| c.iter().any(|c| c.subs.iter().any(|s| s.0 == ch)))
    }

    /// Queues `data` for every subscription to `topic`, within each client's QUEUE_BYTES
    /// (beyond: dropped, counted); never waits. Returns the messages queued.
    pub(crate) fn publish(&self, topic: Topic, log_time: u64, data: &[u8]) -> u64 {
        let Some(ch) = self.channel(topic) else {
            return 0;
        };
        let Ok(clients) = self.clients.lock() else {
            return 0;
        };
        let mut n = 0;
        for c in clients.iter() {
            for &(_, sub) in c.subs.iter().filter(|s| s.0 == ch) {
                let len = 13 + data.len();
                if c.queued.load(Relaxed) + len > QUEUE_BYTES {
                    self.counts.dropped.fetch_add(1, Relaxed);
                    continue;
                }
                let mut frame = Vec::with_capacity(len);
                frame.push(0x01);
                frame.extend_from_slice(&sub.to_le_bytes());
                frame.extend_from_slice(&log_time.to_le_bytes());
                frame.extend_from_slice(data);
                c.queued.fetch_add(len, Relaxed);
                if c.tx.send(frame).is_err() {
                    c.queued.fetch_sub(len, Relaxed);
                } else {
                    n += 1;
                }
            }
        }
        n
    }

    fn subscribe(&self, id: u64, msg: &Value) {
        let Ok(mut clients) = self.clients.lock() else {
            return;
        };
        let Some(c) = clients.iter_mut().find(|c| c.id == id) else {
            return;
        };
        let n = self.topics.len() as u32;
        match msg["op"].as_str() {
            Some("subscribe") => {
                for s in msg["subscriptions"].as_array().into_iter().flatten() {
                    let (Some(sub), Some(ch)) = (s["id"].as_u64(), s["channelId"].as_u64()) else {
                        continue;
                    };
                    let (sub, ch) = (sub as u32, ch as u32);
                    // Known channels, a subscription id once, at most one per channel.
                    if (1..=n).contains(&ch) && !c.subs.iter().any(|s| s.1 == sub || s.0 == ch) {
                        c.subs.push((ch, sub));
                    }
                }
            }
            Some("unsubscribe") => {
                let ids: Vec<u64> = msg["subscriptionIds"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(Value::as_u64)
                    .collect();
                c.subs.retain(|s| !ids.contains(&(s.1 as u64)));
            }
            _ => {}
        }
    }

    fn remove(&self, id: u64) {
        if let Ok(mut clients) = self.clients.lock() {
            clients.retain(|c| c.id != id);
        }
    }
}

/// Accepts connections until the runtime ends, MAX_CLIENTS at a time.
pub(crate) async fn serve(listener: tokio::net::TcpListener, shared: Arc<Shared>) {
    loop {
        let Ok((stream, _)) = listener.accept().await else {
            // Out of descriptors or the like: try again shortly, never spin.
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
            continue;
        };
        if shared.counts.active.load(Relaxed) >= MAX_CLIENTS {
            shared.counts.refused.fetch_add(1, Relaxed);
            continue; // dropped: closed
        }
        shared.counts.active.fetch_add(1, Relaxed);
        let sh = shared.clone();
        tokio::spawn(async move {
            let _ = stream.set_nodelay(true);
            client(stream, &sh).await;
            sh.counts.active.fetch_sub(1, Relaxed);
        });
    }
}

/// The subprotocol to answer for the ones a client offers (the first it offers that is
/// served), or the refusal that names those served.
#[allow(clippy::result_large_err)] // the handshake callback's own type
fn negotiate(req: &Request, mut res: Response) -> Result<Response, ErrorResponse> {
    let offered: Vec<String> = req
        .headers()
        .get_all("sec-websocket-protocol")
        .iter()
        .filter_map(|h| h.to_str().ok())
        .flat_map(|h| h.split(',').map(|p| p.trim().to_string()))
        .collect();
    if let Some(p) = offered.iter().find(|p| SUBPROTOCOLS.contains(&p.as_str())) {
        if let Ok(v) = HeaderValue::from_str(p) {
            res.headers_mut().insert("sec-websocket-protocol", v);
            return Ok(res);
        }
    }
    let mut refusal = ErrorResponse::new(Some(format!(
        "the Foxglove WebSocket protocol is served as subprotocol {} or {}; offered: {}",
        SUBPROTOCOLS[0],
        SUBPROTOCOLS[1],
        if offered.is_empty() {
            "none".to_string()
        } else {
            offered.join(", ")
        }
    )));
    *refusal.status_mut() = tokio_tungstenite::tungstenite::http::StatusCode::BAD_REQUEST;
    Err(refusal)
}

/// One client: the handshake, the server's announcements, then its subscriptions and the
/// messages queued for it, until it leaves, stalls or the runtime ends.
async fn client(stream: tokio::net::TcpStream, shared: &Shared) {
    let config = WebSocketConfig::default()
        .read_buffer_size(16 * 1024)
        .max_message_size(Some(MAX_CLIENT_MESSAGE))
        .max_frame_size(Some(MAX_CLIENT_MESSAGE))
        .max_write_buffer_size(QUEUE_BYTES);
    let ws = tokio::time::timeout(
        HANDSHAKE_TIMEOUT,
        tokio_tungstenite::accept_hdr_async_with_config(stream, negotiate, Some(config)),
    )
    .await;
    let Ok(Ok(ws)) = ws else { return };
    let (mut sink, mut incoming) = ws.split();
    let id = shared.next.fetch_add(1, Relaxed);
    let info = json!({
        "op": "serverInfo",
        "name": "quartet",
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": {},
        "sessionId": id.to_string(),
    });
    for hello in [info.to_string(), shared.advertise.clone()] {
        let sent = tokio::time::timeout(WRITE_TIMEOUT, sink.send(Message::text(hello))).await;
        if !matches!(sent, Ok(Ok(()))) {
            return;
        }
    }
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    let queued = Arc::new(AtomicUsize::new(0));
    if let Ok(mut c) = shared.clients.lock() {
        c.push(Client {
            id,
            subs: Vec::new(),
            tx,
            queued: queued.clone(),
        });
    }
    loop {
        tokio::select! {
            m = incoming.next() => match m {
                Some(Ok(Message::Text(t))) => {
                    if let Ok(v) = serde_json::from_str::<Value>(t.as_str()) {
                        shared.subscribe(id, &v);
                    }
                }
                Some(Ok(Message::Close(_))) | Some(Err(_)) | None => break,
                Some(Ok(_)) => {} // binary, ping (answered by tungstenite), pong
            },
            f = rx.recv() => {
                let Some(frame) = f else { break };
                let len = frame.len();
                let sent = tokio::time::timeout(WRITE_TIMEOUT, sink.send(Message::binary(frame))).await;
                queued.fetch_sub(len, Relaxed);
                if !matches!(sent, Ok(Ok(()))) {
                    break; // stalled for WRITE_TIMEOUT, or gone
                }
            }
        }
    }
    shared.remove(id);
}
