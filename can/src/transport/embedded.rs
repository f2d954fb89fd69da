//! An embedded in-process CAN bus: any number of nodes, every frame delivered to every other
//! node in one global send order (as on a real bus, where arbitration serialises frames),
//! usable from any threads, lock-free and allocation-free after construction.
//!
//! Frames live in one broadcast ring. A sender claims the next sequence number with one
//! atomic add and publishes the slot seqlock-style; every node reads the ring with its own
//! cursor. A node that falls more than the ring's capacity behind loses the oldest frames
//! and counts them, like a CAN controller whose receive FIFO overflowed; senders never wait
//! for receivers. Blocking receives sleep on a futex that every publish wakes.

use std::sync::atomic::{fence, AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use quartet_rt::clock::monotonic_ns;

use super::{Bus, BusEvent, Filter, Received, RxFrame, Timestamp, TimestampSource, TransportError};
use crate::frame::CanFrame;

const FLAG_EXTENDED: u64 = 1;
const FLAG_REMOTE: u64 = 2;
const FLAG_EVENT: u64 = 4;
const MAX_FILTERS: usize = 16;
/// How long a blocking receive spins before it sleeps on the futex (ns).
const SPIN_NS: u64 = 30_000;

struct Slot {
    /// 2·seq + 1 while being written, 2·seq + 2 once published.
    stamp: AtomicU64,
    /// id | len << 32 | flags << 40 | sender << 48
    head: AtomicU64,
    data: AtomicU64,
    time_ns: AtomicU64,
}

struct Shared {
    slots: Box<[Slot]>,
    mask: u64,
    next_seq: AtomicU64,
    /// Futex word: bumped after every publish.
    published: AtomicU32,
    waiters: AtomicU32,
    next_node: AtomicU32,
}

/// The bus itself: create nodes from it. Cheap to clone (shared ring).
#[derive(Clone)]
pub struct EmbeddedBus {
    shared: Arc<Shared>,
}

impl Default for EmbeddedBus {
    fn default() -> Self {
        Self::new(4096)
    }
}

impl EmbeddedBus {
    /// A bus whose ring holds `capacity` frames (rounded up to a power of two, at least 16):
    /// how far a node may fall behind before it loses frames.
    pub fn new(capacity: usize) -> Self {
        let cap = capacity.max(16).next_power_of_two();
        let slots = (0..cap)
            .map(|_| Slot {
                stamp: AtomicU64::new(0),
                head: AtomicU64::new(0),
                data: AtomicU64::new(0),
                time_ns: AtomicU64::new(0),
            })
            .collect();
        EmbeddedBus {
            shared: Arc::new(Shared {
                slots,
                mask: cap as u64 - 1,
                next_seq: AtomicU64::new(0),
                published: AtomicU32::new(0),
                waiters: AtomicU32::new(0),
                next_node: AtomicU32::new(1),
            }),
        }
    }

    /// A new node; it receives the frames sent after its creation by any other node.
    pub fn node(&self, name: &str) -> EmbeddedNode {
        let id = self.shared.next_node.fetch_add(1, Ordering::Relaxed) & 0xFFFF;
        EmbeddedNode {
            shared: self.shared.clone(),
            id,
            cursor: self.shared.next_seq.load(Ordering::Acquire),
            filters: [Filter { id: 0, mask: 0 }; MAX_FILTERS],
            n_filters: 0,
            lost: 0,
            name: format!("embedded:{name}"),
        }
    }
}

/// One node on an [`EmbeddedBus`]. `Send`; use each node from one thread at a time.
pub struct EmbeddedNode {
    shared: Arc<Shared>,
    id: u32,
    cursor: u64,
    filters: [Filter; MAX_FILTERS],
    n_filters: usize,
    lost: u64,
    name: String,
}

impl EmbeddedNode {
    /// Frames this node lost because it fell more than the ring's capacity behind.
    pub fn lost_frames(&self) -> u64 {
        self.lost
    }

    /// Puts a bus-state event on the bus for every other node (fault injection: the
    /// embedded bus itself never fails).
    pub fn send_event(&mut self, event: BusEvent) {
        self.publish(FLAG_EVENT << 40, event as u64);
    }

    fn publish(&self, head: u64, data: u64) {
        let sh = &*self.shared;
        let seq = sh.next_seq.fetch_add(1, Ordering::AcqRel);
        let slot = &sh.slots[(seq & sh.mask) as usize];
        slot.stamp.store(2 * seq + 1, Ordering::Relaxed);
        fence(Ordering::Release);
        slot.head
            .store(head | (self.id as u64) << 48, Ordering::Relaxed);
        slot.data.store(data, Ordering::Relaxed);
        slot.time_ns.store(monotonic_ns(), Ordering::Relaxed);
        slot.stamp.store(2 * seq + 2, Ordering::Release);
        sh.published.fetch_add(1, Ordering::Release);
        if sh.waiters.load(Ordering::SeqCst) > 0 {
            futex_wake_all(&sh.published);
        }
    }

    fn passes(&self, frame: &CanFrame) -> bool {
        self.n_filters == 0
            || self.filters[..self.n_filters]
                .iter()
                .any(|f| f.matches(frame))
    }

    /// The next item from the ring, if one is published.
    fn poll(&mut self) -> Option<Received> {
        let sh = &*self.shared;
        loop {
            let slot = &sh.slots[(self.cursor & sh.mask) as usize];
            let want = 2 * self.cursor + 2;
            let s1 = slot.stamp.load(Ordering::Acquire);
            if s1 < want {
                // Not yet published (or being written). If the writers are more than a ring
                // ahead, this slot was lapped while being rewritten: skip to the oldest frame.
                let next = sh.next_seq.load(Ordering::Acquire);
                if next > self.cursor + sh.mask + 1 {
                    skip_to_oldest(&mut self.cursor, &mut self.lost, sh.mask, next);
                    continue;
                }
                return None;
            }
            if s1 > want {
                let next = sh.next_seq.load(Ordering::Acquire);
                skip_to_oldest(&mut self.cursor, &mut self.lost, sh.mask, next);
                continue;
            }
            let head = slot.head.load(Ordering::Relaxed);
            let data = slot.data.load(Ordering::Relaxed);
            let time_ns = slot.time_ns.load(Ordering::Relaxed);
            fence(Ordering::Acquire);
            if slot.stamp.load(Ordering::Relaxed) != s1 {
                let next = sh.next_seq.load(Ordering::Acquire);
                skip_to_oldest(&mut self.cursor, &mut self.lost, sh.mask, next);
                continue;
            }
            self.cursor += 1;
            if (head >> 48) as u32 == self.id {
                continue; // our own frame: a CAN node does not receive what it sends
            }
            let flags = (head >> 40) & 0xFF;
            let ts = Timestamp {
                monotonic_ns: time_ns,
                source: TimestampSource::Local,
            };
            if flags & FLAG_EVENT != 0 {
                return Some(Received::Event(event_from_code(data), ts));
            }
            let id = head as u32;
            let len = ((head >> 32) & 0xFF) as u8;
            let frame = if flags & FLAG_REMOTE != 0 {
                CanFrame::new_remote(id, flags & FLAG_EXTENDED != 0, len)
            } else if flags & FLAG_EXTENDED != 0 {
                CanFrame::new_extended(id, &data.to_le_bytes()[..len as usize])
            } else {
                CanFrame::new(id, &data.to_le_bytes()[..len as usize])
            }
            .expect("frames on the ring were valid when sent");
            if self.passes(&frame) {
                return Some(Received::Frame(RxFrame {
                    frame,
                    timestamp: ts,
                }));
            }
        }
    }
}

/// Moves a lapped cursor to the oldest frame still in the ring, counting what was lost.
fn skip_to_oldest(cursor: &mut u64, lost: &mut u64, mask: u64, next: u64) {
    let oldest = next.saturating_sub(mask); // leave one slot of slack for a writer in progress
    if oldest > *cursor {
        *lost += oldest - *cursor;
        *cursor = oldest;
    }
}

fn event_from_code(code: u64) -> BusEvent {
    use BusEvent::*;
    [
        BusOff,
        Restarted,
        ErrorWarning,
        ErrorPassive,
        ErrorActive,
        BufferOverflow,
        NoAck,
        LostArbitration,
        ProtocolViolation,
        TransceiverError,
        TxTimeout,
        Other,
    ]
    .get(code as usize)
    .copied()
    .unwrap_or(Other)
}

impl Bus for EmbeddedNode {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let mut flags = 0;
        if frame.is_extended() {
            flags |= FLAG_EXTENDED;
        }
        if frame.is_remote() {
            flags |= FLAG_REMOTE;
        }
        let mut d = [0u8; 8];
        d[..frame.data().len()].copy_from_slice(frame.data());
        let head = frame.id() as u64 | (frame.len() as u64) << 32 | flags << 40;
        self.publish(head, u64::from_le_bytes(d));
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        if let Some(r) = self.poll() {
            return Ok(Some(r));
        }
        if timeout.is_zero() {
            return Ok(None);
        }
        let deadline = monotonic_ns().saturating_add(timeout.as_nanos() as u64);
        // Spin briefly first: a peer thread usually answers within microseconds, and a
        // futex sleep and wake costs tens of them (more in a VM).
        let spin_until = monotonic_ns().saturating_add(SPIN_NS).min(deadline);
        while monotonic_ns() < spin_until {
            if let Some(r) = self.poll() {
                return Ok(Some(r));
            }
            std::hint::spin_loop();
        }
        let sh = self.shared.clone();
        loop {
            let seen = sh.published.load(Ordering::Acquire);
            sh.waiters.fetch_add(1, Ordering::SeqCst);
            let r = self.poll();
            if r.is_none() {
                let now = monotonic_ns();
                if now < deadline {
                    futex_wait(&sh.published, seen, deadline - now);
                }
            }
            sh.waiters.fetch_sub(1, Ordering::SeqCst);
            if let Some(r) = r.or_else(|| self.poll()) {
                return Ok(Some(r));
            }
            if monotonic_ns() >= deadline {
                return Ok(None);
            }
        }
    }

    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), TransportError> {
        if filters.len() > MAX_FILTERS {
            return Err(TransportError::TooManyFilters { max: MAX_FILTERS });
        }
        self.filters[..filters.len()].copy_from_slice(filters);
        self.n_filters = filters.len();
        Ok(())
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn rx_dropped(&self) -> u64 {
        self.lost
    }
}

