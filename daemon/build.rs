//! The git commit this binary is built from, as `QUARTET_GIT_COMMIT` (every recording's
//! identity, `quartet --version`): "unknown" outside a checkout or without git, never a
//! failed build. Rebuilt when HEAD moves (the files git keeps it in).

use std::path::{Path, PathBuf};
use std::process::Command;

fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .args(args)
        .current_dir(dir)
        .output()
        .ok()?;
    let text = String::from_utf8(out.stdout).ok()?;
    (out.status.success() && !text.trim().is_empty()).then(|| text.trim().to_string())
}

fn main() {
    let here = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    println!("cargo:rerun-if-changed=build.rs");
    let commit = git(&here, &["rev-parse", "HEAD"]);
    if let Some(dir) = git(&here, &["rev-parse", "--absolute-git-dir"]) {
        let dir = PathBuf::from(dir);
        let mut watch = vec![dir.join("HEAD"), dir.join("packed-refs")];
        if let Some(r) = git(&here, &["symbolic-ref", "-q", "HEAD"]) {
            watch.push(dir.join(r));
        }
        // Only files that exist: a missing one would rerun this script on every build.
        for f in watch.iter().filter(|f| f.exists()) {
            println!("cargo:rerun-if-changed={}", f.display());
        }
    }
    println!(
        "cargo:rustc-env=QUARTET_GIT_COMMIT={}",
        commit.as_deref().unwrap_or("unknown")
    );
}
