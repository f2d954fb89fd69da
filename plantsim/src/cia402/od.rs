//! The object dictionary of an emulated CiA 402 node: one table ([`OBJECTS`]) that the SDO
//! server serves and that `plantsim/cia402.eds` is generated from ([`eds`]; a test keeps the
//! file equal to it), and the state behind it ([`Node`]).

use quartet_canopen::ds402::{sw, State};
use quartet_canopen::sdo::{AbortCode, Address, Value};
use quartet_dbc::CanFrame;

use super::Nmt;
use crate::core::PlantCore;
use crate::drive::MotorParams;

/// CANopen data types (CiA 301 table 44).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Type {
    /// INTEGER8.
    I8 = 0x0002,
    /// INTEGER16.
    I16 = 0x0003,
    /// INTEGER32.
    I32 = 0x0004,
    /// UNSIGNED8.
    U8 = 0x0005,
    /// UNSIGNED16.
    U16 = 0x0006,
    /// UNSIGNED32.
    U32 = 0x0007,
}

impl Type {
    /// Size in bytes.
    pub fn size(self) -> u8 {
        match self {
            Type::I8 | Type::U8 => 1,
            Type::I16 | Type::U16 => 2,
            Type::I32 | Type::U32 => 4,
        }
    }
}

/// Access of an entry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// Read only (changes: statusword, position).
    Ro,
    /// Read and write.
    Rw,
    /// Constant.
    Const,
}

/// PDO mapping of an entry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Map {
    /// Not mappable.
    No,
    /// Into an RPDO.
    Rx,
    /// Into a TPDO.
    Tx,
}

/// One entry of the dictionary.
#[derive(Clone, Copy, Debug)]
pub struct Entry {
    /// Index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// The object's name (for a sub-index of a record, the entry's).
    pub name: &'static str,
    /// Data type.
    pub ty: Type,
    /// Access.
    pub access: Access,
    /// PDO mapping.
    pub map: Map,
    /// Default value as the EDS writes it (may use `$NODEID`).
    pub default: &'static str,
}

const fn e(
    index: u16,
    sub: u8,
    name: &'static str,
    ty: Type,
    access: Access,
    map: Map,
    default: &'static str,
) -> Entry {
    Entry {
        index,
        sub,
        name,
        ty,
        access,
        map,
        default,
    }
}

use Access::{Const, Ro, Rw};
use Map::{No, Rx, Tx};
use Type::*;

/// Records (objects with sub-indices) and their names.
pub const RECORDS: [(u16, &str); 7] = [
    (0x1018, "Identity object"),
    (0x1400, "RPDO1 communication parameter"),
    (0x1600, "RPDO1 mapping parameter"),
    (0x1800, "TPDO1 communication parameter"),
    (0x1A00, "TPDO1 mapping parameter"),
    (0x608F, "Position encoder resolution"),
    (0x60C2, "Interpolation time period"),
];

