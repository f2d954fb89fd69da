//! The CiA 402 master's start-up, before any cyclic exchange (every step with a timeout):
//! NMT reset communication, the four boot-up messages, over SDO the mode (0x6060 = 10,
//! cyclic synchronous torque, until 0x6061 shows it), the shared RPDO (0x1400/0x1600:
//! COB-ID [`SHARED_RPDO`], each drive its own int16 slot of 0x6071, the other three
//! dummy-mapped; transmission type 1; event timer as the command watchdog), the TPDO
//! (0x1800/0x1A00: statusword and position actual on every SYNC), the producer heartbeat
//! 0x1017 and the interpolation period 0x60C2 = 1 ms, each written value read back; the
//! motor rated torque 0x6076 and the encoder resolution 0x608F read; a fault from before
//! reset; NMT start. The SDO client takes only the answer to its own request.

use std::time::{Duration, Instant};

use quartet_can::transport::{Bus, Received};
use quartet_can::CanFrame;

mod eds_check;
pub use eds_check::eds_shortfalls;

use crate::ds402;
use crate::nmt::{self, Command as NmtCommand};
use crate::sdo::{self, AbortCode, Address, Request, Response, Value};

/// COB-ID of the RPDO all four drives share.
pub const SHARED_RPDO: u16 = 0x200;
/// COB-ID of SYNC (CiA 301's default).
pub const SYNC: u16 = 0x080;

/// Four node ids (drives u1..u4), each 1..=127, all different; or what is wrong.
pub fn check_node_ids(ids: &[u8]) -> Result<[u8; 4], String> {
    let ids: [u8; 4] = ids
        .try_into()
        .map_err(|_| format!("four node ids (drives u1..u4), got {}", ids.len()))?;
    for (i, id) in ids.iter().enumerate() {
        if !(1..=127).contains(id) {
            return Err(format!("node id {id} of drive {}: must be 1..=127", i + 1));
        }
        if ids[..i].contains(id) {
            return Err(format!("node id {id} given twice"));
        }
    }
    Ok(ids)
}

/// What the start-up needs to know.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StartupConfig {
    /// Node ids of drives u1..u4.
    pub node_ids: [u8; 4],
    /// RPDO event timer: a drive without a new RPDO for this long stops (ms).
    pub event_timer_ms: u16,
    /// Producer heartbeat (ms).
    pub heartbeat_ms: u16,
    /// Longest wait for one SDO answer.
    pub sdo_timeout: Duration,
    /// Longest wait for every boot-up message after the reset.
    pub boot_timeout: Duration,
    /// Encoder counts per motor revolution the robot description says (4 × lines): a drive
    /// whose position encoder resolution 0x608F says otherwise is refused, since the
    /// controller would read its position wrongly by their ratio.
    pub counts_per_motor_rev: u32,
}

/// What the drives told at start-up (recorded with the run).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DriveInfo {
    /// 0x1000 device type.
    pub device_type: u32,
    /// 0x1018:01..04 vendor id, product code, revision, serial number.
    pub identity: [u32; 4],
    /// 0x6076 motor rated torque (mN m).
    pub rated_torque_mnm: u32,
    /// 0x608F:01/02 position encoder resolution: encoder increments per motor revolutions
    /// (0, 0: the drive has no 0x608F, its resolution was not checked).
    pub encoder_resolution: (u32, u32),
}

