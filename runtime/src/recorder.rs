//! The recorder thread: pops the loop's records off the lock-free ring, writes them to the
//! MCAP recording with the operator's notes, feeds the live view the same (its `/events` the
//! recording's, message for message), and says every state
//! transition and (at most once a second) the warnings on stderr. It never blocks the
//! control thread: the ring drops what does not fit and counts it. A failing recording is
//! an event with its cause; the run then safe-stops or goes on unrecorded
//! (`record.on_failure`).

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use quartet_record::{Record, Recorder, RecorderStats};

use crate::config::OnRecordFailure;
use crate::live::LiveView;
use crate::operator::Note;
use crate::rt::Progress;
use crate::safety::SafetyState;
use crate::spsc::Consumer;

/// What the recorder thread is given.
pub struct Feed {
    /// The loop's records.
    pub records: Consumer<Record>,
    /// The operator's requests and their outcomes, for `/events`.
    pub notes: Option<Receiver<Note>>,
    /// The live view it feeds.
    pub live: Option<LiveView>,
}

/// The running recorder thread.
pub struct RecorderThread {
    handle: JoinHandle<Option<RecorderStats>>,
    done: Arc<AtomicBool>,
}

impl RecorderThread {
    /// Starts the thread writing to `recorder` (none: it only says and feeds), the
    /// recording at `path` (for messages). On a failure with `record.on_failure =
    /// "safe-stop"` it sets `progress.record_failed`.
    pub fn spawn(
        recorder: Option<Recorder>,
        path: Option<&Path>,
        feed: Feed,
        on_failure: OnRecordFailure,
        progress: Arc<Progress>,
    ) -> std::io::Result<Self> {
        let done = Arc::new(AtomicBool::new(false));
        let mut w = Writing {
            rec: recorder,
            path: path.map_or(String::new(), |p| p.display().to_string()),
            feed,
            warnings: Warnings::default(),
            written_to: None,
            messages: 0,
            failure: None,
            on_failure,
            progress,
        };
        let finished = done.clone();
        let handle = std::thread::Builder::new()
            .name("quartet-recorder".into())
            .spawn(move || {
                loop {
                    let last = finished.load(Ordering::Acquire);
                    let n = w.round();
                    if last && n == 0 {
                        break;
                    }
                    if n == 0 {
                        std::thread::sleep(Duration::from_millis(2));
                    }
                }
                w.close()
            })?;
        Ok(RecorderThread { handle, done })
    }

    /// Drains what is left once the loop has ended, closes the recording and returns its
    /// statistics (None: nothing was to be recorded); Err: the thread panicked.
    pub fn finish(self) -> std::thread::Result<Option<RecorderStats>> {
        self.done.store(true, Ordering::Release);
        self.handle.join()
    }
}

/// The thread's state.
struct Writing {
    rec: Option<Recorder>,
    path: String,
    feed: Feed,
    warnings: Warnings,
    /// The last cycle written.
    written_to: Option<u64>,
    /// Messages written before a failure.
    messages: u64,
    failure: Option<String>,
    on_failure: OnRecordFailure,
    progress: Arc<Progress>,
}

impl Writing {
    /// One round: the notes, every record in the ring, the recorder's tick. Returns the
    /// records popped.
    fn round(&mut self) -> usize {
        let mut error = None;
        self.notes(&mut error);
        let mut n = 0;
        while let Some(r) = self.feed.records.pop() {
            // The operator sends a request's note before the request acts, so a note
            // is in its channel before any record the request caused is in the ring
            // (the ring's push and pop order them): taken here, before that record, it
            // comes first in the recording and on /events.
            self.notes(&mut error);
            self.warnings.observe(&r);
            if let Some(l) = self.feed.live.as_mut() {
                l.observe(&r);
            }
            n += 1;
            if let (Some(w), None) = (self.rec.as_mut(), &error) {
                match w.write(&r) {
                    Ok(()) => {
                        if let Record::Cycle(c) = r {
                            self.written_to = Some(c.k);
                        }
                    }
                    Err(e) => error = Some(e),
                }
            }
        }
        self.warnings.flush(false);
        if let (Some(w), None) = (self.rec.as_mut(), &error) {
            error = w.tick().err();
        }
        if let Some(e) = error {
            self.fail(e);
        }
        n
    }

    /// The operator's requests and their outcomes waiting: said, and noted on /events.
    fn notes(&mut self, error: &mut Option<quartet_record::writer::WriteError>) {
        for note in self.feed.notes.iter().flat_map(|rx| rx.try_iter()) {
            say!("\rquartet: {:<72}", note.text);
            if let Some(l) = self.feed.live.as_mut() {
                l.note(note.t_ns, note.k, "quartet.operator", &note.text);
            }
            if let (Some(w), None) = (self.rec.as_mut(), &*error) {
                *error = w
                    .note(note.t_ns, note.k, "quartet.operator", &note.text)
                    .err();
            }
        }
    }

