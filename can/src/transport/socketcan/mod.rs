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

pub mod bcm;
mod error_frame;
mod read;

use self::bcm::CyclicTx;
use self::error_frame::{events_of, MAX_EVENTS};
use self::read::{read_raw, DropCount};
use quartet_rt::clock::{clock_ns, monotonic_ns};

use super::{
    Bus, BusEvent, CyclicError, Filter, Received, RxFrame, Timestamp, TimestampSource,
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
    #[error("cannot open CAN interface {iface}: {cause}")]
    Os {
        /// The name asked for.
        iface: String,
        /// The OS error (in the message, not a `source`: said once).
        cause: io::Error,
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
    /// The interface's index.
    index: u32,
    /// The frame the kernel sends on its clock ([`Bus::start_cyclic`]), if any.
    cyclic: Option<CyclicTx>,
}

/// The bus events of one error frame, in the kernel's class-bit order, each once.
#[derive(Clone, Copy, Debug, Default)]
struct Events {
    list: [Option<(BusEvent, Timestamp)>; MAX_EVENTS],
    next: usize,
}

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
        let os = |cause| OpenError::Os {
            iface: iface.to_string(),
            cause,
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
            index,
            cyclic: None,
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
                    let frame = frame_of(&raw.frame);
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

    fn start_cyclic(&mut self, frame: &CanFrame, period: Duration) -> Result<(), CyclicError> {
        self.cyclic = None; // one at a time: the old job ends before the new one starts
        match CyclicTx::start(self.index, frame, period) {
            Ok(tx) => {
                self.cyclic = Some(tx);
                Ok(())
            }
            Err(cause) if cause.raw_os_error() == Some(libc::EPROTONOSUPPORT) => {
                Err(CyclicError::NoBroadcastManager { cause })
            }
            Err(cause) => Err(CyclicError::Refused {
                bus: self.iface.clone(),
                cause,
            }),
        }
    }

    fn stop_cyclic(&mut self) {
        self.cyclic = None;
    }
}

/// Our frame of a kernel's classical data or remote frame (the caller took error frames):
/// the identifier without its flag bits, at most 8 bytes as the kernel's length says.
fn frame_of(f: &libc::can_frame) -> Result<CanFrame, crate::FrameError> {
    let extended = f.can_id & libc::CAN_EFF_FLAG != 0;
    let id = f.can_id
        & if extended {
            libc::CAN_EFF_MASK
        } else {
            libc::CAN_SFF_MASK
        };
    let len = f.can_dlc.min(8);
    if f.can_id & libc::CAN_RTR_FLAG != 0 {
        CanFrame::new_remote(id, extended, len)
    } else if extended {
        CanFrame::new_extended(id, &f.data[..len as usize])
    } else {
        CanFrame::new(id, &f.data[..len as usize])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_frames_become_ours_without_their_flag_bits() {
        let raw = |can_id: u32, dlc: u8| {
            // SAFETY: can_frame is plain old data.
            let mut f: libc::can_frame = unsafe { std::mem::zeroed() };
            f.can_id = can_id;
            f.can_dlc = dlc;
            f.data = [1, 2, 3, 4, 5, 6, 7, 8];
            f
        };
        let eff = libc::CAN_EFF_FLAG;
        let rtr = libc::CAN_RTR_FLAG;
        assert_eq!(
            frame_of(&raw(0x181, 6)),
            CanFrame::new(0x181, &[1, 2, 3, 4, 5, 6])
        );
        assert_eq!(frame_of(&raw(0x181, 0)), CanFrame::new(0x181, &[]));
        assert_eq!(
            frame_of(&raw(eff | 0x1ABC_DEF0, 1)),
            CanFrame::new_extended(0x1ABC_DEF0, &[1])
        );
        assert_eq!(
            frame_of(&raw(rtr | 0x182, 6)),
            CanFrame::new_remote(0x182, false, 6)
        );
        assert_eq!(
            frame_of(&raw(eff | rtr | 0x1ABC_DEF0, 2)),
            CanFrame::new_remote(0x1ABC_DEF0, true, 2)
        );
        // A length beyond 8 (the DLC codes 9..15 of classical CAN) is 8 bytes.
        assert_eq!(
            frame_of(&raw(0x100, 15)),
            CanFrame::new(0x100, &[1, 2, 3, 4, 5, 6, 7, 8])
        );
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
