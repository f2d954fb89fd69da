//! The configuration reference (`docs/configuration.md`), generated from the configuration's
//! own types: every key with its type, unit, default, range and meaning. The meaning is the
//! field's doc comment; the unit and the range are read from it (a unit in parentheses, a
//! range as `a..=b` or an interval such as `(0, 100]`), and a test holds every range to what
//! [`DaemonConfig::parse`] accepts at its ends; the defaults are [`DaemonConfig::default`].
//! A test keeps the file equal to [`markdown`].

use serde_json::Value;

use crate::config::DaemonConfig;

/// One key of the file.
#[derive(Clone, Debug, PartialEq)]
pub struct Key {
    /// The table (`loop`, `safety`, …), `None` at the top level.
    pub table: Option<String>,
    /// The key within it.
    pub name: String,
    /// `integer`, `number`, `boolean`, `string`, an array, or the values of an enum.
    pub kind: String,
    /// As TOML writes it; `none` for an optional key left out.
    pub default: String,
    /// The doc comment, in one line.
    pub meaning: String,
    /// The unit the meaning names, if any.
    pub unit: Option<String>,
    /// The range the meaning names, if any.
    pub range: Option<Range>,
}

impl Key {
    /// `table.name`, as error messages name it.
    pub fn dotted(&self) -> String {
        match &self.table {
            Some(t) => format!("{t}.{}", self.name),
            None => self.name.clone(),
        }
    }
}

/// A numeric range as the doc comment states it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    /// Lower end.
    pub lo: f64,
    /// Whether `lo` itself is allowed.
    pub lo_inclusive: bool,
    /// Upper end.
    pub hi: f64,
    /// Whether `hi` itself is allowed.
    pub hi_inclusive: bool,
}

impl Range {
    fn show(&self) -> String {
        format!(
            "{}{}, {}{}",
            if self.lo_inclusive { "[" } else { "(" },
            num(self.lo),
            num(self.hi),
            if self.hi_inclusive { "]" } else { ")" }
        )
    }
}

fn num(v: f64) -> String {
    if v.abs() >= 1e5 && v == v.trunc() {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// The units a doc comment may name, in parentheses right after what they measure.
pub const UNITS: [&str; 17] = [
    "µs",
    "ms",
    "s",
    "A",
    "mm",
    "deg",
    "mm/s",
    "deg/s",
    "m/rad",
    "m",
    "1/s",
    "N m/rad",
    "N m/(rad s)",
    "N m s/rad",
    "samples",
    "cycles",
    "m per N",
];

/// The first unit the text names: `(µs)`, `(N m/(rad s))`, or the prose `in m per N`.
fn unit_of(text: &str) -> Option<String> {
    let mut best: Option<(usize, &str)> = None;
    for u in UNITS {
        for pat in [format!("({u})"), format!("({u},"), format!("in {u}")] {
            if let Some(i) = text.find(&pat) {
                // The longest unit at the earliest place: `(N m/rad)` is not `(m)`.
                if best.is_none_or(|(j, b)| i < j || (i == j && u.len() > b.len())) {
                    best = Some((i, u));
                }
            }
        }
    }
    best.map(|(_, u)| u.to_string())
}

fn number(s: &str) -> Option<f64> {
    s.trim().parse::<f64>().ok()
}

/// The first range the text states: `700..=10000`, `(0, 100]`, `[0, 1)`.
fn range_of(text: &str) -> Option<Range> {
    let b = text.as_bytes();
    for (i, w) in text.char_indices() {
        if w == '.' && text[i..].starts_with("..=") {
            let lo_start = text[..i]
                .rfind(|c: char| !(c.is_ascii_digit() || c == '.' || c == 'e' || c == '-'))
                .map_or(0, |j| j + 1);
            let rest = &text[i + 3..];
            let hi_end = rest
                .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == 'e'))
                .unwrap_or(rest.len());
            let hi_text = rest[..hi_end].trim_end_matches('.');
            if let (Some(lo), Some(hi)) = (number(&text[lo_start..i]), number(hi_text)) {
                return Some(Range {
                    lo,
                    lo_inclusive: true,
                    hi,
                    hi_inclusive: true,
                });
            }
        }
        if (w == '(' || w == '[') && i + 1 < b.len() {
            let Some(end) = text[i + 1..].find([')', ']']) else {
                continue;
            };
            let inner = &text[i + 1..i + 1 + end];
            let close = b[i + 1 + end];
            if let Some((l, h)) = inner.split_once(", ") {
                if let (Some(lo), Some(hi)) = (number(l), number(h)) {
                    return Some(Range {
                        lo,
                        lo_inclusive: w == '[',
                        hi,
                        hi_inclusive: close == b']',
                    });
                }
            }
        }
    }
    None
}

