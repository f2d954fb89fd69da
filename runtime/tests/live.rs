//! The live view's bound on its clients: `MAX_CLIENTS` WebSocket sessions at a time, one
//! more closed at once, a freed place taken again.

use std::net::TcpStream;
use std::time::{Duration, Instant};

use quartet_runtime::live::{LiveView, MAX_CLIENTS};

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
