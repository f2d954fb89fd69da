//! The SocketCAN transport against real kernel SocketCAN on vcan interfaces.
//!
//! Needs `vcan0`, `vcan2` and `vcan3` up and `vcan1` created but down (tests running in
//! parallel each use their own interface); `tests/vcan/run.sh` sets this up
//! (inside a VM on hosts without SocketCAN) and runs `candump -L vcan0` alongside, whose
//! capture `tests/python/check_candump.py` then decodes with cantools against the frames
//! this test records in `$QUARTET_VCAN_OUT/sent.jsonl`.
#![cfg(feature = "vcan")]

use std::io::Write;
use std::time::{Duration, Instant};

use quartet_can::transport::socketcan::SocketCanBus;
use quartet_can::transport::{Bus, Filter, Received, TimestampSource};
use quartet_dbc::CanFrame;
use quartet_rt::clock::monotonic_ns;
use quartet_testkit::alloc::{allocations, Counting};
use quartet_tests::random_traffic;

// The SocketCAN reads and writes of the loop's thread allocate nothing (counted below).
#[global_allocator]
static GLOBAL: Counting = Counting;

fn open(iface: &str) -> SocketCanBus {
    SocketCanBus::open(iface).unwrap_or_else(|e| panic!("{e}"))
}

fn recv_frame(
    bus: &mut SocketCanBus,
    timeout: Duration,
) -> Option<(CanFrame, u64, TimestampSource)> {
    loop {
        match bus.recv(timeout).unwrap()? {
            Received::Frame(f) => {
                return Some((f.frame, f.timestamp.monotonic_ns, f.timestamp.source))
            }
            Received::Event(..) => continue,
        }
    }
}

#[test]
fn every_message_crosses_vcan0_unchanged_with_kernel_timestamps() {
    let out_dir =
        std::env::var("QUARTET_VCAN_OUT").expect("QUARTET_VCAN_OUT names the output folder");
    let mut tx = open("vcan0");
    let mut rx = open("vcan0");
    let traffic = random_traffic(20, 0x5EED_CAFE);
    let mut log = std::fs::File::create(format!("{out_dir}/sent.jsonl")).unwrap();
    let mut last_ts = 0;
    for (frame, values) in &traffic {
        let before = monotonic_ns();
        tx.send(frame).unwrap();
        let (got, ts, source) =
            recv_frame(&mut rx, Duration::from_secs(5)).expect("frame arrives on vcan0");
        assert_eq!(&got, frame);
        assert_eq!(source, TimestampSource::Kernel);
        // Kernel stamps, moved onto CLOCK_MONOTONIC, fall between send and now (1 ms slack
        // for the realtime/monotonic offset sampled at receive time).
        assert!(
            ts + 1_000_000 >= before && ts <= monotonic_ns() + 1_000_000,
            "stamp {ts} outside [{before}, now]"
        );
        assert!(ts + 1_000_000 >= last_ts, "stamps go backwards");
        last_ts = ts;
        writeln!(log, "{values}").unwrap();
    }
    // Nothing else arrived.
    assert_eq!(recv_frame(&mut rx, Duration::ZERO), None);
    eprintln!(
        "vcan0: {} frames of {} messages sent and received",
        traffic.len(),
        quartet_dbc::MESSAGES.len()
    );
}

#[test]
fn non_blocking_and_timeout_reads() {
    let mut rx = open("vcan2");
    let t0 = Instant::now();
    assert_eq!(rx.recv(Duration::ZERO).unwrap(), None);
    let t1 = Instant::now();
    assert_eq!(rx.recv(Duration::from_millis(50)).unwrap(), None);
    assert!(
        t1.elapsed() >= Duration::from_millis(50),
        "timeout read returned early"
    );
    assert!(
        t1 - t0 < Duration::from_millis(50),
        "non-blocking read waited"
    );
    // A frame sent from another thread while we wait ends the wait.
    let h = std::thread::spawn(|| {
        std::thread::sleep(Duration::from_millis(20));
        open("vcan2")
            .send(&CanFrame::new(0x7AB, &[1, 2, 3]).unwrap())
            .unwrap();
    });
    let got = recv_frame(&mut rx, Duration::from_secs(10));
    h.join().unwrap();
    assert_eq!(
        got.map(|g| g.0),
        Some(CanFrame::new(0x7AB, &[1, 2, 3]).unwrap())
    );
}

