//! A whole run: the control thread (bridge + real-time loop), the recorder thread fed by
//! the lock-free ring, and a progress line on the calling thread. `quartet run` gives it a
//! SocketCAN bus; `quartet demo` the embedded bus with the emulated drives in-process.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use quartet_can::transport::Bus;
use quartet_model::trajectory::file::Format;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};

use super::bridge::{Bridge, BridgeStats};
use super::config::{DaemonConfig, SyncSource};
use super::live::LiveView;
use super::recorder::{Feed, RecorderThread};
use super::rt::{run_loop, InLoopDrives, LoopStats, Pacing, Progress};
use super::safety::{Reason, SafetyState};
use super::spsc;
use quartet_record::Record;
use quartet_record::{Recorder, RecorderStats, RunInfo};
use quartet_rt::make_realtime;

/// How to run.
pub struct SessionOptions {
    /// Pacing of the loop.
    pub pacing: Pacing,
    /// Stop gracefully after this long of the motion (s, from its start: a start-up
    /// approach to the trajectory's first point is not counted).
    pub duration_s: Option<f64>,
    /// MCAP recording, created exclusively …
    pub record: Option<PathBuf>,
    /// … or replacing an existing one when it is whole (`--force`).
    pub record_replace: bool,
    /// Shown by the calling thread while the loop runs (the command line's progress line).
    pub progress: Option<Box<dyn ShowProgress>>,
    /// Text of the configuration file, for the recording's metadata.
    pub config_text: String,
    /// Text of the robot description, for the recording's metadata.
    pub robot_text: String,
    /// The drives' wire protocol; `None`: the native profile.
    pub profile: Option<Box<dyn crate::drive::DriveProfile>>,
    /// What the drives reported at start-up (TOML), for the recording's metadata.
    pub drives_info: String,
    /// The reference to follow.
    pub trajectory: Trajectory,
    /// The file it came from (format, text), for the recording's metadata; `None`: the
    /// built-in Fig. 7.
    pub trajectory_file: Option<(Format, String)>,
    /// The trajectory's name (the operator's status says it).
    pub trajectory_name: String,
    /// Serve the operator socket here (`quartet ctl`).
    pub socket: Option<PathBuf>,
    /// Serve the live view (Foxglove WebSocket protocol): address, remote allowed, rate (Hz).
    pub live: Option<(std::net::SocketAddr, bool, f64)>,
    /// In lockstep, drives the loop steps in its own thread after each cycle (one core for
    /// the run); `None`: the drives answer from elsewhere (their own thread, a bus).
    pub in_loop_drives: Option<Box<dyn InLoopDrives>>,
    /// The campaign and grid point this run is (`quartet campaign`), for its identity.
    pub campaign: Option<quartet_record::CampaignTag>,
}

/// Where the calling thread shows the run's progress while the loop runs.
pub trait ShowProgress {
    /// Every 500 ms: the loop's progress counters.
    fn show(&mut self, p: &Progress);
    /// Once, when the loop has ended (before the recorder's last lines).
    fn end(&mut self);
}