/// Every entry of the dictionary, in index order.
pub const OBJECTS: &[Entry] = &[
    e(0x1000, 0, "Device type", U32, Const, No, "0x00020192"),
    e(0x1001, 0, "Error register", U8, Ro, No, "0"),
    e(0x1017, 0, "Producer heartbeat time", U16, Rw, No, "0"),
    e(0x1018, 0, "Highest sub-index supported", U8, Const, No, "4"),
    e(0x1018, 1, "Vendor-ID", U32, Const, No, "0x00000000"),
    e(0x1018, 2, "Product code", U32, Const, No, "0x00000402"),
    e(0x1018, 3, "Revision number", U32, Const, No, "0x00010000"),
    e(0x1018, 4, "Serial number", U32, Const, No, "$NODEID+0x0"),
    e(0x1400, 0, "Highest sub-index supported", U8, Const, No, "5"),
    e(
        0x1400,
        1,
        "COB-ID used by RPDO",
        U32,
        Rw,
        No,
        "$NODEID+0x200",
    ),
    e(0x1400, 2, "Transmission type", U8, Rw, No, "255"),
    e(0x1400, 5, "Event timer", U16, Rw, No, "0"),
    e(0x1600, 0, "Number of mapped objects", U8, Rw, No, "1"),
    e(0x1600, 1, "Mapping entry 1", U32, Rw, No, "0x60710010"),
    e(0x1600, 2, "Mapping entry 2", U32, Rw, No, "0"),
    e(0x1600, 3, "Mapping entry 3", U32, Rw, No, "0"),
    e(0x1600, 4, "Mapping entry 4", U32, Rw, No, "0"),
    e(0x1800, 0, "Highest sub-index supported", U8, Const, No, "2"),
    e(
        0x1800,
        1,
        "COB-ID used by TPDO",
        U32,
        Rw,
        No,
        "$NODEID+0x180",
    ),
    e(0x1800, 2, "Transmission type", U8, Rw, No, "1"),
    e(0x1A00, 0, "Number of mapped objects", U8, Rw, No, "2"),
    e(0x1A00, 1, "Mapping entry 1", U32, Rw, No, "0x60410010"),
    e(0x1A00, 2, "Mapping entry 2", U32, Rw, No, "0x60640020"),
    e(0x1A00, 3, "Mapping entry 3", U32, Rw, No, "0"),
    e(0x1A00, 4, "Mapping entry 4", U32, Rw, No, "0"),
    e(0x603F, 0, "Error code", U16, Ro, No, "0"),
    e(0x6040, 0, "Controlword", U16, Rw, No, "0"),
    e(0x6041, 0, "Statusword", U16, Ro, Tx, "0"),
    e(0x6060, 0, "Modes of operation", I8, Rw, No, "0"),
    e(0x6061, 0, "Modes of operation display", I8, Ro, Tx, "0"),
    e(0x6064, 0, "Position actual value", I32, Ro, Tx, "0"),
    e(0x6071, 0, "Target torque", I16, Rw, Rx, "0"),
    e(0x6072, 0, "Max torque", U16, Rw, No, "3000"),
    e(0x6076, 0, "Motor rated torque", U32, Const, No, "47"),
    e(0x6077, 0, "Torque actual value", I16, Ro, Tx, "0"),
    // Position encoder resolution: increments of 0x6064 per motor revolution (4 × the
    // robot description's encoder lines; the default robot's 500 lines here).
    e(0x608F, 0, "Highest sub-index supported", U8, Const, No, "2"),
    e(0x608F, 1, "Encoder increments", U32, Ro, No, "2000"),
    e(0x608F, 2, "Motor revolutions", U32, Ro, No, "1"),
    e(0x60C2, 0, "Highest sub-index supported", U8, Const, No, "2"),
    e(
        0x60C2,
        1,
        "Interpolation time period value",
        U8,
        Rw,
        No,
        "1",
    ),
    e(0x60C2, 2, "Interpolation time index", I8, Rw, No, "-3"),
    e(
        0x6502,
        0,
        "Supported drive modes",
        U32,
        Const,
        No,
        "0x00000200",
    ),
];

/// The entry at `at`, or the abort code that says why there is none.
pub fn entry(at: Address) -> Result<&'static Entry, AbortCode> {
    let mut object = false;
    for e in OBJECTS {
        if e.index == at.index {
            object = true;
            if e.sub == at.sub {
                return Ok(e);
            }
        }
    }
    Err(if object {
        AbortCode::NO_SUB
    } else {
        AbortCode::NO_OBJECT
    })
}

/// Dummy entries a PDO may map (CiA 301 §7.4.7.1: data type indices).
fn dummy_bits(index: u16) -> Option<u8> {
    match index {
        0x0002 | 0x0005 => Some(8),
        0x0003 | 0x0006 => Some(16),
        0x0004 | 0x0007 => Some(32),
        _ => None,
    }
}

/// A PDO's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pdo {
    /// COB-ID (bit 31: not valid).
    pub cob: u32,
    /// Transmission type.
    pub ttype: u8,
    /// RPDO event timer (ms; 0 = off).
    pub event_timer_ms: u16,
    /// Mapping entries (index << 16 | sub << 8 | bits).
    pub map: [u32; 4],
    /// Entries in use.
    pub n: u8,
}

