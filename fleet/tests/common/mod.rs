//! What the fleet's integration tests share: the binaries and the dataset's files.
#![allow(dead_code)] // each test file uses its part

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// quartet-fleet, as cargo built it for these tests.
pub fn fleet_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_quartet-fleet"))
}

/// quartet beside it (`cargo build -p quartet`, which `cargo nextest run --workspace` does).
pub fn quartet_bin() -> PathBuf {
    let q = fleet_bin().with_file_name("quartet");
    assert!(
        q.is_file(),
        "{} is missing: build it (cargo build -p quartet) before this test",
        q.display()
    );
    q
}

/// A process's output as text.
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The Parquet files under `d` (none when it does not exist).
pub fn parquet_files(d: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(d) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            parquet_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "parquet") {
            out.push(p);
        }
    }
}

/// Every Parquet file of the dataset `d` by its path under `d`, with its bytes; hidden
/// folders (the export's scratch, `_campaign`'s are not) left out.
pub fn dataset_files(d: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = Vec::new();
    parquet_files(d, &mut files);
    files
        .into_iter()
        .filter_map(|p| {
            let rel = p.strip_prefix(d).unwrap().display().to_string();
            let hidden = rel.split('/').any(|c| c.starts_with('.'));
            (!hidden).then(|| (rel, std::fs::read(&p).unwrap()))
        })
        .collect()
}
