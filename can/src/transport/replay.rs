//! A bus that plays back what was received and keeps what is sent: one cycle's recorded
//! frames at a time, for a deterministic replay of a recording (quartet-runtime's `replay`).
//! Nothing waits: `recv` hands out the next frame loaded or nothing, whatever the timeout.

use std::time::Duration;

use super::{Bus, Filter, Received, TransportError};
use crate::frame::CanFrame;

/// The replay bus.
#[derive(Debug, Default)]
pub struct ReplayBus {
    rx: Vec<Received>,
    pos: usize,
    sent: Vec<CanFrame>,
}

impl ReplayBus {
    /// Empty, with room for `rx` received and `tx` sent frames a cycle before it allocates.
    pub fn with_capacity(rx: usize, tx: usize) -> Self {
        ReplayBus {
            rx: Vec::with_capacity(rx),
            pos: 0,
            sent: Vec::with_capacity(tx),
        }
    }

    /// A new cycle: nothing to receive, nothing sent.
    pub fn clear(&mut self) {
        self.rx.clear();
        self.pos = 0;
        self.sent.clear();
    }

    /// Queues `r` to be received, after those queued before.
    pub fn push_received(&mut self, r: Received) {
        self.rx.push(r);
    }

    /// What was sent since [`ReplayBus::clear`], in order.
    pub fn sent(&self) -> &[CanFrame] {
        &self.sent
    }
}

impl Bus for ReplayBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.sent.push(*frame);
        Ok(())
    }

    fn recv(&mut self, _timeout: Duration) -> Result<Option<Received>, TransportError> {
        let r = self.rx.get(self.pos).copied();
        self.pos += r.is_some() as usize;
        Ok(r)
    }

    fn set_filters(&mut self, _filters: &[Filter]) -> Result<(), TransportError> {
        Ok(())
    }

    fn name(&self) -> &str {
        "replay"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::{RxFrame, Timestamp, TimestampSource};

    #[test]
    fn it_hands_out_what_was_loaded_in_order_then_nothing_and_keeps_what_is_sent() {
        let mut bus = ReplayBus::with_capacity(4, 2);
        let f = |id: u32| CanFrame::new(id, &[id as u8]).unwrap();
        for id in [0x181, 0x182] {
            bus.push_received(Received::Frame(RxFrame {
                frame: f(id),
                timestamp: Timestamp {
                    monotonic_ns: id as u64,
                    source: TimestampSource::Kernel,
                },
            }));
        }
        let got = |bus: &mut ReplayBus| match bus.recv(Duration::from_secs(60)).unwrap() {
            Some(Received::Frame(rx)) => Some(rx.frame.id()),
            _ => None,
        };
        assert_eq!(got(&mut bus), Some(0x181));
        assert_eq!(got(&mut bus), Some(0x182));
        assert_eq!(got(&mut bus), None); // at once: a replay never waits
        bus.send(&f(0x100)).unwrap();
        assert_eq!(bus.sent(), [f(0x100)]);
        bus.clear();
        assert_eq!((got(&mut bus), bus.sent().len()), (None, 0));
    }
}
