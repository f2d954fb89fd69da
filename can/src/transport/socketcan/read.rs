//! One receive of a classical frame with its control messages: the kernel's timestamp
//! (`SO_TIMESTAMPNS`) and its count of frames dropped at the socket (`SO_RXQ_OVFL`), which
//! socketcan's reader does not hand out.

use std::io;

/// The kernel's count of frames dropped at a socket (`SO_RXQ_OVFL`: a u32 that wraps, sent
/// with a frame whenever it is not zero), followed across wraps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct DropCount {
    last: u32,
    pub(super) total: u64,
}

impl DropCount {
    /// The kernel's count as a frame's control message carried it.
    pub(super) fn saw(&mut self, kernel: u32) {
        self.total += u64::from(kernel.wrapping_sub(self.last));
        self.last = kernel;
    }
}

/// Control-message buffer of one receive: room for `SO_TIMESTAMPNS` (a timespec) and
/// `SO_RXQ_OVFL` (a u32), and more; aligned as `cmsghdr` must be.
#[repr(C, align(8))]
struct Control([u8; 128]);

/// What one `recvmsg` gave: the frame, its kernel timestamp, the socket's drop count.
pub(super) struct RawRead {
    pub(super) frame: libc::can_frame,
    pub(super) stamp: Option<libc::timespec>,
    pub(super) drops: Option<u32>,
}

/// One `recvmsg` of a classical frame on `fd` with its control messages. Real-time safe
/// (stack buffers only).
pub(super) fn read_raw(fd: i32) -> io::Result<RawRead> {
    // SAFETY: can_frame is plain old data; all zeroes is a valid value.
    let mut frame: libc::can_frame = unsafe { std::mem::zeroed() };
    let mut control = Control([0; 128]);
    let mut iov = libc::iovec {
        iov_base: (&mut frame as *mut libc::can_frame).cast(),
        iov_len: std::mem::size_of::<libc::can_frame>(),
    };
    // SAFETY: msghdr is plain old data; the pointers set below outlive the call.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.0.as_mut_ptr().cast();
    msg.msg_controllen = control.0.len() as _;
    // SAFETY: `msg` describes one writable iovec of the frame's size and a writable
    // control buffer, both alive for the call.
    let n = unsafe { libc::recvmsg(fd, &mut msg, 0) };
    if n < 0 {
        return Err(io::Error::last_os_error());
    }
    if n as usize != std::mem::size_of::<libc::can_frame>() {
        // No classical frame (and no message: an error here allocates nothing).
        return Err(io::ErrorKind::InvalidData.into());
    }
    let mut read = RawRead {
        frame,
        stamp: None,
        drops: None,
    };
    // SAFETY: the CMSG_* macros walk the control buffer the kernel filled, within
    // msg_controllen; each payload is read unaligned and only when its length covers it.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            let len = (*c).cmsg_len as usize;
            let data = libc::CMSG_DATA(c);
            match ((*c).cmsg_level, (*c).cmsg_type) {
                (libc::SOL_SOCKET, libc::SO_TIMESTAMPNS)
                    if len
                        >= libc::CMSG_LEN(std::mem::size_of::<libc::timespec>() as u32)
                            as usize =>
                {
                    read.stamp = Some(std::ptr::read_unaligned(data.cast()));
                }
                (libc::SOL_SOCKET, libc::SO_RXQ_OVFL)
                    if len >= libc::CMSG_LEN(std::mem::size_of::<u32>() as u32) as usize =>
                {
                    read.drops = Some(std::ptr::read_unaligned(data.cast()));
                }
                _ => {}
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    Ok(read)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kernels_drop_count_is_followed_across_its_wrap() {
        let mut d = DropCount::default();
        for (kernel, total) in [
            (3, 3),
            (3, 3),
            (10, 10),
            (u32::MAX - 1, u32::MAX as u64 - 1),
        ] {
            d.saw(kernel);
            assert_eq!(d.total, total, "after {kernel}");
        }
        d.saw(5); // across the wrap: u32::MAX − 1 → u32::MAX → 0 → … → 5, 7 more
        assert_eq!(d.total, u32::MAX as u64 - 1 + 7);
    }
}
