//! `quartet dbc …`: bus load, decoding and encoding of frames, from quartet.dbc or, with
//! `--profile cia402`, cia402.dbc.

use std::collections::HashMap;
use std::io::{BufRead, Write};
use std::process::ExitCode;

use anyhow::{anyhow, bail, Context, Result};
use clap::Subcommand;
use quartet_dbc::busload::bus_load;
use quartet_dbc::e2e::{CounterChecker, CounterStatus};
use quartet_dbc::{CanFrame, MessageDef, Protocol, SignalDef};
use serde_json::{json, Map, Value};

#[derive(Subcommand)]
pub enum DbcCommand {
    /// Worst-case bus load of all cyclic messages (table per message plus total).
    Busload {
        /// Bit rate in bit/s (default: the DBC's Baudrate attribute).
        #[arg(long)]
        bitrate: Option<u32>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Decode frames in candump notation (ID#HEX) to JSON, one line per frame.
    ///
    /// Frames come from the arguments, or from standard input when the only argument is `-`
    /// (plain ID#HEX lines or `candump -L` lines). Alive counters are checked along the
    /// sequence per identifier. A bad CRC or counter is reported in the JSON; an unknown ID
    /// or wrong length is an error for arguments and an "error" field for standard input.
    Decode {
        /// Frames such as 181#3930000580F1, or - for standard input.
        #[arg(required = true)]
        frames: Vec<String>,
    },
    /// Encode a message from a JSON object of physical values; prints ID#HEX.
    ///
    /// Value-table signals also take their label ("Request": "Enable"). AliveCounter defaults
    /// to 0 and Crc is computed, unless given. With `-` as MESSAGE, reads JSON lines
    /// {"message": NAME, "signals": {...}} from standard input and prints one frame each.
    Encode {
        /// Message name as in quartet.dbc, e.g. CurrentCommand; or - for standard input.
        message: String,
        /// JSON object, e.g. '{"CurrentSetpoint1": 1.5, ...}' (not with -).
        signals: Option<String>,
    },
    /// List the messages and signals of quartet.dbc.
    List,
}

/// `quartet dbc [--profile P] …`.
#[derive(clap::Args)]
pub struct DbcArgs {
    /// The drives' protocol: quartet (quartet.dbc) or cia402 (cia402.dbc, CANopen).
    #[arg(long, global = true, value_parser = ["quartet", "cia402"], default_value = "quartet")]
    profile: String,
    #[command(subcommand)]
    cmd: DbcCommand,
}

pub fn run(a: DbcArgs) -> Result<ExitCode> {
    let p = if a.profile == "cia402" {
        &quartet_dbc::cia402::PROTOCOL
    } else {
        &quartet_dbc::QUARTET
    };
    match a.cmd {
        DbcCommand::Busload { bitrate, json } => busload(p, bitrate.unwrap_or(p.bitrate), json),
        DbcCommand::Decode { frames } => decode(p, &frames),
        DbcCommand::Encode { message, signals } => encode(p, &message, signals.as_deref()),
        DbcCommand::List => list(p),
    }?;
    Ok(ExitCode::SUCCESS)
}

fn busload(p: &Protocol, bitrate: u32, as_json: bool) -> Result<()> {
    if bitrate == 0 {
        bail!("--bitrate must be positive");
    }
    let (rows, worst, unstuffed) = bus_load(p.messages, bitrate);
    if as_json {
        let msgs: Vec<Value> = rows
            .iter()
            .map(|r| {
                json!({
                    "id": r.message.id, "message": r.message.name, "dlc": r.message.dlc,
                    "cycle_time_ms": r.message.cycle_time_ms, "frames_per_s": r.frames_per_s,
                    "bits_worst_case": r.bits_worst, "bits_unstuffed": r.bits_unstuffed,
                    "load_worst_case_pct": r.load_worst_pct, "load_unstuffed_pct": r.load_unstuffed_pct,
                })
            })
            .collect();
        writeln!(
            std::io::stdout(),
            "{}",
            json!({"bitrate": bitrate, "messages": msgs, "total_worst_case_pct": worst, "total_unstuffed_pct": unstuffed})
        )?;
        return Ok(());
    }
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "Bus load of {} at {} kbit/s (classical CAN, 11-bit IDs, worst-case bit stuffing, 3-bit IFS)\n",
        p.dbc,
        bitrate / 1000
    )?;
    writeln!(
        out,
        "{:<6} {:<16} {:>3} {:>7} {:>9} {:>10} {:>11} {:>12}",
        "ID", "Message", "DLC", "Cycle", "Frames/s", "Bits/frame", "Load worst", "Load nostuff"
    )?;
    for r in &rows {
        writeln!(
            out,
            "{:<6} {:<16} {:>3} {:>4} ms {:>9.0} {:>10} {:>9.2} % {:>10.2} %",
            format!("{:#05x}", r.message.id),
            r.message.name,
            r.message.dlc,
            r.message.cycle_time_ms.unwrap_or(0),
            r.frames_per_s,
            r.bits_worst,
            r.load_worst_pct,
            r.load_unstuffed_pct
        )?;
    }
    writeln!(out, "{:-<84}", "")?;
    writeln!(
        out,
        "{:<59} {:>9.2} % {:>10.2} %",
        "Total (cyclic messages)", worst, unstuffed
    )?;
    let events: Vec<&str> = p
        .messages
        .iter()
        .filter(|m| m.cycle_time_ms.is_none())
        .map(|m| m.name)
        .collect();
    writeln!(out, "\nEvent-driven, not counted: {}", events.join(", "))?;
    Ok(())
}

/// Decimal places that show a signal's resolution exactly.
fn decimals(s: &SignalDef) -> usize {
    let mut d = 0;
    let mut f = s.factor.abs();
    while d < 9 && (f - f.round()).abs() > 1e-9 * f.max(1.0) {
        f *= 10.0;
        d += 1;
    }
    d
}

fn phys_json(s: &SignalDef, raw: i64) -> Value {
    let v = s.raw_to_phys(raw);
    if s.factor.fract() == 0.0 && s.offset.fract() == 0.0 {
        json!(v as i64)
    } else {
        let d = decimals(s);
        let rounded: f64 = format!("{v:.d$}").parse().unwrap_or(v);
        json!(rounded)
    }
}

fn decode_one(
    p: &Protocol,
    frame: &CanFrame,
    checkers: &mut HashMap<u32, CounterChecker>,
) -> Value {
    let mut out = Map::new();
    out.insert("frame".into(), json!(frame.to_string()));
    out.insert("id".into(), json!(frame.id()));
    let Some(id) = frame.std_id() else {
        out.insert(
            "error".into(),
            json!(format!("extended or remote frame: not in {}", p.dbc)),
        );
        return Value::Object(out);
    };
    let Some(m) = p.by_id(id) else {
        out.insert(
            "error".into(),
            json!(format!("unknown CAN ID {id:#05x}: not in {}", p.dbc)),
        );
        return Value::Object(out);
    };
    out.insert("message".into(), json!(m.name));
    if frame.len() != m.dlc {
        out.insert(
            "error".into(),
            json!(format!(
                "{} needs {} data bytes, got {}",
                m.name,
                m.dlc,
                frame.len()
            )),
        );
        return Value::Object(out);
    }
    let data = frame.data();
    let mut signals = Map::new();
    let mut units = Map::new();
    let mut labels = Map::new();
    let mut out_of_range = Vec::new();
    for s in m.signals {
        let raw = s.raw(data);
        signals.insert(s.name.into(), phys_json(s, raw));
        if !s.unit.is_empty() {
            units.insert(s.name.into(), json!(s.unit));
        }
        if let Some(l) = s.label(raw) {
            labels.insert(s.name.into(), json!(l));
        }
        if !s.raw_in_range(raw) {
            out_of_range.push(json!(s.name));
        }
    }
    out.insert("signals".into(), Value::Object(signals));
    out.insert("units".into(), Value::Object(units));
    out.insert("labels".into(), Value::Object(labels));
    out.insert("crc_valid".into(), json!(m.crc_ok(data)));
    if let Some(cs) = m.counter_signal() {
        let status = checkers
            .entry(frame.id())
            .or_insert_with(|| CounterChecker::new(7))
            .check(cs.raw(data) as u8);
        out.insert("counter_valid".into(), json!(status.accepted()));
        out.insert("counter_status".into(), json!(counter_word(status)));
    }
    out.insert("out_of_range".into(), Value::Array(out_of_range));
    Value::Object(out)
}

fn counter_word(s: CounterStatus) -> String {
    match s {
        CounterStatus::First => "first".into(),
        CounterStatus::Ok => "ok".into(),
        CounterStatus::Lost(n) => format!("lost {n}"),
        CounterStatus::Repeated => "repeated".into(),
        CounterStatus::OutOfOrder => "out of order".into(),
        CounterStatus::Resynced => "resynced".into(),
    }
}

/// The longest line `dbc decode -` and `dbc encode -` take (bytes): a candump line is under
/// 100, a JSON request under 1000.
const MAX_LINE: usize = 4096;

/// The lines of `r`, numbered from 1, each at most [`MAX_LINE`] bytes of UTF-8; a longer or
/// undecodable line is an error naming its number (and echoing none of it).
fn bounded_lines(r: impl BufRead) -> impl Iterator<Item = Result<(usize, String)>> {
    let mut r = r.take(0);
    let mut n = 0;
    std::iter::from_fn(move || {
        n += 1;
        let mut buf = Vec::new();
        r.set_limit(MAX_LINE as u64 + 1);
        match r.read_until(b'\n', &mut buf) {
            Ok(0) => None,
            Err(e) => Some(Err(anyhow!("line {n}: reading standard input: {e}"))),
            Ok(_) if buf.len() > MAX_LINE && buf.last() != Some(&b'\n') => {
                Some(Err(anyhow!("line {n}: longer than {MAX_LINE} bytes")))
            }
            Ok(_) => Some(
                String::from_utf8(buf)
                    .map(|l| (n, l.trim_end_matches(['\n', '\r']).to_string()))
                    .map_err(|_| anyhow!("line {n}: not UTF-8")),
            ),
        }
    })
}

/// The frame in a line: `ID#HEX`, or a `candump -L` line `(time) iface ID#HEX`.
fn frame_of_line(line: &str) -> Result<Option<CanFrame>> {
    let line = line.trim();
    if line.is_empty() {
        return Ok(None);
    }
    let token = line.split_whitespace().last().unwrap_or(line);
    token
        .parse::<CanFrame>()
        .map(Some)
        .map_err(|e| anyhow!("\"{line}\": {e}"))
}

fn decode(p: &Protocol, args: &[String]) -> Result<()> {
    let mut checkers = HashMap::new();
    let mut out = std::io::stdout().lock();
    if args.len() == 1 && args[0] == "-" {
        for item in bounded_lines(std::io::stdin().lock()) {
            let (n, line) = item?;
            if let Some(f) = frame_of_line(&line).with_context(|| format!("line {n}"))? {
                writeln!(out, "{}", decode_one(p, &f, &mut checkers))?;
            }
        }
        return Ok(());
    }
    // Parse every argument first so that bad input prints nothing but the error.
    let frames: Vec<CanFrame> = args
        .iter()
        .map(|a| a.parse::<CanFrame>().map_err(|e| anyhow!("{a}: {e}")))
        .collect::<Result<_>>()?;
    for f in &frames {
        if f.is_extended() || f.is_remote() {
            bail!(
                "{f}: {} frame: {} has data frames with 11-bit identifiers only",
                if f.is_remote() {
                    "a remote"
                } else {
                    "an extended"
                },
                p.dbc
            );
        }
        let m = f.std_id().and_then(|id| p.by_id(id)).ok_or_else(|| {
            anyhow!(
                "{f}: unknown CAN ID {:#05x}: not in {} (see quartet dbc list)",
                f.id(),
                p.dbc
            )
        })?;
        if f.len() != m.dlc {
            bail!(
                "{f}: {} needs {} data bytes, got {}",
                m.name,
                m.dlc,
                f.len()
            );
        }
    }
    for f in &frames {
        writeln!(out, "{}", decode_one(p, f, &mut checkers))?;
    }
    Ok(())
}

fn value_of(m: &MessageDef, s: &SignalDef, v: &Value) -> Result<f64> {
    match v {
        Value::Number(n) => {
            let v = n
                .as_f64()
                .ok_or_else(|| anyhow!("{}.{}: not a number", m.name, s.name))?;
            // A signal whose raw value is its physical value (factor 1, offset 0: counters,
            // states, enumerations) takes whole numbers only: 0.5 is not "half enabled".
            if s.factor == 1.0 && s.offset == 0.0 && v.fract() != 0.0 {
                bail!(
                    "{}.{}: takes whole numbers{}, got {v}",
                    m.name,
                    s.name,
                    if s.values.is_empty() {
                        String::new()
                    } else {
                        let labels: Vec<&str> = s.values.iter().map(|(_, l)| *l).collect();
                        format!(" or a label ({})", labels.join(", "))
                    }
                );
            }
            Ok(v)
        }
        Value::Bool(b) if s.size == 1 => Ok(*b as u8 as f64),
        Value::String(label) => s
            .values
            .iter()
            .find(|(_, l)| l == label)
            .map(|(raw, _)| s.raw_to_phys(*raw))
            .ok_or_else(|| {
                let known: Vec<&str> = s.values.iter().map(|(_, l)| *l).collect();
                if known.is_empty() {
                    anyhow!("{}.{}: expected a number, got \"{label}\"", m.name, s.name)
                } else {
                    anyhow!(
                        "{}.{}: unknown label \"{label}\" (one of: {})",
                        m.name,
                        s.name,
                        known.join(", ")
                    )
                }
            }),
        other => bail!("{}.{}: expected a number, got {other}", m.name, s.name),
    }
}

fn encode_one(p: &Protocol, message: &str, signals: &str) -> Result<CanFrame> {
    let m = p.by_name(message).ok_or_else(|| {
        let names: Vec<&str> = p.messages.iter().map(|m| m.name).collect();
        anyhow!(
            "unknown message {message} ({} has: {})",
            p.dbc,
            names.join(", ")
        )
    })?;
    let obj: Map<String, Value> = match serde_json::from_str(signals) {
        Ok(Value::Object(o)) => o,
        Ok(_) => bail!(
            "signals must be a JSON object such as '{{\"{}\": 0}}'",
            m.signals[0].name
        ),
        Err(e) => bail!("malformed JSON: {e}"),
    };
    if let Some(unknown) = obj.keys().find(|k| m.signal(k).is_none()) {
        let names: Vec<&str> = m.signals.iter().map(|s| s.name).collect();
        bail!(
            "{} has no signal {unknown} (signals: {})",
            m.name,
            names.join(", ")
        );
    }
    let mut values = HashMap::new();
    for s in m.signals {
        if let Some(v) = obj.get(s.name) {
            values.insert(s.name, value_of(m, s, v)?);
        }
    }
    m.encode_with(|s| values.get(s.name).copied(), 0)
        .map_err(|e| anyhow!("{}: {e}", m.name))
}

fn encode(p: &Protocol, message: &str, signals: Option<&str>) -> Result<()> {
    let mut out = std::io::stdout().lock();
    if message == "-" {
        // JSON lines: {"message": "CurrentCommand", "signals": {...}}
        for item in bounded_lines(std::io::stdin().lock()) {
            let (n, line) = item?;
            if line.trim().is_empty() {
                continue;
            }
            let req: Value =
                serde_json::from_str(&line).with_context(|| format!("line {n}: malformed JSON"))?;
            let (Some(name), Some(sigs)) = (
                req.get("message").and_then(Value::as_str),
                req.get("signals"),
            ) else {
                bail!("line {n}: expected {{\"message\": NAME, \"signals\": {{...}}}}");
            };
            let frame =
                encode_one(p, name, &sigs.to_string()).with_context(|| format!("line {n}"))?;
            writeln!(out, "{frame}")?;
        }
        return Ok(());
    }
    let signals = signals.ok_or_else(|| {
        anyhow!("give the signals of {message} as a JSON object, e.g. quartet dbc encode {message} '{{\"Signal\": 1.0}}'")
    })?;
    let frame = encode_one(p, message, signals)?;
    writeln!(out, "{frame}")?;
    Ok(())
}

fn list(p: &Protocol) -> Result<()> {
    let mut out = std::io::stdout().lock();
    for m in p.messages {
        let cycle = m
            .cycle_time_ms
            .map_or("event".to_string(), |c| format!("{c} ms"));
        writeln!(
            out,
            "{:#05x} {} (DLC {}, {}, from {})",
            m.id, m.name, m.dlc, cycle, m.transmitter
        )?;
        for s in m.signals {
            writeln!(
                out,
                "    {:<18} bits {:>2}..{:<2} {} x{} {:+} [{} .. {}] {}",
                s.name,
                s.start_bit,
                s.start_bit + s.size,
                if s.signed { "signed  " } else { "unsigned" },
                s.factor,
                s.offset,
                s.min,
                s.max,
                s.unit
            )?;
        }
    }
    Ok(())
}
