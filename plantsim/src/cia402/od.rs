//! The object dictionary of an emulated CiA 402 node: one table ([`OBJECTS`]) that the SDO
//! server serves and that `plantsim/cia402.eds` is generated from ([`eds`]; a test keeps the
//! file equal to it), and the state behind it ([`Node`]). The dictionary's machinery (entry
//! lookup, access, PDO parameter checks, the EDS) is quartet-canopen's; what is here is this
//! drive's objects and what they mean.

use quartet_canopen::ds402::{sw, State};
use quartet_canopen::eds::{self as eds_file, Device};
use quartet_canopen::od::{self, Access, DataType, Entry, PdoMapping};
use quartet_canopen::pdo::{self, Direction, Pdo};
use quartet_canopen::sdo::{AbortCode, Address, Value};
use quartet_dbc::CanFrame;

use super::Nmt;
use crate::core::PlantCore;
use crate::drive::MotorParams;

const fn e(
    index: u16,
    sub: u8,
    name: &'static str,
    ty: DataType,
    access: Access,
    map: PdoMapping,
    default: &'static str,
) -> Entry {
    Entry::new(index, sub, name, ty, access, map, default)
}

use Access::{Const, Ro, Rw};
use DataType::*;
use PdoMapping::{No, Rx, Tx};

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
    od::entry(OBJECTS, at)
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

fn default_of(index: u16, sub: u8, id: u8) -> i64 {
    let e = entry(Address { index, sub }).expect("in the table");
    od::parse_default(e.default, id).expect("the table's defaults are numbers")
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
            rpdo: Pdo::disabled(Direction::Rx),
            tpdo: Pdo::disabled(Direction::Tx),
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
            dir: Direction::Rx,
            cob: d(0x1400, 1) as u32,
            ttype: d(0x1400, 2) as u8,
            event_timer_ms: d(0x1400, 5) as u16,
            map: [d(0x1600, 1) as u32, 0, 0, 0],
            n: d(0x1600, 0) as u8,
        };
        self.tpdo = Pdo {
            dir: Direction::Tx,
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
        let mut torque = None;
        let taken = self.rpdo.unpack(data, |m, raw| {
            if m >> 16 == 0x6071 {
                torque = Some(raw as u16 as i16);
            }
        });
        if let Some(t) = torque {
            self.target_torque = t;
        }
        taken
    }

    /// The TPDO frame with the mapped values now.
    pub fn tpdo(&self, counts: i64, core: &PlantCore) -> Option<CanFrame> {
        let (data, len) = self.tpdo.pack(|m| self.value(m >> 16, core, counts))?;
        CanFrame::new(self.tpdo.cob & 0x7FF, &data[..len]).ok()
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
        od::check_upload(e)?;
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
            _ => od::parse_default(e.default, self.id).expect("the table's defaults are numbers")
                as u32,
        };
        Ok(Value::new(v, e.ty.size()))
    }

    /// SDO download.
    pub fn write(&mut self, at: Address, v: Value) -> Result<Effect, AbortCode> {
        od::check_download(entry(at)?, v)?;
        let u = v.as_u32();
        let mut effect = Effect::default();
        match (at.index, at.sub) {
            (0x1017, 0) => self.heartbeat_ms = u as u16,
            (0x1400, 1) => self.rpdo.cob = pdo::check_cob(self.rpdo.cob, u)?,
            (0x1400, 2) => self.rpdo.ttype = pdo::check_ttype(u, Direction::Rx)?,
            (0x1400, 5) => self.rpdo.event_timer_ms = u as u16,
            (0x1600, 0) => self.rpdo.n = pdo::check_count(&self.rpdo, u)?,
            (0x1600, s) => {
                self.rpdo.map[s as usize - 1] = pdo::check_entry(OBJECTS, &self.rpdo, u)?
            }
            (0x1800, 1) => self.tpdo.cob = pdo::check_cob(self.tpdo.cob, u)?,
            (0x1800, 2) => self.tpdo.ttype = pdo::check_ttype(u, Direction::Tx)?,
            (0x1A00, 0) => self.tpdo.n = pdo::check_count(&self.tpdo, u)?,
            (0x1A00, s) => {
                self.tpdo.map[s as usize - 1] = pdo::check_entry(OBJECTS, &self.tpdo, u)?
            }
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

/// The EDS (CiA 306) of the dictionary, as `plantsim/cia402.eds` holds it.
pub fn eds() -> String {
    eds_file::write(&Device {
        comment: "Generated from plantsim/src/cia402/od.rs (a test keeps them equal).",
        file_name: "cia402.eds",
        description: "quartet-plantsim: an emulated CiA 402 servo drive (CST)",
        vendor_name: "quartet",
        vendor_number: 0,
        product_name: "quartet-plantsim CiA 402 drive",
        product_number: 0x402,
        revision_number: 0x10000,
        baud_kbit: 1000,
        pdos: (1, 1),
        records: &RECORDS,
        objects: OBJECTS,
    })
}
