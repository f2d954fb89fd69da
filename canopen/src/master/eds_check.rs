//! What the start-up needs of a drive, checked against the drive's EDS before the bus is
//! touched: every object it reads, writes and maps, with the access and mapping it uses.
//! A drive whose EDS lacks one would abort that SDO at start-up; here the operator learns
//! it from the file, with every missing object at once.

use crate::eds::Eds;
use crate::od::{Access, DataType};

/// How the start-up uses an object.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Use {
    /// Read over SDO.
    Read,
    /// Written over SDO (and read back).
    Write,
    /// Mapped into the shared RPDO (and so written cyclically).
    Rpdo,
    /// Mapped into the drive's TPDO.
    Tpdo,
}

/// Index, sub-index, name, type, use, and whether the start-up manages without it.
type Need = (u16, u8, &'static str, DataType, Use, bool);

/// The objects [`super::startup`] and the cyclic exchange use, in the order it uses them.
const NEEDS: &[Need] = {
    use DataType::*;
    use Use::*;
    &[
        (0x1000, 0, "device type", U32, Read, false),
        (0x1018, 1, "vendor-ID", U32, Read, false),
        (0x1018, 2, "product code", U32, Read, false),
        (0x1018, 3, "revision number", U32, Read, false),
        (0x1018, 4, "serial number", U32, Read, false),
        (0x6060, 0, "modes of operation", I8, Write, false),
        (0x6061, 0, "modes of operation display", I8, Read, false),
        (0x1400, 1, "RPDO1 COB-ID", U32, Write, false),
        (0x1400, 2, "RPDO1 transmission type", U8, Write, false),
        (0x1400, 5, "RPDO1 event timer", U16, Write, false),
        (
            0x1600,
            0,
            "RPDO1 number of mapped objects",
            U8,
            Write,
            false,
        ),
        (0x1600, 1, "RPDO1 mapping entry 1", U32, Write, false),
        (0x1600, 2, "RPDO1 mapping entry 2", U32, Write, false),
        (0x1600, 3, "RPDO1 mapping entry 3", U32, Write, false),
        (0x1600, 4, "RPDO1 mapping entry 4", U32, Write, false),
        (0x1800, 1, "TPDO1 COB-ID", U32, Write, false),
        (0x1800, 2, "TPDO1 transmission type", U8, Write, false),
        (
            0x1A00,
            0,
            "TPDO1 number of mapped objects",
            U8,
            Write,
            false,
        ),
        (0x1A00, 1, "TPDO1 mapping entry 1", U32, Write, false),
        (0x1A00, 2, "TPDO1 mapping entry 2", U32, Write, false),
        (0x1017, 0, "producer heartbeat time", U16, Write, false),
        (
            0x60C2,
            1,
            "interpolation time period value",
            U8,
            Write,
            false,
        ),
        (0x60C2, 2, "interpolation time index", I8, Write, false),
        (0x6076, 0, "motor rated torque", U32, Read, false),
        (0x608F, 1, "position encoder increments", U32, Read, true),
        (
            0x608F,
            2,
            "position encoder motor revolutions",
            U32,
            Read,
            true,
        ),
        (0x6040, 0, "controlword", U16, Write, false),
        (0x6041, 0, "statusword", U16, Tpdo, false),
        (0x603F, 0, "error code", U16, Read, true),
        (0x6064, 0, "position actual value", I32, Tpdo, false),
        (0x6071, 0, "target torque", I16, Rpdo, false),
    ]
};

/// Every way `eds` falls short of what the start-up and the cyclic exchange use, one phrase
/// each (empty: it has all of it): an object absent, of another type, not readable or not
/// writable, or not mappable where it is mapped. Objects the start-up manages without
/// (0x608F, 0x603F) may be absent.
pub fn eds_shortfalls(eds: &Eds) -> Vec<String> {
    let mut out = Vec::new();
    for &(index, sub, name, ty, how, optional) in NEEDS {
        let at = format!("0x{index:04X}:{sub:02X} ({name})");
        let Some(e) = eds.entry(index, sub) else {
            if !optional {
                out.push(format!("{at} is not in it"));
            }
            continue;
        };
        if e.ty != Some(ty) {
            out.push(format!(
                "{at} is of data type 0x{:04X}, the start-up uses 0x{:04X}",
                e.data_type, ty as u16
            ));
        }
        let readable = e.access != Access::Wo;
        let writable = matches!(e.access, Access::Rw | Access::Wo);
        let problem = match how {
            Use::Read if !readable => Some("is write-only, the start-up reads it"),
            Use::Write if !(readable && writable) => {
                Some("is not read-write, the start-up writes it and reads it back")
            }
            Use::Rpdo if !writable || !e.pdo_mapping => {
                Some("is not a writable, mappable object, the shared RPDO maps it")
            }
            Use::Tpdo if !readable || !e.pdo_mapping => {
                Some("is not a mappable object, the TPDO maps it")
            }
            _ => None,
        };
        if let Some(p) = problem {
            out.push(format!("{at} {p}"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eds::EdsEntry;

    fn full() -> Eds {
        let entries = NEEDS
            .iter()
            .map(|&(index, sub, name, ty, how, _)| EdsEntry {
                index,
                sub,
                name: name.into(),
                data_type: ty as u16,
                ty: Some(ty),
                access: if how == Use::Read || how == Use::Tpdo {
                    Access::Ro
                } else {
                    Access::Rw
                },
                pdo_mapping: matches!(how, Use::Rpdo | Use::Tpdo),
                default: "0".into(),
            })
            .collect();
        Eds {
            entries,
            ..Eds::default()
        }
    }

    #[test]
    fn a_drive_with_every_object_passes_and_each_shortfall_is_named() {
        assert_eq!(eds_shortfalls(&full()), Vec::<String>::new());
        let mut eds = full();
        // Optional objects may be missing.
        eds.entries
            .retain(|e| e.index != 0x608F && e.index != 0x603F);
        assert_eq!(eds_shortfalls(&eds), Vec::<String>::new());
        eds.entries.retain(|e| e.index != 0x60C2);
        for e in &mut eds.entries {
            match (e.index, e.sub) {
                (0x6060, 0) => e.access = Access::Ro,
                (0x6071, 0) => e.pdo_mapping = false,
                (0x6064, 0) => (e.data_type, e.ty) = (0x0007, Some(DataType::U32)),
                _ => {}
            }
        }
        assert_eq!(
            eds_shortfalls(&eds),
            [
                "0x6060:00 (modes of operation) is not read-write, the start-up writes it and reads it back",
                "0x60C2:01 (interpolation time period value) is not in it",
                "0x60C2:02 (interpolation time index) is not in it",
                "0x6064:00 (position actual value) is of data type 0x0007, the start-up uses 0x0004",
                "0x6071:00 (target torque) is not a writable, mappable object, the shared RPDO maps it",
            ]
        );
    }
}
