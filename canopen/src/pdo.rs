//! PDO parameters as a device keeps them (CiA 301 §7.5.2.35–.38: the communication
//! parameter 0x1400/0x1800 and the mapping 0x1600/0x1A00), the checks a write of each must
//! pass, and the walk of a PDO's bytes through its mapping. Real-time safe: no allocation.
//!
//! ```
//! use quartet_canopen::od::{Access, DataType, Entry, PdoMapping};
//! use quartet_canopen::pdo::{self, Direction, Pdo};
//! use quartet_canopen::sdo::AbortCode;
//!
//! const TABLE: &[Entry] = &[
//!     Entry::new(0x6071, 0, "Target torque", DataType::I16, Access::Rw, PdoMapping::Rx, "0"),
//! ];
//! let mut rpdo = Pdo::disabled(Direction::Rx);
//! // Mapping: entries change only with the count at 0, and only mappable ones of their size.
//! rpdo.map[0] = pdo::check_entry(TABLE, &rpdo, 0x6071_0010)?;
//! assert_eq!(pdo::check_entry(TABLE, &rpdo, 0x6071_0020), Err(AbortCode::NOT_MAPPABLE));
//! rpdo.n = pdo::check_count(&rpdo, 1)?;
//! // A boot-up identifier (0x700 + node) is not a PDO's to take.
//! assert_eq!(pdo::check_cob(rpdo.cob, 0x714), Err(AbortCode::INVALID_VALUE));
//! rpdo.cob = pdo::check_cob(rpdo.cob, 0x214)?;
//! let mut got = None;
//! assert!(rpdo.unpack(&[0x2C, 0x01], |m, raw| got = Some((m >> 16, raw as u16 as i16))));
//! assert_eq!(got, Some((0x6071, 300)));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::od::{self, Entry, PdoMapping};
use crate::sdo::{AbortCode, Address};

/// Which way a PDO goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Received by the device (RPDO).
    Rx,
    /// Transmitted by the device (TPDO).
    Tx,
}

impl Direction {
    fn mapping(self) -> PdoMapping {
        match self {
            Direction::Rx => PdoMapping::Rx,
            Direction::Tx => PdoMapping::Tx,
        }
    }
}

/// Bit 31 of a PDO's COB-ID: the PDO does not exist (is not valid).
pub const NOT_VALID: u32 = 0x8000_0000;

/// A PDO's parameters: up to four mapped entries of up to 64 bits together.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pdo {
    /// Which way it goes.
    pub dir: Direction,
    /// COB-ID (bit 31: not valid).
    pub cob: u32,
    /// Transmission type.
    pub ttype: u8,
    /// Event timer (ms; 0 = off). For an RPDO, its deadline (CiA 301 7.2.2.2.4).
    pub event_timer_ms: u16,
    /// Mapping entries (index << 16 | sub << 8 | bits).
    pub map: [u32; 4],
    /// Entries in use.
    pub n: u8,
}

impl Pdo {
    /// A PDO that is not valid and maps nothing.
    pub fn disabled(dir: Direction) -> Pdo {
        Pdo {
            dir,
            cob: NOT_VALID,
            ttype: 0,
            event_timer_ms: 0,
            map: [0; 4],
            n: 0,
        }
    }

    /// Valid (COB-ID bit 31 clear).
    pub fn valid(&self) -> bool {
        self.cob & NOT_VALID == 0
    }

    /// The CAN identifier.
    pub fn can_id(&self) -> u16 {
        (self.cob & 0x7FF) as u16
    }

    /// The mapping entries in use.
    pub fn mapped(&self) -> &[u32] {
        &self.map[..self.n as usize]
    }