/// One node's state and dictionary values.
#[derive(Clone, Debug)]
pub struct Node {
    /// Node id (1..=127).
    pub id: u8,
    /// The plant's drive behind it (0..4: u1..u4).
    pub drive: usize,
    /// NMT state.
    pub nmt: Nmt,
    /// CiA 402 state.
    pub state: State,
    /// The last controlword written (for fault reset's edge).
    pub controlword_prev: u16,
    /// 0x6060.
    pub mode: i8,
    /// 0x1017 (ms).
    pub heartbeat_ms: u16,
    /// Next heartbeat (s, simulated).
    pub next_hb: f64,
    /// 0x1001.
    pub error_register: u8,
    /// The last EMCY error code.
    pub last_error: u16,
    /// 0x6071 (‰ of rated torque).
    pub target_torque: i16,
    /// 0x6072 (‰).
    pub max_torque: u16,
    /// 0x1400 / 0x1600.
    pub rpdo: Pdo,
    /// 0x1800 / 0x1A00.
    pub tpdo: Pdo,
    /// SYNCs since the last TPDO (for transmission types 2..240).
    syncs: u8,
    /// 0x60C2:01, :02.
    pub interpolation: (u8, i8),
    /// 0x6076 (mN m).
    pub rated_torque_mnm: u32,
    /// Fault injection: objects this node answers reads of with another value.
    pub misreports: Vec<(Address, u32)>,
    /// Fault injection: the node ignores every controlword.
    pub deaf: bool,
}

/// What a write changes beyond the dictionary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Effect {
    /// A controlword to hand to the state machine.
    pub controlword: Option<u16>,
}

fn parse_default(text: &str, id: u8) -> i64 {
    let (base, plus) = match text.strip_prefix("$NODEID") {
        Some(rest) => (id as i64, rest.strip_prefix('+').unwrap_or("")),
        None => (0, text),
    };
    if plus.is_empty() {
        return base;
    }
    let v = match plus.strip_prefix("0x") {
        Some(h) => i64::from_str_radix(h, 16).expect("hex default"),
        None => plus.parse().expect("decimal default"),
    };
    base + v
}

fn default_of(index: u16, sub: u8, id: u8) -> i64 {
    let e = entry(Address { index, sub }).expect("in the table");
    parse_default(e.default, id)
}

impl Node {
    /// A node as it boots, with `motor`'s rated torque.
    pub fn new(id: u8, drive: usize, motor: &MotorParams) -> Self {
        let mut n = Node {
            id,
            drive,
            nmt: Nmt::BootUp,
            state: State::NotReadyToSwitchOn,
            controlword_prev: 0,
            mode: 0,
            heartbeat_ms: 0,
            next_hb: 0.0,
            error_register: 0,
            last_error: 0,
            target_torque: 0,
            max_torque: 3000,
            rpdo: Pdo {
                cob: 0,
                ttype: 0,
                event_timer_ms: 0,
                map: [0; 4],
                n: 0,
            },
            tpdo: Pdo {
                cob: 0,
                ttype: 0,
                event_timer_ms: 0,
                map: [0; 4],
                n: 0,
            },
            syncs: 0,
            interpolation: (1, -3),
            rated_torque_mnm: 0,
            misreports: Vec::new(),
            deaf: false,
        };
        n.reset(motor, false);
        n
    }

