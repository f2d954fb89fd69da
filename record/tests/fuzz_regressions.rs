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
