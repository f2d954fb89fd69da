//! Which run a recording is: a run id (UUID v7: time-ordered), the rig, host and kernel it
//! ran on, the build (version, git commit), hashes of what it ran with (configuration, robot
//! description, trajectory), the controller, the drives' profile and the start time (UTC).
//! Written into the metadata record (keys [`KEYS`]) and the `/session/summary`; a recording
//! from before 2026-12-24 has none, and its identity is derived ([`RunIdentity::derive`]):
//! the run id from the file's content hash (UUID v8), the rest from what its metadata holds,
//! and `derived` says so.

use std::collections::BTreeMap;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The identity of a run.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct RunIdentity {
    /// The run id: a UUID v7 (its first 48 bits the start in ms since 1970), or for an older
    /// recording a UUID v8 of the file's SHA-256.
    pub run_id: String,
    /// True when the identity was derived from an older recording rather than recorded.
    pub derived: bool,
    /// The rig (`[rig] name`, default the host name).
    pub rig: String,
    /// The host name.
    pub host: String,
    /// The kernel release.
    pub kernel: String,
    /// quartet's version (Cargo's).
    pub version: String,
    /// The git commit quartet was built from; "unknown" outside a checkout.
    pub commit: String,
    /// SHA-256 (hex) of the configuration as recorded (the file's text, else the effective
    /// configuration).
    pub config_sha256: String,
    /// SHA-256 (hex) of the robot description's text.
    pub robot_sha256: String,
    /// SHA-256 (hex) of the trajectory file's text; `builtin:NAME` for a built-in one
    /// (`builtin:fig7`, `builtin:hold`).
    pub trajectory_sha256: String,
    /// The controller at the start (`gpc`, `psd-projection`, …).
    pub controller: String,
    /// The drives' profile: `quartet` or `cia402`.
    pub profile: String,
    /// The trajectory: its file's name as given, or `builtin:NAME` (absent before
    /// 2026-12-24: "unknown").
    #[serde(default = "unknown")]
    pub trajectory_name: String,
    /// How the loop was timed: `wall-clock` (1 kHz on the host's clock), `lockstep` (as fast
    /// as the drives answer: no real-time figure), `replay` or `offline` (an experiment's
    /// plant); absent before 2026-12-24: "unknown".
    #[serde(default = "unknown")]
    pub mode: String,
    /// When the run started (RFC 3339, UTC, milliseconds).
    pub start_utc: String,
    /// For a replay: the run id of the recording replayed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replay_of: Option<String>,
    /// For a run of `quartet campaign`: which campaign and which point of its grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub campaign: Option<CampaignTag>,
}

/// Which campaign a run belongs to and which point of its grid it is (`quartet campaign`:
/// a run of the same point, campaign, version and commit already in a dataset is skipped).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct CampaignTag {
    /// The campaign's name (its grid file's `name`).
    pub name: String,
    /// The point: SHA-256 (hex, 16 digits) of its parameters (the grid's values, the
    /// campaign's base configuration, robot and duration).
    pub point: String,
}

/// The metadata keys the identity is written under (the controller and version have keys
/// of their own from before: `controller`, `version`).
pub const KEYS: [&str; 15] = [
    "run_id",
    "rig",
    "host",
    "kernel",
    "commit",
    "config_sha256",
    "robot_sha256",
    "trajectory_sha256",
    "profile",
    "trajectory_name",
    "mode",
    "start_utc",
    "replay_of",
    "campaign",
    "campaign_point",
];

fn unknown() -> String {
    "unknown".into()
}

/// SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// A new run id: UUID v7 at `unix_ms`, the rest random.
pub fn new_run_id(unix_ms: u64) -> String {
    let secs = unix_ms / 1000;
    let nanos = (unix_ms % 1000) as u32 * 1_000_000;
    let ts = uuid::Timestamp::from_unix(uuid::NoContext, secs, nanos);
    uuid::Uuid::new_v7(ts).hyphenated().to_string()
}

/// `unix_ns` as RFC 3339 in UTC with milliseconds (`2026-12-24T09:53:51.123Z`).
pub fn utc_rfc3339(unix_ns: u64) -> String {
    let secs = unix_ns / 1_000_000_000;
    let ms = (unix_ns / 1_000_000) % 1000;
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// The proleptic Gregorian date of a day count since 1970-01-01 (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + (m <= 2) as i64;
    (y, m, d)
}

