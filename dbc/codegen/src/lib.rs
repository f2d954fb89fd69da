//! quartet-dbc-codegen: the Rust codec generated from a DBC, run by quartet-dbc's build
//! script on `quartet.dbc`.
//!
//! The DBC is the single source of truth: identifiers, bit positions, scaling, ranges, value
//! tables, comments and cycle times all come from it, so editing a factor there changes the
//! generated code at the next build. The generator refuses (with a message naming the message
//! and signal) anything the runtime does not implement: extended identifiers, multiplexing,
//! big-endian signals, overlapping signals, a misplaced Crc.
//!
//! Output (`$OUT_DIR/quartet_codec.rs`):
//! - `static` metadata for every message and signal (`MESSAGES`), used by the generic
//!   encoder/decoder, the bus-load calculator and the CLI;
//! - one typed struct per message *family*: messages named `<Base><N>` with identical layouts
//!   (e.g. `DriveFeedback1..4`) share one type that carries the node number;
//! - one enum per value table with at least two entries;
//! - `Message` (every family) and `decode(id, data)`.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use can_dbc::{
    AttributeValue, ByteOrder, Comment, Dbc, MessageId, MultiplexIndicator, NumericValue, ValueType,
};

/// Why the generator refuses a DBC: one line naming the message and signal.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CodegenError(pub String);

impl std::fmt::Display for CodegenError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CodegenError {}

macro_rules! fail {
    ($($arg:tt)*) => {
        return Err(CodegenError(format!($($arg)*)))
    };
}

/// The codec for a DBC's text (what `quartet-dbc`'s build script writes to
/// `$OUT_DIR/quartet_codec.rs`), or why the DBC is refused. Every cyclic message must carry
/// E2E protection (quartet.dbc's rule).
pub fn generate(dbc_text: &str) -> Result<String, CodegenError> {
    generate_with(dbc_text, &Options { require_e2e: true })
}

/// What a protocol demands of its DBC beyond what the generator supports.
#[derive(Clone, Copy, Debug)]
pub struct Options {
    /// Every cyclic message needs `AliveCounter` and `Crc` signals (quartet.dbc); CANopen
    /// (cia402.dbc) has neither and relies on the CAN CRC, deadlines and heartbeats.
    pub require_e2e: bool,
}

/// As [`generate`], with the protocol's own rules.
pub fn generate_with(dbc_text: &str, opts: &Options) -> Result<String, CodegenError> {
    let dbc = Dbc::try_from(dbc_text).map_err(|e| CodegenError(format!("cannot parse: {e:?}")))?;
    generate_checked(&dbc, opts)
}

/// A signal as the generator needs it.
#[derive(Clone, PartialEq)]
struct Sig {
    name: String,
    start: u32,
    size: u32,
    signed: bool,
    factor: f64,
    offset: f64,
    min: f64,
    max: f64,
    unit: String,
    comment: String,
    values: Vec<(i64, String)>,
    receivers: Vec<String>,
}

/// How the typed API exposes a signal.
enum Kind {
    /// Value table with two or more entries: an enum type.
    Enum(String),
    /// One bit without a value table.
    Bool,
    /// factor 1, offset 0: an integer of the given Rust type.
    Int(&'static str),
    /// Anything else: f64 in physical units.
    Float,
}

struct Msg {
    name: String,
    id: u16,
    dlc: usize,
    cycle_ms: Option<u32>,
    transmitter: String,
    comment: String,
    signals: Vec<Sig>,
    crc_byte: Option<usize>,
    counter: Option<usize>,
}

fn num(v: &NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => *u as f64,
        NumericValue::Int(i) => *i as f64,
        NumericValue::Double(d) => *d,
    }
}