    /// Walks a received PDO's bytes through the mapping: `f(entry, raw)` for each mapped
    /// entry, its bits zero-extended. False, and `f` not called at all, when `data` is
    /// shorter than the mapping (CiA 301 7.2.2.2.4: not processed).
    pub fn unpack(&self, data: &[u8], mut f: impl FnMut(u32, u32)) -> bool {
        let bits: usize = self.mapped().iter().map(|m| (m & 0xFF) as usize).sum();
        if data.len() * 8 < bits {
            return false;
        }
        let mut at = 0usize;
        for &m in self.mapped() {
            let n = ((m & 0xFF) / 8) as usize;
            let mut raw = [0u8; 4];
            raw[..n].copy_from_slice(&data[at..at + n]);
            f(m, u32::from_le_bytes(raw));
            at += n;
        }
        true
    }

    /// Packs the mapped entries' values (`value(entry)`, raw bits) into a PDO's bytes;
    /// `None` when `value` has none for an entry. Returns the bytes and their length.
    pub fn pack(&self, mut value: impl FnMut(u32) -> Option<u32>) -> Option<([u8; 8], usize)> {
        let mut data = [0u8; 8];
        let mut at = 0usize;
        for &m in self.mapped() {
            let n = ((m & 0xFF) / 8) as usize;
            data[at..at + n].copy_from_slice(&value(m)?.to_le_bytes()[..n]);
            at += n;
        }
        Some((data, at))
    }
}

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

/// A COB-ID write (0x1400:01, 0x1800:01): 11-bit identifiers only, none restricted, and
/// while the PDO is valid only bit 31 may change (CiA 301 §7.5.2.35). The value to keep.
pub fn check_cob(old: u32, new: u32) -> Result<u32, AbortCode> {
    let valid = old & NOT_VALID == 0;
    if new & 0x2000_0000 != 0 || new & 0x1FFF_F800 != 0 {
        return Err(AbortCode::INVALID_VALUE); // extended ids are not supported
    }
    if restricted_can_id(new & 0x7FF) {
        return Err(AbortCode::INVALID_VALUE);
    }
    if valid && new & NOT_VALID == 0 && (new & 0x7FF) != (old & 0x7FF) {
        return Err(AbortCode::INVALID_VALUE);
    }
    Ok(new & 0xC000_07FF)
}

/// A transmission type (0x1400:02, 0x1800:02): synchronous, every 1..=240 SYNCs; for an
/// RPDO also 254 and 255 (event-driven, CiA 301 7.2.2.2.3: its own default), whose target a
/// device in a cyclic synchronous mode applies at the next SYNC as every target.
/// Refused (0x06090030): 0 (acyclic synchronous), 241..=251 (reserved), 252/253 (RTR
/// only), and an event-driven TPDO (not implemented: a TPDO here goes on SYNC).
pub fn check_ttype(u: u32, dir: Direction) -> Result<u8, AbortCode> {
    match (u, dir) {
        (1..=240, _) | (254 | 255, Direction::Rx) => Ok(u as u8),
        _ => Err(AbortCode::INVALID_VALUE),
    }
}

/// Dummy entries an RPDO may map (CiA 301 §7.4.7.1: the data type indices), by their bits.
pub fn dummy_bits(index: u16) -> Option<u8> {
    match index {
        0x0002 | 0x0005 => Some(8),
        0x0003 | 0x0006 => Some(16),
        0x0004 | 0x0007 => Some(32),
        _ => None,
    }
}

/// A mapping entry write (0x1600:01.., 0x1A00:01..): only with the count at 0 (CiA 301
/// §7.5.2.36; 0x08000022 otherwise), and only an entry of `table` mappable this way with
/// its own size in bits, or for an RPDO a dummy entry (0x06040041 otherwise).
pub fn check_entry(table: &[Entry], pdo: &Pdo, u: u32) -> Result<u32, AbortCode> {
    if pdo.n != 0 {
        return Err(AbortCode::DEVICE_STATE);
    }
    let (index, sub, bits) = ((u >> 16) as u16, ((u >> 8) & 0xFF) as u8, (u & 0xFF) as u8);
    if u == 0 {
        return Ok(0);
    }
    if pdo.dir == Direction::Rx {
        if let Some(b) = dummy_bits(index) {
            return if b == bits && sub == 0 {
                Ok(u)
            } else {
                Err(AbortCode::NOT_MAPPABLE)
            };
        }
    }
    let e = od::entry(table, Address { index, sub }).map_err(|_| AbortCode::NOT_MAPPABLE)?;
    if e.map != pdo.dir.mapping() || e.ty.size() * 8 != bits {
        return Err(AbortCode::NOT_MAPPABLE);
    }
    Ok(u)
}

