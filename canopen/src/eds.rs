//! Electronic data sheets (CiA 306, the INI-style EDS): a dictionary table written as one
//! ([`write()`]), and an EDS read back into its objects ([`parse`]): every variable, record and
//! array with its sub-indices, data type, access, PDO mapping and default. What a master
//! needs from a drive's EDS before it talks to the drive; what a device's table looks like
//! to the CANopen tools (python `canopen`, CANopen editors).
//!
//! ```
//! use quartet_canopen::eds::{self, Device};
//! use quartet_canopen::od::{Access, DataType, Entry, PdoMapping};
//!
//! const TABLE: &[Entry] = &[
//!     Entry::new(0x1000, 0, "Device type", DataType::U32, Access::Const, PdoMapping::No, "0x00020192"),
//!     Entry::new(0x6071, 0, "Target torque", DataType::I16, Access::Rw, PdoMapping::Rx, "0"),
//! ];
//! let text = eds::write(&Device { objects: TABLE, ..Device::example() });
//! let read = eds::parse(&text)?;
//! let torque = read.entry(0x6071, 0).expect("written");
//! assert_eq!((torque.ty, torque.access, torque.pdo_mapping), (Some(DataType::I16), Access::Rw, true));
//! assert_eq!(read.entries.len(), 2);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::BTreeMap;
use std::fmt::Write;

use crate::od::{Access, DataType, Entry, PdoMapping};

/// What an EDS says of the device beyond its dictionary.
#[derive(Clone, Copy, Debug)]
pub struct Device<'a> {
    /// A comment line at the top (where the file comes from), or empty.
    pub comment: &'a str,
    /// `FileName`.
    pub file_name: &'a str,
    /// `Description`.
    pub description: &'a str,
    /// `VendorName` and `CreatedBy`.
    pub vendor_name: &'a str,
    /// `VendorNumber`.
    pub vendor_number: u32,
    /// `ProductName`.
    pub product_name: &'a str,
    /// `ProductNumber`.
    pub product_number: u32,
    /// `RevisionNumber`.
    pub revision_number: u32,
    /// The one bit rate supported (kbit/s: 10, 20, 50, 125, 250, 500, 800 or 1000).
    pub baud_kbit: u16,
    /// `NrOfRXPDO`, `NrOfTXPDO`.
    pub pdos: (u8, u8),
    /// Objects with sub-indices and their names.
    pub records: &'a [(u16, &'a str)],
    /// Every entry, in index order.
    pub objects: &'a [Entry],
}

impl Device<'static> {
    /// A device at 1 Mbit/s with one PDO each way and nothing in its dictionary (for
    /// examples and tests: fill in the rest with struct update syntax).
    pub fn example() -> Device<'static> {
        Device {
            comment: "",
            file_name: "example.eds",
            description: "an example device",
            vendor_name: "example",
            vendor_number: 0,
            product_name: "example",
            product_number: 0,
            revision_number: 0,
            baud_kbit: 1000,
            pdos: (1, 1),
            records: &[],
            objects: &[],
        }
    }
}

const BAUD_RATES: [u16; 8] = [10, 20, 50, 125, 250, 500, 800, 1000];
const MANDATORY: [u16; 3] = [0x1000, 0x1001, 0x1018];