/// Why a session could not run, with the cause.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The operator socket could not be served.
    #[error(transparent)]
    Operator(#[from] crate::operator::OperatorError),
    /// The recording could not be created.
    #[error(transparent)]
    Record(#[from] quartet_record::writer::WriteError),
    /// The live view could not be served.
    #[error(transparent)]
    Live(#[from] crate::live::LiveError),
    /// A thread could not be started.
    #[error("cannot start the {thread} thread: {cause}")]
    Spawn {
        /// Which.
        thread: &'static str,
        /// What the OS said.
        cause: std::io::Error,
    },
    /// A thread panicked (a bug: its message went to stderr).
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
}

/// What a run produced.
pub struct SessionResult {
    /// Deadline statistics.
    pub loop_stats: LoopStats,
    /// Bridge counters.
    pub bridge: BridgeStats,
    /// Final state and its reason.
    pub state: SafetyState,
    /// Why it stopped.
    pub reason: Reason,
    /// RMS of the observed position error while running (m).
    pub rms_error_m: f64,
    /// Largest observed position error while running (m).
    pub max_error_m: f64,
    /// ∫Σu² dt (N² m² s).
    pub motor_load: f64,
    /// How far time scaling left the reference behind its trajectory's time at the end
    /// (s); `None` without `[time_scaling]`.
    pub path_lag_s: Option<f64>,
    /// Time in Running (s).
    pub running_s: f64,
    /// Time in the motion proper at the end (s): Running and Stopping past the start-up
    /// approach.
    pub motion_s: f64,
    /// Real-time scheduling warnings.
    pub warnings: Vec<String>,
    /// Recorder statistics.
    pub recorder: Option<RecorderStats>,
    /// Drives whose feedback was missing at the end (went silent).
    pub silent: [bool; 4],
    /// The loop ran in lockstep: its timing is not a real-time figure.
    pub lockstep: bool,
    /// The controllers of the run, from which cycle.
    pub controllers: crate::controllers::ControllerLog,
    /// The drives the loop stepped in its own thread, given back ([`SessionOptions::in_loop_drives`]).
    pub in_loop_drives: Option<Box<dyn InLoopDrives>>,
}

/// Runs the bridge on `bus` until it stops (or `stop` is set: graceful stop): the operator
/// socket, the recording and the live view opened first (an error there is an error before
/// anything moves), then the recorder thread and the control thread; this thread shows
/// `opts.progress` every 500 ms until the control thread ends.
pub fn run_session(
    cfg: &DaemonConfig,
    desc: &Description,
    bus: Box<dyn Bus>,
    mut opts: SessionOptions,
    stop: &'static AtomicBool,
) -> Result<SessionResult, SessionError> {
    if let (Pacing::Realtime, Some(cpu)) = (opts.pacing, cfg.loop_.cpu) {
        // This thread and the recorder (spawned below, inheriting it) stay off the loop's
        // CPU: a write in progress there delayed the loop's wake-ups (demo p99 157 µs
        // against the bare loop's 88 µs).
        if let Err(e) = quartet_rt::sched::keep_off(cpu) {
            say!("quartet: warning: cannot keep the recorder off CPU {cpu}: {e}");
        }
    }
    let nominal = Robot::nominal(desc);
    let torque_per_amp = nominal.drive.torque_per_amp();
    let bridge = match opts.profile.take() {
        Some(p) => Bridge::with_profile(cfg, nominal, opts.trajectory.clone(), p),
        None => Bridge::new(cfg, nominal, opts.trajectory.clone()),
    };
    let (producer, consumer) = spsc::channel::<Record>(RING);
    let progress = Arc::new(Progress::default());
    let operator = Operator::start(cfg, desc, &opts, &progress, stop)?;
    let recorder = recording(cfg, &opts, torque_per_amp)?;
    let live = live_view(cfg, &opts, recorder.as_ref())?;
    let feed = Feed {
        records: consumer,
        notes: operator.notes,
        live,
    };
    let rec_thread = RecorderThread::spawn(
        recorder,
        opts.record.as_deref(),
        feed,
        cfg.record.on_failure,
        progress.clone(),
    )
    .map_err(|cause| SessionError::Spawn {
        thread: "recorder",
        cause,
    })?;
    let control = Control {
        bridge,
        bus,
        producer,
        loop_end: operator.loop_end,
        progress: progress.clone(),
        drives: opts.in_loop_drives.take(),
    };
    let ctl_thread = control.spawn(cfg, opts.pacing, opts.duration_s, stop)?;
    watch(&ctl_thread, &progress, opts.progress.as_deref_mut());
    let (bridge, loop_stats, warnings, drives) = ctl_thread
        .join()
        .map_err(|_| SessionError::Panicked("control"))?;
    if let Some(s) = operator.server {
        s.stop();
    }
    let recorder = rec_thread
        .finish()
        .map_err(|_| SessionError::Panicked("recorder"))?;
    let lockstep = matches!(opts.pacing, Pacing::Lockstep { .. });
    let mut result = SessionResult::of(
        &bridge,
        loop_stats,
        lockstep,
        warnings,
        recorder,
        cfg.period_s(),
    );
    result.in_loop_drives = drives;
    Ok(result)
}

/// Until the control thread ends: `show` every 500 ms, then its end.
fn watch(
    ctl_thread: &std::thread::JoinHandle<ControlEnd>,
    progress: &Progress,
    mut show: Option<&mut (dyn ShowProgress + 'static)>,
) {
    let mut last_shown = std::time::Instant::now();
    while !ctl_thread.is_finished() {
        std::thread::sleep(Duration::from_millis(50));
        if let Some(p) = show.as_deref_mut() {
            if last_shown.elapsed() >= Duration::from_millis(500) {
                last_shown = std::time::Instant::now();
                p.show(progress);
            }
        }
    }
    if let Some(p) = show {
        p.end();
    }
}

impl SessionResult {
    /// What the run produced, from the bridge at its end and the loop's statistics (and
    /// whether it ran in lockstep); `period_s`: the loop's period (s).
    fn of(
        bridge: &Bridge,
        loop_stats: LoopStats,
        lockstep: bool,
        warnings: Vec<String>,
        recorder: Option<RecorderStats>,
        period_s: f64,
    ) -> Self {
        let t = bridge.totals;
        let n = t.running_cycles.max(1) as f64;
        SessionResult {
            loop_stats,
            bridge: bridge.stats,
            state: bridge.state(),
            reason: bridge.reason(),
            rms_error_m: (t.err_sq_sum / n).sqrt(),
            max_error_m: t.err_max,
            motor_load: t.motor_load,
            path_lag_s: bridge.path_lag(),
            running_s: t.running_cycles as f64 * period_s,
            motion_s: bridge.motion_time(),
            warnings,
            recorder,
            silent: std::array::from_fn(|i| bridge.drives[i].missing > 0),
            lockstep,
            controllers: bridge.controllers,
            in_loop_drives: None,
        }
    }
}

/// The records that the ring from the control thread to the recorder thread holds; beyond
/// them a record is dropped and counted (the summary's `records dropped`), never waited for.
pub const RING: usize = 1 << 15;

/// The operator socket's ends (all None without `--socket`).
struct Operator {
    loop_end: Option<crate::operator::command::LoopEnd>,
    server: Option<crate::operator::Server>,
    notes: Option<std::sync::mpsc::Receiver<crate::operator::Note>>,
}

impl Operator {
    /// Bound before anything moves (a socket in use is an error now, not after start-up);
    /// its requests reach the loop through lock-free rings only.
    fn start(
        cfg: &DaemonConfig,
        desc: &Description,
        opts: &SessionOptions,
        progress: &Arc<Progress>,
        stop: &'static AtomicBool,
    ) -> Result<Self, SessionError> {
        let Some(path) = &opts.socket else {
            return Ok(Operator {
                loop_end: None,
                server: None,
                notes: None,
            });
        };
        let (loop_end, op_end) = crate::operator::command::rings();
        let (notes_tx, notes_rx) = std::sync::mpsc::sync_channel(crate::operator::NOTES);
        let server = crate::operator::start(
            path,
            cfg,
            desc,
            &opts.trajectory_name,
            op_end,
            crate::operator::Link {
                progress: progress.clone(),
                stop,
                notes: notes_tx,
            },
        )?;
        say!(
            "quartet: operator socket {} (quartet ctl --socket {} status)",
            path.display(),
            path.display()
        );
        Ok(Operator {
            loop_end: Some(loop_end),
            server: Some(server),
            notes: Some(notes_rx),
        })
    }
}

/// The recording of `--record`, created with the run's metadata.
fn recording(
    cfg: &DaemonConfig,
    opts: &SessionOptions,
    torque_per_amp: f64,
) -> Result<Option<Recorder>, SessionError> {
    let Some(p) = &opts.record else {
        return Ok(None);
    };
    let effective = cfg.to_toml();
    let recorded_config = quartet_record::writer::recorded_config(&opts.config_text, &effective);
    let trajectory = opts
        .trajectory_file
        .as_ref()
        .map(|(f, text)| (f.name(), text.as_str()));
    let identity = crate::identity::new_identity(
        cfg,
        &crate::identity::Inputs {
            config: recorded_config,
            robot: &opts.robot_text,
            trajectory: trajectory.map(|t| t.1),
            trajectory_name: if opts.trajectory.is_here() {
                "hold"
            } else {
                "fig7"
            },
            trajectory_file: trajectory.map(|_| opts.trajectory_name.as_str()),
            mode: match opts.pacing {
                Pacing::Realtime => "wall-clock",
                Pacing::Lockstep { .. } => "lockstep",
            },
            campaign: opts.campaign.as_ref(),
        },
        None,
    );
    let info = RunInfo {
        controller: cfg.controller.name(),
        config_text: &opts.config_text,
        effective_config: &effective,
        robot_text: &opts.robot_text,
        torque_per_amp,
        period_s: cfg.period_s(),
        drives: &opts.drives_info,
        trajectory,
        identity: &identity,
    };
    Ok(Some(Recorder::create(p, &info, opts.record_replace)?))
}

/// The live view of `--live`, fed by the recorder thread (never by the loop), on the
/// recording's clock where there is one.
fn live_view(
    cfg: &DaemonConfig,
    opts: &SessionOptions,
    recorder: Option<&Recorder>,
) -> Result<Option<LiveView>, SessionError> {
    let Some((addr, remote, rate)) = opts.live else {
        return Ok(None);
    };
    let mut l = LiveView::start(addr, remote, rate, cfg.period_s())?;
    if let Some(w) = recorder {
        l.use_clock_of(w);
    }
    say!(
        "quartet: live view on ws://{} ({rate} Hz; Foxglove: Open connection)",
        std::net::SocketAddr::new(addr.ip(), l.port())
    );
    Ok(Some(l))
}

/// What the control thread owns.
struct Control {
    bridge: Bridge,
    bus: Box<dyn Bus>,
    producer: spsc::Producer<Record>,
    loop_end: Option<crate::operator::command::LoopEnd>,
    progress: Arc<Progress>,
    drives: Option<Box<dyn InLoopDrives>>,
}

/// What the control thread returns: the bridge, the loop's statistics, its warnings, the
/// drives it stepped.
type ControlEnd = (
    Bridge,
    LoopStats,
    Vec<String>,
    Option<Box<dyn InLoopDrives>>,
);

impl Control {
    /// The control thread: real-time scheduling (on the wall clock), the kernel's SYNC
    /// where configured, the loop until it ends.
    fn spawn(
        mut self,
        cfg: &DaemonConfig,
        pacing: Pacing,
        duration: Option<f64>,
        stop: &'static AtomicBool,
    ) -> Result<std::thread::JoinHandle<ControlEnd>, SessionError> {
        let loop_cfg = cfg.loop_.clone();
        let kernel_sync = cfg.drives.sync == SyncSource::Kernel;
        let sync_phase = cfg.drives.sync_phase;
        std::thread::Builder::new()
            .name("quartet-control".into())
            .spawn(move || {
                let mut warnings = if pacing == Pacing::Realtime {
                    make_realtime(&loop_cfg.rt_request())
                } else {
                    vec![]
                };
                if kernel_sync {
                    warnings.extend(self.start_kernel_sync(loop_cfg.period_us, sync_phase));
                }
                let mut stats = LoopStats::new();
                run_loop(
                    &mut self.bridge,
                    self.bus.as_mut(),
                    pacing,
                    &loop_cfg,
                    stop,
                    duration,
                    &mut self.producer,
                    &mut stats,
                    &self.progress,
                    self.loop_end.as_mut(),
                    self.drives
                        .as_deref_mut()
                        .map(|d| d as &mut dyn InLoopDrives),
                );
                self.bus.stop_cyclic();
                (self.bridge, stats, warnings, self.drives)
            })
            .map_err(|cause| SessionError::Spawn {
                thread: "control",
                cause,
            })
    }

    /// The kernel's SYNC starts with the loop and ends with it (and with the process: the
    /// kernel deletes the job when the socket closes). A warning where it cannot: the loop
    /// then sends the SYNC.
    fn start_kernel_sync(&mut self, period_us: u64, sync_phase: f64) -> Option<String> {
        match self.bridge.start_kernel_sync(self.bus.as_mut()) {
            Ok(true) => {
                say!(
                    "quartet: SYNC from the kernel (SocketCAN broadcast manager) every {} µs on {}; the loop wakes {:.0} % into each period",
                    period_us,
                    self.bus.name(),
                    sync_phase * 100.0
                );
                None
            }
            Ok(false) => None,
            Err(e) => {
                let w = format!("drives.sync = \"kernel\": {e}; the loop sends the SYNC");
                say!("quartet: warning: {w}");
                Some(w)
            }
        }
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 * 1e-3
}

impl SessionResult {
    /// The results table printed at exit; its first line names the controllers of the run
    /// with the cycle of each switch.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let l = &self.loop_stats;
        let b = &self.bridge;
        s += &format!(
            "controller {}: {} after {:.3} s running ({})\n",
            self.controllers.describe(),
            self.state.name(),
            self.running_s,
            self.reason.describe()
        );
        s += &format!(
            "  tracking (observed)   RMS {:.4} mm   max {:.4} mm   motor load {:.4} N^2 m^2 s\n",
            self.rms_error_m * 1e3,
            self.max_error_m * 1e3,
            self.motor_load
        );
        if let Some(lag) = self.path_lag_s {
            s += &format!(
                "  time scaling          the reference {:.1} ms behind its trajectory's time\n",
                lag * 1e3
            );
        }
        s += &format!(
            "  {:<22} {:>10} {:>10} {:>10} {:>10}{}\n",
            "deadline (µs)",
            "p50",
            "p99",
            "p99.9",
            "max",
            if self.lockstep {
                "   (lockstep: as fast as the drives answer, not real-time figures)"
            } else {
                ""
            }
        );
        // With the kernel's SYNC, how far the wake-ups were from their phase after it.
        let phase = (!l.sync_phase_error.is_empty())
            .then_some(("phase to kernel SYNC", &l.sync_phase_error));
        for (name, h) in [
            ("wake-up lateness", &l.lateness),
            ("compute (wake→send)", &l.compute),
            ("feedback age", &l.feedback_age),
        ]
        .into_iter()
        .chain(phase)
        {
            s += &format!(
                "  {:<22} {:>10.1} {:>10.1} {:>10.1} {:>10.1}\n",
                name,
                us(h.quantile(0.5)),
                us(h.quantile(0.99)),
                us(h.quantile(0.999)),
                us(h.max())
            );
        }
        s += &format!(
            "  cycles {}  late wake-ups {}  overruns {}  skipped periods {}  stalls {} (longest {:.1} ms)  wall {:.2} s\n",
            b.cycles, l.late_wakeups, l.overruns, l.skipped_periods, b.stalls, b.longest_stall_us as f64 * 1e-3, l.wall_s
        );
        s += &format!(
            "  feedback missing {:?} (after a late loop {:?})  CRC errors {:?}  counter errors {:?}  foreign frames {}  tx dropped {}  rx dropped {}  records dropped {}\n",
            b.feedback_missing, b.feedback_missing_after_stall, b.crc_errors, b.counter_errors, b.foreign, b.tx_dropped, b.rx_dropped, l.records_dropped
        );
        for w in &self.warnings {
            s += &format!("  warning: {w}\n");
        }
        s
    }
}