fn collect(dbc: &Dbc, opts: &Options) -> Result<Vec<Msg>, CodegenError> {
    let mut out = Vec::new();
    for m in &dbc.messages {
        let id = match m.id {
            MessageId::Standard(id) if id <= 0x7FF => id,
            _ => fail!("message {}: only 11-bit identifiers are supported", m.name),
        };
        if m.size > 8 {
            fail!(
                "message {}: DLC {} exceeds classical CAN's 8 bytes",
                m.name,
                m.size
            );
        }
        let dlc = m.size as usize;
        let cycle_ms = match dbc.message_attribute(m.id, "GenMsgCycleTime") {
            Some(AttributeValue::Uint(v)) if *v > 0 => Some(*v as u32),
            Some(AttributeValue::Int(v)) if *v > 0 => Some(*v as u32),
            Some(AttributeValue::Double(v)) if *v > 0.0 => Some(*v as u32),
            _ => None,
        };
        let mut signals = Vec::new();
        let mut used = 0u64;
        for s in &m.signals {
            let ctx = format!("signal {}.{}", m.name, s.name);
            if s.multiplexer_indicator != MultiplexIndicator::Plain {
                fail!("{ctx}: multiplexed signals are not supported");
            }
            if s.byte_order != ByteOrder::LittleEndian {
                fail!("{ctx}: big-endian (Motorola) signals are not supported; use @1");
            }
            let (start, size) = (s.start_bit as u32, s.size as u32);
            if size == 0 || size > 64 || start + size > 8 * dlc as u32 {
                fail!(
                    "{ctx}: bits {start}..{} do not fit in {dlc} bytes",
                    start + size
                );
            }
            let mask = if size == 64 {
                u64::MAX
            } else {
                ((1u64 << size) - 1) << start
            };
            if used & mask != 0 {
                fail!("{ctx}: overlaps another signal");
            }
            used |= mask;
            if s.factor == 0.0 {
                fail!("{ctx}: factor must not be zero");
            }
            // The accessor `snake(name)` must not shadow a method every message has.
            const RESERVED: [&str; 9] = [
                "new", "node", "id", "def", "data", "to_frame", "decode", "seal", "crc_ok",
            ];
            if RESERVED.contains(&snake(&s.name).as_str()) {
                fail!(
                    "{ctx}: the name is taken by a method every message has ({}); rename the signal",
                    RESERVED.join(", ")
                );
            }
            let comment = dbc.signal_comment(m.id, &s.name).unwrap_or("").to_string();
            let mut values: Vec<(i64, String)> = dbc
                .value_descriptions_for_signal(m.id, &s.name)
                .map(|v| v.iter().map(|d| (d.id, d.description.clone())).collect())
                .unwrap_or_default();
            values.sort();
            signals.push(Sig {
                name: s.name.clone(),
                start,
                size,
                signed: s.value_type == ValueType::Signed,
                factor: s.factor,
                offset: s.offset,
                min: num(&s.min),
                max: num(&s.max),
                unit: s.unit.clone(),
                comment,
                values,
                receivers: s.receivers.clone(),
            });
        }
        let crc = signals.iter().position(|s| s.name == "Crc");
        let counter = signals.iter().position(|s| s.name == "AliveCounter");
        let crc_byte = match crc {
            None => None,
            Some(i) => {
                let s = &signals[i];
                if s.size != 8 || s.start % 8 != 0 || s.signed || s.factor != 1.0 || s.offset != 0.0
                {
                    fail!(
                    "message {}: Crc must be one whole unsigned byte (start multiple of 8, size 8, factor 1)",
                    m.name
                );
                }
                Some((s.start / 8) as usize)
            }
        };
        if let Some(i) = counter {
            let s = &signals[i];
            if s.size != 4 || s.signed || s.factor != 1.0 || s.offset != 0.0 {
                fail!(
                    "message {}: AliveCounter must be a 4-bit unsigned raw counter",
                    m.name
                );
            }
        }
        if opts.require_e2e && cycle_ms.is_some() && (crc.is_none() || counter.is_none()) {
            fail!(
                "message {}: every cyclic message needs AliveCounter and Crc signals",
                m.name
            );
        }
        let comment = dbc.message_comment(m.id).unwrap_or("").to_string();
        out.push(Msg {
            name: m.name.clone(),
            id,
            dlc,
            cycle_ms,
            transmitter: m.transmitter.clone().unwrap_or_default(),
            comment,
            signals,
            crc_byte,
            counter,
        });
    }
    out.sort_by_key(|m| m.id);
    Ok(out)
}

/// Splits `DriveFeedback3` into (`DriveFeedback`, Some(3)).
fn split_node(name: &str) -> (&str, Option<u8>) {
    let base = name.trim_end_matches(|c: char| c.is_ascii_digit());
    if base.len() == name.len() || base.is_empty() {
        return (name, None);
    }
    match name[base.len()..].parse::<u8>() {
        Ok(n) => (base, Some(n)),
        Err(_) => (name, None),
    }
}

fn same_layout(a: &Msg, b: &Msg) -> bool {
    a.dlc == b.dlc
        && a.cycle_ms == b.cycle_ms
        && a.signals.len() == b.signals.len()
        && a.signals.iter().zip(&b.signals).all(|(x, y)| {
            x.name == y.name
                && x.start == y.start
                && x.size == y.size
                && x.signed == y.signed
                && x.factor == y.factor
                && x.offset == y.offset
                && x.min == y.min
                && x.max == y.max
                && x.unit == y.unit
                && x.values == y.values
        })
}

/// A typed Rust message: one DBC message, or a family of identical per-node messages.
struct Family<'a> {
    rust: String,
    /// (node, index into the message list); node is None for a single message.
    members: Vec<(Option<u8>, usize)>,
    first: &'a Msg,
}

