//! A campaign's grid (`GRID.toml`): lists of values whose every combination is one lockstep
//! run. The configuration keys of `[grid]` are the daemon's (`docs/configuration.md`),
//! dotted (`"gpc.lambda_abs"`); `seed` and `robot_seed` are the emulated drives' noise seed
//! and the as-built robot's seed (its description's `[as_built] seed`).
//!
//! ```toml
//! name = "nightly"             # in every run's identity (1-64 of A-Z a-z 0-9 . _ -)
//! duration_s = 20.0            # each run's motion time (default: the trajectory and a hold)
//! config = "base.toml"         # the base configuration, beside this file (default: built-in)
//! timeout_s = 600              # the longest a run may take on the wall clock
//! seed = [1]                   # the emulated drives' noise seeds
//! robot_seed = [1, 2, 3]       # as-built robots (default: the description's own seed)
//!
//! [grid]
//! controller = ["gpc", "psd-projection"]
//! "rig.name" = ["rig-a", "rig-b", "rig-c"]
//! ```
//!
//! Every point's configuration is checked by the daemon's own parser before anything runs:
//! a key it does not know or a value out of its range is refused naming the grid's key.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use quartet_record::identity::sha256_hex;
use toml::{Table, Value};

/// The largest grid file read (bytes).
pub const MAX_GRID_BYTES: u64 = 1 << 20;
/// The most points a campaign may have.
pub const MAX_POINTS: usize = 10_000;
/// The longest run's wall-clock limit a grid may ask for (s).
pub const MAX_TIMEOUT_S: f64 = 86_400.0;
/// A run's wall-clock limit when the grid does not say.
pub const DEFAULT_TIMEOUT_S: f64 = 600.0;

/// Configuration keys whose values are paths: made absolute, so that a point's
/// configuration reads the same files wherever it is written.
const PATH_KEYS: [&str; 3] = ["robot", "trajectory", "drives.eds"];

/// A campaign's grid, read and checked.
#[derive(Clone, Debug)]
pub struct Grid {
    /// The campaign's name.
    pub name: String,
    /// Each run's motion time (s); `None`: the trajectory's and the demo's hold.
    pub duration_s: Option<f64>,
    /// The longest a run may take (s, wall clock) before it is killed and counted failed.
    pub timeout_s: f64,
    /// The points: the `[grid]` keys in sorted order, the last varying fastest, then
    /// `robot_seed`, then `seed` slowest.
    pub points: Vec<Point>,
}

/// One run of the grid.
#[derive(Clone, Debug)]
pub struct Point {
    /// Its key: the first 16 hex digits of the SHA-256 of its parameters.
    pub key: String,
    /// The configuration it runs with (checked; `robot` is set where its robot is written).
    pub config: Table,
    /// The robot description it runs with when the grid sets `robot_seed` (TOML text).
    pub robot: Option<String>,
    /// The emulated drives' noise seed.
    pub seed: u64,
    /// What makes it this point, for the progress and the logs (`controller=gpc seed=1`).
    pub label: String,
}

impl Point {
    /// Its configuration's text, with `robot` at `robot_file` when it has a robot of its own.
    pub fn config_text(&self, robot_file: Option<&Path>) -> String {
        let mut t = self.config.clone();
        if let Some(f) = robot_file {
            t.insert(
                "robot".into(),
                Value::String(f.to_string_lossy().into_owned()),
            );
        }
        toml::to_string(&t).unwrap_or_default()
    }
}

/// Why a grid is refused: one line naming the key.
#[derive(Debug, thiserror::Error)]
#[error("{}: {why}", path.display())]
pub struct GridError {
    path: PathBuf,
    why: String,
}