#[test]
fn receive_filters_and_frame_kinds() {
    let mut tx = open("vcan3");
    let mut rx = open("vcan3");
    let mut all = open("vcan3");
    rx.set_filters(&[
        Filter::exact(0x181),
        Filter {
            id: 0x1ABC_DEF0,
            mask: 0x1FFF_FFFF,
        },
    ])
    .unwrap();
    let frames = [
        CanFrame::new(0x100, &[0; 8]).unwrap(),
        CanFrame::new(0x181, &[1, 2, 3, 4, 5, 6]).unwrap(),
        CanFrame::new_extended(0x1ABC_DEF0, &[9]).unwrap(),
        CanFrame::new_remote(0x182, false, 6).unwrap(),
        CanFrame::new(0x181, &[]).unwrap(),
    ];
    for f in &frames {
        tx.send(f).unwrap();
    }
    // Every kind of frame crosses the kernel unchanged.
    for f in &frames {
        assert_eq!(
            recv_frame(&mut all, Duration::from_secs(5))
                .map(|g| g.0)
                .as_ref(),
            Some(f)
        );
    }
    // The filtered socket sees only what passes.
    let mut seen = vec![];
    while let Some((f, ..)) = recv_frame(&mut rx, Duration::from_millis(200)) {
        seen.push(f);
    }
    assert_eq!(seen, [frames[1], frames[2], frames[4]]);
}

/// A reader that does not keep up loses frames in the kernel (its socket's receive queue is
/// full); SO_RXQ_OVFL makes that a count ([`Bus::rx_dropped`]), exact to the frame: after
/// each frame read, the frames dropped so far are those sent before it and never read.
#[test]
fn frames_dropped_by_a_full_receive_queue_are_counted_to_the_frame() {
    const SENT: u32 = 5000;
    let mut tx = open("vcan26");
    let mut rx = open("vcan26");
    let mut allocated_tx = 0;
    for n in 0..SENT {
        let f = CanFrame::new(0x123, &n.to_le_bytes()).unwrap();
        let t0 = Instant::now();
        // The sender's own queue may be full for a moment: wait, never skip a number.
        loop {
            let mut sent = Ok(());
            allocated_tx += allocations(|| sent = tx.send(&f));
            let Err(e) = sent else { break };
            assert!(t0.elapsed() < Duration::from_secs(5), "frame {n}: {e}");
            std::thread::sleep(Duration::from_micros(100));
        }
    }
    assert_eq!(allocated_tx, 0, "allocations in {SENT} SocketCAN sends");
    // Read each frame as it comes: after each, the kernel's count covers the frames
    // dropped before it arrived. A full queue drops the newest arrivals, so the oldest are
    // read first and the count moves only with the frame that came after the drops: a
    // marker sent once the queue is drained.
    let (mut read, mut last, mut marker_sent) = (0u64, None, false);
    let mut allocated = 0;
    loop {
        let mut got = None;
        allocated += allocations(|| got = recv_frame(&mut rx, Duration::from_millis(200)));
        let Some((f, ..)) = got else {
            if marker_sent {
                break;
            }
            tx.send(&CanFrame::new(0x123, &SENT.to_le_bytes()).unwrap())
                .unwrap();
            marker_sent = true;
            continue;
        };
        let n = u32::from_le_bytes(f.data()[..4].try_into().unwrap());
        assert!(
            last.is_none_or(|l| n > l),
            "frame {n} after {last:?}: out of order"
        );
        assert_eq!(
            rx.rx_dropped(),
            u64::from(n) - read,
            "frame {n}, the {}th read",
            read + 1
        );
        (read, last) = (read + 1, Some(n));
    }
    let dropped = rx.rx_dropped();
    assert_eq!(last, Some(SENT), "the marker came last");
    assert_eq!(read + dropped, u64::from(SENT) + 1);
    assert!(
        dropped > 0,
        "a queue that held all {SENT} frames proves nothing"
    );
    assert_eq!(
        tx.rx_dropped(),
        0,
        "the sender reads nothing and drops nothing"
    );
    assert_eq!(
        allocated,
        0,
        "allocations in {} reads of SocketCAN",
        read + 1
    );
    let read = read - 1; // without the marker
    eprintln!("vcan26: {SENT} frames sent unread, {read} read, {dropped} dropped by the kernel and counted");
}

#[test]
fn missing_and_down_interfaces_are_explained() {
    let e = SocketCanBus::open("vcan42").err().unwrap().to_string();
    assert_eq!(
        e,
        "interface vcan42 does not exist; create it with: ip link add dev vcan42 type vcan && ip link set up vcan42 \
         (for real hardware: ip link set vcan42 type can bitrate 1000000 && ip link set up vcan42)"
    );
    let e = SocketCanBus::open("vcan1").err().unwrap().to_string();
    assert_eq!(
        e,
        "interface vcan1 is down; bring it up with: ip link set up vcan1"
    );
}

/// `quartet doctor --iface`: what the kernel says of an interface, with a verdict.
fn doctor(iface: &str) -> (Option<i32>, serde_json::Value) {
    let q = quartet_tests::bin_dir().join("quartet");
    let out = quartet_testkit::run_program(
        q.to_str().unwrap(),
        &["doctor", "--iface", iface, "--seconds", "0.2", "--json"],
        Duration::from_secs(60),
    );
    let j = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "doctor --iface {iface}: {e}; stderr {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out.status.code(), j)
}