    /// NMT reset: communication objects to their defaults, and with `!keep_app` (reset node)
    /// the application's too. The state machine restarts in Switch on disabled.
    pub fn reset(&mut self, motor: &MotorParams, keep_app: bool) {
        let id = self.id;
        let d = |i, s| default_of(i, s, id);
        self.heartbeat_ms = d(0x1017, 0) as u16;
        self.error_register = 0;
        self.rpdo = Pdo {
            cob: d(0x1400, 1) as u32,
            ttype: d(0x1400, 2) as u8,
            event_timer_ms: d(0x1400, 5) as u16,
            map: [d(0x1600, 1) as u32, 0, 0, 0],
            n: d(0x1600, 0) as u8,
        };
        self.tpdo = Pdo {
            cob: d(0x1800, 1) as u32,
            ttype: d(0x1800, 2) as u8,
            event_timer_ms: 0,
            map: [d(0x1A00, 1) as u32, d(0x1A00, 2) as u32, 0, 0],
            n: d(0x1A00, 0) as u8,
        };
        if !keep_app {
            self.mode = 0;
            self.target_torque = 0;
            self.max_torque = d(0x6072, 0) as u16;
            self.interpolation = (1, -3);
        }
        self.state = State::SwitchOnDisabled;
        self.controlword_prev = 0;
        self.syncs = 0;
        self.rated_torque_mnm = (motor.kt * motor.continuous_current * 1000.0).round() as u32;
    }

    /// Its RPDO deadline (s): the event timer 0x1400:05; infinite while it is 0 (off).
    pub fn watchdog_s(&self) -> f64 {
        if self.rpdo.event_timer_ms == 0 {
            f64::INFINITY
        } else {
            self.rpdo.event_timer_ms as f64 * 1e-3
        }
    }

    /// The statusword: the state's bits, remote, warning at the error register.
    pub fn statusword(&self) -> u16 {
        // Bit 12 in the cyclic synchronous modes: the drive follows the target (CiA 402
        // 6.3.2, "target torque ignored" when 0).
        let following = if self.state == State::OperationEnabled && self.mode == 10 {
            1 << 12
        } else {
            0
        };
        self.state.statusword_bits() | sw::REMOTE | following
    }

    /// The RPDO is valid (COB-ID bit 31 clear).
    pub fn rpdo_valid(&self) -> bool {
        self.rpdo.cob & 0x8000_0000 == 0
    }

    /// The RPDO's COB-ID.
    pub fn rpdo_cob(&self) -> u16 {
        (self.rpdo.cob & 0x7FF) as u16
    }

    /// The TPDO is valid.
    pub fn tpdo_valid(&self) -> bool {
        self.tpdo.cob & 0x8000_0000 == 0
    }

    /// Counts a SYNC for the TPDO's transmission type; true when it is due.
    pub fn tpdo_due(&mut self) -> bool {
        self.syncs = self.syncs.saturating_add(1);
        if self.syncs >= self.tpdo.ttype.max(1) {
            self.syncs = 0;
            true
        } else {
            false
        }
    }

    /// Applies an RPDO's bytes through the mapping; false when too short.
    /// An RPDO shorter than its mapping is not processed (false; counted by the caller). No
    /// EMCY 0x8210 is sent for it (optional in CiA 301): at 1 kHz it would be a flood.
    pub fn take_rpdo(&mut self, data: &[u8]) -> bool {
        let mut bit = 0usize;
        let mut torque = None;
        for m in &self.rpdo.map[..self.rpdo.n as usize] {
            let bits = (m & 0xFF) as usize;
            if data.len() * 8 < bit + bits {
                return false;
            }
            if m >> 16 == 0x6071 {
                torque = Some(i16::from_le_bytes([data[bit / 8], data[bit / 8 + 1]]));
            }
            bit += bits;
        }
        if let Some(t) = torque {
            self.target_torque = t;
        }
        true
    }

    /// The TPDO frame with the mapped values now.
    pub fn tpdo(&self, counts: i64, core: &PlantCore) -> Option<CanFrame> {
        let mut data = [0u8; 8];
        let mut at = 0usize;
        for m in &self.tpdo.map[..self.tpdo.n as usize] {
            let v = self.value(m >> 16, core, counts)?;
            let n = ((m & 0xFF) / 8) as usize;
            data[at..at + n].copy_from_slice(&v.to_le_bytes()[..n]);
            at += n;
        }
        CanFrame::new(self.tpdo.cob & 0x7FF, &data[..at]).ok()
    }

