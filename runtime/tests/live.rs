//! The live view's bounds on its clients: `MAX_CLIENTS` connections at a time, one more
//! closed at once, a freed place taken again; handshakes within their timeout, client
//! frames within their size; one listening socket; both names of the protocol served.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use quartet_runtime::live::{LiveView, HANDSHAKE_TIMEOUT, MAX_CLIENTS};

mod common;

/// A Foxglove WebSocket session, or why it failed.
fn session(port: u16) -> Result<tungstenite::WebSocket<TcpStream>, String> {
    common::session(port, Duration::from_secs(5))
}

/// Waits (up to 5 s) until the view counts `active` clients and `refused` refusals.
fn until_counted(view: &LiveView, want: (usize, u64)) {
    let t0 = Instant::now();
    while view.clients() != want {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "clients {:?}, expected {want:?}",
            view.clients()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn the_live_view_serves_at_most_max_clients_and_closes_one_more_at_once() {
    let view = LiveView::start("127.0.0.1:0".parse().unwrap(), false, 100.0, 1e-3).unwrap();
    let port = view.port();
    let mut open: Vec<_> = (0..MAX_CLIENTS)
        .map(|i| session(port).unwrap_or_else(|e| panic!("client {}: {e}", i + 1)))
        .collect();
    until_counted(&view, (MAX_CLIENTS, 0));
    // One more: the connection is accepted and closed before any handshake.
    let extra = session(port);
    assert!(extra.is_err(), "client {} was served", MAX_CLIENTS + 1);
    until_counted(&view, (MAX_CLIENTS, 1));
    // Those served are served: each reads its server info.
    for ws in open.iter_mut() {
        let m = ws.read().unwrap();
        assert!(m.to_string().contains("\"op\":\"serverInfo\""), "{m}");
    }
    // A place freed is taken again.
    let mut gone = open.pop().unwrap();
    gone.close(None).unwrap();
    while gone.read().is_ok() {}
    drop(gone);
    until_counted(&view, (MAX_CLIENTS - 1, 1));
    let again = session(port).expect("a freed place is served");
    until_counted(&view, (MAX_CLIENTS, 1));
    drop((again, open));
    view.stop();
}

#[test]
fn idle_or_oversized_clients_hold_nothing() {
    // Issue 29, finding 10: 32 idle TCP connections locked out every viewer (no handshake
    // timeout); clients sending all but the last byte of a 16 MiB frame took 1 GB.
    let view = LiveView::start("127.0.0.1:0".parse().unwrap(), false, 100.0, 1e-3).unwrap();
    let port = view.port();
    // Every place taken by connections that never shake hands …
    let idle: Vec<TcpStream> = (0..MAX_CLIENTS)
        .map(|_| TcpStream::connect(("127.0.0.1", port)).unwrap())
        .collect();
    until_counted(&view, (MAX_CLIENTS, 0));
    assert!(session(port).is_err());
    // … is free again after the handshake timeout, and a viewer is served.
    let t0 = Instant::now();
    until_counted_within(&view, 0, HANDSHAKE_TIMEOUT + Duration::from_secs(3));
    assert!(t0.elapsed() >= HANDSHAKE_TIMEOUT - Duration::from_millis(500));
    let mut ws = session(port).expect("served after the idle ones timed out");
    assert!(ws
        .read()
        .unwrap()
        .to_string()
        .contains("\"op\":\"serverInfo\""));
    drop(idle);
    // Frames announcing 16 MiB: each connection closed at the header, its payload unread.
    let mut big: Vec<_> = (0..MAX_CLIENTS - 1)
        .map(|_| session(port).unwrap().into_inner())
        .collect();
    for s in big.iter_mut() {
        // A masked binary frame: FIN + opcode 2, mask bit + 127, a 64-bit length of 16 MiB.
        let mut header = vec![0x82, 0xFF];
        header.extend_from_slice(&(16u64 << 20).to_be_bytes());
        header.extend_from_slice(&[1, 2, 3, 4]);
        s.write_all(&header).unwrap();
        let _ = s.write_all(&vec![0u8; 256 * 1024]);
    }
    for s in big.iter_mut() {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut buf = [0u8; 65536];
        let t = Instant::now();
        // The server's messages, then the end: the connection closed, not waiting for 16 MiB.
        loop {
            match s.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(_) => assert!(t.elapsed() < Duration::from_secs(4), "not closed"),
            }
        }
        assert!(
            t.elapsed() < Duration::from_secs(4),
            "not closed within 4 s"
        );
    }
    until_counted_within(&view, 1, Duration::from_secs(5));
    drop(ws);
    view.stop();
}

#[test]
fn a_client_of_the_published_protocol_name_is_served_and_a_refusal_names_both() {
    let view = LiveView::start("127.0.0.1:0".parse().unwrap(), false, 100.0, 1e-3).unwrap();
    let port = view.port();
    for offered in [
        "foxglove.websocket.v1",
        "foxglove.sdk.v1",
        "x.other, foxglove.websocket.v1",
    ] {
        let mut ws = common::session_offering(port, offered, Duration::from_secs(5))
            .unwrap_or_else(|e| panic!("{offered}: {e}"));
        let info = ws.read().unwrap().to_string();
        assert!(info.contains("\"op\":\"serverInfo\""), "{info}");
        let adv: serde_json::Value = serde_json::from_str(&ws.read().unwrap().to_string()).unwrap();
        assert_eq!(adv["op"], "advertise");
        assert_eq!(adv["channels"].as_array().unwrap().len(), 5, "{adv}");
    }
    let e = common::session_offering(port, "foxglove.v2", Duration::from_secs(5)).unwrap_err();
    assert!(e.contains("400"), "{e}");
    // The body says what is served (read with a raw request).
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.write_all(
        b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
          Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n",
    )
    .unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut reply = String::new();
    let _ = s.read_to_string(&mut reply);
    assert!(
        reply.contains(
            "served as subprotocol foxglove.websocket.v1 or foxglove.sdk.v1; offered: none"
        ),
        "{reply}"
    );
    view.stop();
}

/// Waits until the view counts `active` clients, within `limit`.
fn until_counted_within(view: &LiveView, active: usize, limit: Duration) {
    let t0 = Instant::now();
    while view.clients().0 != active {
        assert!(
            t0.elapsed() < limit,
            "clients {:?}, expected {active}",
            view.clients()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}
