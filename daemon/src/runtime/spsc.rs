//! A bounded lock-free single-producer single-consumer ring for `Copy` records: the control
//! thread pushes (never blocks; a full ring drops the record and counts it), the recorder
//! thread pops. Storage is allocated once.

use std::cell::UnsafeCell;
use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

struct Ring<T> {
    slots: Box<[UnsafeCell<MaybeUninit<T>>]>,
    head: AtomicUsize, // next to write (producer)
    tail: AtomicUsize, // next to read (consumer)
    dropped: AtomicU64,
}

// SAFETY: a slot is written only by the producer while it is outside [tail, head) and read
// only by the consumer while inside; head/tail publish with Release and observe with
// Acquire, so a slot is never accessed by both threads at once. T: Copy + Send.
unsafe impl<T: Copy + Send> Sync for Ring<T> {}

/// The pushing end.
pub struct Producer<T> {
    ring: Arc<Ring<T>>,
}

/// The popping end.
pub struct Consumer<T> {
    ring: Arc<Ring<T>>,
}

/// A ring of `capacity` records (rounded up to a power of two).
pub fn channel<T: Copy + Send>(capacity: usize) -> (Producer<T>, Consumer<T>) {
    let cap = capacity.max(2).next_power_of_two();
    let ring = Arc::new(Ring {
        slots: (0..cap)
            .map(|_| UnsafeCell::new(MaybeUninit::uninit()))
            .collect(),
        head: AtomicUsize::new(0),
        tail: AtomicUsize::new(0),
        dropped: AtomicU64::new(0),
    });
    (Producer { ring: ring.clone() }, Consumer { ring })
}

impl<T: Copy + Send> Producer<T> {
    /// Pushes a record; when the ring is full the record is dropped and counted.
    /// Real-time safe: wait-free, no allocation.
    pub fn push(&mut self, v: T) -> bool {
        let r = &*self.ring;
        let head = r.head.load(Ordering::Relaxed);
        let tail = r.tail.load(Ordering::Acquire);
        if head.wrapping_sub(tail) >= r.slots.len() {
            r.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        // SAFETY: the slot at `head` is outside [tail, head): only we touch it.
        unsafe { (*r.slots[head & (r.slots.len() - 1)].get()).write(v) };
        r.head.store(head.wrapping_add(1), Ordering::Release);
        true
    }

    /// Records dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.ring.dropped.load(Ordering::Relaxed)
    }

    /// Free slots now (at least this many pushes will succeed). Real-time safe.
    pub fn free(&self) -> usize {
        let r = &*self.ring;
        let used = r
            .head
            .load(Ordering::Relaxed)
            .wrapping_sub(r.tail.load(Ordering::Acquire));
        r.slots.len() - used
    }
}

impl<T: Copy + Send> Consumer<T> {
    /// Pops the oldest record.
    pub fn pop(&mut self) -> Option<T> {
        let r = &*self.ring;
        let tail = r.tail.load(Ordering::Relaxed);
        let head = r.head.load(Ordering::Acquire);
        if tail == head {
            return None;
        }
        // SAFETY: the slot at `tail` is inside [tail, head): written and published.
        let v = unsafe { (*r.slots[tail & (r.slots.len() - 1)].get()).assume_init() };
        r.tail.store(tail.wrapping_add(1), Ordering::Release);
        Some(v)
    }

    /// Records dropped by the producer.
    pub fn dropped(&self) -> u64 {
        self.ring.dropped.load(Ordering::Relaxed)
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
