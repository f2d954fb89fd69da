//! Generates the Rust codec from `quartet.dbc` at build time (quartet-dbc-codegen): editing
//! a factor, a bit position or a range in the DBC changes the codec at the next build, and a
//! layout the runtime does not implement fails the build with one line naming the signal.

use std::path::PathBuf;

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let dbc_path = manifest.join("quartet.dbc");
    println!("cargo:rerun-if-changed={}", dbc_path.display());
    let text = std::fs::read_to_string(&dbc_path)
        .unwrap_or_else(|e| fail(&format!("cannot read {}: {e}", dbc_path.display())));
    let code = quartet_dbc_codegen::generate(&text).unwrap_or_else(|e| fail(&e.0));
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap()).join("quartet_codec.rs");
    std::fs::write(&out, code).unwrap_or_else(|e| fail(&format!("cannot write {out:?}: {e}")));
}

fn fail(msg: &str) -> ! {
    // A build script's panic message is shown by cargo; make it one clear line.
    panic!("quartet.dbc: {msg}");
}
