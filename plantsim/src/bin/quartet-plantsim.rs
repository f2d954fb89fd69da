//! `quartet-plantsim`: four emulated DC motor drives and the as-built robot on a CAN
//! interface, indistinguishable on the bus from the lab rig but for this program's own log.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, ValueEnum};
use quartet_can::transport::socketcan::SocketCanBus;
use quartet_model::Description;
use quartet_plantsim::cia402::Cia402Plant;
use quartet_plantsim::runner::Emulation;
use quartet_plantsim::summary::Summary;
use quartet_plantsim::{run, FaultPlan, Mode, PlantConfig, PlantCore, Stop, Timing, TruthLog};
use quartet_rt::{make_realtime, RtRequest};

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    /// Advance on the wall clock, free-running like hardware.
    Realtime,
    /// Advance exactly one control period per command frame (deterministic).
    Lockstep,
}

/// Emulates the four drives of the quartet robot on a CAN interface.
///
/// The drives answer each CurrentCommand (SYNC) with their feedback after a processing
/// delay, run a 20 kHz current loop on a brushed DC motor model coupled to the as-built
/// mechanism, check CRC and alive counters, trip their command watchdog and report faults.
/// SIGINT or SIGTERM ends the run and prints a summary of what was seen and injected.
#[derive(Parser)]
#[command(name = "quartet-plantsim", version, about)]
struct Args {
    /// SocketCAN interface, e.g. vcan0 or can0.
    #[arg(long)]
    iface: String,
    /// Robot description (TOML); default: the built-in robot (model/robots/default.toml).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// realtime: the plant runs on the wall clock; lockstep: one period per command frame.
    #[arg(long, value_enum, default_value = "realtime")]
    mode: ModeArg,
    /// Fault plan (TOML): drops, latency, duplicates, bad CRCs, stuck encoders, glitches,
    /// drive faults, bus silence (see the plantsim crate docs).
    #[arg(long)]
    faults: Option<PathBuf>,
    /// Seed of sensor noise, sensor offsets and fault injection.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Ground-truth log (CSV: true pose, angles, currents, setpoints, drive states).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Stop after this much simulated time (s).
    #[arg(long)]
    duration: Option<f64>,
    /// Control period that one command frame stands for in lockstep mode (ms).
    #[arg(long, default_value_t = 1.0)]
    period_ms: f64,
    /// Lockstep: when no frame arrives for this long (ms of wall-clock time), advance one
    /// period anyway, so that the watchdogs trip after the controller died.
    #[arg(long)]
    idle_tick_ms: Option<f64>,
    /// Lockstep: answer each command no sooner than this long (ms of wall-clock time) after
    /// the last answers, so that observers slower than the simulation keep up (a python-can
    /// node in an emulated VM); simulated time and every frame are unchanged. 0..=1000.
    #[arg(long)]
    pace_ms: Option<f64>,
    /// Drive N (1..4) is another node on the bus (e.g. tests/python/drive_node.py): the plant
    /// simulates its motor but sends, instead of its frames, its sensor readings as
    /// SimSensorN (0x7F0 + N: 20-bit encoder counts u32 LE, measured current i16 LE in 5 mA steps).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=4))]
    external_drive: Option<u8>,
    /// Time from a command's arrival to the feedback being ready (µs).
    #[arg(long, default_value_t = 100.0)]
    processing_delay_us: f64,
    /// Command watchdog (ms) of the native profile; CiA 402 nodes have their own, each its
    /// RPDO event timer 0x1400:05 (off while 0).
    #[arg(long, default_value_t = 20.0)]
    watchdog_ms: f64,
    /// Probability that a frame to the drives is lost (overrides the plan).
    #[arg(long, allow_negative_numbers = true)]
    drop_rx: Option<f64>,
    /// Probability that a frame from the drives is lost (overrides the plan).
    #[arg(long, allow_negative_numbers = true)]
    drop_tx: Option<f64>,
    /// Probability that a frame from the drives is sent twice (overrides the plan).
    #[arg(long, allow_negative_numbers = true)]
    duplicate: Option<f64>,
    /// Probability that a frame from the drives carries a wrong CRC (overrides the plan).
    #[arg(long, allow_negative_numbers = true)]
    corrupt_crc: Option<f64>,
    /// The drives' protocol: quartet (quartet.dbc) or cia402 (CANopen CiA 402 nodes in
    /// cyclic synchronous torque mode, object dictionary as in plantsim/cia402.eds).
    #[arg(long, value_parser = ["quartet", "cia402"], default_value = "quartet")]
    profile: String,
    /// CiA 402: the node ids of drives u1..u4 (1..=127).
    #[arg(long, value_delimiter = ',', default_values_t = [1u8, 2, 3, 4])]
    node_ids: Vec<u8>,
    /// Real time: SCHED_FIFO priority of the drives (1..=99; default one above the daemon's
    /// 80, as hardware never yields to the controller it answers).
    #[arg(long, default_value_t = 81, value_parser = clap::value_parser!(i32).range(1..=99))]
    rt_priority: i32,
    /// Real time: pin the drives to this CPU (another than the daemon's control thread).
    #[arg(long)]
    cpu: Option<usize>,
    /// Real time: busy-poll the bus for this long before a frame falls due instead of
    /// sleeping (µs, 0..=800; a woken CPU is late, a drive's processor never sleeps). Use only with
    /// --cpu on a CPU the daemon does not use: the poll takes that CPU.
    #[arg(long, default_value_t = 0.0)]
    spin_us: f64,
    /// Extra reply latency (µs, overrides the plan).
    #[arg(long, allow_negative_numbers = true)]
    latency_us: Option<f64>,
    /// Uniform reply jitter (µs, overrides the plan).
    #[arg(long, allow_negative_numbers = true)]
    jitter_us: Option<f64>,
}