    /// A process value (statusword, position, torque, mode) as raw bits.
    fn value(&self, index: u32, core: &PlantCore, counts: i64) -> Option<u32> {
        Some(match index {
            0x6041 => self.statusword() as u32,
            0x6061 => self.mode as u8 as u32,
            0x6064 => counts as i32 as u32,
            0x6077 => {
                let cont = core.motor().continuous_current;
                let permille = core.current(self.drive as u8 + 1) / cont * 1000.0;
                (permille.round().clamp(-32768.0, 32767.0) as i16) as u16 as u32
            }
            _ => return None,
        })
    }

    /// SDO upload.
    pub fn read(
        &self,
        at: Address,
        core: &PlantCore,
        counts: &[i64; 4],
    ) -> Result<Value, AbortCode> {
        let e = entry(at)?;
        if let Some(&(_, v)) = self.misreports.iter().find(|(a, _)| *a == at) {
            return Ok(Value::new(v, e.ty.size()));
        }
        let v: u32 = match (at.index, at.sub) {
            (0x1001, 0) => self.error_register as u32,
            (0x603F, 0) => self.last_error as u32,
            (0x1017, 0) => self.heartbeat_ms as u32,
            (0x1018, 4) => self.id as u32,
            (0x1400, 1) => self.rpdo.cob,
            (0x1400, 2) => self.rpdo.ttype as u32,
            (0x1400, 5) => self.rpdo.event_timer_ms as u32,
            (0x1600, 0) => self.rpdo.n as u32,
            (0x1600, s) => self.rpdo.map[s as usize - 1],
            (0x1800, 1) => self.tpdo.cob,
            (0x1800, 2) => self.tpdo.ttype as u32,
            (0x1A00, 0) => self.tpdo.n as u32,
            (0x1A00, s) => self.tpdo.map[s as usize - 1],
            (0x6040, 0) => self.controlword_prev as u32,
            (0x6060, 0) => self.mode as u8 as u32,
            (0x6071, 0) => self.target_torque as u16 as u32,
            (0x6072, 0) => self.max_torque as u32,
            (0x6076, 0) => self.rated_torque_mnm,
            (0x608F, 1) => core.motor().counts_per_rev,
            (0x60C2, 1) => self.interpolation.0 as u32,
            (0x60C2, 2) => self.interpolation.1 as u8 as u32,
            (0x6041 | 0x6061 | 0x6064 | 0x6077, 0) => self
                .value(at.index as u32, core, counts[self.drive])
                .expect("process value"),
            _ => parse_default(e.default, self.id) as u32,
        };
        Ok(Value::new(v, e.ty.size()))
    }

    /// SDO download.
    pub fn write(&mut self, at: Address, v: Value) -> Result<Effect, AbortCode> {
        let e = entry(at)?;
        if e.access != Access::Rw {
            return Err(AbortCode::READ_ONLY);
        }
        if v.len() != e.ty.size() {
            return Err(AbortCode::LENGTH);
        }
        let u = v.as_u32();
        let mut effect = Effect::default();
        match (at.index, at.sub) {
            (0x1017, 0) => self.heartbeat_ms = u as u16,
            (0x1400, 1) => self.rpdo.cob = check_cob(self.rpdo.cob, u)?,
            (0x1400, 2) => self.rpdo.ttype = check_ttype(u, Map::Rx)?,
            (0x1400, 5) => self.rpdo.event_timer_ms = u as u16,
            (0x1600, 0) => self.rpdo.n = check_count(&self.rpdo, u)?,
            (0x1600, s) => self.rpdo.map[s as usize - 1] = check_entry(&self.rpdo, u, Map::Rx)?,
            (0x1800, 1) => self.tpdo.cob = check_cob(self.tpdo.cob, u)?,
            (0x1800, 2) => self.tpdo.ttype = check_ttype(u, Map::Tx)?,
            (0x1A00, 0) => self.tpdo.n = check_count(&self.tpdo, u)?,
            (0x1A00, s) => self.tpdo.map[s as usize - 1] = check_entry(&self.tpdo, u, Map::Tx)?,
            (0x6040, 0) => effect.controlword = Some(u as u16),
            (0x6060, 0) => {
                // Cyclic synchronous torque only.
                if v.as_i32() != 10 {
                    return Err(AbortCode::INVALID_VALUE);
                }
                self.mode = 10;
            }
            (0x6071, 0) => self.target_torque = v.as_i32() as i16,
            (0x6072, 0) => {
                if u > 5000 {
                    return Err(AbortCode::TOO_HIGH);
                }
                self.max_torque = u as u16
            }
            (0x60C2, 1) => self.interpolation.0 = u as u8,
            (0x60C2, 2) => self.interpolation.1 = v.as_i32() as i8,
            _ => return Err(AbortCode::READ_ONLY),
        }
        Ok(effect)
    }
}