/// Why the start-up failed: the one line the operator reads.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StartupError {
    /// A drive sent no boot-up message.
    #[error("drive u{drive} (node {node}) sent no boot-up message within {ms} ms after NMT reset communication: is it powered, on the bus, at 1 Mbit/s, with that node id?")]
    NoBootUp {
        /// Drive 1..4.
        drive: u8,
        /// Its node id.
        node: u8,
        /// The wait (ms).
        ms: u128,
    },
    /// An SDO was aborted.
    #[error("drive u{drive} (node {node}) aborted the SDO {what} of {at}: {code}")]
    Abort {
        /// Drive 1..4.
        drive: u8,
        /// Its node id.
        node: u8,
        /// "write" or "read".
        what: &'static str,
        /// The object.
        at: Address,
        /// Why.
        code: AbortCode,
    },
    /// No SDO answer.
    #[error("drive u{drive} (node {node}) did not answer the SDO {what} of {at} within {ms} ms{}", stray_note(*stray))]
    Timeout {
        /// Drive 1..4.
        drive: u8,
        /// Its node id.
        node: u8,
        /// "write" or "read".
        what: &'static str,
        /// The object.
        at: Address,
        /// The wait (ms).
        ms: u128,
        /// Frames on its response identifier that answered no request of ours, ignored.
        stray: u32,
    },
    /// A value read back is not the one written.
    #[error("drive u{drive} (node {node}): {at} reads back {got:#x} after writing {wrote:#x}")]
    ReadBack {
        /// Drive 1..4.
        drive: u8,
        /// Its node id.
        node: u8,
        /// The object.
        at: Address,
        /// Written.
        wrote: u32,
        /// Read.
        got: u32,
    },
    /// Not a CiA 402 drive, or no CST.
    #[error("drive u{drive} (node {node}): {why}")]
    Unsuitable {
        /// Drive 1..4.
        drive: u8,
        /// Its node id.
        node: u8,
        /// What is missing.
        why: String,
    },
    /// The bus failed.
    #[error("the CAN bus: {0}")]
    Bus(String),
    /// A drive is in Fault at start-up, and a fault reset does not clear it.
    #[error("drive u{drive} (node {node}) is in Fault at start-up and stays there after a fault reset (statusword {status:#06x}): {}", fault_note(*code))]
    Fault {
        /// Drive 1..4.
        drive: u8,
        /// Its node id.
        node: u8,
        /// Its statusword (0x6041).
        status: u16,
        /// Its error code (0x603F), when it has one.
        code: Option<u16>,
    },
}

/// What a drive's error code (0x603F) says.
fn fault_note(code: Option<u16>) -> String {
    match code {
        Some(c) => format!(
            "error code 0x603F = {c:#06x} ({}); clear its cause (a safe torque off input, a latched fault) before the start-up",
            ds402::emcy_meaning(c)
        ),
        None => "it has no error code 0x603F to say why".into(),
    }
}

/// What a timeout adds about the answers that were not this request's.
fn stray_note(stray: u32) -> String {
    match stray {
        0 => String::new(),
        n => format!(" ({n} frame(s) on its SDO response identifier answered no request of this start-up and were ignored)"),
    }
}

/// An NMT command to every node.
fn nmt_all(bus: &mut dyn Bus, cmd: NmtCommand) -> Result<(), StartupError> {
    bus.send(&nmt::command_frame(cmd, 0))
        .map_err(|e| StartupError::Bus(e.to_string()))
}

fn send(bus: &mut dyn Bus, id: u16, data: &[u8]) -> Result<(), StartupError> {
    let f = CanFrame::new(id as u32, data).expect("a classical frame");
    bus.send(&f).map_err(|e| StartupError::Bus(e.to_string()))
}

