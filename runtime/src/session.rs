//! A whole run: the control thread (bridge + real-time loop), the recorder thread fed by
//! the lock-free ring, and a progress line on the calling thread. `quartet run` gives it a
//! SocketCAN bus; `quartet demo` the embedded bus with the emulated drives in-process.

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use quartet_dbc::transport::Bus;
use quartet_model::trajectory::file::Format;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};

use super::bridge::{Bridge, BridgeStats};
use super::config::{DaemonConfig, OnRecordFailure, SyncSource};
use super::rt::{run_loop, state_of, LoopStats, Pacing, Progress};
use super::safety::{Reason, SafetyState};
use super::spsc;
use quartet_record::Record;
use quartet_record::{Recorder, RecorderStats, RunInfo};
use quartet_rt::make_realtime;

/// How to run.
pub struct SessionOptions {
    /// Pacing of the loop.
    pub pacing: Pacing,
    /// Stop gracefully after this long in Running (s).
    pub duration_s: Option<f64>,
    /// MCAP recording, created exclusively …
    pub record: Option<PathBuf>,
    /// … or replacing an existing one when it is whole (`--force`).
    pub record_replace: bool,
    /// Print a progress line to stderr.
    pub progress: bool,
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
    /// Real-time scheduling warnings.
    pub warnings: Vec<String>,
    /// Recorder statistics.
    pub recorder: Option<RecorderStats>,
    /// Drives whose feedback was missing at the end (went silent).
    pub silent: [bool; 4],
}