fn line<'a>(j: &'a serde_json::Value, check: &str) -> &'a serde_json::Value {
    j["findings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["check"] == check)
        .unwrap_or_else(|| panic!("no {check} line in {j}"))
}

#[test]
fn doctor_reports_the_interface() {
    let (_, up) = doctor("vcan0");
    let link = line(&up, "CAN link");
    // A vcan interface is created with the CAN FD MTU.
    assert_eq!(
        link["seen"],
        "vcan0 up, CAN FD capable (mtu 72; quartet sends classical frames), virtual: no bit timing"
    );
    assert_eq!(link["verdict"], "ok");
    assert_eq!(line(&up, "transmit queue")["verdict"], "note");
    // A down interface: the run could not start, and the verdict says so (exit 1).
    let (code, down) = doctor("vcan1");
    assert_eq!(line(&down, "CAN link")["seen"], "vcan1 down");
    assert_eq!(line(&down, "CAN link")["verdict"], "fail");
    assert_eq!(
        (code, &down["can_hold"]),
        (Some(1), &serde_json::json!(false))
    );
    assert!(
        down["verdict"].as_str().unwrap().contains("CAN link"),
        "{}",
        down["verdict"]
    );
    let (code, none) = doctor("vcan42");
    assert_eq!(code, Some(1));
    let seen = line(&none, "CAN link")["seen"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(seen.starts_with("interface vcan42: "), "{seen}");
}

/// The kernel's broadcast manager sends a frame every period by itself (vcan27): 1 ms SYNCs
/// whose receive stamps are a millisecond apart, a second `start_cyclic` replacing the first
/// (5 ms), and nothing after `stop_cyclic`, nor after the bus is dropped.
///
/// The kernel re-arms its timer from the moment the handler runs (`bcm_tx_set_expiry`:
/// now + ival), so each period is the one set plus the timer's latency: a few µs on a real
/// CPU, hundreds under the emulated one and more while another test loads it. The bounds are
/// therefore: never shorter than the period (5 % for stamp jitter), at most 1 ms of latency,
/// and the 5 ms job's periods more than 2.5 times the 1 ms job's (the second job did replace
/// the first, whatever the latency).
#[test]
fn the_kernel_sends_a_cyclic_frame_every_period_until_it_is_stopped() {
    let sync = CanFrame::new(0x080, &[]).unwrap();
    let mut tx = open("vcan27");
    let mut rx = open("vcan27");
    let periods = |rx: &mut SocketCanBus, n: usize| -> Vec<f64> {
        let mut t = vec![];
        while t.len() < n + 1 {
            let (f, ts, source) = recv_frame(rx, Duration::from_secs(2)).expect("a cyclic frame");
            assert_eq!((f, source), (sync, TimestampSource::Kernel));
            t.push(ts);
        }
        let mut d: Vec<f64> = t.windows(2).map(|w| (w[1] - w[0]) as f64 * 1e-3).collect();
        d.sort_by(f64::total_cmp);
        d
    };
    // Periods in µs: the period set, plus the timer's latency (at most 1 ms here).
    let within =
        |median: f64, period_us: f64| (0.95 * period_us..period_us + 1000.0).contains(&median);
    tx.start_cyclic(&sync, Duration::from_millis(1)).unwrap();
    let d = periods(&mut rx, 200);
    let median_1ms = d[d.len() / 2];
    assert!(
        within(median_1ms, 1000.0),
        "1 ms job: median {median_1ms} µs: {d:?}"
    );
    // A second job replaces the first: 5 ms now (the first frames after the switch may be
    // of either, so some are skipped).
    tx.start_cyclic(&sync, Duration::from_millis(5)).unwrap();
    let _ = periods(&mut rx, 2);
    let d = periods(&mut rx, 20);
    let median = d[d.len() / 2];
    assert!(
        within(median, 5000.0),
        "5 ms job: median {median} µs: {d:?}"
    );
    assert!(
        median > 2.5 * median_1ms,
        "the 5 ms job replaced the 1 ms one: medians {median_1ms} and {median} µs"
    );
    tx.stop_cyclic();
    while recv_frame(&mut rx, Duration::from_millis(20)).is_some() {} // in flight
    assert_eq!(
        recv_frame(&mut rx, Duration::from_millis(100)),
        None,
        "stopped"
    );
    // Dropping the bus ends its job too (the kernel deletes it with the socket).
    tx.start_cyclic(&sync, Duration::from_millis(1)).unwrap();
    assert!(recv_frame(&mut rx, Duration::from_secs(2)).is_some());
    drop(tx);
    while recv_frame(&mut rx, Duration::from_millis(20)).is_some() {}
    assert_eq!(
        recv_frame(&mut rx, Duration::from_millis(100)),
        None,
        "dropped"
    );
    println!(
        "drill: SocketCAN broadcast manager — cyclic SYNC at 1 ms and 5 ms (medians {median_1ms:.1} and {median:.1} µs), none after stop or drop"
    );
}
