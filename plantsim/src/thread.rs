//! The emulated drives on a thread of their own beside a control loop in the same process
//! (`quartet demo`): where that thread runs ([`Placement`]) and starting it ([`spawn`]).
//! Its end gives the plant back, and with [`Drives::hand_over`] its bus too: a lockstep run
//! of CiA 402 drives has them answer the start-up's SDOs on their thread and then steps them
//! in the loop's own ([`InLoop::resume`](crate::runner::InLoop::resume)).
//!
//! On the wall clock the emulated drives stand for hardware that never sleeps: their thread
//! is real-time above the loop's priority, on another CPU than the loop's where there are two
//! (the scheduler starved them first: 4 answers missing in a row), and there it busy-polls
//! for the last `spin` before a frame falls due (a sleeping vCPU took up to 1.4 ms to wake:
//! answers missed by drive 4, whose frame is the last of the cycle's, 425 µs before the next
//! wake-up). In lockstep nothing is real-time.

use std::sync::atomic::AtomicBool;
use std::thread::JoinHandle;
use std::time::Duration;

use quartet_can::transport::Bus;
use quartet_rt::{make_realtime, RtRequest};

use crate::runner::{run, Emulation, Mode, RunError, Stop, Timing};

/// How long [`spawn`] waits for the thread to say what real-time scheduling it was refused.
pub const WARNINGS_WITHIN: Duration = Duration::from_secs(5);

/// Where the drives' thread runs and how it paces.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Real-time scheduling of the thread (none in lockstep).
    pub rt: Option<RtRequest>,
    /// The runner's pacing.
    pub mode: Mode,
}

impl Placement {
    /// Lockstep: one period per command frame, no real-time thread.
    pub fn lockstep() -> Self {
        Placement {
            rt: None,
            mode: Mode::LOCKSTEP,
        }
    }

    /// On the wall clock beside a loop pinned to `loop_cpu` (None: not pinned) at
    /// `loop_priority`, on a host of `cpus` CPUs: one priority above the loop's, on the
    /// next CPU, busy-polling for `spin` before a frame is due. Where the loop is not pinned
    /// and there are two CPUs or more, the loop is given the last CPU and the drives the one
    /// before: the second value is the loop's CPU to use. On one CPU the drives share it and
    /// never spin.
    pub fn beside_loop(
        loop_cpu: Option<usize>,
        loop_priority: i32,
        cpus: usize,
        spin: Duration,
    ) -> (Self, Option<usize>) {
        let (drives_cpu, loop_cpu) = match (loop_cpu, cpus) {
            (c, 0 | 1) => (None, c),
            (Some(c), n) => (Some((c + 1) % n), Some(c)),
            (None, n) => (Some(n - 2), Some(n - 1)),
        };
        let rt = RtRequest {
            priority: (loop_priority + 1).min(99),
            cpu: drives_cpu,
            lock_memory: false,
        };
        let spin = if drives_cpu.is_some() {
            spin
        } else {
            Duration::ZERO // sharing the loop's CPU: never spin
        };
        let placement = Placement {
            rt: Some(rt),
            mode: Mode::Realtime { spin },
        };
        (placement, loop_cpu)
    }
}

/// What the drives' thread returns: the plant (for its summary), the timing of its
/// answers, and how the run ended.
pub type DrivesEnd = (Box<dyn Emulation>, Timing, Result<(), RunError>);

/// The running drives' thread on a bus `B`.
pub struct Drives<B> {
    handle: JoinHandle<(DrivesEnd, B)>,
    /// What real-time scheduling the thread was refused (one line each).
    pub warnings: Vec<String>,
}

impl<B> Drives<B> {
    /// Waits for the thread, which ends once `stop` (given to [`spawn`]) is set.
    pub fn join(self) -> std::thread::Result<DrivesEnd> {
        self.handle.join().map(|(end, _)| end)
    }

    /// [`join`](Self::join), and the bus back: what the thread had not read yet is still on
    /// it (the thread reads a frame and answers it before it looks at `stop` again).
    pub fn hand_over(self) -> std::thread::Result<(DrivesEnd, B)> {
        self.handle.join()
    }
}

/// Starts `plant` on `bus` on a thread named `quartet-drives`, placed as `placement` says,
/// until `stop` is set; waits up to [`WARNINGS_WITHIN`] for what its scheduling was refused.
pub fn spawn<B: Bus + Send + 'static>(
    mut plant: Box<dyn Emulation>,
    mut bus: B,
    placement: Placement,
    stop: &'static AtomicBool,
) -> std::io::Result<Drives<B>> {
    let (warn_tx, warn_rx) = std::sync::mpsc::channel();
    let handle = std::thread::Builder::new()
        .name("quartet-drives".into())
        .spawn(move || {
            if let Some(rt) = &placement.rt {
                let _ = warn_tx.send(make_realtime(rt));
            }
            drop(warn_tx);
            let mut timing = Timing::new();
            let r = run(
                plant.as_mut(),
                &mut bus,
                placement.mode,
                Stop {
                    flag: stop,
                    after_s: None,
                },
                None,
                &mut timing,
            );
            ((plant, timing, r), bus)
        })?;
    let warnings = warn_rx.recv_timeout(WARNINGS_WITHIN).unwrap_or_default();
    Ok(Drives { handle, warnings })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_drives_go_one_priority_above_the_loop_on_the_next_cpu() {
        let spin = Duration::from_micros(300);
        let (p, loop_cpu) = Placement::beside_loop(Some(3), 80, 4, spin);
        assert_eq!(loop_cpu, Some(3));
        assert_eq!(
            p.rt,
            Some(RtRequest {
                priority: 81,
                cpu: Some(0),
                lock_memory: false
            })
        );
        assert_eq!(p.mode, Mode::Realtime { spin });
        // An unpinned loop gets the last CPU, the drives the one before.
        let (p, loop_cpu) = Placement::beside_loop(None, 99, 2, spin);
        assert_eq!(
            (loop_cpu, p.rt.unwrap().cpu, p.rt.unwrap().priority),
            (Some(1), Some(0), 99)
        );
        // One CPU: shared, and never spinning.
        let (p, loop_cpu) = Placement::beside_loop(None, 80, 1, spin);
        assert_eq!((loop_cpu, p.rt.unwrap().cpu), (None, None));
        assert_eq!(
            p.mode,
            Mode::Realtime {
                spin: Duration::ZERO
            }
        );
        assert_eq!(Placement::lockstep().rt, None);
    }
}