/// Runs the bridge on `bus` until it stops (or `stop` is set: graceful stop).
pub fn run_session(
    cfg: &DaemonConfig,
    desc: &Description,
    mut bus: Box<dyn Bus>,
    opts: SessionOptions,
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
    let mut bridge = match opts.profile {
        Some(p) => Bridge::with_profile(cfg, nominal, opts.trajectory.clone(), p),
        None => Bridge::new(cfg, nominal, opts.trajectory.clone()),
    };
    let (mut producer, mut consumer) = spsc::channel::<Record>(1 << 15);
    let progress = Arc::new(Progress::default());
    // The operator socket, bound before anything moves (a socket in use is an error now,
    // not after start-up); its requests reach the loop through lock-free rings only.
    let (mut loop_end, server, notes) = match &opts.socket {
        None => (None, None, None),
        Some(path) => {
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
            (Some(loop_end), Some(server), Some(notes_rx))
        }
    };
    let recorder = match &opts.record {
        Some(p) => Some(Recorder::create(
            p,
            &RunInfo {
                controller: cfg.controller.name(),
                config_text: &opts.config_text,
                effective_config: &cfg.to_toml(),
                robot_text: &opts.robot_text,
                torque_per_amp,
                drives: &opts.drives_info,
                trajectory: opts
                    .trajectory_file
                    .as_ref()
                    .map(|(f, text)| (f.name(), text.as_str())),
            },
            opts.record_replace,
        )?),
        None => None,
    };
    // The live view, fed by the recorder thread (never by the loop).
    let mut live = match opts.live {
        None => None,
        Some((addr, remote, rate)) => {
            let mut l = crate::live::LiveView::start(addr, remote, rate, cfg.period_s())?;
            if let Some(w) = &recorder {
                l.use_clock_of(w);
            }
            say!(
                "quartet: live view on ws://{} ({rate} Hz; Foxglove: Open connection)",
                std::net::SocketAddr::new(addr.ip(), l.port())
            );
            Some(l)
        }
    };
    let done = Arc::new(AtomicBool::new(false));
    // The recorder thread: pops records, writes MCAP; never blocks the control thread.
    let rec_done = done.clone();
    let rec_path = opts.record.clone();
    let on_failure = cfg.record.on_failure;
    let rec_progress = progress.clone();
    let rec_thread = std::thread::Builder::new()
        .name("quartet-recorder".into())
        .spawn(move || -> Option<RecorderStats> {
            let mut rec = recorder;
            let mut warnings = Warnings::default();
            let path = rec_path.map_or(String::new(), |p| p.display().to_string());
            let mut written_to = None; // the last cycle written
            let mut messages = 0; // written before a failure
            let mut failure: Option<String> = None;
            loop {
                let finished = rec_done.load(Ordering::Acquire);
                let mut n = 0;
                let mut error = None;
                // The operator's requests and their outcomes: said, and noted on /events.
                for note in notes.iter().flat_map(|rx| rx.try_iter()) {
                    say!("\rquartet: {:<72}", note.text);
                    if let (Some(w), None) = (rec.as_mut(), &error) {
                        error = w
                            .note(note.t_ns, note.k, "quartet.operator", &note.text)
                            .err();
                    }
                }
                while let Some(r) = consumer.pop() {
                    warnings.observe(&r);
                    if let Some(l) = live.as_mut() {
                        l.observe(&r);
                    }
                    n += 1;
                    if let (Some(w), None) = (rec.as_mut(), &error) {
                        match w.write(&r) {
                            Ok(()) => {
                                if let Record::Cycle(c) = r {
                                    written_to = Some(c.k);
                                }
                            }
                            Err(e) => error = Some(e),
                        }
                    }
                }
                warnings.flush(false);
                if let (Some(w), None) = (rec.as_mut(), &error) {
                    error = w.tick().err();
                }
                // A failing recording (disk full, I/O error) is an event with its cause, the
                // file and the last cycle recorded; then the run safe-stops or goes on
                // unrecorded, as `record.on_failure` says (the ring is drained on either way).
                if let Some(e) = error {
                    messages = rec.take().map_or(0, |w| w.durable_messages());
                    let then = match on_failure {
                        OnRecordFailure::SafeStop => {
                            rec_progress.record_failed.store(true, Ordering::Relaxed);
                            "safe-stop (record.on_failure = \"safe-stop\")"
                        }
                        OnRecordFailure::Continue => {
                            "the run goes on unrecorded (record.on_failure = \"continue\")"
                        }
                    };
                    let msg = format!(
                        "recording {path} failed after cycle {}: {e:#}; it holds {messages} messages; {then}",
                        written_to.map_or("(none)".to_string(), |k: u64| k.to_string()),
                    );
                    say!("\rquartet: error: {msg}");
                    failure = Some(msg);
                }
                if finished && n == 0 {
                    break;
                }
                if n == 0 {
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
            warnings.flush(true);
            if let Some(l) = live.take() {
                l.stop();
            }
            let dropped = consumer.dropped();
            match rec.map(|w| w.finish(dropped)) {
                Some(Ok(s)) => messages = s.messages,
                Some(Err(e)) => {
                    let msg = format!("recording {path} could not be closed: {e:#}");
                    say!("\rquartet: error: {msg}");
                    failure = Some(msg);
                }
                None if failure.is_none() => return None, // nothing was to be recorded
                None => {}
            }
            Some(RecorderStats {
                messages,
                dropped,
                failure,
            })
        })
        .map_err(|cause| SessionError::Spawn {
            thread: "recorder",
            cause,
        })?;
    // The control thread.
    let loop_cfg = cfg.loop_.clone();
    let prog = progress.clone();
    let pacing = opts.pacing;
    let duration = opts.duration_s;
    let kernel_sync = cfg.drives.sync == SyncSource::Kernel;
    let sync_phase = cfg.drives.sync_phase;
    let ctl_thread = std::thread::Builder::new()
        .name("quartet-control".into())
        .spawn(move || {
            let mut warnings = if pacing == Pacing::Realtime {
                make_realtime(&loop_cfg.rt_request())
            } else {
                vec![]
            };
            // The kernel's SYNC starts with the loop and ends with it (and with the process:
            // the kernel deletes the job when the socket closes).
            if kernel_sync {
                match bridge.start_kernel_sync(bus.as_mut()) {
                    Ok(true) => say!(
                        "quartet: SYNC from the kernel (SocketCAN broadcast manager) every {} µs on {}; the loop wakes {:.0} % into each period",
                        loop_cfg.period_us,
                        bus.name(),
                        sync_phase * 100.0
                    ),
                    Ok(false) => {}
                    Err(e) => {
                        let w = format!("drives.sync = \"kernel\": {e}; the loop sends the SYNC");
                        say!("quartet: warning: {w}");
                        warnings.push(w);
                    }
                }
            }
            let mut stats = LoopStats::new();
            run_loop(
                &mut bridge,
                bus.as_mut(),
                pacing,
                &loop_cfg,
                stop,
                duration,
                &mut producer,
                &mut stats,
                &prog,
                loop_end.as_mut(),
            );
            bus.stop_cyclic();
            (bridge, stats, warnings)
        })
        .map_err(|cause| SessionError::Spawn {
            thread: "control",
            cause,
        })?;
    let mut last_print = std::time::Instant::now();
    while !ctl_thread.is_finished() {
        std::thread::sleep(Duration::from_millis(50));
        if opts.progress && last_print.elapsed() >= Duration::from_millis(500) {
            last_print = std::time::Instant::now();
            let _ = write!(
                std::io::stderr(),
                "\r{:<9} t = {:6.2} s  cycles {:>7}  error {:7.3} mm  overruns {}   ",
                state_of(progress.state.load(Ordering::Relaxed)).name(),
                progress.run_time_us.load(Ordering::Relaxed) as f64 * 1e-6,
                progress.cycles.load(Ordering::Relaxed),
                progress.error_um.load(Ordering::Relaxed) as f64 * 1e-3,
                progress.overruns.load(Ordering::Relaxed),
            );
        }
    }
    if opts.progress {
        let _ = writeln!(std::io::stderr());
    }
    let (bridge, loop_stats, warnings) = ctl_thread
        .join()
        .map_err(|_| SessionError::Panicked("control"))?;
    if let Some(s) = server {
        s.stop();
    }
    done.store(true, Ordering::Release);
    let recorder = rec_thread
        .join()
        .map_err(|_| SessionError::Panicked("recorder"))?;
    let n = bridge.running_cycles.max(1) as f64;
    Ok(SessionResult {
        loop_stats,
        bridge: bridge.stats,
        state: bridge.state(),
        reason: bridge.reason(),
        rms_error_m: (bridge.err_sq_sum / n).sqrt(),
        max_error_m: bridge.err_max,
        motor_load: bridge.motor_load,
        path_lag_s: bridge.path_lag(),
        running_s: bridge.running_cycles as f64 * cfg.period_s(),
        warnings,
        recorder,
        silent: std::array::from_fn(|i| bridge.drives[i].missing > 0),
    })
}

/// Logging off the control thread: every state transition with its reason, and warnings
/// about missing feedback and overruns at most once per second, with totals (no spam).
#[derive(Default)]
struct Warnings {
    missing: [u64; 4],
    missing_reported: [u64; 4],
    overruns: u64,
    overruns_reported: u64,
    last: Option<std::time::Instant>,
}

impl Warnings {
    fn observe(&mut self, r: &Record) {
        match r {
            Record::Event(e) => say!(
                "\rquartet: {} -> {}: {}",
                e.from.name(),
                e.to.name(),
                e.reason.describe()
            ),
            Record::Cycle(c) => {
                if c.state == SafetyState::Running {
                    for i in 0..4 {
                        self.missing[i] += !c.fb_fresh[i] as u64;
                    }
                }
                self.overruns += c.overrun as u64;
            }
            Record::Frame(_) | Record::Summary(_) => {}
        }
    }

    fn flush(&mut self, force: bool) {
        if !force
            && self
                .last
                .is_some_and(|t| t.elapsed() < Duration::from_secs(1))
        {
            return;
        }
        for i in 0..4 {
            if self.missing[i] > self.missing_reported[i] {
                say!(
                    "\rquartet: warning: feedback missing from drive {} in {} more cycles ({} in all)",
                    i + 1,
                    self.missing[i] - self.missing_reported[i],
                    self.missing[i]
                );
                self.missing_reported[i] = self.missing[i];
            }
        }
        if self.overruns > self.overruns_reported {
            say!(
                "\rquartet: warning: {} more overruns ({} in all)",
                self.overruns - self.overruns_reported,
                self.overruns
            );
            self.overruns_reported = self.overruns;
        }
        self.last = Some(std::time::Instant::now());
    }
}

/// One line on stderr, never a panic: a closed stderr (`quartet demo 2>&1 | head -1`) must not
/// take the recorder thread, and with it the recording, down.
macro_rules! say {
    ($($arg:tt)*) => {{
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}
pub(crate) use say;

fn us(ns: u64) -> f64 {
    ns as f64 * 1e-3
}

impl SessionResult {
    /// The results table printed at exit.
    pub fn table(&self, controller: &str) -> String {
        let mut s = String::new();
        let l = &self.loop_stats;
        let b = &self.bridge;
        s += &format!(
            "controller {controller}: {} after {:.3} s running ({})\n",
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
            "  {:<22} {:>10} {:>10} {:>10} {:>10}\n",
            "deadline (µs)", "p50", "p99", "p99.9", "max"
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