/// The EDS of `d`.
pub fn write(d: &Device) -> String {
    let mut o = String::new();
    if !d.comment.is_empty() {
        let _ = writeln!(o, "; {}", d.comment);
    }
    let _ = write!(
        o,
        "[FileInfo]\nFileName={}\nFileVersion=1\nFileRevision=0\nEDSVersion=4.0\n\
         Description={}\nCreatedBy={}\n\n\
         [DeviceInfo]\nVendorName={}\nVendorNumber={}\nProductName={}\n\
         ProductNumber=0x{:X}\nRevisionNumber=0x{:X}\nOrderCode=\n",
        d.file_name,
        d.description,
        d.vendor_name,
        d.vendor_name,
        d.vendor_number,
        d.product_name,
        d.product_number,
        d.revision_number
    );
    for b in BAUD_RATES {
        let _ = writeln!(o, "BaudRate_{b}={}", (b == d.baud_kbit) as u8);
    }
    let _ = write!(
        o,
        "SimpleBootUpMaster=0\nSimpleBootUpSlave=1\nGranularity=8\nDynamicChannelsSupported=0\n\
         GroupMessaging=0\nNrOfRXPDO={}\nNrOfTXPDO={}\nLSS_Supported=0\n\n\
         [DummyUsage]\nDummy0001=0\nDummy0002=1\nDummy0003=1\nDummy0004=1\nDummy0005=1\n\
         Dummy0006=1\nDummy0007=1\n\n",
        d.pdos.0, d.pdos.1
    );
    let mut indices: Vec<u16> = d.objects.iter().map(|e| e.index).collect();
    indices.dedup();
    let mandatory: Vec<u16> = indices
        .iter()
        .copied()
        .filter(|i| MANDATORY.contains(i))
        .collect();
    let optional: Vec<u16> = indices
        .iter()
        .copied()
        .filter(|i| !MANDATORY.contains(i) && *i < 0x2000 || *i >= 0x6000)
        .collect();
    let manufacturer: Vec<u16> = indices
        .iter()
        .copied()
        .filter(|i| (0x2000..0x6000).contains(i))
        .collect();
    list(&mut o, "MandatoryObjects", &mandatory);
    list(&mut o, "OptionalObjects", &optional);
    list(&mut o, "ManufacturerObjects", &manufacturer);
    for i in indices {
        let subs: Vec<&Entry> = d.objects.iter().filter(|e| e.index == i).collect();
        match d.records.iter().find(|r| r.0 == i) {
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

fn list(o: &mut String, name: &str, v: &[u16]) {
    let _ = writeln!(o, "[{name}]\nSupportedObjects={}", v.len());
    for (k, i) in v.iter().enumerate() {
        let _ = writeln!(o, "{}=0x{i:04X}", k + 1);
    }
    let _ = writeln!(o);
}

fn var(o: &mut String, section: &str, e: &Entry) {
    let _ = writeln!(
        o,
        "[{section}]\nParameterName={}\nObjectType=0x7\nDataType=0x{:04X}\nAccessType={}\n\
         DefaultValue={}\nPDOMapping={}\n",
        e.name,
        e.ty as u16,
        e.access.eds_name(),
        e.default,
        (e.map != PdoMapping::No) as u8
    );
}

/// One entry as an EDS describes it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EdsEntry {
    /// Index.
    pub index: u16,
    /// Sub-index (0 for a variable).
    pub sub: u8,
    /// `ParameterName`.
    pub name: String,
    /// `DataType` as its index (0x0007: UNSIGNED32).
    pub data_type: u16,
    /// The type, when it is one of the expedited integers.
    pub ty: Option<DataType>,
    /// `AccessType` (`rwr` and `rww` read as [`Access::Rw`]).
    pub access: Access,
    /// `PDOMapping`.
    pub pdo_mapping: bool,
    /// `DefaultValue`, as written.
    pub default: String,
}

/// A parsed EDS: its entries in index order, and its records' names.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Eds {
    /// `[DeviceInfo]`'s `ProductName`.
    pub product_name: String,
    /// Every variable, and every sub-index of the records and arrays.
    pub entries: Vec<EdsEntry>,
    /// Objects with sub-indices and their names.
    pub records: Vec<(u16, String)>,
}

impl Eds {
    /// The entry at `index`:`sub`.
    pub fn entry(&self, index: u16, sub: u8) -> Option<&EdsEntry> {
        self.entries
            .iter()
            .find(|e| e.index == index && e.sub == sub)
    }
}

/// An EDS that does not read: the line and what is wrong there.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("EDS{}: {what}", at_line(*line))]
pub struct EdsError {
    /// 1-based line (0: the file as a whole).
    pub line: usize,
    /// What is wrong.
    pub what: String,
}

fn at_line(line: usize) -> String {
    match line {
        0 => String::new(),
        n => format!(" line {n}"),
    }
}

/// The longest EDS [`parse`] reads (bytes): a drive's is tens of kilobytes.
pub const MAX_LEN: usize = 4 << 20;

type Section = BTreeMap<String, (usize, String)>;

/// Reads an EDS. Keys are matched without regard to case, as CiA 306 says; comments (`;`)
/// and blank lines are skipped; an object listed in `[MandatoryObjects]`,
/// `[OptionalObjects]` or `[ManufacturerObjects]` must have its section.
pub fn parse(text: &str) -> Result<Eds, EdsError> {
    if text.len() > MAX_LEN {
        return Err(EdsError {
            line: 0,
            what: format!(
                "{} bytes, over the {MAX_LEN} an EDS may have here",
                text.len()
            ),
        });
    }
    let sections = sections(text)?;
    let mut eds = Eds {
        product_name: sections
            .get("deviceinfo")
            .and_then(|s| s.get("productname"))
            .map(|v| v.1.clone())
            .unwrap_or_default(),
        ..Eds::default()
    };
    for index in listed(&sections)? {
        let name = format!("{index:04x}");
        let Some(s) = sections.get(&name) else {
            return Err(EdsError {
                line: 0,
                what: format!("object 0x{index:04X} is listed but has no [{index:04X}] section"),
            });
        };
        match number(s, "objecttype", &name)?.unwrap_or(7) {
            7 => eds.entries.push(entry(s, index, 0, &name)?),
            8 | 9 => {
                eds.records.push((index, text_of(s, "parametername")));
                let mut subs: Vec<(u8, &Section)> = sections
                    .iter()
                    .filter_map(|(k, v)| {
                        let sub = k.strip_prefix(&name)?.strip_prefix("sub")?;
                        Some((u8::from_str_radix(sub, 16).ok()?, v))
                    })
                    .collect();
                subs.sort_by_key(|s| s.0);
                for (sub, s) in subs {
                    eds.entries
                        .push(entry(s, index, sub, &format!("{name}sub{sub:x}"))?);
                }
            }
            // DOMAIN (2), DEFTYPE (5), DEFSTRUCT (6): no value an SDO of 4 bytes carries.
            _ => {}
        }
    }
    eds.entries.sort_by_key(|e| (e.index, e.sub));
    Ok(eds)
}

fn sections(text: &str) -> Result<BTreeMap<String, Section>, EdsError> {
    let mut out: BTreeMap<String, Section> = BTreeMap::new();
    let mut current: Option<String> = None;
    for (n, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with(';') {
            continue;
        }
        if let Some(name) = line.strip_prefix('[') {
            let Some(name) = name.strip_suffix(']') else {
                return Err(EdsError {
                    line: n + 1,
                    what: format!("section header {line:?} has no closing ]"),
                });
            };
            let name = name.trim().to_ascii_lowercase();
            out.entry(name.clone()).or_default();
            current = Some(name);
            continue;
        }
        let Some((k, v)) = line.split_once('=') else {
            return Err(EdsError {
                line: n + 1,
                what: format!("{line:?} is neither a [section] nor key=value"),
            });
        };
        let Some(section) = current.as_ref() else {
            return Err(EdsError {
                line: n + 1,
                what: "key=value before the first [section]".into(),
            });
        };
        let s = out.get_mut(section).expect("created with its header");
        s.insert(k.trim().to_ascii_lowercase(), (n + 1, v.trim().to_string()));
    }
    Ok(out)
}

/// The indices the object lists name.
fn listed(sections: &BTreeMap<String, Section>) -> Result<Vec<u16>, EdsError> {
    let mut out = Vec::new();
    for list in ["mandatoryobjects", "optionalobjects", "manufacturerobjects"] {
        let Some(s) = sections.get(list) else {
            continue;
        };
        for (k, (line, v)) in s {
            if k == "supportedobjects" {
                continue;
            }
            out.push(parse_u32(v).filter(|i| *i <= 0xFFFF).ok_or(EdsError {
                line: *line,
                what: format!("[{list}] {k}={v}: not an object index"),
            })? as u16);
        }
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

fn entry(s: &Section, index: u16, sub: u8, name: &str) -> Result<EdsEntry, EdsError> {
    let data_type = number(s, "datatype", name)?.ok_or(EdsError {
        line: 0,
        what: format!("[{name}] has no DataType"),
    })?;
    let access = match s.get("accesstype").map(|v| (v.0, v.1.to_ascii_lowercase())) {
        Some((_, a)) if a == "ro" => Access::Ro,
        Some((_, a)) if a == "const" => Access::Const,
        Some((_, a)) if a == "wo" => Access::Wo,
        Some((_, a)) if matches!(a.as_str(), "rw" | "rwr" | "rww") => Access::Rw,
        Some((line, a)) => {
            return Err(EdsError {
                line,
                what: format!("[{name}] AccessType={a}: not ro, wo, rw, rwr, rww or const"),
            })
        }
        None => {
            return Err(EdsError {
                line: 0,
                what: format!("[{name}] has no AccessType"),
            })
        }
    };
    Ok(EdsEntry {
        index,
        sub,
        name: text_of(s, "parametername"),
        data_type: data_type as u16,
        ty: DataType::of_index(data_type as u16),
        access,
        pdo_mapping: number(s, "pdomapping", name)?.unwrap_or(0) != 0,
        default: text_of(s, "defaultvalue"),
    })
}

fn text_of(s: &Section, key: &str) -> String {
    s.get(key).map(|v| v.1.clone()).unwrap_or_default()
}

fn number(s: &Section, key: &str, name: &str) -> Result<Option<u32>, EdsError> {
    match s.get(key) {
        None => Ok(None),
        Some((line, v)) => parse_u32(v).map(Some).ok_or(EdsError {
            line: *line,
            what: format!("[{name}] {key}={v}: not a number"),
        }),
    }
}

fn parse_u32(v: &str) -> Option<u32> {
    match v.strip_prefix("0x").or_else(|| v.strip_prefix("0X")) {
        Some(h) => u32::from_str_radix(h, 16).ok(),
        None => v.parse().ok(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE: &[Entry] = &[
        Entry::new(
            0x1000,
            0,
            "Device type",
            DataType::U32,
            Access::Const,
            PdoMapping::No,
            "0x00020192",
        ),
        Entry::new(
            0x1018,
            0,
            "Highest sub-index supported",
            DataType::U8,
            Access::Const,
            PdoMapping::No,
            "1",
        ),
        Entry::new(
            0x1018,
            1,
            "Vendor-ID",
            DataType::U32,
            Access::Const,
            PdoMapping::No,
            "0",
        ),
        Entry::new(
            0x2001,
            0,
            "Vendor's own",
            DataType::I32,
            Access::Ro,
            PdoMapping::Tx,
            "-3",
        ),
        Entry::new(
            0x6071,
            0,
            "Target torque",
            DataType::I16,
            Access::Rw,
            PdoMapping::Rx,
            "0",
        ),
    ];

    #[test]
    fn a_written_eds_reads_back_as_its_table() {
        let text = write(&Device {
            objects: TABLE,
            records: &[(0x1018, "Identity object")],
            ..Device::example()
        });
        let eds = parse(&text).unwrap();
        assert_eq!(eds.records, [(0x1018, "Identity object".to_string())]);
        assert_eq!(eds.product_name, "example");
        assert_eq!(eds.entries.len(), TABLE.len());
        for (got, want) in eds.entries.iter().zip(TABLE) {
            assert_eq!(
                (
                    got.index,
                    got.sub,
                    got.name.as_str(),
                    got.ty,
                    got.access,
                    got.default.as_str()
                ),
                (
                    want.index,
                    want.sub,
                    want.name,
                    Some(want.ty),
                    want.access,
                    want.default
                )
            );
            assert_eq!(got.pdo_mapping, want.map != PdoMapping::No);
        }
        assert!(
            text.contains("[ManufacturerObjects]\nSupportedObjects=1\n1=0x2001\n"),
            "{text}"
        );
        assert!(text.contains("BaudRate_1000=1\n") && text.contains("BaudRate_500=0\n"));
    }

    #[test]
    fn eds_of_other_tools_read_with_their_liberties() {
        // Lower-case sections and keys, spaces, comments, rww, an array, a string.
        let text = "; a vendor's file\n[deviceinfo]\nproductname = Drive X\n\
                    [OptionalObjects]\nSupportedObjects=3\n1=0x6040\n2=0x1008\n3=0x1600\n\
                    [6040]\nParameterName=Controlword\nObjectType=0x7\nDataType=0x0006\nAccessType=rww\nPDOMapping=1\n\
                    [1008]\nParameterName=Manufacturer device name\nDataType=0x0009\nAccessType=const\nDefaultValue=X\n\
                    [1600]\nParameterName=RPDO1 mapping\nObjectType=8\nSubNumber=2\n\
                    [1600sub0]\nParameterName=Count\nDataType=0x0005\nAccessType=rw\nDefaultValue=1\n\
                    [1600sub1]\nParameterName=Entry 1\nDataType=0x0007\nAccessType=rw\nDefaultValue=0x60400010\n";
        let eds = parse(text).unwrap();
        assert_eq!(eds.product_name, "Drive X");
        let cw = eds.entry(0x6040, 0).unwrap();
        assert_eq!(
            (cw.access, cw.ty, cw.pdo_mapping),
            (Access::Rw, Some(DataType::U16), true)
        );
        let name = eds.entry(0x1008, 0).unwrap();
        assert_eq!((name.data_type, name.ty), (0x0009, None));
        assert_eq!(eds.entry(0x1600, 1).unwrap().default, "0x60400010");
        assert_eq!(eds.entries.len(), 4);
    }

    #[test]
    fn a_bad_eds_names_its_line() {
        let e = |t: &str| parse(t).unwrap_err().to_string();
        assert_eq!(
            e("[FileInfo\n"),
            "EDS line 1: section header \"[FileInfo\" has no closing ]"
        );
        assert_eq!(
            e("Key=1\n"),
            "EDS line 1: key=value before the first [section]"
        );
        assert_eq!(
            e("[A]\njunk\n"),
            "EDS line 2: \"junk\" is neither a [section] nor key=value"
        );
        assert_eq!(
            e("[OptionalObjects]\n1=0x6040\n"),
            "EDS: object 0x6040 is listed but has no [6040] section"
        );
        assert_eq!(
            e("[OptionalObjects]\n1=0x6040\n[6040]\nDataType=0x6\nAccessType=rx\n"),
            "EDS line 5: [6040] AccessType=rx: not ro, wo, rw, rwr, rww or const"
        );
        assert_eq!(
            e("[OptionalObjects]\n1=zz\n"),
            "EDS line 2: [optionalobjects] 1=zz: not an object index"
        );
    }
}