fn futex_wait(word: &AtomicU32, expected: u32, timeout_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `word` is a live, aligned 32-bit atomic for the whole call; FUTEX_WAIT only
    // reads it and sleeps until woken, the value differs from `expected`, or the relative
    // timeout `ts` (valid for the call) expires.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT | libc::FUTEX_PRIVATE_FLAG,
            expected,
            &ts as *const libc::timespec,
        );
    }
}

fn futex_wake_all(word: &AtomicU32) {
    // SAFETY: `word` is a live, aligned 32-bit atomic; FUTEX_WAKE touches no memory.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE | libc::FUTEX_PRIVATE_FLAG,
            i32::MAX,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u32, b: u8) -> CanFrame {
        CanFrame::new(id, &[b, b.wrapping_add(1)]).unwrap()
    }

    fn recv_frame(n: &mut EmbeddedNode) -> Option<CanFrame> {
        match n.recv(Duration::ZERO).unwrap()? {
            Received::Frame(f) => Some(f.frame),
            Received::Event(..) => panic!("unexpected event"),
        }
    }

    #[test]
    fn every_other_node_gets_every_frame_in_send_order() {
        let bus = EmbeddedBus::new(64);
        let mut a = bus.node("a");
        let mut b = bus.node("b");
        let mut c = bus.node("c");
        a.send(&frame(0x100, 1)).unwrap();
        b.send(&frame(0x181, 2)).unwrap();
        a.send(&frame(0x100, 3)).unwrap();
        // c sees all three in order; a and b do not see their own.
        let seen: Vec<u8> = std::iter::from_fn(|| recv_frame(&mut c))
            .map(|f| f.data()[0])
            .collect();
        assert_eq!(seen, [1, 2, 3]);
        let seen_a: Vec<u32> = std::iter::from_fn(|| recv_frame(&mut a))
            .map(|f| f.id())
            .collect();
        assert_eq!(seen_a, [0x181]);
        let seen_b: Vec<u8> = std::iter::from_fn(|| recv_frame(&mut b))
            .map(|f| f.data()[0])
            .collect();
        assert_eq!(seen_b, [1, 3]);
    }

    #[test]
    fn extended_remote_and_empty_frames_survive_the_ring() {
        let bus = EmbeddedBus::new(16);
        let mut a = bus.node("a");
        let mut b = bus.node("b");
        let frames = [
            CanFrame::new_extended(0x1ABC_DEF0, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            CanFrame::new_remote(0x123, false, 4).unwrap(),
            CanFrame::new(0x7FF, &[]).unwrap(),
        ];
        for f in &frames {
            a.send(f).unwrap();
        }
        for f in &frames {
            assert_eq!(recv_frame(&mut b).as_ref(), Some(f));
        }
    }

    #[test]
    fn filters_select_frames_and_events_always_pass() {
        let bus = EmbeddedBus::new(16);
        let mut a = bus.node("a");
        let mut b = bus.node("b");
        b.set_filters(&[
            Filter::exact(0x181),
            Filter {
                id: 0x700,
                mask: 0x780,
            },
        ])
        .unwrap();
        for id in [0x100, 0x181, 0x182, 0x701, 0x704] {
            a.send(&frame(id, 0)).unwrap();
        }
        a.send_event(BusEvent::BusOff);
        let mut got = vec![];
        while let Some(r) = b.recv(Duration::ZERO).unwrap() {
            got.push(match r {
                Received::Frame(f) => format!("{:03X}", f.frame.id()),
                Received::Event(e, _) => format!("{e:?}"),
            });
        }
        assert_eq!(got, ["181", "701", "704", "BusOff"]);
        assert_eq!(
            b.set_filters(&[Filter::exact(1); 17]),
            Err(TransportError::TooManyFilters { max: 16 })
        );
    }

    #[test]
    fn a_node_that_falls_behind_loses_the_oldest_frames_and_counts_them() {
        let bus = EmbeddedBus::new(16);
        let mut a = bus.node("a");
        let mut b = bus.node("b");
        for i in 0..40u8 {
            a.send(&frame(0x100, i)).unwrap();
        }
        let seen: Vec<u8> = std::iter::from_fn(|| recv_frame(&mut b))
            .map(|f| f.data()[0])
            .collect();
        assert_eq!(b.lost_frames() as usize + seen.len(), 40);
        assert!(b.lost_frames() >= 24, "lost {}", b.lost_frames());
        // What the Bus trait reports, and nothing for the sender, which fell behind nobody.
        assert_eq!(b.rx_dropped(), b.lost_frames());
        assert_eq!(a.rx_dropped(), 0);
        // What is left is the newest frames, in order.
        assert_eq!(*seen.last().unwrap(), 39);
        assert!(seen.windows(2).all(|w| w[1] == w[0] + 1));
    }

    #[test]
    fn blocking_receive_wakes_on_send_and_times_out() {
        let bus = EmbeddedBus::new(64);
        let mut a = bus.node("a");
        let mut b = bus.node("b");
        let t0 = std::time::Instant::now();
        assert_eq!(b.recv(Duration::from_millis(20)).unwrap(), None);
        assert!(t0.elapsed() >= Duration::from_millis(20));
        let h = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(5));
            a.send(&frame(0x181, 7)).unwrap();
        });
        let got = b.recv(Duration::from_secs(10)).unwrap();
        h.join().unwrap();
        match got {
            Some(Received::Frame(f)) => assert_eq!(f.frame.data()[0], 7),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn concurrent_senders_are_seen_in_one_order_by_everyone() {
        let bus = EmbeddedBus::new(1 << 16);
        let mut r1 = bus.node("r1");
        let mut r2 = bus.node("r2");
        let senders: Vec<_> = (0..3u32)
            .map(|k| {
                let mut n = bus.node(&format!("s{k}"));
                std::thread::spawn(move || {
                    for i in 0..5000u32 {
                        let id = 0x100 + k;
                        n.send(&CanFrame::new(id, &i.to_le_bytes()).unwrap())
                            .unwrap();
                    }
                })
            })
            .collect();
        for s in senders {
            s.join().unwrap();
        }
        let a: Vec<CanFrame> = std::iter::from_fn(|| recv_frame(&mut r1)).collect();
        let b: Vec<CanFrame> = std::iter::from_fn(|| recv_frame(&mut r2)).collect();
        assert_eq!(a.len(), 15000);
        assert_eq!(a, b);
        // Each sender's own frames stay in its order.
        for k in 0..3u32 {
            let mine: Vec<u32> = a
                .iter()
                .filter(|f| f.id() == 0x100 + k)
                .map(|f| u32::from_le_bytes(f.data().try_into().unwrap()))
                .collect();
            assert_eq!(mine, (0..5000).collect::<Vec<_>>());
        }
    }
}