fn main() -> ExitCode {
    match real_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn real_main() -> Result<()> {
    let a = Args::parse();
    let desc = match &a.robot {
        None => Description::default_robot(),
        Some(p) => {
            let text = quartet_model::description::read_text(p.as_ref(), "robot description")?;
            Description::parse(&text).with_context(|| p.display().to_string())?
        }
    };
    // The drives send their counts in quartet.dbc's 20-bit EncoderCounts (CiA 402's
    // position actual value is 32 bits: any robot description fits it).
    if a.profile == "quartet" {
        let bits = quartet_dbc::encoder_counts_bits();
        quartet_dbc::unwrap::check_revolution(desc.drives.counts_per_joint_rev(), bits).map_err(
            |e| {
                anyhow!(
                    "{}: drives.encoder_lines = {} × 4 × drives.gear_ratio does not fit in the EncoderCounts signal of quartet.dbc: {e}",
                    a.robot.as_deref().map_or("the default robot".into(), |p| p.display().to_string()),
                    desc.drives.encoder_lines
                )
            },
        )?;
    }
    let mut plan = match &a.faults {
        None => FaultPlan::default(),
        Some(p) => {
            let text = quartet_model::description::read_text(p.as_ref(), "fault plan")?;
            FaultPlan::parse(&text).with_context(|| p.display().to_string())?
        }
    };
    for (v, slot) in [
        (a.drop_rx, &mut plan.drop_rx),
        (a.drop_tx, &mut plan.drop_tx),
        (a.duplicate, &mut plan.duplicate),
        (a.corrupt_crc, &mut plan.corrupt_crc),
        (a.latency_us, &mut plan.extra_latency_us),
        (a.jitter_us, &mut plan.jitter_us),
    ] {
        if let Some(v) = v {
            *slot = v;
        }
    }
    plan.validate().context("command-line fault options")?;
    for (name, v) in [
        ("--period-ms", a.period_ms),
        ("--watchdog-ms", a.watchdog_ms),
    ] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{name} must be positive, got {v}");
        }
    }
    if !(a.processing_delay_us.is_finite() && a.processing_delay_us >= 0.0) {
        bail!(
            "--processing-delay-us must be zero or positive, got {}",
            a.processing_delay_us
        );
    }
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration must be positive, got {d}");
        }
    }
    let cfg = PlantConfig {
        period_s: a.period_ms * 1e-3,
        processing_delay_s: a.processing_delay_us * 1e-6,
        watchdog_s: a.watchdog_ms * 1e-3,
        seed: a.seed,
        external_drive: a.external_drive,
        ..PlantConfig::default()
    };
    if a.profile == "cia402" {
        if a.external_drive.is_some() {
            bail!("--external-drive is for --profile quartet only");
        }
        quartet_plantsim::cia402::check_node_ids(&a.node_ids)
            .map_err(|e| anyhow::anyhow!("--node-ids: {e}"))?;
    }
    let mut bus = SocketCanBus::open(&a.iface)?;
    let mut log = match &a.record {
        None => None,
        Some(p) => {
            let f = std::fs::File::create(p)
                .with_context(|| format!("cannot create {}", p.display()))?;
            Some(TruthLog::csv(Box::new(std::io::BufWriter::new(f)))?)
        }
    };
    let core = PlantCore::new(&desc, cfg, plan)?;
    let mut plant: Box<dyn Emulation> = if a.profile == "cia402" {
        let ids: [u8; 4] = a.node_ids[..]
            .try_into()
            .context("--node-ids takes four ids")?;
        Box::new(Cia402Plant::new(core, ids).map_err(|e| anyhow::anyhow!("--node-ids: {e}"))?)
    } else {
        Box::new(core)
    };
    let stop = quartet_rt::signal::stop_on_signals()?;
    let mode = match a.mode {
        ModeArg::Realtime => Mode::Realtime {
            spin: Duration::from_secs_f64(a.spin_us * 1e-6),
        },
        ModeArg::Lockstep => Mode::Lockstep {
            idle_tick: match a.idle_tick_ms {
                Some(ms) if ms.is_finite() && ms > 0.0 => Some(Duration::from_secs_f64(ms * 1e-3)),
                Some(ms) => bail!("--idle-tick-ms must be positive, got {ms}"),
                None => None,
            },
            pace: match a.pace_ms {
                Some(ms) if ms.is_finite() && (0.0..=1000.0).contains(&ms) => {
                    Duration::from_secs_f64(ms * 1e-3)
                }
                Some(ms) => bail!("--pace-ms must be within 0..=1000, got {ms}"),
                None => Duration::ZERO,
            },
        },
    };
    if matches!(mode, Mode::Realtime { .. }) {
        if a.idle_tick_ms.is_some() {
            bail!("--idle-tick-ms applies to --mode lockstep only");
        }
        if a.pace_ms.is_some() {
            bail!("--pace-ms applies to --mode lockstep only");
        }
    }
    eprintln!(
        "quartet-plantsim: 4 drives on {} ({} mode), seed {}",
        a.iface,
        if matches!(mode, Mode::Realtime { .. }) {
            "real-time"
        } else {
            "lockstep"
        },
        a.seed
    );
    // SCHED_FIFO polling through whole periods is throttled by the kernel (RT runtime
    // 95 %): the drives would fall silent for 50 ms a second.
    if !(a.spin_us.is_finite() && (0.0..=800.0).contains(&a.spin_us)) {
        bail!(
            "--spin-us must be in 0..=800 (a real-time thread that never sleeps is throttled by the kernel), got {}",
            a.spin_us
        );
    }
    if a.spin_us > 0.0 && a.cpu.is_none() {
        bail!("--spin-us needs --cpu: a polling thread must have a CPU of its own");
    }
    if a.cpu.is_some() && !matches!(mode, Mode::Realtime { .. }) {
        bail!("--cpu applies to --mode realtime only");
    }
    if matches!(mode, Mode::Realtime { .. }) {
        // Hardware keeps time whatever the host does: the emulation asks for real time too.
        for w in make_realtime(&RtRequest {
            priority: a.rt_priority,
            cpu: a.cpu,
            lock_memory: true,
        }) {
            eprintln!("quartet-plantsim: warning: {w}; the drives' answers may come late");
        }
    }
    let mut timing = Timing::new();
    let result = run(
        plant.as_mut(),
        &mut bus,
        mode,
        Stop {
            flag: stop,
            after_s: a.duration,
        },
        log.as_mut(),
        &mut timing,
    );
    eprint!("{}", Summary(plant.core(), Some(&timing)));
    if let Some(line) = plant.protocol_summary() {
        eprintln!("  {line}");
    }
    result?;
    Ok(())
}