/// One expedited SDO exchange with node `node` (drive `drive`), within `timeout`: only the
/// answer to this request counts ([`Response::answers`]: specifier, index, sub-index); any
/// other frame on the node's response identifier (a late answer to an earlier request, a
/// foreign client's) is counted in `stray` and ignored.
fn sdo_exchange(
    bus: &mut dyn Bus,
    drive: u8,
    node: u8,
    req: Request,
    timeout: Duration,
    stray: &mut u32,
) -> Result<Response, StartupError> {
    let (what, at) = match req {
        Request::Download { at, .. } => ("write", at),
        Request::Upload { at } | Request::Abort { at, .. } => ("read", at),
    };
    send(bus, sdo::REQUEST_BASE + node as u16, &req.encode())?;
    let t0 = Instant::now();
    let answer = sdo::RESPONSE_BASE + node as u16;
    loop {
        let left = timeout.saturating_sub(t0.elapsed());
        if left.is_zero() {
            return Err(StartupError::Timeout {
                drive,
                node,
                what,
                at,
                ms: timeout.as_millis(),
                stray: *stray,
            });
        }
        match bus.recv(left) {
            Ok(Some(Received::Frame(rx))) if rx.frame.std_id() == Some(answer) => {
                let data = rx.frame.data();
                match Response::decode(data) {
                    Ok(r) if !r.answers(&req) => *stray += 1,
                    Ok(Response::Abort { code, .. }) => {
                        return Err(StartupError::Abort {
                            drive,
                            node,
                            what,
                            at,
                            code,
                        })
                    }
                    Ok(r) => return Ok(r),
                    // A frame this client cannot read at this request's address (a
                    // segmented upload of a value over 4 bytes) is an unsuitable answer;
                    // at another address, someone else's.
                    Err(e)
                        if <&[u8; 8]>::try_from(data).is_ok_and(|d| sdo::Address::of(d) == at) =>
                    {
                        return Err(StartupError::Unsuitable {
                            drive,
                            node,
                            why: format!("{e} (answer to {what} of {at})"),
                        })
                    }
                    Err(_) => *stray += 1,
                }
            }
            Ok(_) => {}
            Err(e) => return Err(StartupError::Bus(e.to_string())),
        }
    }
}

/// An expedited SDO client for one drive (the start-up's): each request waits for its own
/// answer within the timeout, and every refusal names drive, node, object and abort code.
pub struct SdoClient<'a> {
    bus: &'a mut dyn Bus,
    drive: u8,
    node: u8,
    timeout: Duration,
    /// Frames on the node's response identifier that answered no request of ours.
    stray: u32,
}

impl<'a> SdoClient<'a> {
    /// A client of node `node` (drive u`drive`, for the messages) on `bus`.
    pub fn new(bus: &'a mut dyn Bus, drive: u8, node: u8, timeout: Duration) -> Self {
        SdoClient {
            bus,
            drive,
            node,
            timeout,
            stray: 0,
        }
    }

    /// Frames on the node's response identifier so far that answered no request of ours.
    pub fn stray(&self) -> u32 {
        self.stray
    }
}

impl SdoClient<'_> {
    /// Reads the object at `index`:`sub`.
    pub fn read(&mut self, index: u16, sub: u8) -> Result<Value, StartupError> {
        let at = Address { index, sub };
        match sdo_exchange(
            self.bus,
            self.drive,
            self.node,
            Request::Upload { at },
            self.timeout,
            &mut self.stray,
        )? {
            Response::Uploaded { value, .. } => Ok(value),
            other => Err(StartupError::Unsuitable {
                drive: self.drive,
                node: self.node,
                why: format!("answered the read of {at} with {other:?}"),
            }),
        }
    }

    /// Writes `value` to the object at `index`:`sub`.
    pub fn write(&mut self, index: u16, sub: u8, value: Value) -> Result<(), StartupError> {
        let at = Address { index, sub };
        sdo_exchange(
            self.bus,
            self.drive,
            self.node,
            Request::Download { at, value },
            self.timeout,
            &mut self.stray,
        )?;
        Ok(())
    }

    /// Writes, then reads back: a drive that keeps another value is refused.
    pub fn set(&mut self, index: u16, sub: u8, value: Value) -> Result<(), StartupError> {
        self.write(index, sub, value)?;
        let got = self.read(index, sub)?;
        if got.as_u32() != value.as_u32() {
            return Err(StartupError::ReadBack {
                drive: self.drive,
                node: self.node,
                at: Address { index, sub },
                wrote: value.as_u32(),
                got: got.as_u32(),
            });
        }
        Ok(())
    }
}

