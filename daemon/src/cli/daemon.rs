//! `quartet run`, `quartet demo`, `quartet check-config`.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Args;
use quartet_can::transport::embedded::{EmbeddedBus, EmbeddedNode};
use quartet_can::transport::socketcan::SocketCanBus;
use quartet_can::transport::Bus;
use quartet_control::ControllerKind;
use quartet_model::Description;
use quartet_plantsim::cia402::Cia402Plant;
use quartet_plantsim::runner::{Emulation, InLoop};
use quartet_plantsim::thread::{Drives as DrivesThread, Placement};
use quartet_plantsim::{FaultPlan, PlantConfig, PlantCore};
use quartet_runtime::config::{DaemonConfig, Profile};
use quartet_runtime::drive::cia402::{format_drive_info, startup, StartupConfig};
use quartet_runtime::drive::DriveProfile;
use quartet_runtime::rt::{InLoopDrives, Pacing};
use quartet_runtime::session::{run_session, SessionOptions, SessionResult};

use super::load::{config_name, load_config, load_robot_for_drives};
use super::trajectory;

/// Recordings are never overwritten in place and never replace an input: `path` must not
/// exist (unless `force`, and then it must be a regular file that is none of `inputs`).
pub(crate) fn check_record_path(
    path: Option<&std::path::Path>,
    force: bool,
    inputs: &[&std::path::Path],
) -> Result<()> {
    use std::os::unix::fs::MetadataExt;
    let Some(path) = path else { return Ok(()) };
    let Ok(meta) = std::fs::metadata(path) else {
        return Ok(());
    };
    for input in inputs {
        if let Ok(m) = std::fs::metadata(input) {
            if (m.dev(), m.ino()) == (meta.dev(), meta.ino()) {
                bail!(
                    "--record {} is the recording being read ({}): it is never replaced",
                    path.display(),
                    input.display()
                );
            }
        }
    }
    if !meta.is_file() {
        bail!("--record {}: not a regular file", path.display());
    }
    if !force {
        bail!(
            "--record {} exists: a recording is never overwritten; choose another name, or --force to replace it",
            path.display()
        );
    }
    Ok(())
}

/// Wall-clock pacing, or lockstep waiting up to `wait_ms` for the drives' answers.
/// What `run` and `demo` load for a session before the drives: the configuration's and the
/// robot's texts, the trajectory, the operator's socket and live view.
struct Session {
    config_text: String,
    robot_text: String,
    traj: trajectory::Loaded,
    socket: Option<PathBuf>,
    live: Option<(std::net::SocketAddr, bool, f64)>,
}

/// The drives' profile and what they reported at start-up.
type Drives = (Option<Box<dyn DriveProfile>>, String);

impl Session {
    /// The session's options (the one place they are built): with its pacing, how long,
    /// the recording (path, replace), the progress line, and the drives.
    fn options(
        self,
        pacing: Pacing,
        duration_s: Option<f64>,
        (record, record_replace): (Option<PathBuf>, bool),
        progress: Option<Box<dyn quartet_runtime::session::ShowProgress>>,
        (profile, drives_info): Drives,
    ) -> SessionOptions {
        SessionOptions {
            pacing,
            duration_s,
            record,
            record_replace,
            progress,
            config_text: self.config_text,
            robot_text: self.robot_text,
            profile,
            drives_info,
            trajectory: self.traj.traj,
            trajectory_file: self.traj.file,
            trajectory_name: self.traj.name,
            socket: self.socket,
            live: self.live,
            in_loop_drives: None,
            campaign: None,
        }
    }
}

fn pacing_for(lockstep: bool, wait_ms: u64) -> Pacing {
    if lockstep {
        Pacing::Lockstep {
            wait: Duration::from_millis(wait_ms),
        }
    } else {
        Pacing::Realtime
    }
}

fn positive(name: &str, v: Option<f64>) -> Result<()> {
    if let Some(d) = v {
        if !(d.is_finite() && d > 0.0) {
            bail!("{name} must be positive, got {d}");
        }
    }
    Ok(())
}

/// How long `quartet demo` holds after the trajectory's end unless `--duration` says
/// otherwise (s).
pub const DEMO_HOLD_S: f64 = 1.5;

