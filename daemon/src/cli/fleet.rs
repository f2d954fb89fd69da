//! `quartet export`: the fleet's commands are `quartet-fleet`'s (its own binary, so that
//! `quartet demo` does not build the Parquet writer), run in this process's place.

use std::ffi::OsString;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;

/// `quartet export RECORDING... --dataset DIR [--frames]`.
#[derive(Args)]
pub struct FleetArgs {
    /// quartet-fleet's arguments (`quartet export --help` shows them).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<OsString>,
}

/// quartet-fleet beside this binary, else on PATH.
fn fleet_binary() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|me| Some(me.parent()?.join("quartet-fleet")))
        .filter(|p| p.is_file())
        .unwrap_or_else(|| PathBuf::from("quartet-fleet"))
}

/// Runs `quartet-fleet SUBCOMMAND ARGS…` in this process's place.
pub fn run(subcommand: &str, a: FleetArgs) -> Result<ExitCode> {
    let bin = fleet_binary();
    // argv[0] "quartet": its usage lines then say `quartet export`, as the user typed.
    let e = std::process::Command::new(&bin)
        .arg0("quartet")
        .arg(subcommand)
        .args(&a.args)
        .exec();
    anyhow::bail!(
        "quartet {subcommand} runs quartet-fleet, which is not here ({}: {e}): build it with `cargo build --release -p quartet-fleet`",
        bin.display()
    )
}
