//! SocketCAN transport (`vcan0` in tests, `can0` in the field) on the `socketcan` crate:
//! classical frames, non-blocking and timeout reads, kernel receive timestamps, receive
//! filters, error frames reported as [`BusEvent`]s, and the frames the kernel dropped
//! because the socket's receive queue was full (`SO_RXQ_OVFL`, [`Bus::rx_dropped`]).

use std::ffi::CString;
use std::io;
use std::os::fd::AsRawFd;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use socketcan::{
    CanFilter, CanFrame as SockFrame, CanSocket, EmbeddedFrame, ExtendedId, Id, Socket,
    SocketOptions, StandardId,
};

use super::{
    clock_ns, monotonic_ns, Bus, BusEvent, Filter, Received, RxFrame, Timestamp, TimestampSource,
    TransportError,
};
use crate::frame::CanFrame;

/// Why a SocketCAN interface could not be opened: each says what to do.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The kernel has no AF_CAN.
    #[error(
        "this kernel has no SocketCAN support (AF_CAN): socket(AF_CAN) failed with \"{0}\"; \
         load the modules (modprobe can can_raw vcan) or use a kernel built with CONFIG_CAN \
         (the test suite runs the vcan tests inside a VM on such machines)"
    )]
    NoCanSupport(io::Error),
    /// No interface of that name.
    #[error(
        "interface {iface} does not exist; create it with: \
         ip link add dev {iface} type vcan && ip link set up {iface} \
         (for real hardware: ip link set {iface} type can bitrate 1000000 && ip link set up {iface})"
    )]
    NoSuchInterface {
        /// The name asked for.
        iface: String,
    },
    /// The interface exists but is down.
    #[error("interface {iface} is down; bring it up with: ip link set up {iface}")]
    InterfaceDown {
        /// The name asked for.
        iface: String,
    },
    /// Anything else the OS refused.
    #[error("cannot open CAN interface {iface}: {source}")]
    Os {
        /// The name asked for.
        iface: String,
        /// The OS error.
        source: io::Error,
    },
}

/// A raw CAN socket bound to one interface.
pub struct SocketCanBus {
    sock: CanSocket,
    iface: String,
    /// The causes of the last error frame not yet handed out: one frame can carry several
    /// (controller warning and error counters, say), each becomes an event of its own.
    pending: Events,
    /// Frames the kernel dropped for a full receive queue, as the last frame read said.
    dropped: DropCount,
}

/// The kernel's count of frames dropped at a socket (`SO_RXQ_OVFL`: a u32 that wraps, sent
/// with a frame whenever it is not zero), followed across wraps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct DropCount {
    last: u32,
    total: u64,
}

impl DropCount {
    /// The kernel's count as a frame's control message carried it.
    fn saw(&mut self, kernel: u32) {
        self.total += u64::from(kernel.wrapping_sub(self.last));
        self.last = kernel;
    }
}

/// Control-message buffer of one receive: room for `SO_TIMESTAMPNS` (a timespec) and
/// `SO_RXQ_OVFL` (a u32), and more; aligned as `cmsghdr` must be.
#[repr(C, align(8))]
struct Control([u8; 128]);

/// What one `recvmsg` gave: the frame, its kernel timestamp, the socket's drop count.
struct RawRead {
    frame: libc::can_frame,
    stamp: Option<libc::timespec>,
    drops: Option<u32>,
}