fn resolve<'a>(root: &'a Value, s: &'a Value) -> &'a Value {
    let r = s
        .get("$ref")
        .or_else(|| s.get("allOf").and_then(|a| a.get(0)?.get("$ref")));
    match r.and_then(Value::as_str) {
        Some(r) => r
            .strip_prefix("#/$defs/")
            .and_then(|n| root.get("$defs")?.get(n))
            .unwrap_or(s),
        None => s,
    }
}

fn describe(s: &Value) -> String {
    s.get("description")
        .and_then(Value::as_str)
        .unwrap_or("")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
}

fn kind_of(root: &Value, s: &Value) -> String {
    let s = resolve(root, s);
    if let Some(vs) = s.get("enum").and_then(Value::as_array) {
        return vs
            .iter()
            .filter_map(Value::as_str)
            .map(|v| format!("`\"{v}\"`"))
            .collect::<Vec<_>>()
            .join(" or ");
    }
    if let Some(vs) = s.get("oneOf").and_then(Value::as_array) {
        let names: Vec<String> = vs
            .iter()
            .filter_map(|v| v.get("const").and_then(Value::as_str))
            .map(|v| format!("`\"{v}\"`"))
            .collect();
        if names.len() == vs.len() {
            return names.join(" or ");
        }
    }
    let t = match s.get("type") {
        Some(Value::String(t)) => t.clone(),
        Some(Value::Array(ts)) => {
            let ts: Vec<&str> = ts
                .iter()
                .filter_map(Value::as_str)
                .filter(|t| *t != "null")
                .collect();
            format!("{}, optional", ts.join(" or "))
        }
        _ => "any".into(),
    };
    if t == "array" {
        let item = s.get("items").map_or("any".into(), |i| kind_of(root, i));
        let n = s.get("minItems").and_then(Value::as_u64);
        return match n {
            Some(n) if Some(n) == s.get("maxItems").and_then(Value::as_u64) => {
                format!("{n} × {item}")
            }
            _ => format!("array of {item}"),
        };
    }
    t
}

fn toml_value(v: Option<&Value>) -> String {
    match v {
        None | Some(Value::Null) => "none".into(),
        Some(Value::String(s)) => format!("\"{s}\""),
        Some(Value::Array(a)) => format!(
            "[{}]",
            a.iter()
                .map(|x| toml_value(Some(x)))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        Some(Value::Number(n)) if n.is_f64() => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if x == x.trunc() && x.abs() < 1e15 {
                format!("{x:.1}")
            } else {
                format!("{x}")
            }
        }
        Some(v) => v.to_string(),
    }
}

/// Every key of the configuration file, table by table in the file's order.
pub fn keys() -> Vec<Key> {
    let root = schemars::schema_for!(DaemonConfig).to_value();
    let defaults = serde_json::to_value(DaemonConfig::default()).unwrap_or(Value::Null);
    let mut top = Vec::new();
    let mut tables = Vec::new();
    let Some(props) = root.get("properties").and_then(Value::as_object) else {
        return top;
    };
    for (name, s) in props {
        let r = resolve(&root, s);
        match r.get("properties").and_then(Value::as_object) {
            Some(fields) => {
                for (field, fs) in fields {
                    let meaning = describe(fs);
                    tables.push(Key {
                        table: Some(name.clone()),
                        name: field.clone(),
                        kind: kind_of(&root, fs),
                        default: toml_value(defaults.get(name).and_then(|t| t.get(field))),
                        unit: unit_of(&meaning),
                        range: range_of(&meaning),
                        meaning,
                    })
                }
            }
            None => {
                let meaning = describe(s);
                top.push(Key {
                    table: None,
                    name: name.clone(),
                    kind: kind_of(&root, s),
                    default: toml_value(defaults.get(name)),
                    unit: unit_of(&meaning),
                    range: range_of(&meaning),
                    meaning,
                })
            }
        }
    }
    top.extend(tables);
    top
}