fn finish(
    result: SessionResult,
    record: Option<&PathBuf>,
    motion_s: Option<f64>,
) -> Result<ExitCode> {
    // Never a panic on a closed stderr (`| head`): the run is over, its exit code stands.
    let mut err = std::io::stderr();
    let _ = write!(err, "{}", result.table());
    // `motion_s`: the trajectory the run began with (None with the operator socket, whose
    // moves replace it); a safe-stop says why it ended on its own.
    let cut_short = motion_s.filter(|&m| result.motion_s + 1e-9 < m && !result.reason.is_fault());
    if let Some(motion_s) = cut_short {
        let _ = writeln!(
            err,
            "  note: the run ended {:.3} s into the trajectory's {motion_s:.3} s: its motion did not end",
            result.motion_s
        );
    }
    if let (Some(p), Some(r)) = (record, &result.recorder) {
        let _ = writeln!(
            err,
            "  recording {}: {} messages{}, {} records dropped",
            p.display(),
            r.messages,
            if r.failure.is_some() {
                " (cut short)"
            } else {
                ""
            },
            r.dropped
        );
    }
    let failure = result.recorder.as_ref().and_then(|r| r.failure.as_ref());
    if let Some(why) = failure {
        let _ = writeln!(err, "error: {why}");
    }
    if result.reason.is_fault() {
        let silent: Vec<String> = (0..4)
            .filter(|&i| result.silent[i])
            .map(|i| (i + 1).to_string())
            .collect();
        let silent = match silent.len() {
            0 => String::new(),
            1 => format!("; drive {} went silent", silent[0]),
            _ => format!("; drives {} went silent", silent.join(", ")),
        };
        let _ = writeln!(
            err,
            "error: safe-stop: {}{silent}",
            result.reason.describe()
        );
        return Ok(ExitCode::from(1));
    }
    if failure.is_some() {
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// The drives' profile for the session: the native one, or CiA 402 once its start-up on
/// `bus` (NMT, SDO configuration, read-back) succeeded. `Err(code)`: the start-up failed and
/// said why on stderr (exit 1: the drives, not the input, are at fault).
fn drive_profile(
    cfg: &DaemonConfig,
    desc: &Description,
    bus: &mut dyn Bus,
) -> std::result::Result<Drives, ExitCode> {
    if cfg.drives.profile == Profile::Quartet {
        return Ok((None, String::new()));
    }
    let d = &cfg.drives;
    let sc = StartupConfig {
        node_ids: d.node_ids,
        event_timer_ms: d.event_timer_ms,
        heartbeat_ms: d.heartbeat_ms,
        sdo_timeout: Duration::from_millis(d.sdo_timeout_ms),
        boot_timeout: Duration::from_millis(d.boot_timeout_ms),
        counts_per_motor_rev: desc.drives.encoder_lines.saturating_mul(4),
    };
    let _ = writeln!(
        std::io::stderr(),
        "quartet: CiA 402 start-up of nodes {:?} (NMT reset, SDO configuration, NMT start)",
        d.node_ids
    );
    let kt = quartet_model::Robot::nominal(desc).drive.torque_constant;
    match startup(bus, &sc, kt) {
        Ok((profile, info)) => {
            let text = format_drive_info(&d.node_ids, &info);
            let rated: Vec<u32> = info.iter().map(|i| i.rated_torque_mnm).collect();
            let _ = writeln!(
                std::io::stderr(),
                "quartet: CiA 402 drives operational; motor rated torque {rated:?} mN m"
            );
            let profile = profile.supervise_heartbeat(d.heartbeat_ms, cfg.loop_.period_us);
            Ok((Some(Box::new(profile)), text))
        }
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: CiA 402 start-up: {e}");
            Err(ExitCode::from(1))
        }
    }
}

/// What `run` and `demo` take alike: the motion, the operator socket, the live view.
#[derive(Args)]
struct SessionArgs {
    /// The trajectory to follow (.toml waypoints or .csv samples, see `quartet
    /// check-trajectory`) [default: the configuration's `trajectory`, else Fig. 7]; checked
    /// against the robot before anything moves.
    #[arg(long)]
    trajectory: Option<PathBuf>,
    /// Serve the operator socket here (`quartet ctl`) [default: the configuration's
    /// operator.socket]. With a socket and no trajectory the daemon holds the pose it finds
    /// and waits for `quartet ctl move FILE`.
    #[arg(long)]
    socket: Option<PathBuf>,
    /// Serve the live view on this address (Foxglove WebSocket protocol, e.g.
    /// 127.0.0.1:8765): the recording's topics, decimated; view only.
    #[arg(long)]
    live: Option<std::net::SocketAddr>,
    /// Allow --live on an address that is not loopback.
    #[arg(long, requires = "live")]
    live_allow_remote: bool,
    /// The live view's rate for the per-cycle topics (Hz).
    #[arg(long, default_value_t = 100.0, requires = "live")]
    live_rate_hz: f64,
}

impl SessionArgs {
    /// The live view's (address, remote allowed, rate) if asked for.
    fn live(&self) -> Option<(std::net::SocketAddr, bool, f64)> {
        self.live
            .map(|addr| (addr, self.live_allow_remote, self.live_rate_hz))
    }
}

/// `quartet run`.
#[derive(Args)]
pub struct RunArgs {
    /// SocketCAN interface of the drives, e.g. can0 or vcan0.
    #[arg(long)]
    iface: String,
    /// Configuration file (TOML, see `quartet check-config`); default: built-in.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Record everything to this MCAP file (a new one: an existing file is refused).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Replace an existing file at --record.
    #[arg(long, requires = "record")]
    force: bool,
    /// Stop gracefully after this long of the motion (s), counted from the trajectory's start
    /// (a start-up approach to its first point comes on top); default: until SIGINT/SIGTERM.
    #[arg(long)]
    duration: Option<f64>,
    /// Do not pace on the clock: run each cycle as soon as the drives answered the last
    /// (for a quartet-plantsim in lockstep mode).
    #[arg(long)]
    lockstep: bool,
    /// How long a lockstep cycle waits for the drives' answers before it counts them as
    /// missing (ms).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    lockstep_wait_ms: u64,
    #[command(flatten)]
    session: SessionArgs,
}

pub fn run(a: RunArgs) -> Result<ExitCode> {
    positive("--duration", a.duration)?;
    check_record_path(a.record.as_deref(), a.force, &[])?;
    let (cfg, text) = load_config(a.config.as_ref())?;
    let (desc, robot_text) = load_robot_for_drives(&cfg, &config_name(a.config.as_ref()))?;
    let (socket, traj) =
        match trajectory::for_session(&cfg, &desc, &a.session.trajectory, &a.session.socket) {
            Ok(x) => x,
            Err(code) => return Ok(code),
        };
    let motion_s = socket.is_none().then(|| traj.traj.end_time());
    let mut bus = SocketCanBus::open(&a.iface)?;
    let stop = quartet_rt::signal::stop_on_signals()?;
    let pacing = pacing_for(a.lockstep, a.lockstep_wait_ms);
    let (profile, drives_info) = match drive_profile(&cfg, &desc, &mut bus) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    let opts = Session {
        config_text: text,
        robot_text,
        traj,
        socket,
        live: a.session.live(),
    }
    .options(
        pacing,
        a.duration,
        (a.record.clone(), a.force),
        None,
        (profile, drives_info),
    );
    let result = run_session(&cfg, &desc, Box::new(bus), opts, stop)?;
    finish(result, a.record.as_ref(), motion_s)
}

/// `quartet demo`.
#[derive(Args)]
pub struct DemoArgs {
    /// The controller [default: the configuration file's, else gpc].
    #[arg(long, value_parser = ["psd", "psd-projection", "gpc", "gpc-incremental", "gpc-constrained"])]
    controller: Option<String>,
    /// Time of the motion (s), counted from the trajectory's start (a start-up approach to
    /// its first point comes on top) [default: the trajectory's length and a short hold,
    /// as the banner says; with --socket, until `quartet ctl stop` or a signal].
    #[arg(long)]
    duration: Option<f64>,
    /// Run plant and controller in lockstep, as fast as they go, instead of at 1 kHz on the
    /// wall clock.
    #[arg(long)]
    lockstep: bool,
    /// Record everything to this MCAP file (a new one: an existing file is refused).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Replace an existing file at --record.
    #[arg(long, requires = "record")]
    force: bool,
    /// Configuration file (TOML); an explicit --controller overrides its controller.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seed of the emulated drives' noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The drives' protocol [default: the configuration's [drives] profile, else quartet]:
    /// cia402 makes the emulated drives CANopen CiA 402 nodes and the daemon their master.
    #[arg(long, value_parser = ["quartet", "cia402"])]
    profile: Option<String>,
    /// On the wall clock, with a CPU of their own: how long before a frame falls due the
    /// emulated drives stop sleeping and poll the bus (µs, at most 80 % of the period; 0:
    /// they always sleep).
    #[arg(long, default_value_t = 300.0)]
    drives_spin_us: f64,
    /// In lockstep, run the emulated drives on a thread of their own (as before 2026-12-24;
    /// the same results, two cores busy) instead of in the loop's thread (one core). CiA 402
    /// drives answer the start-up's SDOs on a thread of their own either way, then (without
    /// this flag) the loop's thread steps them.
    #[arg(long)]
    drives_thread: bool,
    /// The campaign this run belongs to, for its identity (`quartet campaign` sets it).
    #[arg(long, requires = "campaign_point", requires = "record")]
    campaign: Option<String>,
    /// The campaign's grid point this run is (16 hex digits; with --campaign).
    #[arg(long, requires = "campaign")]
    campaign_point: Option<String>,
    #[command(flatten)]
    session: SessionArgs,
}

pub fn demo(a: DemoArgs) -> Result<ExitCode> {
    positive("--duration", a.duration)?;
    if let Some(p) = &a.campaign_point {
        if p.len() != 16 || !p.bytes().all(|b| b.is_ascii_hexdigit()) {
            bail!("--campaign-point must be 16 hex digits, got {p:?}");
        }
    }
    if let Some(n) = &a.campaign {
        quartet_record::identity::check_campaign_name(n)
            .map_err(|e| anyhow::anyhow!("--campaign: {e}"))?;
    }

    check_record_path(a.record.as_deref(), a.force, &[])?;
    let (mut cfg, text) = load_config(a.config.as_ref())?;
    // The drives' thread is SCHED_FIFO: polling for all of a period it would never sleep,
    // and the kernel's RT throttling (sched_rt_runtime_us, 95 % by default) would stop it
    // for 50 ms a second: the drives silent, the loop safe-stopped (measured at 1000 µs).
    let spin_max = 0.8 * cfg.loop_.period_us as f64;
    if !(a.drives_spin_us.is_finite() && (0.0..=spin_max).contains(&a.drives_spin_us)) {
        bail!(
            "--drives-spin-us must be in 0..={spin_max} (at most 80 % of the {} µs period: a real-time thread that never sleeps is throttled by the kernel), got {}",
            cfg.loop_.period_us,
            a.drives_spin_us
        );
    }
    if let Some(c) = &a.controller {
        cfg.controller = ControllerKind::parse(c).context("--controller")?;
    }
    if let Some(p) = &a.profile {
        cfg.drives.profile = if p == "cia402" {
            Profile::Cia402
        } else {
            Profile::Quartet
        };
    }
    let (desc, robot_text) = load_robot_for_drives(&cfg, &config_name(a.config.as_ref()))?;
    let (socket, traj) =
        match trajectory::for_session(&cfg, &desc, &a.session.trajectory, &a.session.socket) {
            Ok(x) => x,
            Err(code) => return Ok(code),
        };
    // A daemon with a socket runs until told to stop; a one-shot demo for its trajectory
    // and a hold after it.
    let motion_s = traj.traj.end_time();
    let duration = match (a.duration, &socket) {
        (Some(d), _) => Some(d),
        (None, Some(_)) => None,
        (None, None) => Some(motion_s + DEMO_HOLD_S),
    };
    let initial_motion_s = socket.is_none().then_some(motion_s);
    let stop = quartet_rt::signal::stop_on_signals()?;
    let bus = EmbeddedBus::new(1 << 14);
    let mut daemon_node = bus.node("daemon");
    let plant_node = bus.node("drives");
    let plant_cfg = PlantConfig {
        seed: a.seed,
        period_s: cfg.period_s(),
        ..PlantConfig::default()
    };
    let core = PlantCore::new(&desc, plant_cfg, FaultPlan::default())?;
    let plant: Box<dyn Emulation> = match cfg.drives.profile {
        Profile::Quartet => Box::new(core),
        Profile::Cia402 => {
            Box::new(Cia402Plant::new(core, cfg.drives.node_ids).map_err(|e| anyhow::anyhow!(e))?)
        }
    };
    static PLANT_STOP: AtomicBool = AtomicBool::new(false);
    let placement = if a.lockstep {
        Placement::lockstep()
    } else {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let spin = Duration::from_secs_f64(a.drives_spin_us * 1e-6);
        let (p, loop_cpu) =
            Placement::beside_loop(cfg.loop_.cpu, cfg.loop_.rt_priority, cpus, spin);
        cfg.loop_.cpu = loop_cpu;
        p
    };
    // In lockstep the drives are stepped in the loop's thread: one core for the run. The
    // CiA 402 drives first answer the start-up on a thread of their own (the master waits
    // for each SDO answer), handed over below.
    let in_loop = a.lockstep && !a.drives_thread;
    let (plant, stepped) = if in_loop && cfg.drives.profile == Profile::Quartet {
        let d: Box<dyn InLoopDrives> = Box::new(Stepped(InLoop::new(plant, plant_node)));
        (None, Some(d))
    } else {
        let t = quartet_plantsim::thread::spawn(plant, plant_node, placement, &PLANT_STOP)?;
        for w in &t.warnings {
            let _ = writeln!(std::io::stderr(), "quartet: warning: emulated drives: {w}");
        }
        (Some(t), None)
    };
    let how_long = match (a.duration, duration) {
        (_, None) => "until stopped".to_string(),
        (None, Some(_)) => format!("its {motion_s:.1} s and a {DEMO_HOLD_S:.1} s hold"),
        (Some(d), _) => format!("{d:.1} s of it"),
    };
    let _ = writeln!(
        std::io::stderr(),
        "quartet demo: {} on the emulated drives ({}), trajectory {}: {how_long} (an approach to its start, where needed, comes first)",
        cfg.controller.name(),
        if a.lockstep {
            "lockstep"
        } else {
            "1 kHz real time"
        },
        traj.name
    );
    let pacing = pacing_for(a.lockstep, 500);
    let (profile, drives_info) = match drive_profile(&cfg, &desc, &mut daemon_node) {
        Ok(p) => p,
        Err(code) => {
            PLANT_STOP.store(true, Ordering::Relaxed);
            if let Some(t) = plant {
                let _ = t.join();
            }
            return Ok(code);
        }
    };
    let (plant, stepped) = match plant {
        Some(t) if in_loop => (None, Some(hand_over(t, &PLANT_STOP)?)),
        plant => (plant, stepped),
    };
    let mut opts = Session {
        config_text: text,
        robot_text,
        traj,
        socket,
        live: a.session.live(),
    }
    .options(
        pacing,
        duration,
        (a.record.clone(), a.force),
        Some(super::progress::ProgressLine::stderr()),
        (profile, drives_info),
    );
    opts.in_loop_drives = stepped;
    opts.campaign = a
        .campaign
        .zip(a.campaign_point)
        .map(|(name, point)| quartet_record::CampaignTag { name, point });
    let t0 = std::time::Instant::now();
    let result = run_session(&cfg, &desc, Box::new(daemon_node), opts, stop);
    let wall = t0.elapsed().as_secs_f64();
    PLANT_STOP.store(true, Ordering::Relaxed);
    let mut result = result?;
    let (plant, timing, plant_result) = match plant {
        Some(t) => t
            .join()
            .map_err(|_| anyhow::anyhow!("the drives' thread panicked"))?,
        None => result
            .in_loop_drives
            .take()
            .and_then(|d| d.into_any().downcast::<InLoop<EmbeddedNode>>().ok())
            .map(|d| d.finish())
            .context("the drives the loop stepped did not come back")?,
    };
    plant_result.context("emulated drives")?;
    let _ = writeln!(std::io::stderr(), "  wall time {wall:.2} s for {:.2} s of simulated running ({:.1}x real time); the drives saw {} valid commands", result.running_s, result.running_s / wall.max(1e-9), plant.core().stats().commands[0]);
    if !a.lockstep {
        let _ = writeln!(
            std::io::stderr(),
            "  drives' answer lateness (µs): {}  ({} later than a period)",
            timing.emit_lateness.quantiles_us(),
            timing.late_batches
        );
    }
    finish(result, a.record.as_ref(), initial_motion_s)
}

/// The drives' thread stopped after the start-up, its plant and bus stepped by the loop's
/// thread from here (what the thread had not read yet is answered at the first step).
fn hand_over(t: DrivesThread<EmbeddedNode>, stop: &AtomicBool) -> Result<Box<dyn InLoopDrives>> {
    stop.store(true, Ordering::Relaxed);
    let ((plant, _, result), node) = t
        .hand_over()
        .map_err(|_| anyhow::anyhow!("the drives' thread panicked"))?;
    result.context("emulated drives (start-up)")?;
    Ok(Box::new(Stepped(InLoop::resume(plant, node))))
}

/// The emulated drives as the loop's thread steps them.
struct Stepped(InLoop<EmbeddedNode>);

impl InLoopDrives for Stepped {
    fn step(&mut self) {
        self.0.step();
    }

    fn into_any(self: Box<Self>) -> Box<dyn std::any::Any + Send> {
        Box::new(self.0)
    }
}

/// `quartet check-config`.
#[derive(Args)]
pub struct CheckConfigArgs {
    /// The configuration file.
    file: PathBuf,
}

pub fn check_config(a: CheckConfigArgs) -> Result<ExitCode> {
    let (cfg, _) = load_config(Some(&a.file))?;
    let (desc, _) = load_robot_for_drives(&cfg, &config_name(Some(&a.file)))?;
    if let Err(code) = trajectory::load_checked(&cfg, &desc, None) {
        return Ok(code);
    }
    // A failing stdout (`> /dev/full`) is an error with its cause, not a panic.
    write!(std::io::stdout(), "{}", cfg.to_toml())
        .and_then(|()| std::io::stdout().flush())
        .context("writing standard output")?;
    Ok(ExitCode::SUCCESS)
}