/// One `recvmsg` of a classical frame on `fd` with its control messages. Real-time safe
/// (stack buffers only).
fn read_raw(fd: i32) -> io::Result<RawRead> {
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

/// The bus events of one error frame, in the kernel's class-bit order, each once.
#[derive(Clone, Copy, Debug, Default)]
struct Events {
    list: [Option<(BusEvent, Timestamp)>; MAX_EVENTS],
    next: usize,
}

/// At most one of each kind an error frame can say.
const MAX_EVENTS: usize = 12;

impl Events {
    fn pop(&mut self) -> Option<(BusEvent, Timestamp)> {
        let e = self.list.get(self.next).copied().flatten()?;
        self.next += 1;
        Some(e)
    }
}

/// Is AF_CAN available in this kernel?
pub fn kernel_has_can() -> Result<(), OpenError> {
    // SAFETY: plain socket(2) call; the descriptor is closed right away.
    let fd = unsafe {
        libc::socket(
            libc::AF_CAN,
            libc::SOCK_RAW | libc::SOCK_CLOEXEC,
            libc::CAN_RAW,
        )
    };
    if fd < 0 {
        return Err(OpenError::NoCanSupport(io::Error::last_os_error()));
    }
    // SAFETY: `fd` is a descriptor we own and do not use afterwards.
    unsafe { libc::close(fd) };
    Ok(())
}

fn interface_flags(fd: i32, iface: &str) -> Option<libc::c_short> {
    let mut req: libc::ifreq = unsafe {
        // SAFETY: ifreq is plain old data; all-zero is a valid value.
        std::mem::zeroed()
    };
    let name = iface.as_bytes();
    if name.len() >= req.ifr_name.len() {
        return None;
    }
    for (d, s) in req.ifr_name.iter_mut().zip(name) {
        *d = *s as libc::c_char;
    }
    // SAFETY: `req` is a valid ifreq with a NUL-terminated name; SIOCGIFFLAGS writes only
    // the flags member of the union.
    let r = unsafe { libc::ioctl(fd, libc::SIOCGIFFLAGS, &mut req) };
    if r != 0 {
        return None;
    }
    // SAFETY: after a successful SIOCGIFFLAGS the union holds ifru_flags.
    Some(unsafe { req.ifr_ifru.ifru_flags })
}

/// What a field engineer checks of a CAN interface before a run (`quartet doctor
/// --iface`), read over rtnetlink like `ip -details -statistics link show`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InterfaceFacts {
    /// Administratively up.
    pub up: bool,
    /// The MTU (16: classical CAN, 72: CAN FD).
    pub mtu: Option<u32>,
    /// Controller state (`error-active`, `error-warning`, `error-passive`, `bus-off`,
    /// `stopped`, `sleeping`); none for a virtual interface.
    pub state: Option<&'static str>,
    /// Nominal bit rate (bit/s); none for a virtual interface.
    pub bitrate: Option<u32>,
    /// Automatic restart after bus-off (ms; 0 = off).
    pub restart_ms: Option<u32>,
    /// Transmit and receive error counters.
    pub error_counters: Option<(u16, u16)>,
    /// The transmit queue length (frames).
    pub txqueuelen: Option<u32>,
}

/// Reads what the kernel knows of `iface`. Fails, naming it, when there is no such
/// interface.
pub fn interface_facts(iface: &str) -> Result<InterfaceFacts, String> {
    use socketcan::nl::CanState;
    let ifc = socketcan::CanInterface::open(iface)
        .map_err(|e| format!("interface {iface}: {e} (ip link show {iface})"))?;
    let d = ifc
        .details()
        .map_err(|e| format!("interface {iface}: cannot read its details: {e}"))?;
    let state = ifc.state().ok().flatten().map(|s| match s {
        CanState::ErrorActive => "error-active",
        CanState::ErrorWarning => "error-warning",
        CanState::ErrorPassive => "error-passive",
        CanState::BusOff => "bus-off",
        CanState::Stopped => "stopped",
        CanState::Sleeping => "sleeping",
    });
    let txqueuelen = std::fs::read_to_string(format!("/sys/class/net/{iface}/tx_queue_len"))
        .ok()
        .and_then(|t| t.trim().parse().ok());
    Ok(InterfaceFacts {
        up: d.is_up,
        mtu: d.mtu.map(|m| m as u32),
        state,
        bitrate: ifc.bit_rate().ok().flatten(),
        restart_ms: ifc.restart_ms().ok().flatten(),
        error_counters: ifc
            .berr_counter()
            .ok()
            .flatten()
            .map(|c| (c.txerr, c.rxerr)),
        txqueuelen,
    })
}

