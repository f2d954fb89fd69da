//! A frame the kernel sends on its own clock: SocketCAN's broadcast manager (`CAN_BCM`,
//! Documentation/networking/can.rst, "Broadcast Manager protocol sockets"). One `TX_SETUP`
//! with `SETTIMER | STARTTIMER`, `count = 0` and `ival2` = the period sends the frame at
//! once and then every period from an hrtimer in the kernel, whatever the process that set
//! it up does: a CANopen SYNC whose period no longer carries a user-space loop's wake-up
//! jitter (the ros_canopen maintainers' advice for SYNC producers). The kernel deletes the
//! job when its socket closes, so a process that dies (even by SIGKILL) takes its SYNC
//! with it.

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::time::Duration;

use crate::frame::CanFrame;

/// A `TX_SETUP` or `TX_DELETE` message: the header and the one frame it carries (the
/// kernel's `struct bcm_msg_head` with `frames[1]`).
#[repr(C)]
struct Message {
    head: libc::bcm_msg_head,
    frame: libc::can_frame,
}

// The layout the kernel reads (x86-64 and every 64-bit Linux): a 56-byte header, the frame
// right after it.
const _: () = assert!(std::mem::size_of::<libc::bcm_msg_head>() == 56);
const _: () = assert!(std::mem::size_of::<Message>() == 72);

/// A frame sent cyclically by the kernel until this is dropped.
pub struct CyclicTx {
    fd: OwnedFd,
    can_id: u32,
    period: Duration,
}

impl CyclicTx {
    /// Sends `frame` on the interface with index `ifindex` now and then every `period`
    /// (at least 1 µs, at most an hour), from the kernel's timer. Errors: the kernel has no
    /// broadcast manager (`EPROTONOSUPPORT`: module `can-bcm` missing), or refused the job.
    pub fn start(ifindex: u32, frame: &CanFrame, period: Duration) -> io::Result<CyclicTx> {
        if period < Duration::from_micros(1) || period > Duration::from_secs(3600) {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("a cyclic period of {period:?} is outside 1 µs..1 h"),
            ));
        }
        // SAFETY: plain socket(2); the descriptor is owned right below.
        let raw = unsafe {
            libc::socket(
                libc::AF_CAN,
                libc::SOCK_DGRAM | libc::SOCK_CLOEXEC,
                libc::CAN_BCM,
            )
        };
        if raw < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `raw` is a fresh descriptor nobody else owns.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        // SAFETY: sockaddr_can is plain old data; all-zero is valid.
        let mut addr: libc::sockaddr_can = unsafe { std::mem::zeroed() };
        addr.can_family = libc::AF_CAN as libc::sa_family_t;
        addr.can_ifindex = ifindex as libc::c_int;
        // SAFETY: `addr` is a valid sockaddr_can of the length given.
        let r = unsafe {
            libc::connect(
                fd.as_raw_fd(),
                &addr as *const libc::sockaddr_can as *const libc::sockaddr,
                std::mem::size_of::<libc::sockaddr_can>() as libc::socklen_t,
            )
        };
        if r < 0 {
            return Err(io::Error::last_os_error());
        }
        let can_id = frame.id()
            | if frame.is_extended() {
                libc::CAN_EFF_FLAG
            } else {
                0
            };
        let tx = CyclicTx { fd, can_id, period };
        let mut m = tx.message(libc::TX_SETUP);
        m.head.flags = libc::SETTIMER | libc::STARTTIMER;
        m.head.count = 0; // no first interval: ival2 from the start
        m.head.ival2 = libc::bcm_timeval {
            tv_sec: period.as_secs() as libc::c_long,
            tv_usec: period.subsec_micros() as libc::c_long,
        };
        m.head.nframes = 1;
        m.frame.can_id = can_id
            | if frame.is_remote() {
                libc::CAN_RTR_FLAG
            } else {
                0
            };
        m.frame.can_dlc = frame.len() as u8;
        m.frame.data[..frame.data().len()].copy_from_slice(frame.data());
        tx.write(&m)?;
        Ok(tx)
    }

    /// The period it was started with.
    pub fn period(&self) -> Duration {
        self.period
    }

    fn message(&self, opcode: u32) -> Message {
        // SAFETY: both structs are plain old data; all-zero is valid.
        let mut m: Message = unsafe { std::mem::zeroed() };
        m.head.opcode = opcode;
        m.head.can_id = self.can_id;
        m
    }

    fn write(&self, m: &Message) -> io::Result<()> {
        let len = if m.head.nframes == 0 {
            std::mem::size_of::<libc::bcm_msg_head>()
        } else {
            std::mem::size_of::<Message>()
        };
        // SAFETY: `m` is valid for `len` bytes (a header, and the frame when it has one).
        let n = unsafe { libc::write(self.fd.as_raw_fd(), m as *const Message as *const _, len) };
        if n < 0 {
            return Err(io::Error::last_os_error());
        }
        if n as usize != len {
            return Err(io::Error::new(
                io::ErrorKind::WriteZero,
                format!("the broadcast manager took {n} of {len} bytes"),
            ));
        }
        Ok(())
    }
}

impl Drop for CyclicTx {
    fn drop(&mut self) {
        // The close deletes the job too; the explicit delete stops it before the descriptor
        // is gone, whatever else holds it (a fork that inherited it, say).
        let _ = self.write(&self.message(libc::TX_DELETE));
    }
}