fn families(msgs: &[Msg]) -> Vec<Family<'_>> {
    let mut by_base: BTreeMap<&str, Vec<(u8, usize)>> = BTreeMap::new();
    for (i, m) in msgs.iter().enumerate() {
        if let (base, Some(n)) = split_node(&m.name) {
            by_base.entry(base).or_default().push((n, i));
        }
    }
    let mut fams = Vec::new();
    let mut taken = vec![false; msgs.len()];
    for (base, mut members) in by_base {
        members.sort();
        let first = &msgs[members[0].1];
        let uniform = members.len() >= 2
            && members.iter().all(|&(_, i)| same_layout(first, &msgs[i]))
            && members.windows(2).all(|w| w[0].0 != w[1].0)
            && !msgs.iter().any(|m| m.name == base);
        if uniform {
            for &(_, i) in &members {
                taken[i] = true;
            }
            fams.push(Family {
                rust: base.to_string(),
                members: members.iter().map(|&(n, i)| (Some(n), i)).collect(),
                first,
            });
        }
    }
    for (i, m) in msgs.iter().enumerate() {
        if !taken[i] {
            fams.push(Family {
                rust: m.name.clone(),
                members: vec![(None, i)],
                first: m,
            });
        }
    }
    fams.sort_by_key(|f| msgs[f.members[0].1].id);
    fams
}