/// Boots and configures the four drives; on success they are NMT operational in Switch on
/// disabled, and what they reported is returned. On failure nothing is left enabled: every
/// drive is sent to pre-operational.
pub fn startup(bus: &mut dyn Bus, cfg: &StartupConfig) -> Result<[DriveInfo; 4], StartupError> {
    let r = startup_inner(bus, cfg);
    if r.is_err() {
        let _ = nmt_all(bus, NmtCommand::EnterPreOperational);
    }
    r
}

fn startup_inner(bus: &mut dyn Bus, cfg: &StartupConfig) -> Result<[DriveInfo; 4], StartupError> {
    wait_for_boot_ups(bus, cfg)?;
    let mut info = [DriveInfo::default(); 4];
    for (i, &node) in cfg.node_ids.iter().enumerate() {
        let mut c = SdoClient::new(&mut *bus, i as u8 + 1, node, cfg.sdo_timeout);
        info[i] = c.configure(i, cfg)?;
    }
    nmt_all(bus, NmtCommand::Start)?;
    Ok(info)
}

/// NMT reset communication, then every drive's boot-up message within the boot timeout.
fn wait_for_boot_ups(bus: &mut dyn Bus, cfg: &StartupConfig) -> Result<(), StartupError> {
    nmt_all(bus, NmtCommand::ResetCommunication)?;
    let t0 = Instant::now();
    let mut booted = [false; 4];
    while !booted.iter().all(|b| *b) {
        let left = cfg.boot_timeout.saturating_sub(t0.elapsed());
        if left.is_zero() {
            let i = booted.iter().position(|b| !b).expect("one missing");
            return Err(StartupError::NoBootUp {
                drive: i as u8 + 1,
                node: cfg.node_ids[i],
                ms: cfg.boot_timeout.as_millis(),
            });
        }
        match bus.recv(left) {
            Ok(Some(Received::Frame(rx))) => {
                let boot_up = rx
                    .frame
                    .std_id()
                    .and_then(|id| nmt::heartbeat_of(id, rx.frame.data()))
                    .filter(|(_, state)| *state == nmt::State::BootUp);
                if let Some((node, _)) = boot_up {
                    if let Some(i) = cfg.node_ids.iter().position(|n| *n == node) {
                        booted[i] = true;
                    }
                }
            }
            Ok(_) => {}
            Err(e) => return Err(StartupError::Bus(e.to_string())),
        }
    }
    Ok(())
}