fn cell(s: &str) -> String {
    s.replace('|', "\\|")
}

/// `docs/configuration.md`.
pub fn markdown() -> String {
    let mut out = String::from(
        "# Configuration reference\n\n\
         <!-- Generated from the configuration's types (quartet_runtime::config_reference); \
         `UPDATE_SNAPSHOTS=1 cargo test -p quartet-runtime --test config_reference` after a change. -->\n\n\
         The daemon's configuration is one TOML file (`quartet run --config FILE`, `quartet \
         demo --config FILE`); every key has a default, so an empty file is a configuration. \
         A key it does not know, a value of the wrong type or out of its range is refused \
         with the key's name (`quartet check-config FILE` checks a file, and the controller \
         gains against the robot's stability bounds). Ranges are what the daemon accepts \
         (`[a, b]` includes an end, `(a, b)` excludes it); some keys are bounded further by \
         others, as their meaning says. An example: [`deploy/quartet.toml`](../deploy/quartet.toml).\n",
    );
    let mut table: Option<Option<String>> = None;
    for k in keys() {
        if table.as_ref() != Some(&k.table) {
            out.push_str(&match &k.table {
                None => "\n## Top level\n\n".to_string(),
                Some(t) => format!("\n## `[{t}]`\n\n"),
            });
            out.push_str(
                "| key | type | unit | default | range | meaning |\n|---|---|---|---|---|---|\n",
            );
            table = Some(k.table.clone());
        }
        out.push_str(&format!(
            "| `{}` | {} | {} | `{}` | {} | {} |\n",
            k.name,
            cell(&k.kind),
            k.unit.as_deref().map_or("—".into(), cell),
            cell(&k.default),
            k.range.map_or("—".into(), |r| r.show()),
            cell(&k.meaning),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_and_ranges_are_read_as_the_comments_write_them() {
        assert_eq!(
            unit_of("Control period (µs), 700..=10000: one"),
            Some("µs".into())
        );
        assert_eq!(
            unit_of("Integral gain (N m/(rad s))."),
            Some("N m/(rad s)".into())
        );
        assert_eq!(
            unit_of("Proportional gain (N m/rad)."),
            Some("N m/rad".into())
        );
        assert_eq!(
            unit_of("Penalisation λ, in m per N: the"),
            Some("m per N".into())
        );
        assert_eq!(unit_of("Lock all memory (mlockall) when permitted."), None);
        let r = range_of("Control period (µs), 700..=10000: one").unwrap();
        assert_eq!(
            (r.lo, r.lo_inclusive, r.hi, r.hi_inclusive),
            (700.0, true, 10000.0, true)
        );
        let r = range_of("for longer than this (ms), (0, 100]. Shorter").unwrap();
        assert_eq!(
            (r.lo, r.lo_inclusive, r.hi, r.hi_inclusive),
            (0.0, false, 100.0, true)
        );
        let r = range_of("Lowest rate σ_min in [0, 1): 0 lets").unwrap();
        assert_eq!(
            (r.lo, r.lo_inclusive, r.hi, r.hi_inclusive),
            (0.0, true, 1.0, false)
        );
        let r = range_of("exceeds this (singularity), (1, 1e6].").unwrap();
        assert_eq!((r.lo, r.hi), (1.0, 1e6));
        assert_eq!(range_of("(mlockall) when permitted"), None);
        assert_eq!(
            Range {
                lo: 1.0,
                lo_inclusive: false,
                hi: 1e6,
                hi_inclusive: true
            }
            .show(),
            "(1, 1e6]"
        );
    }
}
