//! Putting the plant on a bus: lockstep (simulated time advances one period per command
//! frame; deterministic) or real time (the plant advances on the wall clock like hardware,
//! whatever the daemon does).

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use quartet_can::transport::{Bus, Received, TransportError};
use quartet_dbc::{CanFrame, DriveHeartbeat};
use quartet_rt::clock::monotonic_ns;

use quartet_rt::Histogram;

use crate::core::{PlantConfig, PlantCore, PlantError, TruthSample};

/// What a runner puts on the bus: the plant behind one drive profile's protocol (the
/// native [`PlantCore`], or [`crate::cia402::Cia402Plant`] in front of it).
pub trait Emulation: Send {
    /// The plant behind the protocol (drives and mechanism: the exit summary's).
    fn core(&self) -> &PlantCore;
    /// What the protocol itself did, as one line for the exit summary (CiA 402: SYNCs,
    /// PDOs, SDO requests, NMT commands, EMCYs); None where it has nothing of its own.
    fn protocol_summary(&self) -> Option<String> {
        None
    }
    /// The emulation settings.
    fn config(&self) -> &PlantConfig;
    /// Simulated time (s).
    fn time(&self) -> f64;
    /// Power-up: the first frames (heartbeats, boot-up) become due. Call once.
    fn power_up(&mut self);
    /// A received frame at the current simulated time; true when it was the SYNC that
    /// advances lockstep time by one period.
    fn handle(&mut self, frame: &CanFrame) -> Result<bool, PlantError>;
    /// Integrates up to `t_end` (s) and raises the time-driven events.
    fn advance_to(&mut self, t_end: f64) -> Result<(), PlantError>;
    /// Moves the frames due by `t` into `out`, in bus order.
    fn take_due(&mut self, t: f64, out: &mut Vec<CanFrame>);
    /// The earliest due time of a queued frame.
    fn next_due(&self) -> Option<f64>;
    /// The next time-driven frame (heartbeat).
    fn next_heartbeat(&self) -> f64;
    /// Keep ground-truth samples for a log.
    fn keep_truth(&mut self, on: bool);
    /// Moves the kept ground-truth samples into `into`.
    fn drain_truth(&mut self, into: &mut Vec<TruthSample>);
}

impl Emulation for PlantCore {
    fn core(&self) -> &PlantCore {
        self
    }
    fn config(&self) -> &PlantConfig {
        PlantCore::config(self)
    }
    fn time(&self) -> f64 {
        PlantCore::time(self)
    }
    fn power_up(&mut self) {
        PlantCore::power_up(self)
    }
    fn handle(&mut self, frame: &CanFrame) -> Result<bool, PlantError> {
        PlantCore::handle(self, frame)
    }
    fn advance_to(&mut self, t_end: f64) -> Result<(), PlantError> {
        PlantCore::advance_to(self, t_end)
    }
    fn take_due(&mut self, t: f64, out: &mut Vec<CanFrame>) {
        let from = out.len();
        PlantCore::take_due(self, t, out);
        // The plan's heartbeat loss, here and not in the core: behind a front-end (CiA 402)
        // the native heartbeats are not what goes on the bus.
        if self.plan_has_heartbeat_loss() {
            let now = self.time();
            let mut i = from;
            while i < out.len() {
                match DriveHeartbeat::node_of(out[i].id() as u16) {
                    Some(n) if self.heartbeat_lost(n as usize - 1, now) => {
                        out.remove(i);
                    }
                    _ => i += 1,
                }
            }
        }
    }
    fn next_due(&self) -> Option<f64> {
        PlantCore::next_due(self)
    }
    fn next_heartbeat(&self) -> f64 {
        PlantCore::next_heartbeat(self)
    }
    fn keep_truth(&mut self, on: bool) {
        PlantCore::keep_truth(self, on)
    }
    fn drain_truth(&mut self, into: &mut Vec<TruthSample>) {
        PlantCore::drain_truth(self, into)
    }
}

