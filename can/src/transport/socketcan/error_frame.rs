//! Error frames (linux/can/error.h) as [`BusEvent`]s, decoded from the raw frame without
//! allocating.

use crate::transport::BusEvent;

/// At most one of each kind an error frame can say.
pub(super) const MAX_EVENTS: usize = 12;

/// The events an error frame stands for (linux/can/error.h), in its class-bit order, each
/// once: every class bit, and every condition of the controller's bitfield (RX and TX
/// warning together are one warning). The error counters are no event; an unknown class
/// bit, an undefined controller bit or transceiver code, a controller class with no
/// condition, and a frame with nothing but counters are `Other`. Decoded here from the raw
/// frame, not by socketcan's `CanError`, whose list of causes goes to the heap beyond two
/// (a bus error with its counters and a controller state): the loop's thread reads these.
/// The same events as socketcan's decoding for every frame (a test checks it). Real-time
/// safe.
pub(super) fn events_of(can_id: u32, data: &[u8; 8]) -> ([Option<BusEvent>; MAX_EVENTS], usize) {
    use libc::{
        CAN_ERR_ACK, CAN_ERR_BUSERROR, CAN_ERR_BUSOFF, CAN_ERR_CNT, CAN_ERR_CRTL, CAN_ERR_LOSTARB,
        CAN_ERR_MASK, CAN_ERR_PROT, CAN_ERR_RESTARTED, CAN_ERR_TRX, CAN_ERR_TX_TIMEOUT,
    };
    const KNOWN: u32 = CAN_ERR_TX_TIMEOUT
        | CAN_ERR_LOSTARB
        | CAN_ERR_CRTL
        | CAN_ERR_PROT
        | CAN_ERR_TRX
        | CAN_ERR_ACK
        | CAN_ERR_BUSOFF
        | CAN_ERR_BUSERROR
        | CAN_ERR_RESTARTED
        | CAN_ERR_CNT;
    let mut out = [None; MAX_EVENTS];
    let mut n = 0;
    let mut push = |e: BusEvent| {
        if n < MAX_EVENTS && !out[..n].contains(&Some(e)) {
            out[n] = Some(e);
            n += 1;
        }
    };
    let bits = can_id & CAN_ERR_MASK;
    let class = |c: u32| bits & c != 0;
    if class(CAN_ERR_TX_TIMEOUT) {
        push(BusEvent::TxTimeout);
    }
    if class(CAN_ERR_LOSTARB) {
        push(BusEvent::LostArbitration);
    }
    if class(CAN_ERR_CRTL) {
        // data[1]: RX/TX overflow 0x01/0x02, warning 0x04/0x08, passive 0x10/0x20,
        // back to active 0x40; 0x80 is undefined.
        let c = data[1];
        for (mask, event) in [
            (0x03, BusEvent::BufferOverflow),
            (0x0C, BusEvent::ErrorWarning),
            (0x30, BusEvent::ErrorPassive),
            (0x40, BusEvent::ErrorActive),
        ] {
            if c & mask != 0 {
                push(event);
            }
        }
        if c & 0x7F == 0 || c & 0x80 != 0 {
            push(BusEvent::Other); // unspecified, or a bit without a meaning
        }
    }
    if class(CAN_ERR_PROT) {
        push(BusEvent::ProtocolViolation);
    }
    if class(CAN_ERR_TRX) {
        push(BusEvent::TransceiverError);
        // data[4]: CAN-H faults 0x04..=0x07 in the low nibble, CAN-L 0x40..=0x80 in the high.
        let (h, l) = (data[4] & 0x0F, data[4] >> 4);
        if !(h == 0 || (4..=7).contains(&h)) || !(l == 0 || (4..=8).contains(&l)) {
            push(BusEvent::Other);
        }
    }
    if class(CAN_ERR_ACK) {
        push(BusEvent::NoAck);
    }
    if class(CAN_ERR_BUSOFF) {
        push(BusEvent::BusOff);
    }
    if class(CAN_ERR_BUSERROR) {
        push(BusEvent::ProtocolViolation);
    }
    if class(CAN_ERR_RESTARTED) {
        push(BusEvent::Restarted);
    }
    if bits & !KNOWN != 0 || bits & !CAN_ERR_CNT == 0 {
        // Class bits nobody defined; or no class but the counters (or none at all).
        push(BusEvent::Other);
    }
    (out, n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::CanFrame as SockFrame;

    use socketcan::errors::{ControllerProblems, ErrorCause};
    use socketcan::CanError;

    /// The events of a raw error frame: its class bits and data.
    fn events(class: u32, data: [u8; 8]) -> Vec<BusEvent> {
        let (list, n) = events_of(libc::CAN_ERR_FLAG | class, &data);
        list[..n].iter().map(|e| e.unwrap()).collect()
    }

    /// The events by socketcan's decoding of the frame (what the transport did until
    /// 2026-12-18): the reference the raw decoding is checked against.
    fn events_by_socketcan(can_id: u32, data: [u8; 8]) -> Vec<BusEvent> {
        // SAFETY: can_frame is plain old data.
        let mut f: libc::can_frame = unsafe { std::mem::zeroed() };
        f.can_id = can_id;
        f.can_dlc = 8;
        f.data = data;
        let SockFrame::Error(e) = SockFrame::from(f) else {
            panic!("{can_id:#x} is an error frame")
        };
        let err = CanError::from(e);
        let mut out = vec![];
        let mut push = |e: BusEvent| {
            if !out.contains(&e) {
                out.push(e);
            }
        };
        let mut any = false;
        for cause in err.causes() {
            match *cause {
                ErrorCause::TransmitTimeout => push(BusEvent::TxTimeout),
                ErrorCause::LostArbitration(_) => push(BusEvent::LostArbitration),
                ErrorCause::Controller(p) => {
                    for (flags, event) in [
                        (
                            ControllerProblems::RX_OVERFLOW | ControllerProblems::TX_OVERFLOW,
                            BusEvent::BufferOverflow,
                        ),
                        (
                            ControllerProblems::RX_WARNING | ControllerProblems::TX_WARNING,
                            BusEvent::ErrorWarning,
                        ),
                        (
                            ControllerProblems::RX_PASSIVE | ControllerProblems::TX_PASSIVE,
                            BusEvent::ErrorPassive,
                        ),
                        (ControllerProblems::ACTIVE, BusEvent::ErrorActive),
                    ] {
                        if p.intersects(flags) {
                            push(event);
                        }
                    }
                    if p.is_empty() {
                        push(BusEvent::Other);
                    }
                }
                ErrorCause::Protocol { .. } | ErrorCause::BusError => {
                    push(BusEvent::ProtocolViolation)
                }
                ErrorCause::Transceiver { .. } => push(BusEvent::TransceiverError),
                ErrorCause::NoAck => push(BusEvent::NoAck),
                ErrorCause::BusOff => push(BusEvent::BusOff),
                ErrorCause::Restarted => push(BusEvent::Restarted),
                ErrorCause::Counters { .. } => continue,
                _ => push(BusEvent::Other),
            }
            any = true;
        }
        if !any {
            push(BusEvent::Other);
        }
        out
    }

    #[test]
    fn error_frames_decode_as_socketcan_decodes_them() {
        // The other bytes from a fixed-seed xorshift: the same frames every run.
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut random = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut checked = 0;
        // Every class bit and one undefined beyond them, against every controller condition,
        // the transceiver codes (valid, undefined, both lines) and random bytes elsewhere.
        for class in 0..0x800u32 {
            for ctrl in [
                0x00, 0x01, 0x02, 0x04, 0x08, 0x0C, 0x10, 0x20, 0x11, 0x40, 0x80, 0x7F, 0xFF,
            ] {
                for trx in [
                    0x00, 0x04, 0x07, 0x08, 0x03, 0x40, 0x80, 0x90, 0x44, 0x0F, 0xF0,
                ] {
                    let mut data = random().to_le_bytes();
                    data[1] = ctrl;
                    data[4] = trx;
                    let id = libc::CAN_ERR_FLAG | class;
                    let (list, n) = events_of(id, &data);
                    let ours: Vec<BusEvent> = list[..n].iter().map(|e| e.unwrap()).collect();
                    assert_eq!(
                        ours,
                        events_by_socketcan(id, data),
                        "class {class:#05x}, data {data:02x?}"
                    );
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 2048 * 13 * 11);
    }

    #[test]
    fn decoding_an_error_frame_allocates_nothing() {
        // Every class at once: socketcan's list of causes would go to the heap.
        use quartet_testkit::alloc::allocations;
        let one = allocations(|| drop(std::hint::black_box(vec![0u8; 16])));
        assert_eq!(one, 1, "the counter counts in this test binary");
        let data = [3, 0x3F, 0xFF, 0x08, 0x44, 0, 255, 128];
        let mut n = 0;
        let allocated = allocations(|| {
            n = std::hint::black_box(events_of(libc::CAN_ERR_FLAG | 0x7FF, &data)).1;
        });
        // 11: every class's event, the controller's three conditions, and Other for 0x400.
        assert_eq!((allocated, n), (0, 11));
    }

    #[test]
    fn error_frames_map_to_bus_state_events() {
        use libc::{CAN_ERR_ACK, CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_LOSTARB, CAN_ERR_RESTARTED};
        use BusEvent::*;
        let z = [0u8; 8];
        assert_eq!(events(CAN_ERR_BUSOFF, z), [BusOff]);
        assert_eq!(events(CAN_ERR_RESTARTED, z), [Restarted]);
        assert_eq!(events(CAN_ERR_ACK, z), [NoAck]);
        assert_eq!(
            events(CAN_ERR_LOSTARB, [3, 0, 0, 0, 0, 0, 0, 0]),
            [LostArbitration]
        );
        let ctrl = |c: u8| events(CAN_ERR_CRTL, [0, c, 0, 0, 0, 0, 0, 0]);
        assert_eq!(ctrl(0x20), [ErrorPassive]); // TX passive
        assert_eq!(ctrl(0x04), [ErrorWarning]); // RX warning
        assert_eq!(ctrl(0x01), [BufferOverflow]); // RX overflow
        assert_eq!(ctrl(0x40), [ErrorActive]);
        assert_eq!(ctrl(0x00), [Other]); // unspecified
        assert_eq!(events(0x400, z), [Other]); // a class bit nobody defined
    }

    #[test]
    fn every_cause_of_an_error_frame_is_an_event_of_its_own() {
        use libc::{CAN_ERR_BUSERROR, CAN_ERR_BUSOFF, CAN_ERR_CNT, CAN_ERR_CRTL};
        use BusEvent::*;
        // What the kernel's can_change_state() sends on a symmetric warning: the controller
        // class with RX and TX warning ORed, and the error counters: one warning.
        assert_eq!(
            events(CAN_ERR_CRTL | CAN_ERR_CNT, [0, 0x0C, 0, 0, 0, 0, 97, 12]),
            [ErrorWarning]
        );
        // An sja1000 going bus-off after a protocol violation: every class, in class-bit
        // order, bus-off (0x40) before the bus error (0x80) (socketcan 3 called such a frame
        // Unknown).
        assert_eq!(
            events(
                CAN_ERR_CRTL | CAN_ERR_BUSERROR | CAN_ERR_BUSOFF | CAN_ERR_CNT,
                [0, 0x20, 0, 0, 0, 0, 255, 0]
            ),
            [ErrorPassive, BusOff, ProtocolViolation]
        );
        // A controller overflowing while passive: both conditions of the one bitfield.
        assert_eq!(
            events(CAN_ERR_CRTL, [0, 0x11, 0, 0, 0, 0, 0, 0]),
            [BufferOverflow, ErrorPassive]
        );
        // Counters alone say no event but that something was reported.
        assert_eq!(events(CAN_ERR_CNT, [0, 0, 0, 0, 0, 0, 1, 1]), [Other]);
    }
}
