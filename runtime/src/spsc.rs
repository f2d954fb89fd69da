//! The ring between the control thread and the recorder: a bounded lock-free
//! single-producer single-consumer queue (rtrb: cache-padded indices, each side caching the
//! other's), storage allocated once at construction. The control thread pushes and never
//! blocks: a full ring drops the record and counts it (this thin wrapper's counter, which
//! the recorder reports); the recorder thread pops.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// The pushing end (the control thread's).
pub struct Producer<T> {
    ring: rtrb::Producer<T>,
    dropped: Arc<AtomicU64>,
}

/// The popping end (the recorder thread's).
pub struct Consumer<T> {
    ring: rtrb::Consumer<T>,
    dropped: Arc<AtomicU64>,
}

/// A ring of `capacity` records (at least 2).
pub fn channel<T: Copy + Send>(capacity: usize) -> (Producer<T>, Consumer<T>) {
    let (p, c) = rtrb::RingBuffer::new(capacity.max(2));
    let dropped = Arc::new(AtomicU64::new(0));
    (
        Producer {
            ring: p,
            dropped: dropped.clone(),
        },
        Consumer { ring: c, dropped },
    )
}

impl<T: Copy + Send> Producer<T> {
    /// Pushes a record; when the ring is full the record is dropped and counted.
    /// Real-time safe: wait-free, no allocation.
    pub fn push(&mut self, v: T) -> bool {
        if self.ring.push(v).is_ok() {
            return true;
        }
        self.dropped.fetch_add(1, Ordering::Relaxed);
        false
    }

    /// Records dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Free slots now (at least this many pushes will succeed). Real-time safe.
    pub fn free(&self) -> usize {
        self.ring.slots()
    }

    /// The consumer is gone (the recorder thread ended). Real-time safe.
    pub fn is_abandoned(&self) -> bool {
        self.ring.is_abandoned()
    }
}

impl<T: Copy + Send> Consumer<T> {
    /// Pops the oldest record.
    pub fn pop(&mut self) -> Option<T> {
        self.ring.pop().ok()
    }

    /// Records dropped by the producer.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn everything_arrives_in_order_across_threads() {
        let (mut p, mut c) = channel::<u64>(1024);
        let h = std::thread::spawn(move || {
            let mut n = 0;
            while n < 200_000 {
                if p.push(n) {
                    n += 1;
                }
            }
            p.dropped()
        });
        let mut expect = 0;
        while expect < 200_000 {
            if let Some(v) = c.pop() {
                assert_eq!(v, expect);
                expect += 1;
            }
        }
        h.join().unwrap();
        assert_eq!(c.pop(), None);
    }

    #[test]
    fn a_full_ring_drops_and_counts() {
        let (mut p, mut c) = channel::<u32>(4);
        assert_eq!(p.free(), 4);
        for i in 0..6 {
            let _ = p.push(i);
        }
        assert_eq!(p.dropped(), 2);
        assert_eq!(p.free(), 0);
        assert_eq!(
            std::iter::from_fn(|| c.pop()).collect::<Vec<_>>(),
            [0, 1, 2, 3]
        );
        assert_eq!(p.free(), 4);
    }
}
