//! An object dictionary (CiA 301 §7.4): the entries of a device as a table, each with its
//! data type, access and PDO mapping, and the default as an EDS writes it (`$NODEID+0x200`).
//! A device's table is a `const` slice of [`Entry`]; [`crate::eds`] writes it as an EDS and
//! reads an EDS back into entries, [`crate::pdo`] checks PDO parameters against it, and
//! [`crate::sdo::serve`] answers a master's SDO requests from it.
//!
//! ```
//! use quartet_canopen::od::{self, Access, DataType, Entry, PdoMapping};
//! use quartet_canopen::sdo::{AbortCode, Address, Value};
//!
//! const TABLE: &[Entry] = &[
//!     Entry::new(0x1000, 0, "Device type", DataType::U32, Access::Const, PdoMapping::No, "0x00020192"),
//!     Entry::new(0x1400, 1, "COB-ID used by RPDO", DataType::U32, Access::Rw, PdoMapping::No, "$NODEID+0x200"),
//! ];
//! let cob = od::entry(TABLE, Address { index: 0x1400, sub: 1 })?;
//! assert_eq!(od::parse_default(cob.default, 5)?, 0x205);
//! // A write of the wrong length, or to a constant, is refused with its abort code.
//! assert_eq!(od::check_download(cob, Value::u16(0x205)), Err(AbortCode::LENGTH));
//! let device_type = od::entry(TABLE, Address { index: 0x1000, sub: 0 })?;
//! assert_eq!(od::check_download(device_type, Value::u32(0)), Err(AbortCode::READ_ONLY));
//! assert_eq!(od::entry(TABLE, Address { index: 0x1000, sub: 1 }).err(), Some(AbortCode::NO_SUB));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::sdo::{AbortCode, Address, Value};

/// CANopen data types (CiA 301 table 44) of the expedited objects.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DataType {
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

impl DataType {
    /// Size in bytes.
    pub fn size(self) -> u8 {
        match self {
            DataType::I8 | DataType::U8 => 1,
            DataType::I16 | DataType::U16 => 2,
            DataType::I32 | DataType::U32 => 4,
        }
    }

    /// The type of an EDS `DataType=` index; `None` for the types no expedited object here
    /// has (BOOLEAN, REAL32, strings, …).
    pub fn of_index(index: u16) -> Option<DataType> {
        Some(match index {
            0x0002 => DataType::I8,
            0x0003 => DataType::I16,
            0x0004 => DataType::I32,
            0x0005 => DataType::U8,
            0x0006 => DataType::U16,
            0x0007 => DataType::U32,
            _ => return None,
        })
    }
}

/// Access of an entry (the EDS `AccessType`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// Read only (may change: a statusword, a position).
    Ro,
    /// Read and write.
    Rw,
    /// Write only.
    Wo,
    /// Constant.
    Const,
}

impl Access {
    /// As the EDS writes it.
    pub fn eds_name(self) -> &'static str {
        match self {
            Access::Ro => "ro",
            Access::Rw => "rw",
            Access::Wo => "wo",
            Access::Const => "const",
        }
    }
}

/// Which PDO may map an entry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PdoMapping {
    /// Not mappable.
    No,
    /// Into an RPDO (the master writes it cyclically).
    Rx,
    /// Into a TPDO (the device sends it cyclically).
    Tx,
}

/// One entry of a dictionary.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Entry {
    /// Index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// The object's name (for a sub-index of a record, the entry's).
    pub name: &'static str,
    /// Data type.
    pub ty: DataType,
    /// Access.
    pub access: Access,
    /// PDO mapping.
    pub map: PdoMapping,
    /// Default value as the EDS writes it (may use `$NODEID`).
    pub default: &'static str,
}

