//! What the runtime's test binaries share: a Foxglove WebSocket client session.

use std::net::TcpStream;
use std::time::Duration;

use tungstenite::client::IntoClientRequest;

/// A Foxglove WebSocket session on 127.0.0.1:`port` (the SDK's subprotocol), reads timing
/// out after `read_timeout`; or why it failed.
pub fn session(
    port: u16,
    read_timeout: Duration,
) -> Result<tungstenite::WebSocket<TcpStream>, String> {
    session_offering(port, "foxglove.sdk.v1", read_timeout)
}

/// A session offering the subprotocols `offered` (as the header writes them).
pub fn session_offering(
    port: u16,
    offered: &str,
    read_timeout: Duration,
) -> Result<tungstenite::WebSocket<TcpStream>, String> {
    let tcp = TcpStream::connect(("127.0.0.1", port)).map_err(|e| e.to_string())?;
    tcp.set_read_timeout(Some(read_timeout))
        .map_err(|e| e.to_string())?;
    let mut req = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .map_err(|e| e.to_string())?;
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", offered.parse().unwrap());
    tungstenite::client(req, tcp)
        .map(|(ws, _)| ws)
        .map_err(|e| e.to_string())
}