/// Reads and checks the grid at `path`; `robot_text` reads a robot description a
/// configuration names (the daemon's bounded reader).
pub fn read(path: &Path) -> Result<Grid, GridError> {
    let err = |why: String| GridError {
        path: path.to_path_buf(),
        why,
    };
    let text = quartet_files::read_text(path, MAX_GRID_BYTES, "campaign grid")
        .map_err(|e| err(e.to_string()))?;
    let base_dir = path.parent().unwrap_or(Path::new("."));
    parse(&text, base_dir).map_err(err)
}

/// The grid of `text`, its relative paths beside `base_dir`.
pub fn parse(text: &str, base_dir: &Path) -> Result<Grid, String> {
    let mut top: Table = text.parse().map_err(|e: toml::de::Error| {
        format!("not a grid: {}", e.message().lines().next().unwrap_or(""))
    })?;
    let name = match top.remove("name") {
        Some(Value::String(s)) => s,
        Some(v) => return Err(format!("name: a string, got {}", v.type_str())),
        None => return Err("name: missing (the campaign's name)".into()),
    };
    quartet_record::identity::check_campaign_name(&name).map_err(|e| format!("name: {e}"))?;
    let duration_s = match top.remove("duration_s") {
        None => None,
        Some(v) => Some(positive("duration_s", &v, 86_400.0)?),
    };
    let timeout_s = match top.remove("timeout_s") {
        None => DEFAULT_TIMEOUT_S,
        Some(v) => positive("timeout_s", &v, MAX_TIMEOUT_S)?,
    };
    let (base, base_config) = match top.remove("config") {
        None => (Table::new(), None),
        Some(Value::String(p)) => {
            let file = base_dir.join(&p);
            let text = quartet_files::read_text(&file, MAX_GRID_BYTES, "configuration")
                .map_err(|e| format!("config: {e}"))?;
            let table: Table = text.parse().map_err(|e: toml::de::Error| {
                format!("config: {}: {}", file.display(), e.message())
            })?;
            (absolute_paths(table, &file)?, Some(text))
        }
        Some(v) => return Err(format!("config: a file name, got {}", v.type_str())),
    };
    let seeds = seed_list(&mut top, "seed")?.unwrap_or_else(|| vec![1]);
    let robot_seeds = seed_list(&mut top, "robot_seed")?;
    let axes = match top.remove("grid") {
        None => Vec::new(),
        Some(Value::Table(t)) => axes(t, base_dir)?,
        Some(v) => return Err(format!("grid: a table of lists, got {}", v.type_str())),
    };
    if let Some(k) = top.keys().next() {
        return Err(format!(
            "{k}: not a key of a grid (name, duration_s, config, timeout_s, seed, robot_seed, [grid])"
        ));
    }
    let count = axes
        .iter()
        .map(|(_, v)| v.len())
        .chain([seeds.len(), robot_seeds.as_ref().map_or(1, Vec::len)])
        .try_fold(1usize, |n, m| n.checked_mul(m).filter(|&n| n <= MAX_POINTS));
    let Some(count) = count else {
        return Err(format!("the grid has more than {MAX_POINTS} points"));
    };
    // The robot every point starts from: the base configuration's, else the built-in one.
    let robot_of = |cfg: &Table| -> Result<String, String> {
        match cfg.get("robot") {
            Some(Value::String(p)) => {
                quartet_files::read_text(Path::new(p), MAX_GRID_BYTES, "robot description")
                    .map_err(|e| format!("robot: {e}"))
            }
            _ => Ok(quartet_model::description::DEFAULT_TOML.to_string()),
        }
    };
    let mut points = Vec::with_capacity(count);
    for i in 0..count {
        // Mixed radix: the grid's last list fastest, its first, then robot_seed, then seed
        // slowest.
        let mut rest = i;
        let mut pick = |len: usize| {
            let j = rest % len;
            rest /= len;
            j
        };
        let mut chosen: Vec<(&str, &Value)> = Vec::with_capacity(axes.len());
        for (k, vals) in axes.iter().rev() {
            chosen.push((k, &vals[pick(vals.len())]));
        }
        chosen.reverse();
        let robot_seed = robot_seeds.as_ref().map(|s| s[pick(s.len())]);
        let seed = seeds[pick(seeds.len())];
        let mut cfg = base.clone();
        for (k, v) in &chosen {
            set_dotted(&mut cfg, k, (*v).clone())?;
        }
        let robot = match robot_seed {
            None => None,
            Some(s) => Some(with_seed(&robot_of(&cfg)?, s)?),
        };
        let config = toml::to_string(&cfg).map_err(|e| format!("grid: {e}"))?;
        let mut label = String::new();
        for (k, v) in &chosen {
            let _ = write!(label, "{k}={v} ");
        }
        if let Some(s) = robot_seed {
            let _ = write!(label, "robot_seed={s} ");
        }
        let _ = write!(label, "seed={seed}");
        check_config(&config, &label)?;
        // The key: what the run is made of, not where it was written from.
        let ident = format!(
            "campaign {name}\nduration {duration_s:?}\nconfig {config}\nbase {:?}\nrobot {:?}\nseed {seed}\n",
            base_config.as_deref().map(sha256_hex_str),
            robot.as_deref().map(sha256_hex_str)
        );
        points.push(Point {
            key: sha256_hex(ident.as_bytes())[..16].to_string(),
            config: cfg,
            robot,
            seed,
            label,
        });
    }
    Ok(Grid {
        name,
        duration_s,
        timeout_s,
        points,
    })
}