impl SocketCanBus {
    /// Opens `iface` non-blocking, with kernel receive timestamps and every error class
    /// reported. Fails with a message that says what to do when the kernel has no
    /// SocketCAN, the interface is missing or down.
    pub fn open(iface: &str) -> Result<Self, OpenError> {
        kernel_has_can()?;
        let cname = CString::new(iface).map_err(|_| OpenError::NoSuchInterface {
            iface: iface.to_string(),
        })?;
        // SAFETY: `cname` is a valid NUL-terminated string for the call.
        let index = unsafe { libc::if_nametoindex(cname.as_ptr()) };
        if index == 0 {
            return Err(OpenError::NoSuchInterface {
                iface: iface.to_string(),
            });
        }
        let os = |source| OpenError::Os {
            iface: iface.to_string(),
            source,
        };
        let sock = CanSocket::open_iface(index).map_err(os)?;
        if let Some(flags) = interface_flags(sock.as_raw_fd(), iface) {
            if flags & libc::IFF_UP as libc::c_short == 0 {
                return Err(OpenError::InterfaceDown {
                    iface: iface.to_string(),
                });
            }
        }
        sock.set_nonblocking(true).map_err(os)?;
        sock.set_recv_timestamp(true).map_err(os)?;
        sock.set_error_filter_accept_all().map_err(os)?;
        sock.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RXQ_OVFL, 1)
            .map_err(os)?;
        Ok(SocketCanBus {
            pending: Events::default(),
            sock,
            iface: iface.to_string(),
            dropped: DropCount::default(),
        })
    }

    fn wait_readable(&self, timeout: Duration) -> Result<bool, TransportError> {
        let mut pfd = libc::pollfd {
            fd: self.sock.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask.
        let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        if r < 0 {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                return Ok(false);
            }
            return Err(os_error(&e));
        }
        Ok(r > 0)
    }
}

fn os_error(e: &io::Error) -> TransportError {
    match e.raw_os_error() {
        Some(libc::ENOBUFS) | Some(libc::EAGAIN) => TransportError::TxQueueFull,
        Some(libc::ENETDOWN) => TransportError::InterfaceDown,
        Some(errno) => TransportError::Os { errno },
        None => TransportError::Os { errno: libc::EIO },
    }
}

/// Kernel stamps are CLOCK_REALTIME; move them onto CLOCK_MONOTONIC with the offset between
/// the two clocks sampled now: a monotonic reading between two realtime ones, read again
/// (twice at most) while the bracket is wider than [`OFFSET_BRACKET_NS`] (a preemption
/// between the readings made the stamp that much too late: up to 7.6 ms in the VM of the
/// vcan suite, against candump's timestamps of the same frames).
fn to_monotonic(t: SystemTime) -> u64 {
    let mut best = (u64::MAX, 0, 0);
    for _ in 0..3 {
        let r1 = clock_ns(libc::CLOCK_REALTIME);
        let m = monotonic_ns();
        let r2 = clock_ns(libc::CLOCK_REALTIME);
        let width = r2.saturating_sub(r1);
        if width < best.0 {
            best = (width, r1 + width / 2, m);
        }
        if width <= OFFSET_BRACKET_NS {
            break;
        }
    }
    let (_, real_now, mono_now) = best;
    let stamp = t
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(real_now);
    mono_now.saturating_sub(real_now.saturating_sub(stamp))
}

/// How far apart the two realtime readings around a monotonic one may be for the offset
/// between the clocks to be taken (ns): a few clock reads, no preemption.
const OFFSET_BRACKET_NS: u64 = 20_000;

