//! Generates the Rust codecs from `quartet.dbc` and `cia402.dbc` at build time
//! (quartet-dbc-codegen): editing a factor, a bit position or a range in a DBC changes its
//! codec at the next build, and a layout the runtime does not implement fails the build with
//! one line naming the signal.

use std::path::PathBuf;

use quartet_dbc_codegen::{generate_with, Options};

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    for (dbc, out, require_e2e) in [
        ("quartet.dbc", "quartet_codec.rs", true),
        // CANopen: no CRC or alive counter in the frames (the CAN CRC, deadlines, heartbeats).
        ("cia402.dbc", "cia402_codec.rs", false),
    ] {
        let path = manifest.join(dbc);
        println!("cargo:rerun-if-changed={}", path.display());
        let text = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| fail(dbc, &format!("cannot read {}: {e}", path.display())));
        let code =
            generate_with(&text, &Options { require_e2e }).unwrap_or_else(|e| fail(dbc, &e.0));
        let out = out_dir.join(out);
        std::fs::write(&out, code)
            .unwrap_or_else(|e| fail(dbc, &format!("cannot write {out:?}: {e}")));
    }
}

fn fail(dbc: &str, msg: &str) -> ! {
    // A build script's panic message is shown by cargo; make it one clear line.
    panic!("{dbc}: {msg}");
}