fn sha256_hex_str(s: &str) -> String {
    sha256_hex(s.as_bytes())
}

fn positive(key: &str, v: &Value, max: f64) -> Result<f64, String> {
    let x = match v {
        Value::Float(x) => *x,
        Value::Integer(i) => *i as f64,
        v => return Err(format!("{key}: a number of seconds, got {}", v.type_str())),
    };
    match x.is_finite() && x > 0.0 && x <= max {
        true => Ok(x),
        false => Err(format!("{key}: must be in (0, {max}] s, got {x}")),
    }
}

fn seed_list(top: &mut Table, key: &str) -> Result<Option<Vec<u64>>, String> {
    let Some(v) = top.remove(key) else {
        return Ok(None);
    };
    let list = list(key, v)?;
    list.iter()
        .map(|v| match v {
            Value::Integer(i) if *i >= 0 => Ok(*i as u64),
            v => Err(format!("{key}: non-negative integers, got {v}")),
        })
        .collect::<Result<Vec<_>, _>>()
        .map(Some)
}

fn list(key: &str, v: Value) -> Result<Vec<Value>, String> {
    match v {
        Value::Array(a) if !a.is_empty() => Ok(a),
        Value::Array(_) => Err(format!("{key}: an empty list (a grid of no runs)")),
        v => Err(format!(
            "{key}: a list of values, got {} (write [{v}] for one value)",
            v.type_str()
        )),
    }
}

fn axes(t: Table, base_dir: &Path) -> Result<Vec<(String, Vec<Value>)>, String> {
    let mut out = Vec::new();
    for (k, v) in t {
        if let Value::Table(_) = v {
            return Err(format!(
                "grid.{k}: write the key dotted and quoted (\"{k}.key\" = [...])"
            ));
        }
        let mut vals = list(&format!("grid.\"{k}\""), v)?;
        if PATH_KEYS.contains(&k.as_str()) {
            for v in &mut vals {
                if let Value::String(p) = v {
                    let abs = std::path::absolute(base_dir.join(&*p))
                        .map_err(|e| format!("grid.\"{k}\": {p}: {e}"))?;
                    *p = abs.to_string_lossy().into_owned();
                }
            }
        }
        out.push((k, vals));
    }
    Ok(out)
}