/// The `trajectory_sha256` of a run: the file's hash, or `builtin:NAME`.
pub fn trajectory_hash(file_text: Option<&str>, builtin_name: &str) -> String {
    match file_text {
        Some(t) => sha256_hex(t.as_bytes()),
        None => format!("builtin:{builtin_name}"),
    }
}

/// A campaign's name: 1 to 64 of `A-Z a-z 0-9 . _ -` (like a rig's: it is written into
/// file names and matched in queries).
pub fn check_campaign_name(name: &str) -> Result<(), String> {
    let ok = (1..=64).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b));
    match ok {
        true => Ok(()),
        false => Err(format!(
            "a campaign's name is 1 to 64 of A-Z a-z 0-9 . _ -, got {name:?}"
        )),
    }
}

impl RunIdentity {
    /// An identity with every field empty: for tools and tests whose recordings are of no
    /// run (a fuzz regression, a round trip of the codec).
    pub const fn blank() -> RunIdentity {
        RunIdentity {
            run_id: String::new(),
            derived: false,
            rig: String::new(),
            host: String::new(),
            kernel: String::new(),
            version: String::new(),
            commit: String::new(),
            config_sha256: String::new(),
            robot_sha256: String::new(),
            trajectory_sha256: String::new(),
            controller: String::new(),
            profile: String::new(),
            trajectory_name: String::new(),
            mode: String::new(),
            start_utc: String::new(),
            replay_of: None,
            campaign: None,
        }
    }

    /// Into the metadata record (every key of [`KEYS`] but an absent `replay_of`); nothing
    /// for a [`blank`](RunIdentity::blank) one (its reader derives one).
    pub fn write_metadata(&self, meta: &mut BTreeMap<String, String>) {
        if self.run_id.is_empty() {
            return;
        }
        let mut put = |k: &str, v: &str| {
            meta.insert(k.to_string(), v.to_string());
        };
        put("run_id", &self.run_id);
        put("rig", &self.rig);
        put("host", &self.host);
        put("kernel", &self.kernel);
        put("commit", &self.commit);
        put("config_sha256", &self.config_sha256);
        put("robot_sha256", &self.robot_sha256);
        put("trajectory_sha256", &self.trajectory_sha256);
        put("profile", &self.profile);
        put("trajectory_name", &self.trajectory_name);
        put("mode", &self.mode);
        put("start_utc", &self.start_utc);
        if let Some(r) = &self.replay_of {
            put("replay_of", r);
        }
        if let Some(c) = &self.campaign {
            put("campaign", &c.name);
            put("campaign_point", &c.point);
        }
    }

    /// The identity a metadata record holds; `None` when it has no `run_id` (a recording
    /// from before identities).
    pub fn from_metadata(meta: &BTreeMap<String, String>) -> Option<RunIdentity> {
        let get = |k: &str| meta.get(k).cloned().unwrap_or_else(|| "unknown".into());
        Some(RunIdentity {
            run_id: meta.get("run_id")?.clone(),
            derived: false,
            rig: get("rig"),
            host: get("host"),
            kernel: get("kernel"),
            version: get("version"),
            commit: get("commit"),
            config_sha256: get("config_sha256"),
            robot_sha256: get("robot_sha256"),
            trajectory_sha256: get("trajectory_sha256"),
            controller: get("controller"),
            profile: get("profile"),
            trajectory_name: get("trajectory_name"),
            mode: get("mode"),
            start_utc: get("start_utc"),
            replay_of: meta.get("replay_of").cloned(),
            campaign: match (meta.get("campaign"), meta.get("campaign_point")) {
                (Some(name), Some(point)) => Some(CampaignTag {
                    name: name.clone(),
                    point: point.clone(),
                }),
                _ => None,
            },
        })
    }

