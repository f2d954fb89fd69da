//! The checker: a thread of its own that parses and checks the motions `move` asks for, so
//! that the thread answering `stop` and `safe-stop` never does that work. One check at a
//! time; each is cancelled by a stop, a safe-stop or the server's end, and given up after
//! [`CHECK_TIMEOUT`] (the trajectory's duration is bounded by `safety.max_trajectory_s`, so
//! the check is too).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::Duration;

use quartet_model::kinematics::Pose;
use quartet_model::trajectory::check::{check_cancellable, CheckError, Limits};
use quartet_model::trajectory::file::{self, Format};
use quartet_model::trajectory::Trajectory;
use quartet_model::Robot;

use crate::config::{approach_plan, ApproachConfig};

/// The longest a check may take before it is given up (refused).
pub const CHECK_TIMEOUT: Duration = Duration::from_secs(30);

/// A motion to check.
pub struct Job {
    /// Its name (for the messages).
    pub name: String,
    /// Its format.
    pub format: Format,
    /// Its text.
    pub text: String,
    /// The reference held, from which the loop will plan the approach …
    pub from: Pose,
    /// … when it is Running (before, the pose it will hold is not known yet).
    pub running: bool,
    /// The answer: the trajectory, or why not.
    pub reply: tokio::sync::oneshot::Sender<Result<Checked, String>>,
}

/// A motion that passed.
pub struct Checked {
    /// The trajectory (without its approach: the loop plans it).
    pub traj: Trajectory,
    /// The approach's distance (mm) and turn (deg) from the pose held.
    pub approach_mm: f64,
    /// See `approach_mm`.
    pub approach_deg: f64,
    /// An approach there is.
    pub approaches: bool,
}

/// The operator thread's end of the checker.
pub struct Checker {
    jobs: SyncSender<Job>,
    cancel: Arc<AtomicBool>,
    busy: Arc<AtomicBool>,
}

impl Checker {
    /// Starts the thread: it checks against `limits` on `robot`, approaches planned by
    /// `approach` in periods of `period_s`.
    pub fn start(
        robot: Robot,
        limits: Limits,
        approach: ApproachConfig,
        period_s: f64,
    ) -> std::io::Result<Checker> {
        let (jobs, rx) = std::sync::mpsc::sync_channel(1);
        let cancel = Arc::new(AtomicBool::new(false));
        let busy = Arc::new(AtomicBool::new(false));
        let ctx = Context {
            robot,
            limits,
            approach,
            period_s,
            cancel: cancel.clone(),
            busy: busy.clone(),
        };
        std::thread::Builder::new()
            .name("quartet-check".into())
            .spawn(move || ctx.serve(rx))?;
        Ok(Checker { jobs, cancel, busy })
    }

    /// Hands `job` over; `Err` with it back when a check is under way.
    #[allow(clippy::result_large_err)]
    pub fn submit(&self, job: Job) -> Result<(), Job> {
        if self.busy.swap(true, Ordering::AcqRel) {
            return Err(job);
        }
        self.cancel.store(false, Ordering::Relaxed);
        match self.jobs.try_send(job) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(j) | TrySendError::Disconnected(j)) => {
                self.busy.store(false, Ordering::Release);
                Err(j)
            }
        }
    }

    /// Ends the check under way (within a few thousand samples).
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }
}

impl Drop for Checker {
    fn drop(&mut self) {
        self.cancel(); // the thread ends when the channel closes
    }
}

struct Context {
    robot: Robot,
    limits: Limits,
    approach: ApproachConfig,
    period_s: f64,
    cancel: Arc<AtomicBool>,
    busy: Arc<AtomicBool>,
}

impl Context {
    fn serve(self, rx: Receiver<Job>) {
        while let Ok(job) = rx.recv() {
            let Job {
                name,
                format,
                text,
                from,
                running,
                reply,
            } = job;
            let answer = self.check(&name, format, &text, from, running);
            drop(text);
            self.busy.store(false, Ordering::Release);
            let _ = reply.send(answer);
        }
    }

    fn check(
        &self,
        name: &str,
        format: Format,
        text: &str,
        from: Pose,
        running: bool,
    ) -> Result<Checked, String> {
        let traj = file::parse(format, text).map_err(|why| format!("{name}: {why}"))?;
        // Checked as the loop will follow it: in Running with the approach from the
        // reference held (the loop plans the same one from there); before, the pose it
        // will hold is not known yet (the running safety watches that approach).
        let approach = running
            .then(|| approach_plan(&self.approach, &from, &traj.start(), self.period_s))
            .flatten();
        let mut planned = traj.clone();
        if let Some((_, _, dur)) = approach {
            planned.set_approach(from, dur);
        }
        match check_cancellable(&self.robot, &planned, &self.limits, &self.cancel) {
            Ok(_) => {}
            Err(CheckError::Violation(mut v)) => {
                // Times as the file writes them: the motion's own, or the approach's.
                let a = planned.approach_s();
                let during = if v.t_s < a {
                    " (during the approach from the pose held; t from its start)"
                } else {
                    v.t_s -= a;
                    ""
                };
                return Err(format!("{name}: {v}{during}"));
            }
            Err(CheckError::Cancelled { t_s }) => {
                return Err(format!(
                    "{name}: the check was cancelled at {t_s:.3} s of it"
                ))
            }
        }
        let d = traj.start() - from;
        Ok(Checked {
            approach_mm: d.fixed_rows::<2>(0).norm() * 1e3,
            approach_deg: d.z.abs().to_degrees(),
            approaches: approach.is_some(),
            traj,
        })
    }
}