/// A COB-ID write: while the PDO is valid only bit 31 may change (CiA 301 §7.5.2.35).
/// The CAN-IDs CiA 301 (7.3.5, restricted CAN-IDs) keeps from any configurable
/// communication object: NMT, SYNC/EMCY and TIME neighbours, the SDO and NMT error control
/// ranges. A PDO there could speak for another node (a boot-up for node 20 from node 30).
pub fn restricted_can_id(id: u32) -> bool {
    matches!(
        id,
        0x000
            | 0x001..=0x07F
            | 0x101..=0x180
            | 0x581..=0x5FF
            | 0x601..=0x67F
            | 0x6E0..=0x6FF
            | 0x701..=0x77F
            | 0x780..=0x7FF
    )
}

fn check_cob(old: u32, new: u32) -> Result<u32, AbortCode> {
    let valid = old & 0x8000_0000 == 0;
    if new & 0x2000_0000 != 0 || new & 0x1FFF_F800 != 0 {
        return Err(AbortCode::INVALID_VALUE); // extended ids are not supported
    }
    if restricted_can_id(new & 0x7FF) {
        return Err(AbortCode::INVALID_VALUE);
    }
    if valid && new & 0x8000_0000 == 0 && (new & 0x7FF) != (old & 0x7FF) {
        return Err(AbortCode::INVALID_VALUE);
    }
    Ok(new & 0xC000_07FF)
}

/// A transmission type (0x1400:02, 0x1800:02): synchronous, every 1..=240 SYNCs; for the
/// RPDO also 254 and 255 (event-driven, CiA 301 7.2.2.2.3: its own default), whose target
/// the node, in cyclic synchronous torque, applies at the next SYNC as every target.
/// Refused (0x06090030): 0 (acyclic synchronous), 241..=251 (reserved), 252/253 (RTR
/// only), and an event-driven TPDO (not implemented: the nodes send theirs on SYNC).
fn check_ttype(u: u32, dir: Map) -> Result<u8, AbortCode> {
    match (u, dir) {
        (1..=240, _) | (254 | 255, Map::Rx) => Ok(u as u8),
        _ => Err(AbortCode::INVALID_VALUE),
    }
}

/// Mapping entries may change only with the count at 0 (CiA 301 §7.5.2.36).
fn check_entry(pdo: &Pdo, u: u32, dir: Map) -> Result<u32, AbortCode> {
    if pdo.n != 0 {
        return Err(AbortCode::DEVICE_STATE);
    }
    let (index, sub, bits) = ((u >> 16) as u16, ((u >> 8) & 0xFF) as u8, (u & 0xFF) as u8);
    if u == 0 {
        return Ok(0);
    }
    if dir == Map::Rx {
        if let Some(b) = dummy_bits(index) {
            return if b == bits && sub == 0 {
                Ok(u)
            } else {
                Err(AbortCode::NOT_MAPPABLE)
            };
        }
    }
    let e = entry(Address { index, sub }).map_err(|_| AbortCode::NOT_MAPPABLE)?;
    if e.map != dir || e.ty.size() * 8 != bits {
        return Err(AbortCode::NOT_MAPPABLE);
    }
    Ok(u)
}