    /// A failing recording (disk full, I/O error): an event with its cause, the file and
    /// the last cycle recorded; then the run safe-stops or goes on unrecorded, as
    /// `record.on_failure` says (the ring is drained on either way).
    fn fail(&mut self, e: quartet_record::writer::WriteError) {
        self.messages = self.rec.take().map_or(0, |w| w.durable_messages());
        let then = match self.on_failure {
            OnRecordFailure::SafeStop => {
                self.progress.record_failed.store(true, Ordering::Relaxed);
                "safe-stop (record.on_failure = \"safe-stop\")"
            }
            OnRecordFailure::Continue => {
                "the run goes on unrecorded (record.on_failure = \"continue\")"
            }
        };
        let msg = format!(
            "recording {} failed after cycle {}: {e:#}; it holds {} messages; {then}",
            self.path,
            self.written_to
                .map_or("(none)".to_string(), |k| k.to_string()),
            self.messages,
        );
        say!("\rquartet: error: {msg}");
        self.failure = Some(msg);
    }

    /// The end: the last warnings, the live view stopped, the recording closed with the
    /// ring's drop count in its summary.
    fn close(mut self) -> Option<RecorderStats> {
        self.warnings.flush(true);
        if let Some(l) = self.feed.live.take() {
            l.stop();
        }
        let dropped = self.feed.records.dropped();
        match self.rec.map(|w| w.finish(dropped)) {
            Some(Ok(s)) => self.messages = s.messages,
            Some(Err(e)) => {
                let msg = format!("recording {} could not be closed: {e:#}", self.path);
                say!("\rquartet: error: {msg}");
                self.failure = Some(msg);
            }
            None if self.failure.is_none() => return None, // nothing was to be recorded
            None => {}
        }
        Some(RecorderStats {
            messages: self.messages,
            dropped,
            failure: self.failure,
        })
    }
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

#[cfg(test)]
mod tests {
    use std::sync::mpsc::sync_channel;
    use std::time::Instant;

    use quartet_record::{EventRecord, Reason, RunIdentity, RunInfo};

    use super::*;

    const RUN: RunInfo = RunInfo {
        controller: "gpc",
        config_text: "",
        effective_config: "[loop]\nperiod_us = 1000\n",
        robot_text: "",
        torque_per_amp: 1.0,
        period_s: 1e-3,
        drives: "",
        trajectory: None,
        identity: &RunIdentity::blank(),
    };

    #[test]
    fn a_note_sent_before_a_record_comes_before_it_in_the_recording() {
        // What the operator does for a request (its note, then the act the loop turns into
        // records), 200 times as fast as the ring lets it: each note must come before its
        // request's record (notes may come before older records still in the ring).
        let path = quartet_testkit::fresh_dir("runtime", "notes-first").join("notes.mcap");
        let rec = Recorder::create(&path, &RUN, false).unwrap();
        let (mut records, consumer) = crate::spsc::channel(4);
        let (notes, rx) = sync_channel(crate::operator::NOTES);
        let feed = Feed {
            records: consumer,
            notes: Some(rx),
            live: None,
        };
        let progress = Arc::new(Progress::default());
        let thread = RecorderThread::spawn(
            Some(rec),
            Some(&path),
            feed,
            OnRecordFailure::Continue,
            progress,
        )
        .unwrap();
        const N: u64 = 200;
        for k in 0..N {
            notes
                .send(Note {
                    t_ns: 1_000_000 * k,
                    k,
                    text: format!("operator: request {k}: accepted"),
                })
                .unwrap();
            let deadline = Instant::now() + Duration::from_secs(10);
            while records.free() == 0 {
                assert!(Instant::now() < deadline, "the recorder took nothing");
                std::thread::yield_now();
            }
            assert!(records.push(Record::Event(EventRecord {
                k,
                t_ns: 1_000_000 * k + 1,
                from: SafetyState::Running,
                to: SafetyState::Running,
                reason: Reason::Progress,
            })));
        }
        drop(notes);
        let stats = thread.finish().unwrap().unwrap();
        assert_eq!(stats.failure, None);
        let got = quartet_record::read::read(&path, Default::default()).unwrap();
        let order: Vec<String> = got
            .events
            .iter()
            .map(|e| match e.message.strip_prefix("operator: request ") {
                Some(note) => format!("note {}", note.trim_end_matches(": accepted")),
                None => format!("event {}", e.k),
            })
            .collect();
        let at = |what: &str| order.iter().position(|o| o == what);
        for k in 0..N {
            let (note, event) = (at(&format!("note {k}")), at(&format!("event {k}")));
            assert!(
                note.is_some() && event.is_some() && note < event,
                "request {k}: note at {note:?}, its record at {event:?}: {order:?}"
            );
        }
        assert_eq!(order.len(), 2 * N as usize);
    }
}