/// How simulated time relates to the wall clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Free-running on the wall clock.
    Realtime {
        /// Busy-poll the bus instead of sleeping when the next frame falls due within this
        /// long: a sleeping CPU takes tens to hundreds of microseconds to wake (more in a VM),
        /// a drive's processor is never asleep. Only for a thread with a CPU of its own.
        spin: Duration,
    },
    /// One period per command frame (deterministic: simulated time follows the commands).
    Lockstep {
        /// When no frame arrives for this long of wall-clock time, one period passes anyway:
        /// the drives' clock goes on when the controller falls silent (so that their
        /// watchdogs can trip), slowly enough never to race a live controller.
        idle_tick: Option<Duration>,
        /// Each period's answers go out no sooner than this long (wall clock) after the
        /// last period's: a lockstep run paced for observers slower than the simulation
        /// (a python-can node in an emulated VM). Zero: as fast as the commands come.
        pace: Duration,
    },
}

impl Mode {
    /// One period per command frame, nothing else: no idle tick, no pacing.
    pub const LOCKSTEP: Mode = Mode::Lockstep {
        idle_tick: None,
        pace: Duration::ZERO,
    };
}

/// Why a run ended badly.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The plant failed.
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// The bus failed (its error the source: said once by `{:#}`).
    #[error("bus")]
    Bus(#[from] TransportError),
    /// Writing the ground-truth log failed.
    #[error("ground-truth log")]
    Log(#[from] std::io::Error),
}

/// Where the ground truth goes: a CSV file (`--record`), one row per drive and period.
pub struct TruthLog {
    out: Box<dyn Write + Send>,
    buf: Vec<TruthSample>,
}

impl TruthLog {
    /// A CSV log with a header line.
    pub fn csv(mut out: Box<dyn Write + Send>) -> std::io::Result<Self> {
        writeln!(
            out,
            "t_s,x_m,y_m,psi_rad,q1_1_rad,q1_2_rad,q1_3_rad,q1_4_rad,i1_a,i2_a,i3_a,i4_a,sp1_a,sp2_a,sp3_a,sp4_a,state1,state2,state3,state4,cmd1_s,cmd2_s,cmd3_s,cmd4_s"
        )?;
        Ok(TruthLog {
            out,
            buf: Vec::with_capacity(1024),
        })
    }

    fn flush_from(&mut self, core: &mut dyn Emulation) -> std::io::Result<()> {
        core.drain_truth(&mut self.buf);
        for s in self.buf.drain(..) {
            write!(self.out, "{:.6},{},{},{}", s.t, s.x.x, s.x.y, s.x.z)?;
            for v in s.q1.iter().chain(&s.current).chain(&s.setpoint) {
                write!(self.out, ",{v}")?;
            }
            for st in &s.state {
                write!(self.out, ",{}", st.label())?;
            }
            for c in &s.last_cmd {
                write!(self.out, ",{c:.6}")?;
            }
            writeln!(self.out)?;
        }
        Ok(())
    }

    /// Flushes to the file.
    pub fn finish(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// How punctual the drives were on the wall clock ([`Mode::Realtime`]; empty in lockstep,
/// where time is simulated). Hardware answers on time; an emulator that does not is the
/// first suspect for answers the daemon misses.
pub struct Timing {
    /// From the first frame of a batch falling due (a feedback after its processing delay)
    /// to the batch having been sent (ns).
    pub emit_lateness: Histogram,
    /// Batches sent more than one control period after falling due.
    pub late_batches: u64,
    /// Frames the drives' receive queue dropped unread ([`Bus::rx_dropped`]): commands
    /// lost because the emulation read too late (each shows as a counter jump).
    pub rx_dropped: u64,
}

impl Timing {
    /// Nothing measured yet (allocates the histogram once).
    pub fn new() -> Self {
        Timing {
            emit_lateness: Histogram::new(),
            late_batches: 0,
            rx_dropped: 0,
        }
    }
}

impl Default for Timing {
    fn default() -> Self {
        Self::new()
    }
}

/// When to stop.
pub struct Stop<'a> {
    /// Set from outside (signal handler, another thread).
    pub flag: &'a AtomicBool,
    /// Stop after this much simulated time (s).
    pub after_s: Option<f64>,
}

fn send_all(bus: &mut dyn Bus, frames: &mut Vec<CanFrame>) -> Result<(), TransportError> {
    for f in frames.drain(..) {
        match bus.send(&f) {
            // A full transmit queue loses the frame, as a drive's CAN controller would.
            Ok(()) | Err(TransportError::TxQueueFull) => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// Runs the plant on `bus` until stopped. Returns when the stop flag is set, the simulated
/// time limit is reached, or on an error.
pub fn run(
    core: &mut dyn Emulation,
    bus: &mut dyn Bus,
    mode: Mode,
    stop: Stop,
    mut log: Option<&mut TruthLog>,
    timing: &mut Timing,
) -> Result<(), RunError> {
    let mut out = Vec::with_capacity(64);
    core.keep_truth(log.is_some());
    let period = core_period(core);
    let t0 = monotonic_ns();
    let now = || (monotonic_ns() - t0) as f64 * 1e-9;
    // Power-up: the first heartbeats go out at once.
    core.power_up();
    core.take_due(f64::INFINITY, &mut out);
    send_all(bus, &mut out)?;
    let mut last_log = 0.0;
    let mut next_step_ns = 0;
    loop {
        timing.rx_dropped = bus.rx_dropped();
        if stop.flag.load(Ordering::Relaxed)
            || stop.after_s.is_some_and(|s| core.time() >= s - 1e-12)
        {
            break;
        }
        match mode {
            Mode::Lockstep { idle_tick, pace } => {
                // Nothing happens between command frames; wait for the next one.
                let Some(r) = bus.recv(idle_tick.unwrap_or(Duration::from_millis(50)))? else {
                    if idle_tick.is_some() {
                        advance_one_period(core, bus, &mut out, period)?;
                    }
                    continue;
                };
                let Received::Frame(rx) = r else { continue };
                let sync = core.handle(&rx.frame)?;
                core.take_due(f64::INFINITY, &mut out);
                send_all(bus, &mut out)?;
                if sync {
                    if !pace.is_zero() {
                        // No sooner than `pace` after the last period began (no burst to
                        // catch up after a late one).
                        quartet_rt::sleep_until(next_step_ns);
                        next_step_ns = monotonic_ns() + pace.as_nanos() as u64;
                    }
                    advance_one_period(core, bus, &mut out, period)?;
                }
            }
            Mode::Realtime { spin } => {
                let t = now();
                let next = core
                    .next_due()
                    .unwrap_or(f64::INFINITY)
                    .min(core.next_heartbeat())
                    .min(t + 0.5e-3);
                let until = next - t;
                let received = if until <= spin.as_secs_f64() {
                    spin_recv(bus, || now() >= next)?
                } else {
                    let wait = until - spin.as_secs_f64();
                    bus.recv(Duration::from_secs_f64(wait.clamp(0.0, 0.05)))?
                };
                if let Some(Received::Frame(rx)) = received {
                    // Latch at the frame's arrival (kernel or transport timestamp).
                    let t_rx = ((rx.timestamp.monotonic_ns.saturating_sub(t0)) as f64 * 1e-9)
                        .max(core.time());
                    core.advance_to(t_rx)?;
                    core.handle(&rx.frame)?;
                }
                core.advance_to(now())?;
                let due = core.next_due().filter(|d| *d <= core.time());
                core.take_due(core.time(), &mut out);
                send_all(bus, &mut out)?;
                if let Some(due) = due {
                    let late = ((now() - due) * 1e9).max(0.0) as u64;
                    timing.emit_lateness.record(late);
                    if late as f64 > period * 1e9 {
                        timing.late_batches += 1;
                    }
                }
            }
        }
        if let Some(l) = log.as_deref_mut() {
            if core.time() - last_log >= 0.1 {
                l.flush_from(core)?;
                last_log = core.time();
            }
        }
    }
    if let Some(l) = log {
        l.flush_from(core)?;
        l.finish()?;
    }
    Ok(())
}

/// Busy-polls `bus` until a frame arrives or `done()`.
fn spin_recv(
    bus: &mut dyn Bus,
    done: impl Fn() -> bool,
) -> Result<Option<Received>, TransportError> {
    loop {
        if let Some(r) = bus.recv(Duration::ZERO)? {
            return Ok(Some(r));
        }
        if done() {
            return Ok(None);
        }
        std::hint::spin_loop();
    }
}

/// The plant stepped by its caller instead of a thread of its own (lockstep, one thread for
/// the loop and the drives): each [`step`](InLoop::step) takes what the bus brought, answers
/// it as [`run`]'s lockstep mode does, and lets a period pass at each command frame (the
/// SYNC). The frames still cross the bus and the codec.
pub struct InLoop<B: Bus> {
    plant: Box<dyn Emulation>,
    bus: B,
    out: Vec<CanFrame>,
    period: f64,
    result: Result<(), RunError>,
}

impl<B: Bus> InLoop<B> {
    /// `plant` on `bus`, powered up as [`run`] does it: the first heartbeats go out at once.
    pub fn new(mut plant: Box<dyn Emulation>, bus: B) -> Self {
        plant.keep_truth(false);
        plant.power_up();
        let mut s = Self::resume(plant, bus);
        s.plant.take_due(f64::INFINITY, &mut s.out);
        s.result = send_all(&mut s.bus, &mut s.out).map_err(RunError::from);
        s
    }

    /// `plant` on `bus` as a thread of its own left them ([`Drives::hand_over`]): powered
    /// up and answering already (CiA 402 drives after the start-up's SDOs); what is on the
    /// bus is answered at the first [`step`](InLoop::step).
    ///
    /// [`Drives::hand_over`]: crate::thread::Drives::hand_over
    pub fn resume(plant: Box<dyn Emulation>, bus: B) -> Self {
        let period = core_period(plant.as_ref());
        InLoop {
            plant,
            bus,
            out: Vec::with_capacity(64),
            period,
            result: Ok(()),
        }
    }

    /// Everything on the bus answered; after an error nothing more (the error is kept).
    pub fn step(&mut self) {
        if self.result.is_ok() {
            self.result = self.answer();
        }
    }

    fn answer(&mut self) -> Result<(), RunError> {
        while let Some(r) = self.bus.recv(Duration::ZERO)? {
            let Received::Frame(rx) = r else { continue };
            let sync = self.plant.handle(&rx.frame)?;
            self.plant.take_due(f64::INFINITY, &mut self.out);
            send_all(&mut self.bus, &mut self.out)?;
            if sync {
                advance_one_period(
                    self.plant.as_mut(),
                    &mut self.bus,
                    &mut self.out,
                    self.period,
                )?;
            }
        }
        Ok(())
    }

    /// The plant and how its run went, as a thread of its own would give them back.
    pub fn finish(self) -> crate::thread::DrivesEnd {
        (self.plant, Timing::new(), self.result)
    }
}

/// Lockstep: one period passes; what fell due goes out.
fn advance_one_period(
    core: &mut dyn Emulation,
    bus: &mut dyn Bus,
    out: &mut Vec<CanFrame>,
    period: f64,
) -> Result<(), RunError> {
    core.advance_to(core.time() + period)?;
    core.take_due(f64::INFINITY, out);
    send_all(bus, out)?;
    Ok(())
}

fn core_period(core: &dyn Emulation) -> f64 {
    core.config().period_s
}