/// Setting the count validates the entries it covers and the PDO's length (64 bits).
fn check_count(pdo: &Pdo, u: u32) -> Result<u8, AbortCode> {
    if u as usize > pdo.map.len() {
        return Err(AbortCode::TOO_HIGH);
    }
    if pdo.map[..u as usize].contains(&0) {
        return Err(AbortCode::INCOMPATIBLE);
    }
    let bits: u32 = pdo.map[..u as usize].iter().map(|m| m & 0xFF).sum();
    if bits > 64 {
        return Err(AbortCode::PDO_TOO_LONG);
    }
    Ok(u as u8)
}

/// The EDS (CiA 306) of the dictionary, as `plantsim/cia402.eds` holds it.
pub fn eds() -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let _ = write!(
        o,
        "; Generated from plantsim/src/cia402/od.rs (a test keeps them equal).\n\
         [FileInfo]\nFileName=cia402.eds\nFileVersion=1\nFileRevision=0\nEDSVersion=4.0\n\
         Description=quartet-plantsim: an emulated CiA 402 servo drive (CST)\n\
         CreatedBy=quartet\n\n\
         [DeviceInfo]\nVendorName=quartet\nVendorNumber=0\nProductName=quartet-plantsim CiA 402 drive\n\
         ProductNumber=0x402\nRevisionNumber=0x10000\nOrderCode=\n\
         BaudRate_10=0\nBaudRate_20=0\nBaudRate_50=0\nBaudRate_125=0\nBaudRate_250=0\n\
         BaudRate_500=0\nBaudRate_800=0\nBaudRate_1000=1\nSimpleBootUpMaster=0\n\
         SimpleBootUpSlave=1\nGranularity=8\nDynamicChannelsSupported=0\nGroupMessaging=0\n\
         NrOfRXPDO=1\nNrOfTXPDO=1\nLSS_Supported=0\n\n\
         [DummyUsage]\nDummy0001=0\nDummy0002=1\nDummy0003=1\nDummy0004=1\nDummy0005=1\n\
         Dummy0006=1\nDummy0007=1\n\n"
    );
    let mut indices: Vec<u16> = OBJECTS.iter().map(|e| e.index).collect();
    indices.dedup();
    let mandatory = [0x1000u16, 0x1001, 0x1018];
    let optional: Vec<u16> = indices
        .iter()
        .copied()
        .filter(|i| !mandatory.contains(i))
        .collect();
    let list = |o: &mut String, name: &str, v: &[u16]| {
        let _ = writeln!(o, "[{name}]\nSupportedObjects={}", v.len());
        for (k, i) in v.iter().enumerate() {
            let _ = writeln!(o, "{}=0x{i:04X}", k + 1);
        }
        let _ = writeln!(o);
    };
    list(&mut o, "MandatoryObjects", &mandatory);
    list(&mut o, "OptionalObjects", &optional);
    list(&mut o, "ManufacturerObjects", &[]);
    let var = |o: &mut String, section: &str, e: &Entry| {
        let access = match e.access {
            Access::Ro => "ro",
            Access::Rw => "rw",
            Access::Const => "const",
        };
        let _ = writeln!(
            o,
            "[{section}]\nParameterName={}\nObjectType=0x7\nDataType=0x{:04X}\nAccessType={access}\n\
             DefaultValue={}\nPDOMapping={}\n",
            e.name,
            e.ty as u16,
            e.default,
            (e.map != Map::No) as u8
        );
    };
    for i in indices {
        let subs: Vec<&Entry> = OBJECTS.iter().filter(|e| e.index == i).collect();
        match RECORDS.iter().find(|r| r.0 == i) {
            Some((_, name)) => {
                let _ = writeln!(
                    o,
                    "[{i:04X}]\nParameterName={name}\nObjectType=0x9\nSubNumber={}\n",
                    subs.len()
                );
                for e in subs {
                    var(&mut o, &format!("{i:04X}sub{:X}", e.sub), e);
                }
            }
            None => var(&mut o, &format!("{i:04X}"), subs[0]),
        }
    }
    o
}