impl SdoClient<'_> {
    /// Drive `i` (0..4) from its device type to its PDOs, heartbeat and interpolation
    /// period, then a fault from before cleared; what it reported.
    fn configure(&mut self, i: usize, cfg: &StartupConfig) -> Result<DriveInfo, StartupError> {
        let device_type = self.read(0x1000, 0)?.as_u32();
        if device_type & 0xFFFF != 402 {
            return Err(self.unsuitable(format!(
                "device type 0x1000 = {device_type:#010x} is not a CiA 402 drive"
            )));
        }
        let mut identity = [0; 4];
        for (k, v) in identity.iter_mut().enumerate() {
            *v = self.read(0x1018, k as u8 + 1)?.as_u32();
        }
        self.select_cyclic_synchronous_torque(cfg)?;
        self.map_pdos(i, cfg)?;
        self.set(0x1017, 0, Value::u16(cfg.heartbeat_ms))?;
        self.set(0x60C2, 1, Value::u8(1))?;
        self.set(0x60C2, 2, Value::i8(-3))?;
        let rated = self.read(0x6076, 0)?.as_u32();
        if rated == 0 {
            return Err(self.unsuitable(
                "motor rated torque 0x6076 is 0: target torques would be meaningless".into(),
            ));
        }
        let resolution = self.encoder_resolution(cfg)?;
        self.clear_fault(cfg)?;
        Ok(DriveInfo {
            device_type,
            identity,
            rated_torque_mnm: rated,
            encoder_resolution: resolution,
        })
    }

    /// The start-up refusal of this drive, saying why.
    fn unsuitable(&self, why: String) -> StartupError {
        StartupError::Unsuitable {
            drive: self.drive,
            node: self.node,
            why,
        }
    }

    /// 0x6060 = 10 (cyclic synchronous torque), then 0x6061 until it shows the mode: the
    /// mode it runs in, not the one asked for (CiA 402 6.2.2: 0x6061 follows 0x6060 once the
    /// drive has switched; canopen's BaseNode402 waits for it too).
    fn select_cyclic_synchronous_torque(
        &mut self,
        cfg: &StartupConfig,
    ) -> Result<(), StartupError> {
        if let Err(e) = self.write(0x6060, 0, Value::i8(10)) {
            return Err(match e {
                StartupError::Abort { code, .. } => self.unsuitable(format!(
                    "refuses cyclic synchronous torque (0x6060 = 10): {code}"
                )),
                e => e,
            });
        }
        self.set(0x6060, 0, Value::i8(10))?;
        let t_mode = Instant::now();
        loop {
            let shown = self.read(0x6061, 0)?.as_i32() as i8;
            if shown == 10 {
                return Ok(());
            }
            if t_mode.elapsed() >= cfg.sdo_timeout {
                return Err(self.unsuitable(format!(
                    "modes of operation display 0x6061 = {shown} ({}) {} ms after 0x6060 = 10 was written: it does not run in cyclic synchronous torque",
                    ds402::mode_name(shown),
                    cfg.sdo_timeout.as_millis()
                )));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Drive `i`'s slot of the shared RPDO (disable, unmap, map, enable; the event timer its
    /// deadline) and its TPDO: statusword and position actual on every SYNC.
    fn map_pdos(&mut self, i: usize, cfg: &StartupConfig) -> Result<(), StartupError> {
        self.write(0x1400, 1, Value::u32(0x8000_0000 | SHARED_RPDO as u32))?;
        self.set(0x1600, 0, Value::u8(0))?;
        for k in 0..4 {
            let e = if k == i { 0x6071_0010 } else { 0x0003_0010 };
            self.set(0x1600, k as u8 + 1, Value::u32(e))?;
        }
        self.set(0x1600, 0, Value::u8(4))?;
        self.set(0x1400, 2, Value::u8(1))?;
        self.set(0x1400, 5, Value::u16(cfg.event_timer_ms))?;
        self.set(0x1400, 1, Value::u32(SHARED_RPDO as u32))?;
        let tpdo = 0x180 + self.node as u32;
        self.write(0x1800, 1, Value::u32(0x8000_0000 | tpdo))?;
        self.set(0x1A00, 0, Value::u8(0))?;
        self.set(0x1A00, 1, Value::u32(0x6041_0010))?;
        self.set(0x1A00, 2, Value::u32(0x6064_0020))?;
        self.set(0x1A00, 0, Value::u8(2))?;
        self.set(0x1800, 2, Value::u8(1))?;
        self.set(0x1800, 1, Value::u32(tpdo))
    }

    /// 0x608F (increments, motor revolutions), (0, 0) where the drive has no such object;
    /// refused where it disagrees with the robot description's counts per revolution.
    fn encoder_resolution(&mut self, cfg: &StartupConfig) -> Result<(u32, u32), StartupError> {
        let resolution = match (self.read(0x608F, 1), self.read(0x608F, 2)) {
            (Ok(inc), Ok(revs)) => (inc.as_u32(), revs.as_u32()),
            (Err(StartupError::Abort { code, .. }), _)
            | (_, Err(StartupError::Abort { code, .. }))
                if code == AbortCode::NO_OBJECT || code == AbortCode::NO_SUB =>
            {
                (0, 0)
            }
            (Err(e), _) | (_, Err(e)) => return Err(e),
        };
        let want = cfg.counts_per_motor_rev as u64;
        if resolution != (0, 0) && resolution.0 as u64 != want * resolution.1 as u64 {
            return Err(self.unsuitable(format!(
                "position encoder resolution 0x608F is {} increments per {} motor revolution(s); the robot description has {want} counts per revolution (4 × drives.encoder_lines)",
                resolution.0, resolution.1
            )));
        }
        Ok(resolution)
    }

    /// A drive in Fault now: a fault latched before (a dead master's RPDO timeout) is
    /// cleared by a fault reset (a rising edge of controlword bit 7); one whose cause is
    /// still there (its safe torque off input low) stays in Fault and is named with its
    /// error code, not left to the enable timeout.
    fn clear_fault(&mut self, cfg: &StartupConfig) -> Result<(), StartupError> {
        let mut status = self.read(0x6041, 0)?.as_u32() as u16;
        let in_fault = |s: u16| ds402::State::from_statusword(s) == Some(ds402::State::Fault);
        if in_fault(status) {
            self.write(0x6040, 0, Value::u16(0x0000))?;
            self.write(0x6040, 0, Value::u16(0x0080))?;
            let t_reset = Instant::now();
            while in_fault(status) && t_reset.elapsed() < cfg.sdo_timeout {
                std::thread::sleep(Duration::from_millis(10));
                status = self.read(0x6041, 0)?.as_u32() as u16;
            }
        }
        if !in_fault(status) {
            return Ok(());
        }
        let code = match self.read(0x603F, 0) {
            Ok(v) => Some(v.as_u32() as u16),
            Err(StartupError::Abort { .. }) => None,
            Err(e) => return Err(e),
        };
        Err(StartupError::Fault {
            drive: self.drive,
            node: self.node,
            status,
            code,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quartet_can::transport::embedded::{EmbeddedBus, EmbeddedNode};

    #[test]
    fn an_sdo_answer_counts_only_for_its_own_request() {
        // Issue 30: any frame on 0x580 + id was taken as the answer, a late one to an
        // earlier request or a foreign client's included.
        let bus = EmbeddedBus::new(1 << 8);
        let (mut me, mut node) = (bus.node("daemon"), bus.node("drive"));
        let at = Address {
            index: 0x1000,
            sub: 0,
        };
        let queue = |node: &mut EmbeddedNode, r: Response| {
            let f = CanFrame::new(sdo::RESPONSE_BASE as u32 + 5, &r.encode()).unwrap();
            node.send(&f).unwrap();
        };
        // Waiting already: a late answer to a write, the answer to another object's read,
        // then this read's own.
        queue(&mut node, Response::Downloaded { at });
        queue(
            &mut node,
            Response::Uploaded {
                at: Address {
                    index: 0x1018,
                    sub: 1,
                },
                value: Value::u32(0xBAD),
            },
        );
        queue(
            &mut node,
            Response::Uploaded {
                at,
                value: Value::u32(0x2_0192),
            },
        );
        let mut stray = 0;
        let r = sdo_exchange(
            &mut me,
            1,
            5,
            Request::Upload { at },
            Duration::from_secs(1),
            &mut stray,
        )
        .unwrap();
        assert_eq!(
            r,
            Response::Uploaded {
                at,
                value: Value::u32(0x2_0192)
            }
        );
        assert_eq!(stray, 2);
        // Only strays: the timeout says so.
        queue(&mut node, Response::Downloaded { at });
        let e = sdo_exchange(
            &mut me,
            1,
            5,
            Request::Upload { at },
            Duration::from_millis(50),
            &mut stray,
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "drive u1 (node 5) did not answer the SDO read of 0x1000:00 within 50 ms (3 frame(s) on its SDO response identifier answered no request of this start-up and were ignored)"
        );
    }
}