/// The events an error frame stands for (linux/can/error.h), in its class-bit order, each
/// once: every class bit, and every condition of the controller's bitfield (RX and TX
/// warning together are one warning). The error counters are no event; an unknown class
/// bit, an undefined controller bit or transceiver code, a controller class with no
/// condition, and a frame with nothing but counters are `Other`. Decoded here from the raw
/// frame, not by socketcan's `CanError`, whose list of causes goes to the heap beyond two
/// (a bus error with its counters and a controller state): the loop's thread reads these.
/// The same events as socketcan's decoding for every frame (a test checks it). Real-time
/// safe.
fn events_of(can_id: u32, data: &[u8; 8]) -> ([Option<BusEvent>; MAX_EVENTS], usize) {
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

impl Bus for SocketCanBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let id: Id = if frame.is_extended() {
            ExtendedId::new(frame.id())
                .expect("checked at construction")
                .into()
        } else {
            StandardId::new(frame.id() as u16)
                .expect("checked at construction")
                .into()
        };
        let f = if frame.is_remote() {
            SockFrame::new_remote(id, frame.len())
        } else {
            SockFrame::new(id, frame.data())
        }
        .expect("checked at construction");
        self.sock.write_frame(&f).map_err(|e| os_error(&e))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        if let Some((event, ts)) = self.pending.pop() {
            return Ok(Some(Received::Event(event, ts)));
        }
        let deadline = monotonic_ns().saturating_add(timeout.as_nanos() as u64);
        loop {
            match read_raw(self.sock.as_raw_fd()) {
                Ok(raw) => {
                    if let Some(kernel) = raw.drops {
                        self.dropped.saw(kernel);
                    }
                    // SO_TIMESTAMPNS is set at open: a frame without its stamp is the
                    // socket misbehaving, as socketcan's reader treats it.
                    let Some(t) = raw.stamp else {
                        return Err(TransportError::Os { errno: libc::EIO });
                    };
                    let t = UNIX_EPOCH + Duration::new(t.tv_sec as u64, t.tv_nsec as u32);
                    let ts = Timestamp {
                        monotonic_ns: to_monotonic(t),
                        source: TimestampSource::Kernel,
                    };
                    if raw.frame.can_id & libc::CAN_ERR_FLAG != 0 {
                        let (events, _) = events_of(raw.frame.can_id, &raw.frame.data);
                        self.pending = Events {
                            list: events.map(|e| e.map(|e| (e, ts))),
                            next: 0,
                        };
                        match self.pending.pop() {
                            Some((event, ts)) => return Ok(Some(Received::Event(event, ts))),
                            None => continue,
                        }
                    }
                    let frame = match SockFrame::from(raw.frame) {
                        SockFrame::Error(_) => continue, // taken above
                        SockFrame::Remote(r) => {
                            CanFrame::new_remote(raw_id(r.id()), r.is_extended(), r.dlc() as u8)
                        }
                        SockFrame::Data(d) if d.is_extended() => {
                            CanFrame::new_extended(raw_id(d.id()), d.data())
                        }
                        SockFrame::Data(d) => CanFrame::new(raw_id(d.id()), d.data()),
                    };
                    match frame {
                        Ok(frame) => {
                            return Ok(Some(Received::Frame(RxFrame {
                                frame,
                                timestamp: ts,
                            })))
                        }
                        Err(_) => continue, // cannot happen for classical frames; skip
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    let now = monotonic_ns();
                    if now >= deadline {
                        return Ok(None);
                    }
                    if !self.wait_readable(Duration::from_nanos(deadline - now))? {
                        return Ok(None);
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(os_error(&e)),
            }
        }
    }

    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), TransportError> {
        let r = if filters.is_empty() {
            self.sock.set_filter_accept_all()
        } else {
            let fs: Vec<CanFilter> = filters
                .iter()
                .map(|f| CanFilter::new(f.id, f.mask))
                .collect();
            self.sock.set_filters(&fs)
        };
        r.map_err(|e| os_error(&e))
    }

    fn name(&self) -> &str {
        &self.iface
    }

    fn rx_dropped(&self) -> u64 {
        self.dropped.total
    }
}

fn raw_id(id: Id) -> u32 {
    match id {
        Id::Standard(s) => s.as_raw() as u32,
        Id::Extended(e) => e.as_raw(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn missing_interface_or_kernel_support_is_explained() {
        // On kernels without AF_CAN (our CI hosts) the first message applies, elsewhere the
        // second: both say what to do, neither is a bare errno.
        let e = SocketCanBus::open("qtnoexist0")
            .err()
            .expect("no such interface")
            .to_string();
        if kernel_has_can().is_err() {
            assert!(
                e.starts_with("this kernel has no SocketCAN support (AF_CAN)"),
                "{e}"
            );
        } else {
            assert!(e.starts_with("interface qtnoexist0 does not exist; create it with: ip link add dev qtnoexist0 type vcan"), "{e}");
        }
    }
}