impl Entry {
    /// An entry (a `const fn`, for a device's `const` table).
    pub const fn new(
        index: u16,
        sub: u8,
        name: &'static str,
        ty: DataType,
        access: Access,
        map: PdoMapping,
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

    /// Its address.
    pub fn address(&self) -> Address {
        Address {
            index: self.index,
            sub: self.sub,
        }
    }
}

/// The entry at `at` in `table`, or the abort code that says why there is none: no such
/// object (0x06020000), or the object but not that sub-index (0x06090011).
pub fn entry(table: &[Entry], at: Address) -> Result<&Entry, AbortCode> {
    let mut object = false;
    for e in table {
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

/// A default as an EDS writes it that is not a number (or `$NODEID`, `$NODEID+n`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("default value {0:?} is not a number, $NODEID or $NODEID+number")]
pub struct BadDefault(pub String);

/// The value of an EDS default for node `node_id`: decimal, `0x` hexadecimal, `$NODEID`, or
/// `$NODEID+` either (CiA 306 §4.6.3).
pub fn parse_default(text: &str, node_id: u8) -> Result<i64, BadDefault> {
    let text = text.trim();
    let bad = || BadDefault(text.to_string());
    let (base, rest) = match text.strip_prefix("$NODEID") {
        Some(rest) => match rest.trim_start().strip_prefix('+') {
            Some(plus) => (node_id as i64, plus.trim()),
            None if rest.trim().is_empty() => return Ok(node_id as i64),
            None => return Err(bad()),
        },
        None => (0, text),
    };
    let (neg, digits) = match rest.strip_prefix('-') {
        Some(d) => (true, d),
        None => (false, rest),
    };
    let v = match digits
        .strip_prefix("0x")
        .or_else(|| digits.strip_prefix("0X"))
    {
        Some(h) => i64::from_str_radix(h, 16),
        None => digits.parse(),
    }
    .map_err(|_| bad())?;
    Ok(base + if neg { -v } else { v })
}

/// Whether a download of `value` may go to `e`: read-only and constant entries refuse
/// (0x06010002), a value of another length than the type's too (0x06070010). What the
/// value means is the device's to check.
pub fn check_download(e: &Entry, value: Value) -> Result<(), AbortCode> {
    if !matches!(e.access, Access::Rw | Access::Wo) {
        return Err(AbortCode::READ_ONLY);
    }
    if value.len() != e.ty.size() {
        return Err(AbortCode::LENGTH);
    }
    Ok(())
}

/// Whether `e` may be uploaded: a write-only entry refuses (0x06010001).
pub fn check_upload(e: &Entry) -> Result<(), AbortCode> {
    match e.access {
        Access::Wo => Err(AbortCode::WRITE_ONLY),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_read_as_the_eds_writes_them() {
        assert_eq!(parse_default("0", 3), Ok(0));
        assert_eq!(parse_default("-3", 3), Ok(-3));
        assert_eq!(parse_default("255", 3), Ok(255));
        assert_eq!(parse_default("0x00020192", 3), Ok(0x0002_0192));
        assert_eq!(parse_default("$NODEID", 3), Ok(3));
        assert_eq!(parse_default("$NODEID+0x180", 3), Ok(0x183));
        assert_eq!(parse_default("$NODEID + 0x200", 127), Ok(0x27F));
        assert_eq!(parse_default("$NODEID+12", 1), Ok(13));
        for bad in ["", "x", "0xZZ", "$NODEID*2", "$NODE+1"] {
            assert!(parse_default(bad, 1).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn lookups_say_which_part_is_missing() {
        const T: &[Entry] = &[Entry::new(
            0x6060,
            0,
            "Modes of operation",
            DataType::I8,
            Access::Rw,
            PdoMapping::No,
            "0",
        )];
        let at = |index, sub| Address { index, sub };
        assert_eq!(entry(T, at(0x6060, 0)).unwrap().name, "Modes of operation");
        assert_eq!(entry(T, at(0x6060, 1)), Err(AbortCode::NO_SUB));
        assert_eq!(entry(T, at(0x6061, 0)), Err(AbortCode::NO_OBJECT));
        let e = &T[0];
        assert_eq!(check_download(e, Value::i8(10)), Ok(()));
        assert_eq!(check_download(e, Value::i16(10)), Err(AbortCode::LENGTH));
    }
}