/// The base configuration's paths (`robot`, `trajectory`, `drives.eds`: beside the
/// configuration when relative, as the daemon reads them) made absolute.
fn absolute_paths(mut t: Table, file: &Path) -> Result<Table, String> {
    let dir = std::path::absolute(file.parent().unwrap_or(Path::new(".")))
        .map_err(|e| format!("config: {}: {e}", file.display()))?;
    let abs = |v: &mut Value| {
        if let Value::String(p) = v {
            *p = dir.join(&*p).to_string_lossy().into_owned();
        }
    };
    for key in ["robot", "trajectory"] {
        if let Some(v) = t.get_mut(key) {
            abs(v);
        }
    }
    if let Some(Value::Table(d)) = t.get_mut("drives") {
        if let Some(v) = d.get_mut("eds") {
            abs(v);
        }
    }
    Ok(t)
}

/// Sets `a.b.c = v` in `t`, creating the tables on the way.
fn set_dotted(t: &mut Table, key: &str, v: Value) -> Result<(), String> {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().filter(|s| !s.is_empty());
    let Some(last) = last else {
        return Err(format!("grid.\"{key}\": not a configuration key"));
    };
    let mut at = t;
    for p in parts {
        let next = at
            .entry(p.to_string())
            .or_insert_with(|| Value::Table(Table::new()));
        at = match next {
            Value::Table(n) => n,
            _ => {
                return Err(format!(
                    "grid.\"{key}\": {p} is not a table of the configuration"
                ))
            }
        };
    }
    at.insert(last.to_string(), v);
    Ok(())
}

/// The robot description `text` with its `[as_built] seed` set to `seed`.
fn with_seed(text: &str, seed: u64) -> Result<String, String> {
    let mut t: Table = text
        .parse()
        .map_err(|e: toml::de::Error| format!("robot description: {}", e.message()))?;
    let seed = i64::try_from(seed).map_err(|_| format!("robot_seed: {seed} is too large"))?;
    set_dotted(&mut t, "as_built.seed", Value::Integer(seed)).map_err(|e| format!("robot: {e}"))?;
    let text = toml::to_string(&t).map_err(|e| format!("robot description: {e}"))?;
    quartet_model::description::Description::parse(&text)
        .map_err(|e| format!("robot description: {e}"))?;
    Ok(text)
}