    /// The identity of an older recording, from its metadata, the SHA-256 of the whole
    /// file (`content_sha256`, hex) and the wall-clock time of its first message
    /// (`start_unix_ns`): what it does not say (rig, host, kernel, commit) is "unknown".
    pub fn derive(
        meta: &BTreeMap<String, String>,
        content_sha256: &str,
        start_unix_ns: Option<u64>,
    ) -> RunIdentity {
        let mut bytes = [0u8; 16];
        for (i, b) in bytes.iter_mut().enumerate() {
            *b = content_sha256
                .get(2 * i..2 * i + 2)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .unwrap_or(0);
        }
        let text = |k: &str| meta.get(k).map(String::as_str);
        let unknown = || "unknown".to_string();
        RunIdentity {
            run_id: uuid::Uuid::new_v8(bytes).hyphenated().to_string(),
            derived: true,
            rig: unknown(),
            host: unknown(),
            kernel: unknown(),
            version: text("version").map_or_else(unknown, str::to_string),
            commit: unknown(),
            config_sha256: text("config").map_or_else(unknown, |t| sha256_hex(t.as_bytes())),
            robot_sha256: text("robot").map_or_else(unknown, |t| sha256_hex(t.as_bytes())),
            trajectory_sha256: trajectory_hash(text("trajectory"), "fig7"),
            controller: text("controller").map_or_else(unknown, str::to_string),
            profile: if meta.contains_key("drives") {
                "cia402"
            } else {
                "quartet"
            }
            .into(),
            trajectory_name: if meta.contains_key("trajectory") {
                unknown()
            } else {
                "builtin:fig7".into()
            },
            mode: unknown(),
            start_utc: start_unix_ns.map_or_else(unknown, utc_rfc3339),
            replay_of: None,
            campaign: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates_as_date_prints_them() {
        // As python's datetime.utcfromtimestamp prints them.
        assert_eq!(utc_rfc3339(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(
            utc_rfc3339(951_782_400_000_000_000),
            "2000-02-29T00:00:00.000Z"
        );
        assert_eq!(
            utc_rfc3339(1_798_106_031_123_456_789),
            "2026-12-24T09:53:51.123Z"
        );
        assert_eq!(
            utc_rfc3339(4_107_542_399_999_000_000),
            "2100-02-28T23:59:59.999Z"
        );
    }

    #[test]
    fn run_ids_are_uuid_v7_in_time_order() {
        let a = new_run_id(1_798_106_031_123);
        let b = new_run_id(1_798_106_031_124);
        let u = uuid::Uuid::parse_str(&a).unwrap();
        assert_eq!(u.get_version_num(), 7);
        assert_eq!(&a[..13], "01a2a778-a413", "48 bits of milliseconds: {a}");
        assert!(a < b, "{a} {b}");
        assert_ne!(new_run_id(1), new_run_id(1), "random beyond the time");
    }

    #[test]
    fn identities_round_trip_through_metadata_and_older_ones_are_derived() {
        let id = RunIdentity {
            run_id: new_run_id(5),
            rig: "rig-a".into(),
            host: "h".into(),
            kernel: "6.1".into(),
            version: "0.1.0".into(),
            commit: "abc".into(),
            config_sha256: sha256_hex(b"c"),
            robot_sha256: sha256_hex(b"r"),
            trajectory_sha256: trajectory_hash(None, "fig7"),
            controller: "gpc".into(),
            profile: "quartet".into(),
            trajectory_name: "builtin:fig7".into(),
            mode: "lockstep".into(),
            start_utc: utc_rfc3339(5_000_000),
            campaign: Some(CampaignTag {
                name: "nightly".into(),
                point: "0123456789abcdef".into(),
            }),
            ..RunIdentity::default()
        };
        let mut meta = BTreeMap::new();
        meta.insert("version".to_string(), "0.1.0".to_string());
        meta.insert("controller".to_string(), "gpc".to_string());
        id.write_metadata(&mut meta);
        assert_eq!(RunIdentity::from_metadata(&meta), Some(id.clone()));
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        // An older recording: no run_id.
        let mut old = BTreeMap::new();
        old.insert("version".to_string(), "0.1.0".to_string());
        old.insert("controller".to_string(), "psd".to_string());
        old.insert("robot".to_string(), "r".to_string());
        old.insert("drives".to_string(), "[[drive]]".to_string());
        assert_eq!(RunIdentity::from_metadata(&old), None);
        let d = RunIdentity::derive(&old, &sha256_hex(b"file"), Some(0));
        assert!(d.derived);
        let u = uuid::Uuid::parse_str(&d.run_id).unwrap();
        assert_eq!(u.get_version_num(), 8);
        assert_eq!(&d.run_id[..8], &sha256_hex(b"file")[..8]);
        assert_eq!(
            (d.controller.as_str(), d.profile.as_str(), d.rig.as_str()),
            ("psd", "cia402", "unknown")
        );
        assert_eq!(d.robot_sha256, sha256_hex(b"r"));
        assert_eq!(d.config_sha256, "unknown");
        assert_eq!(d.trajectory_sha256, "builtin:fig7");
        assert_eq!(d.start_utc, "1970-01-01T00:00:00.000Z");
        assert_eq!(
            RunIdentity::derive(&old, &sha256_hex(b"file"), None).run_id,
            d.run_id
        );
    }
}