/// A count write (0x1600:00, 0x1A00:00): at most the entries there are (0x06090031), every
/// entry it covers set (0x06040043), 64 bits at most together (0x06040042).
pub fn check_count(pdo: &Pdo, u: u32) -> Result<u8, AbortCode> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_valid_pdo_keeps_its_identifier_until_made_invalid() {
        assert_eq!(check_cob(0x201, 0x202), Err(AbortCode::INVALID_VALUE));
        assert_eq!(check_cob(0x201, NOT_VALID | 0x202), Ok(NOT_VALID | 0x202));
        assert_eq!(check_cob(NOT_VALID | 0x202, 0x203), Ok(0x203));
        // Extended identifiers, and every restricted range's ends.
        assert_eq!(
            check_cob(NOT_VALID, 0x2000_0203),
            Err(AbortCode::INVALID_VALUE)
        );
        for id in [
            0x000, 0x07F, 0x101, 0x180, 0x581, 0x5FF, 0x601, 0x67F, 0x6E0, 0x6FF, 0x701, 0x7FF,
        ] {
            assert_eq!(
                check_cob(NOT_VALID, id),
                Err(AbortCode::INVALID_VALUE),
                "{id:#x}"
            );
        }
        for id in [0x080, 0x100, 0x181, 0x580, 0x600, 0x680, 0x6DF, 0x700] {
            assert!(check_cob(NOT_VALID, id).is_ok(), "{id:#x}");
        }
    }

    #[test]
    fn transmission_types_by_direction() {
        assert_eq!(check_ttype(1, Direction::Tx), Ok(1));
        assert_eq!(check_ttype(240, Direction::Rx), Ok(240));
        assert_eq!(check_ttype(255, Direction::Rx), Ok(255));
        for t in [0, 241, 251, 252, 253] {
            assert_eq!(check_ttype(t, Direction::Rx), Err(AbortCode::INVALID_VALUE));
        }
        assert_eq!(
            check_ttype(255, Direction::Tx),
            Err(AbortCode::INVALID_VALUE)
        );
    }

    #[test]
    fn counts_cover_set_entries_of_64_bits_at_most() {
        let mut p = Pdo::disabled(Direction::Tx);
        p.map = [0x6041_0010, 0x6064_0020, 0x6064_0020, 0];
        assert_eq!(check_count(&p, 2), Ok(2));
        assert_eq!(check_count(&p, 3), Err(AbortCode::PDO_TOO_LONG));
        assert_eq!(check_count(&p, 4), Err(AbortCode::INCOMPATIBLE));
        assert_eq!(check_count(&p, 5), Err(AbortCode::TOO_HIGH));
    }

    #[test]
    fn pdos_pack_and_unpack_through_the_mapping() {
        let mut p = Pdo::disabled(Direction::Tx);
        p.map = [0x6041_0010, 0x6064_0020, 0, 0];
        p.n = 2;
        let (data, len) = p
            .pack(|m| {
                Some(if m >> 16 == 0x6041 {
                    0x0237
                } else {
                    -2i32 as u32
                })
            })
            .unwrap();
        assert_eq!(&data[..len], &[0x37, 0x02, 0xFE, 0xFF, 0xFF, 0xFF]);
        let mut got = Vec::new();
        assert!(p.unpack(&data[..len], |m, raw| got.push((m, raw))));
        assert_eq!(got, [(0x6041_0010, 0x0237), (0x6064_0020, 0xFFFF_FFFE)]);
        let mut called = false;
        assert!(!p.unpack(&data[..5], |_, _| called = true));
        assert!(!called, "a short PDO is not processed at all");
        assert_eq!(p.pack(|_| None), None);
    }
}