/// The daemon's own check of a point's configuration.
fn check_config(text: &str, label: &str) -> Result<(), String> {
    quartet_runtime::config::DaemonConfig::parse(text)
        .map(|_| ())
        .map_err(|e| format!("the point {label}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GRID: &str = r#"
name = "t"
duration_s = 2
robot_seed = [1, 2]
[grid]
controller = ["gpc", "psd"]
"gpc.lambda_abs" = [1e-4, 2e-4, 3e-4]
"#;

    #[test]
    fn every_combination_is_a_point_the_last_list_fastest() {
        let g = parse(GRID, Path::new("/x")).unwrap();
        assert_eq!(g.points.len(), 2 * 3 * 2);
        let labels: Vec<&str> = g.points.iter().map(|p| p.label.as_str()).collect();
        assert_eq!(
            labels[0],
            "controller=\"gpc\" gpc.lambda_abs=0.0001 robot_seed=1 seed=1"
        );
        assert_eq!(
            labels[1],
            "controller=\"gpc\" gpc.lambda_abs=0.0002 robot_seed=1 seed=1"
        );
        assert_eq!(
            labels[3],
            "controller=\"psd\" gpc.lambda_abs=0.0001 robot_seed=1 seed=1"
        );
        assert_eq!(
            labels[6],
            "controller=\"gpc\" gpc.lambda_abs=0.0001 robot_seed=2 seed=1"
        );
        let keys: HashSet<&str> = g.points.iter().map(|p| p.key.as_str()).collect();
        assert_eq!(keys.len(), 12, "distinct keys");
        // The point's own configuration and robot.
        let p = &g.points[7];
        assert_eq!(p.config["controller"].as_str(), Some("gpc"));
        assert_eq!(p.config["gpc"]["lambda_abs"].as_float(), Some(2e-4));
        let robot =
            quartet_model::description::Description::parse(p.robot.as_deref().unwrap()).unwrap();
        assert_eq!(robot.as_built.seed, 2);
        let cfg = quartet_runtime::config::DaemonConfig::parse(
            &p.config_text(Some(Path::new("/r.toml"))),
        )
        .unwrap();
        assert_eq!(cfg.robot.as_deref(), Some("/r.toml"));
    }

    use std::collections::HashSet;

    #[test]
    fn keys_are_the_points_parameters_not_the_grid_around_them() {
        let a = parse(GRID, Path::new("/x")).unwrap();
        // Another folder, a list grown by one value: the old points keep their keys.
        let grown = GRID.replace("[1e-4, 2e-4, 3e-4]", "[1e-4, 2e-4, 3e-4, 4e-4]");
        let b = parse(&grown, Path::new("/elsewhere")).unwrap();
        let bk: HashSet<&str> = b.points.iter().map(|p| p.key.as_str()).collect();
        assert_eq!(b.points.len(), 16);
        assert!(a.points.iter().all(|p| bk.contains(p.key.as_str())));
        // Another campaign name or duration: other points.
        let c = parse(
            &GRID.replace("duration_s = 2", "duration_s = 3"),
            Path::new("/x"),
        )
        .unwrap();
        assert!(c.points.iter().all(|p| !bk.contains(p.key.as_str())));
        let d = parse(
            &GRID.replace("name = \"t\"", "name = \"u\""),
            Path::new("/x"),
        )
        .unwrap();
        assert!(d.points.iter().all(|p| !bk.contains(p.key.as_str())));
    }

    #[test]
    fn a_bad_grid_is_refused_naming_its_key() {
        let bad = |text: &str, want: &str| {
            let e = parse(text, Path::new("/x")).unwrap_err();
            assert!(e.contains(want), "{e:?} should say {want:?}");
            assert!(!e.contains('\n'), "one line: {e:?}");
        };
        bad("duration_s = 1", "name: missing");
        bad("name = \"a b\"", "name: a campaign's name is 1 to 64");
        bad(
            "name = \"t\"\nduration_s = -1",
            "duration_s: must be in (0, 86400]",
        );
        bad("name = \"t\"\njobs = 2", "jobs: not a key of a grid");
        bad(
            "name = \"t\"\n[grid]\ncontroller = \"gpc\"",
            "grid.\"controller\": a list of values",
        );
        bad("name = \"t\"\n[grid]\ncontroller = []", "an empty list");
        bad(
            "name = \"t\"\n[grid]\n\"gpc.lambda\" = [1.0]",
            "the point gpc.lambda=1.0 seed=1: ",
        );
        bad(
            "name = \"t\"\n[grid]\ncontroller = [\"pid\"]",
            "the point controller=\"pid\" seed=1",
        );
        bad(
            "name = \"t\"\n[grid]\n\"loop.period_us\" = [100]",
            "period_us",
        );
        bad("name = \"t\"\nseed = [-1]", "seed: non-negative integers");
        bad(
            "name = \"t\"\n[grid]\n[grid.gpc]\nhorizon = [1]",
            "write the key dotted",
        );
        let many = "name = \"t\"\nseed = [".to_string()
            + &(0..101)
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(",")
            + "]\nrobot_seed = ["
            + &(0..100)
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(",")
            + "]";
        bad(&many, "more than 10000 points");
    }

    #[test]
    fn paths_in_the_grid_are_beside_it() {
        let g = parse(
            "name = \"t\"\n[grid]\ntrajectory = [\"a.toml\", \"/abs/b.csv\"]",
            Path::new("/grids"),
        )
        .unwrap();
        let t: Vec<_> = g
            .points
            .iter()
            .map(|p| p.config["trajectory"].as_str().unwrap())
            .collect();
        assert_eq!(t, ["/grids/a.toml", "/abs/b.csv"]);
    }
}
