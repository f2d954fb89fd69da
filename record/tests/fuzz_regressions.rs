//! Inputs the fuzzers found (scripts/fuzz.sh), each read as the tools read it: an error or
//! a recovery that names the damage, never a crash or an allocation the file cannot back.

use std::path::Path;

use quartet_record::read::{read, ReadOptions};

fn data(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

#[test]
fn a_metadata_string_claiming_1_9_gb_is_damage_not_an_allocation() {
    // A recording whose metadata record has one length prefix mutated to 1 919 252 047:
    // the MCAP library reserved that much before reading it (libFuzzer: out-of-memory).
    let e = read(
        &data("fuzz-oom-metadata-string.mcap"),
        ReadOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("is damaged where its quartet metadata should be: bad record at byte")
            && e.contains("record 0x0c: the metadata claims 1919252047 bytes"),
        "{e}"
    );
}

#[test]
fn a_record_length_beyond_the_file_is_named_as_damage_not_as_a_length() {
    // Issue 29, finding 15: a recording cut short in garbage read "… 18446744073709551615
    // bytes long". A real recording's head, then a record whose length field is all ones.
    let dir = std::env::temp_dir().join(format!("quartet-len-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good.mcap");
    let mut w = quartet_record::Recorder::create(
        &good,
        &quartet_record::RunInfo {
            controller: "gpc",
            config_text: "",
            effective_config: "",
            robot_text: "",
            torque_per_amp: 0.4212,
            period_s: 1e-3,
            drives: "",
            trajectory: None,
            identity: &quartet_record::RunIdentity::blank(),
        },
        false,
    )
    .unwrap();
    w.tick().unwrap();
    drop(w);
    // Its records up to the data end (0x0f), then the bogus one in their place.
    let whole = std::fs::read(&good).unwrap();
    let mut at = 8;
    while whole[at] != 0x0f {
        let len = u64::from_le_bytes(whole[at + 1..at + 9].try_into().unwrap());
        at += 9 + len as usize;
    }
    let mut bytes = whole[..at].to_vec();
    bytes.push(0x05);
    bytes.extend_from_slice(&u64::MAX.to_le_bytes());
    bytes.extend_from_slice(b"garbage");
    let r = quartet_record::read::read_bytes(&good, &bytes, ReadOptions::default()).unwrap();
    let why = r.recovery.error.unwrap_or_default();
    assert!(
        why.contains("gives a length beyond the file, 7 bytes present"),
        "{why}"
    );
    assert!(!why.contains("18446744073709551615"), "{why}");
    let _ = std::fs::remove_dir_all(dir);
}
