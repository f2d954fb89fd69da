//! `quartet`: the hardware-in-the-loop bridge for a redundantly actuated planar parallel
//! robot (four DC drives on CAN).

use std::io::Write;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cli;

/// `quartet --version`: Cargo's version and the git commit of the build.
const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (commit ",
    env!("QUARTET_GIT_COMMIT"),
    ")"
);

/// quartet: four drives that cooperate instead of fighting.
///
/// A hardware-in-the-loop bridge for a planar parallel robot with 3 degrees of freedom
/// driven by 4 DC motors over CAN.
#[derive(Parser)]
#[command(name = "quartet", version = VERSION, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The wire protocols (quartet.dbc, cia402.dbc): bus load, decode and encode frames.
    Dbc(cli::dbc::DbcArgs),
    /// Reproduce the paper's experiments offline (Fig. 8, Fig. 9, steady offset).
    Experiment(cli::experiment::ExperimentArgs),
    /// Run the bridge against real or emulated drives on SocketCAN.
    Run(cli::daemon::RunArgs),
    /// Ask a running daemon over its operator socket: status, move FILE, hold, stop,
    /// safe-stop.
    Ctl(cli::ctl::CtlArgs),
    /// The daemon and the emulated drives in one process on the embedded bus: the Fig. 7
    /// trajectory (or --trajectory FILE), a progress line, a results table.
    Demo(cli::daemon::DemoArgs),
    /// Validate a configuration file and print the effective configuration.
    CheckConfig(cli::daemon::CheckConfigArgs),
    /// Check a trajectory file against the robot before anything moves: reachable at every
    /// 1 ms sample, away from singularities, within the drives' current and voltage.
    CheckTrajectory(cli::trajectory::CheckTrajectoryArgs),
    /// Where the platform can stand at an orientation: a map and its extent, within the
    /// configuration's conditioning limits.
    Workspace(cli::workspace::WorkspaceArgs),
    /// Check this host (and a CAN interface) before a run: kernel, isolation, scheduling,
    /// a cyclictest-style timer measurement at the configured period; ends with a verdict.
    Doctor(cli::doctor::DoctorArgs),
    /// Analyse one recording (or compare two): metrics, figures, a report.
    Analyze(cli::analyze::AnalyzeArgs),
    /// Replay a recording's feedback through a controller: bit-for-bit check, or a what-if.
    Replay(cli::analyze::ReplayArgs),
    /// Export recordings into a Parquet dataset (runs, cycles, events, frames), partitioned
    /// by rig, date and run: `quartet export RECORDING... --dataset DIR [--frames]` (runs
    /// quartet-fleet; docs/dataset.md).
    #[command(disable_help_flag = true)]
    Export(cli::fleet::FleetArgs),
    /// Run a grid of lockstep runs (controller × trajectory × robot seed × configuration
    /// values), N at a time, each recorded and exported into a dataset; resumable:
    /// `quartet campaign GRID.toml --dataset DIR [--jobs N]` (runs quartet-fleet).
    #[command(disable_help_flag = true)]
    Campaign(cli::fleet::FleetArgs),
    /// Reports over a dataset on an embedded SQL engine (DataFusion): `quartet fleet DIR
    /// [runs|kpi|trend|regress|lateness|errors]` or `--sql "SELECT …"` (runs quartet-fleet;
    /// docs/fleet.md).
    #[command(disable_help_flag = true)]
    Fleet(cli::fleet::FleetArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    quartet_runtime::identity::set_build_commit(env!("QUARTET_GIT_COMMIT"));
    let result = match cli.command {
        Command::Dbc(cmd) => cli::dbc::run(cmd),
        Command::Experiment(args) => cli::experiment::run(args),
        Command::Run(args) => cli::daemon::run(args),
        Command::Ctl(args) => cli::ctl::ctl(args),
        Command::Demo(args) => cli::daemon::demo(args),
        Command::CheckConfig(args) => cli::daemon::check_config(args),
        Command::CheckTrajectory(args) => cli::trajectory::check_trajectory(args),
        Command::Workspace(args) => cli::workspace::workspace_cmd(args),
        Command::Doctor(args) => cli::doctor::doctor(args),
        Command::Analyze(args) => cli::analyze::analyze(args),
        Command::Replay(args) => cli::analyze::replay(args),
        Command::Export(args) => cli::fleet::run("export", args),
        Command::Campaign(args) => cli::fleet::run("campaign", args),
        Command::Fleet(args) => cli::fleet::run("fleet", args),
    };
    match result {
        Ok(code) => code,
        // A closed pipe (`quartet dbc decode - | head`) is the reader's choice, not an error.
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: {e:#}");
            ExitCode::from(2)
        }
    }
}
