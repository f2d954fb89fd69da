//! The live view listens on the address asked and nowhere else (issue 29, finding 10: the
//! SDK's own server on an ephemeral loopback port was reachable by any local user past the
//! gate). A test binary of its own: no other test's listener beside it.

use quartet_runtime::live::LiveView;

/// Listening TCP sockets this process holds (by their inodes in /proc/self/fd).
fn listening_sockets() -> usize {
    let ours: std::collections::HashSet<String> = std::fs::read_dir("/proc/self/fd")
        .unwrap()
        .flatten()
        .filter_map(|e| std::fs::read_link(e.path()).ok())
        .filter_map(|l| {
            let l = l.to_string_lossy().into_owned();
            l.strip_prefix("socket:[")?
                .strip_suffix(']')
                .map(str::to_string)
        })
        .collect();
    ["/proc/self/net/tcp", "/proc/self/net/tcp6"]
        .iter()
        .flat_map(|p| {
            std::fs::read_to_string(p)
                .unwrap_or_default()
                .lines()
                .skip(1)
                .map(str::to_string)
                .collect::<Vec<_>>()
        })
        .filter(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            f.len() > 9 && f[3] == "0A" && ours.contains(f[9])
        })
        .count()
}

#[test]
fn the_view_listens_only_where_asked() {
    let before = listening_sockets();
    let view = LiveView::start("127.0.0.1:0".parse().unwrap(), false, 100.0, 1e-3).unwrap();
    assert_eq!(
        listening_sockets(),
        before + 1,
        "one listening socket: the one asked"
    );
    view.stop();
    assert_eq!(listening_sockets(), before, "and none after it stopped");
}