fn snake(name: &str) -> String {
    let mut out = String::new();
    let chars: Vec<char> = name.chars().collect();
    for (i, &c) in chars.iter().enumerate() {
        if c.is_ascii_uppercase() {
            let prev_lower = i > 0 && (chars[i - 1].is_ascii_lowercase());
            let next_lower = i + 1 < chars.len() && chars[i + 1].is_ascii_lowercase();
            let prev_upper = i > 0 && chars[i - 1].is_ascii_uppercase();
            if i > 0 && (prev_lower || (prev_upper && next_lower)) {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

fn shouty(name: &str) -> String {
    snake(name).to_ascii_uppercase()
}

fn unit_suffix(unit: &str) -> String {
    let u: String = match unit {
        "%" => "pct".into(),
        u => u
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect::<String>()
            .to_ascii_lowercase(),
    };
    if u.is_empty() {
        u
    } else {
        format!("_{u}")
    }
}

fn int_type(s: &Sig) -> &'static str {
    match (s.signed, s.size) {
        (false, 0..=8) => "u8",
        (false, 9..=16) => "u16",
        (false, 17..=32) => "u32",
        (false, _) => "u64",
        (true, 0..=8) => "i8",
        (true, 9..=16) => "i16",
        (true, 17..=32) => "i32",
        (true, _) => "i64",
    }
}

fn enum_name(s: &Sig) -> String {
    split_node(&s.name).0.to_string()
}

fn kind(s: &Sig) -> Kind {
    if s.values.len() >= 2 && s.factor == 1.0 && s.offset == 0.0 {
        Kind::Enum(enum_name(s))
    } else if s.size == 1 && s.factor == 1.0 && s.offset == 0.0 {
        Kind::Bool
    } else if s.factor == 1.0 && s.offset == 0.0 {
        Kind::Int(int_type(s))
    } else {
        Kind::Float
    }
}

/// Does the value table name every raw value in [min, max]?
fn table_complete(s: &Sig) -> bool {
    let (lo, hi) = (s.min as i64, s.max as i64);
    hi - lo < 4096 && (lo..=hi).all(|v| s.values.iter().any(|(k, _)| *k == v))
}

fn rust_str(s: &str) -> String {
    format!("{s:?}")
}

fn f64_lit(v: f64) -> String {
    let s = format!("{v:?}");
    if s.contains('.') || s.contains('e') || s.contains("inf") || s.contains("NaN") {
        s
    } else {
        format!("{s}.0")
    }
}

fn doc(out: &mut String, indent: &str, text: &str) {
    for line in text.lines() {
        let _ = writeln!(out, "{indent}/// {line}");
    }
}

/// The codec for a parsed DBC, or why it is refused.
pub fn generate_from(dbc: &Dbc) -> Result<String, CodegenError> {
    generate_checked(dbc, &Options { require_e2e: true })
}

fn generate_checked(dbc: &Dbc, opts: &Options) -> Result<String, CodegenError> {
    let msgs = collect(dbc, opts)?;
    let fams = families(&msgs);
    let mut o = String::new();
    let _ = writeln!(
        o,
        "// @generated by quartet-dbc-codegen from quartet.dbc. Do not edit: edit the DBC.\n"
    );

    let bitrate = match dbc
        .attribute_values_database
        .iter()
        .find(|a| a.name == "Baudrate")
        .map(|a| &a.value)
        .or_else(|| dbc.attribute_default("Baudrate"))
    {
        Some(AttributeValue::Uint(v)) => *v as u32,
        Some(AttributeValue::Int(v)) => *v as u32,
        Some(AttributeValue::Double(v)) => *v as u32,
        _ => fail!("the database needs a Baudrate attribute (bit/s)"),
    };
    let db_comment = dbc
        .comments
        .iter()
        .find_map(|c| match c {
            Comment::Plain { comment } => Some(comment.clone()),
            _ => None,
        })
        .unwrap_or_default();
    let _ = writeln!(
        o,
        "/// Nominal bit rate of the bus, from the database attribute `Baudrate` (bit/s)."
    );
    let _ = writeln!(o, "pub const BITRATE: u32 = {bitrate};");
    let _ = writeln!(o, "/// The database comment of quartet.dbc.");
    let _ = writeln!(
        o,
        "pub const DATABASE_COMMENT: &str = {};",
        rust_str(&db_comment)
    );

    // ---- metadata ----
    for m in &msgs {
        let _ = writeln!(
            o,
            "static SIGNALS_{}: [SignalDef; {}] = [",
            shouty(&m.name),
            m.signals.len()
        );
        for s in &m.signals {
            let values: Vec<String> = s
                .values
                .iter()
                .map(|(k, v)| format!("({k}, {})", rust_str(v)))
                .collect();
            let receivers: Vec<String> = s.receivers.iter().map(|r| rust_str(r)).collect();
            let _ = writeln!(
                o,
                "    SignalDef {{ name: {}, start_bit: {}, size: {}, signed: {}, factor: {}, offset: {}, min: {}, max: {}, unit: {}, comment: {}, values: &[{}], receivers: &[{}] }},",
                rust_str(&s.name),
                s.start,
                s.size,
                s.signed,
                f64_lit(s.factor),
                f64_lit(s.offset),
                f64_lit(s.min),
                f64_lit(s.max),
                rust_str(&s.unit),
                rust_str(&s.comment),
                values.join(", "),
                receivers.join(", ")
            );
        }
        let _ = writeln!(o, "];");
    }
    let _ = writeln!(
        o,
        "/// Every message of quartet.dbc, sorted by identifier (= arbitration priority)."
    );
    let _ = writeln!(o, "pub static MESSAGES: [MessageDef; {}] = [", msgs.len());
    for m in &msgs {
        let _ = writeln!(
            o,
            "    MessageDef {{ name: {}, id: {:#05x}, dlc: {}, cycle_time_ms: {}, transmitter: {}, comment: {}, signals: &SIGNALS_{}, crc_byte: {}, counter: {} }},",
            rust_str(&m.name),
            m.id,
            m.dlc,
            m.cycle_ms.map_or("None".into(), |c| format!("Some({c})")),
            rust_str(&m.transmitter),
            rust_str(&m.comment),
            shouty(&m.name),
            m.crc_byte.map_or("None".into(), |c| format!("Some({c})")),
            m.counter.map_or("None".into(), |c| format!("Some({c})")),
        );
    }
    let _ = writeln!(o, "];\n");

    // ---- enums from value tables ----
    let mut enums: BTreeMap<String, Sig> = BTreeMap::new();
    for m in &msgs {
        for s in &m.signals {
            if let Kind::Enum(name) = kind(s) {
                match enums.get(&name) {
                    Some(prev) if prev.values != s.values || prev.size != s.size || prev.signed != s.signed => fail!(
                        "value tables named {name} differ between signals ({} in {}); give them distinct names",
                        s.name, m.name
                    ),
                    Some(_) => {}
                    None => {
                        enums.insert(name, s.clone());
                    }
                }
            }
        }
    }
    for (name, s) in &enums {
        gen_enum(&mut o, name, s);
    }

    // ---- typed messages ----
    for f in &fams {
        gen_family(&mut o, f, &msgs);
    }

    // ---- the Message enum and decode ----
    let _ = writeln!(o, "/// Any message of quartet.dbc, decoded and validated.");
    let _ = writeln!(o, "#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]");
    let _ = writeln!(o, "pub enum Message {{");
    for f in &fams {
        let _ = writeln!(o, "    /// See [`{0}`].\n    {0}({0}),", f.rust);
    }
    let _ = writeln!(o, "}}\n");
    let _ = writeln!(o, "impl Message {{");
    let _ = writeln!(o, "    /// The CAN identifier of this message.\n    pub fn id(&self) -> u16 {{\n        match self {{");
    for f in &fams {
        let _ = writeln!(o, "            Message::{0}(m) => m.id(),", f.rust);
    }
    let _ = writeln!(o, "        }}\n    }}");
    let _ = writeln!(o, "    /// The DBC metadata of this message.\n    pub fn def(&self) -> &'static MessageDef {{\n        match self {{");
    for f in &fams {
        let _ = writeln!(o, "            Message::{0}(m) => m.def(),", f.rust);
    }
    let _ = writeln!(o, "        }}\n    }}");
    let _ = writeln!(
        o,
        "    /// The payload bytes.\n    pub fn data(&self) -> &[u8] {{\n        match self {{"
    );
    for f in &fams {
        let _ = writeln!(o, "            Message::{0}(m) => m.data(),", f.rust);
    }
    let _ = writeln!(o, "        }}\n    }}");
    let _ = writeln!(o, "}}\n");
    let _ = writeln!(o, "/// Decodes and validates a frame: known identifier, exact length, CRC, every signal in range.");
    let _ = writeln!(o, "/// Real-time safe: no allocation.");
    let _ = writeln!(
        o,
        "pub fn decode(id: u16, data: &[u8]) -> Result<Message, DecodeError> {{"
    );
    let _ = writeln!(o, "    match id {{");
    for f in &fams {
        let ids: Vec<String> = f
            .members
            .iter()
            .map(|&(_, i)| format!("{:#05x}", msgs[i].id))
            .collect();
        let _ = writeln!(
            o,
            "        {} => {}::decode(id, data).map(Message::{}),",
            ids.join(" | "),
            f.rust,
            f.rust
        );
    }
    let _ = writeln!(
        o,
        "        _ => Err(DecodeError::UnknownId {{ id: id as u32 }}),\n    }}\n}}"
    );
    Ok(o)
}

fn gen_enum(o: &mut String, name: &str, s: &Sig) {
    let ty = int_type(s);
    let complete = table_complete(s);
    let _ = writeln!(
        o,
        "/// Value table `{name}` of quartet.dbc (signal `{}`).",
        s.name
    );
    let _ = writeln!(o, "#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]");
    let _ = writeln!(o, "pub enum {name} {{");
    for (k, v) in &s.values {
        let _ = writeln!(o, "    /// Raw value {k}.\n    {v},");
    }
    if !complete {
        let _ = writeln!(
            o,
            "    /// A raw value in range that the value table does not name.\n    Other({ty}),"
        );
    }
    let _ = writeln!(o, "}}\n");
    let _ = writeln!(o, "impl {name} {{");
    let _ = writeln!(o, "    /// The raw value on the wire.\n    pub const fn raw(self) -> {ty} {{\n        match self {{");
    for (k, v) in &s.values {
        let _ = writeln!(o, "            {name}::{v} => {k},");
    }
    if !complete {
        let _ = writeln!(o, "            {name}::Other(raw) => raw,");
    }
    let _ = writeln!(o, "        }}\n    }}");
    let _ = writeln!(
        o,
        "    /// The variant for a raw value; `None` when the raw value is outside the signal's range.\n    pub const fn from_raw(raw: {ty}) -> Option<Self> {{\n        match raw {{"
    );
    for (k, v) in &s.values {
        let _ = writeln!(o, "            {k} => Some({name}::{v}),");
    }
    if complete {
        let _ = writeln!(o, "            _ => None,");
    } else {
        let _ = writeln!(
            o,
            "            r if (r as f64) >= {} && (r as f64) <= {} => Some({name}::Other(r)),\n            _ => None,",
            f64_lit(s.min),
            f64_lit(s.max)
        );
    }
    let _ = writeln!(o, "        }}\n    }}");
    let _ = writeln!(o, "    /// The label in the value table (`\"Other\"` for unnamed values).\n    pub const fn label(self) -> &'static str {{\n        match self {{");
    for (_, v) in &s.values {
        let _ = writeln!(o, "            {name}::{v} => {},", rust_str(v));
    }
    if !complete {
        let _ = writeln!(o, "            {name}::Other(_) => \"Other\",");
    }
    let _ = writeln!(o, "        }}\n    }}\n}}\n");
}

fn gen_family(o: &mut String, f: &Family, msgs: &[Msg]) {
    let m = f.first;
    let name = &f.rust;
    let dlc = m.dlc;
    let sigs = format!("SIGNALS_{}", shouty(&m.name));
    let is_family = f.members[0].0.is_some();
    let member_names: Vec<&str> = f
        .members
        .iter()
        .map(|&(_, i)| msgs[i].name.as_str())
        .collect();

    if !m.comment.is_empty() {
        doc(o, "", &m.comment);
        let _ = writeln!(o, "///");
    }
    if is_family {
        let _ = writeln!(
            o,
            "/// One type for the DBC messages {} (identical layouts, one per node).",
            member_names.join(", ")
        );
    }
    let _ = writeln!(o, "#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]");
    let _ = writeln!(o, "pub struct {name} {{");
    if is_family {
        let _ = writeln!(o, "    node: u8,");
    }
    let _ = writeln!(o, "    data: [u8; {dlc}],\n}}\n");
    let _ = writeln!(o, "impl {name} {{");
    // constants
    let ids: Vec<String> = f
        .members
        .iter()
        .map(|&(_, i)| format!("{:#05x}", msgs[i].id))
        .collect();
    let def_idx: Vec<usize> = f.members.iter().map(|&(_, i)| i).collect();
    if is_family {
        let nodes: Vec<String> = f
            .members
            .iter()
            .map(|&(n, _)| n.unwrap().to_string())
            .collect();
        let _ = writeln!(o, "    /// Node numbers of the family members, in identifier order.\n    pub const NODES: [u8; {}] = [{}];", nodes.len(), nodes.join(", "));
        let _ = writeln!(o, "    /// CAN identifiers of the family members, in the order of [`Self::NODES`].\n    pub const IDS: [u16; {}] = [{}];", ids.len(), ids.join(", "));
    } else {
        let _ = writeln!(
            o,
            "    /// CAN identifier.\n    pub const ID: u16 = {};",
            ids[0]
        );
    }
    let _ = writeln!(
        o,
        "    /// Data length in bytes.\n    pub const DLC: usize = {dlc};"
    );
    let _ = writeln!(
        o,
        "    /// `GenMsgCycleTime` in ms; `None` for event-driven messages.\n    pub const CYCLE_TIME_MS: Option<u32> = {};",
        m.cycle_ms.map_or("None".into(), |c| format!("Some({c})"))
    );

    // constructors and identity
    if is_family {
        let _ = writeln!(o, "    /// A message for `node` with every signal raw 0; `None` for a node not in [`Self::NODES`].");
        let _ = writeln!(o, "    pub const fn new(node: u8) -> Option<Self> {{\n        let mut i = 0;\n        while i < Self::NODES.len() {{\n            if Self::NODES[i] == node {{\n                return Some(Self {{ node, data: [0; {dlc}] }});\n            }}\n            i += 1;\n        }}\n        None\n    }}");
        let _ = writeln!(
            o,
            "    /// The node number for a CAN identifier of this family."
        );
        let _ = writeln!(o, "    pub const fn node_of(id: u16) -> Option<u8> {{\n        let mut i = 0;\n        while i < Self::IDS.len() {{\n            if Self::IDS[i] == id {{\n                return Some(Self::NODES[i]);\n            }}\n            i += 1;\n        }}\n        None\n    }}");
        let _ = writeln!(o, "    /// The node (drive) number this message belongs to.\n    pub const fn node(&self) -> u8 {{\n        self.node\n    }}");
        let _ = writeln!(o, "    /// The CAN identifier of this message.\n    pub const fn id(&self) -> u16 {{\n        match self.node {{");
        for &(n, i) in &f.members {
            let _ = writeln!(o, "            {} => {:#05x},", n.unwrap(), msgs[i].id);
        }
        let _ = writeln!(o, "            _ => unreachable!(),\n        }}\n    }}");
        let _ = writeln!(o, "    /// The DBC metadata of this message.\n    pub fn def(&self) -> &'static MessageDef {{\n        match self.node {{");
        for (&(n, _), idx) in f.members.iter().zip(&def_idx) {
            let _ = writeln!(o, "            {} => &MESSAGES[{idx}],", n.unwrap());
        }
        let _ = writeln!(o, "            _ => unreachable!(),\n        }}\n    }}");
    } else {
        let _ = writeln!(o, "    /// A message with every signal raw 0.\n    pub const fn new() -> Self {{\n        Self {{ data: [0; {dlc}] }}\n    }}");
        let _ = writeln!(o, "    /// The CAN identifier of this message.\n    pub const fn id(&self) -> u16 {{\n        Self::ID\n    }}");
        let _ = writeln!(o, "    /// The DBC metadata of this message.\n    pub fn def(&self) -> &'static MessageDef {{\n        &MESSAGES[{}]\n    }}", def_idx[0]);
    }
    let _ = writeln!(o, "    /// The payload bytes.\n    pub const fn data(&self) -> &[u8; {dlc}] {{\n        &self.data\n    }}");
    let _ = writeln!(o, "    /// The frame to put on the bus (payload as it is: call `seal` first).\n    pub fn to_frame(&self) -> CanFrame {{\n        CanFrame::from_std(self.id(), &self.data)\n    }}");

    // decode
    let _ = writeln!(o, "    /// Decodes and validates: identifier of this type, exact length, CRC, every signal in range.");
    let _ = writeln!(o, "    /// Real-time safe: no allocation.");
    let _ = writeln!(
        o,
        "    pub fn decode(id: u16, data: &[u8]) -> Result<Self, DecodeError> {{"
    );
    if is_family {
        let _ = writeln!(o, "        let node = Self::node_of(id).ok_or(DecodeError::UnknownId {{ id: id as u32 }})?;");
    } else {
        let _ = writeln!(o, "        if id != Self::ID {{\n            return Err(DecodeError::UnknownId {{ id: id as u32 }});\n        }}");
    }
    let _ = writeln!(
        o,
        "        let mut msg = Self {{ {}data: [0; {dlc}] }};",
        if is_family { "node, " } else { "" }
    );
    let _ = writeln!(o, "        let def = msg.def();");
    let _ = writeln!(o, "        if data.len() != {dlc} {{\n            return Err(DecodeError::WrongLength {{ message: def.name, id, expected: {dlc}, actual: data.len() }});\n        }}");
    let _ = writeln!(o, "        msg.data.copy_from_slice(data);");
    let _ = writeln!(o, "        def.validate(data)?;\n        Ok(msg)\n    }}");

    // signals
    for (j, s) in m.signals.iter().enumerate() {
        let sn = snake(&s.name);
        let sref = format!("{sigs}[{j}]");
        let mut d = String::new();
        if !s.comment.is_empty() {
            d.push_str(&s.comment);
            d.push('\n');
        }
        let range = if s.unit.is_empty() {
            format!("Range [{}, {}].", s.min, s.max)
        } else {
            format!("Range [{}, {}] {}.", s.min, s.max, s.unit)
        };
        let scale = format!(
            "Bits {}..{} (Intel), raw × {} + {}. {range}",
            s.start,
            s.start + s.size,
            s.factor,
            s.offset
        );
        if s.name == "Crc" {
            doc(
                o,
                "    ",
                &format!(
                    "The CRC-8/SAE-J1850 carried in byte {}.",
                    m.crc_byte.unwrap()
                ),
            );
            let _ = writeln!(
                o,
                "    pub const fn crc(&self) -> u8 {{\n        self.data[{}]\n    }}",
                m.crc_byte.unwrap()
            );
            let _ = writeln!(o, "    /// Does the carried CRC match the one computed over identifier and payload?\n    pub fn crc_ok(&self) -> bool {{\n        self.crc() == crate::e2e::frame_crc(self.id(), &self.data, {})\n    }}", m.crc_byte.unwrap());
            continue;
        }
        if s.name == "AliveCounter" {
            doc(o, "    ", &format!("{d}{scale}"));
            let _ = writeln!(o, "    pub fn alive_counter(&self) -> u8 {{\n        {sref}.raw_bits(&self.data) as u8\n    }}");
            continue;
        }
        match kind(s) {
            Kind::Enum(en) => {
                let ty = int_type(s);
                doc(o, "    ", &format!("{d}{scale}"));
                let _ = writeln!(o, "    pub fn {sn}(&self) -> {en} {{\n        {en}::from_raw({sref}.raw(&self.data) as {ty}).expect(\"validated on decode or set by the typed setter\")\n    }}");
                let _ = writeln!(o, "    /// Sets `{}`.\n    pub fn set_{sn}(&mut self, value: {en}) -> &mut Self {{\n        {sref}.write_raw(&mut self.data, value.raw() as i64);\n        self\n    }}", s.name);
            }
            Kind::Bool => {
                doc(o, "    ", &format!("{d}{scale}"));
                let _ = writeln!(o, "    pub fn {sn}(&self) -> bool {{\n        {sref}.raw_bits(&self.data) != 0\n    }}");
                let _ = writeln!(o, "    /// Sets `{}`.\n    pub fn set_{sn}(&mut self, value: bool) -> &mut Self {{\n        {sref}.write_raw(&mut self.data, value as i64);\n        self\n    }}", s.name);
            }
            Kind::Int(ty) => {
                doc(o, "    ", &format!("{d}{scale}"));
                let _ = writeln!(o, "    pub fn {sn}(&self) -> {ty} {{\n        {sref}.raw(&self.data) as {ty}\n    }}");
                let _ = writeln!(o, "    /// Sets `{}`; a value outside its range is an error and leaves the message unchanged.\n    pub fn set_{sn}(&mut self, value: {ty}) -> Result<&mut Self, EncodeError> {{\n        {sref}.encode(&mut self.data, value as f64)?;\n        Ok(self)\n    }}", s.name);
            }
            Kind::Float => {
                let fname = if sn.ends_with(&unit_suffix(&s.unit)) {
                    sn.clone()
                } else {
                    format!("{sn}{}", unit_suffix(&s.unit))
                };
                doc(o, "    ", &format!("{d}{scale}"));
                let _ = writeln!(
                    o,
                    "    pub fn {fname}(&self) -> f64 {{\n        {sref}.phys(&self.data)\n    }}"
                );
                let _ = writeln!(o, "    /// Raw (integer) value of `{}`.\n    pub fn {sn}_raw(&self) -> i64 {{\n        {sref}.raw(&self.data)\n    }}", s.name);
                let _ = writeln!(o, "    /// Sets `{}`, rounding to the nearest raw step; a value outside its range is an error and leaves the message unchanged.\n    pub fn set_{fname}(&mut self, value: f64) -> Result<&mut Self, EncodeError> {{\n        {sref}.encode(&mut self.data, value)?;\n        Ok(self)\n    }}", s.name);
            }
        }
    }
    gen_indexed(o, m);
    if let (Some(ci), Some(cb)) = (m.counter, m.crc_byte) {
        let _ = writeln!(o, "    /// Writes the alive counter (mod 16) and then the CRC: the last step before sending.\n    /// Real-time safe.");
        let _ = writeln!(o, "    pub fn seal(&mut self, counter: u8) -> CanFrame {{\n        {sigs}[{ci}].write_raw(&mut self.data, (counter & 0x0F) as i64);\n        self.data[{cb}] = crate::e2e::frame_crc(self.id(), &self.data, {cb});\n        self.to_frame()\n    }}");
    }
    let _ = writeln!(o, "}}\n");
    if !is_family {
        let _ = writeln!(o, "impl Default for {name} {{\n    fn default() -> Self {{\n        Self::new()\n    }}\n}}\n");
    }
}

/// For signals numbered per node inside one message (`CurrentSetpoint1..4`), indexed
/// accessors taking the node number: `current_setpoint_a(node)`.
fn gen_indexed(o: &mut String, m: &Msg) {
    let mut groups: BTreeMap<&str, Vec<(u8, usize)>> = BTreeMap::new();
    for (j, s) in m.signals.iter().enumerate() {
        if let (base, Some(n)) = split_node(&s.name) {
            groups.entry(base).or_default().push((n, j));
        }
    }
    let sigs = format!("SIGNALS_{}", shouty(&m.name));
    for (base, members) in groups {
        let s0 = &m.signals[members[0].1];
        let same = members.iter().all(|&(_, j)| {
            let s = &m.signals[j];
            (
                s.size, s.signed, s.factor, s.offset, s.min, s.max, &s.unit, &s.values,
            ) == (
                s0.size, s0.signed, s0.factor, s0.offset, s0.min, s0.max, &s0.unit, &s0.values,
            )
        });
        if members.len() < 2 || !same {
            continue;
        }
        let sn = snake(base);
        // Getter and setter bodies with `SIG` standing for the member's SignalDef.
        let (ty, fname, get, set) = match kind(s0) {
            Kind::Enum(en) => (
                en.clone(),
                sn.clone(),
                format!(
                    "{en}::from_raw(SIG.raw(&self.data) as {}).expect(\"validated\")",
                    int_type(s0)
                ),
                "SIG.write_raw(&mut self.data, value.raw() as i64)".to_string(),
            ),
            Kind::Bool => (
                "bool".into(),
                sn.clone(),
                "SIG.raw_bits(&self.data) != 0".into(),
                "SIG.write_raw(&mut self.data, value as i64)".into(),
            ),
            Kind::Int(t) => (
                t.into(),
                sn.clone(),
                format!("SIG.raw(&self.data) as {t}"),
                "SIG.encode(&mut self.data, value as f64)?".into(),
            ),
            Kind::Float => (
                "f64".into(),
                format!("{sn}{}", unit_suffix(&s0.unit)),
                "SIG.phys(&self.data)".into(),
                "SIG.encode(&mut self.data, value)?".into(),
            ),
        };
        let arm = |body: &str, j: usize| body.replace("SIG", &format!("{sigs}[{j}]"));
        let nodes: Vec<String> = members.iter().map(|(n, _)| n.to_string()).collect();
        let _ = writeln!(
            o,
            "    /// `{base}<node>` for node {}; `None` for another node.",
            nodes.join(", ")
        );
        let _ = writeln!(
            o,
            "    pub fn {fname}(&self, node: u8) -> Option<{ty}> {{\n        Some(match node {{"
        );
        for &(n, j) in &members {
            let _ = writeln!(o, "            {n} => {},", arm(&get, j));
        }
        let _ = writeln!(o, "            _ => return None,\n        }})\n    }}");
        let _ = writeln!(
            o,
            "    /// Sets `{base}<node>`; an unknown node or a value out of range is an error."
        );
        let _ = writeln!(o, "    pub fn set_{fname}(&mut self, node: u8, value: {ty}) -> Result<&mut Self, EncodeError> {{\n        match node {{");
        for &(n, j) in &members {
            let _ = writeln!(
                o,
                "            {n} => {{\n                {};\n            }}",
                arm(&set, j)
            );
        }
        let _ = writeln!(o, "            _ => return Err(EncodeError::NoSuchNode {{ signal: {}, node }}),\n        }}\n        Ok(self)\n    }}", rust_str(base));
    }
}
