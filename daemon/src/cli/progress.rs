//! The demo's progress line on stderr: rewritten in place on a terminal; on anything else (a
//! log file, systemd's journal) a whole line every [`LOG_EVERY`], so that the log holds
//! lines, not one ever-growing run of carriage returns.

use std::io::{IsTerminal, Write};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use quartet_runtime::rt::{state_of, Progress};
use quartet_runtime::session::ShowProgress;

/// How often the line is written where stderr is not a terminal.
pub const LOG_EVERY: Duration = Duration::from_secs(10);

/// The progress line.
pub struct ProgressLine {
    terminal: bool,
    /// When the last whole line was written (not a terminal).
    last_line: Option<Instant>,
    /// Something was written in place (a terminal): end it with a newline.
    in_place: bool,
}

impl ProgressLine {
    /// For this process's stderr.
    pub fn stderr() -> Box<dyn ShowProgress> {
        Box::new(ProgressLine {
            terminal: std::io::stderr().is_terminal(),
            last_line: None,
            in_place: false,
        })
    }
}

/// The line's text: state, time in Running, cycles, the last observed error, overruns.
pub fn text(p: &Progress) -> String {
    format!(
        "{:<9} t = {:6.2} s  cycles {:>7}  error {:7.3} mm  overruns {}",
        state_of(p.state.load(Ordering::Relaxed)).name(),
        p.run_time_us.load(Ordering::Relaxed) as f64 * 1e-6,
        p.cycles.load(Ordering::Relaxed),
        p.error_um.load(Ordering::Relaxed) as f64 * 1e-3,
        p.overruns.load(Ordering::Relaxed),
    )
}

impl ShowProgress for ProgressLine {
    fn show(&mut self, p: &Progress) {
        let mut err = std::io::stderr();
        if self.terminal {
            let _ = write!(err, "\r{}   ", text(p));
            self.in_place = true;
        } else if self.last_line.is_none_or(|t| t.elapsed() >= LOG_EVERY) {
            let _ = writeln!(err, "quartet: {}", text(p));
            self.last_line = Some(Instant::now());
        }
    }

    fn end(&mut self) {
        if std::mem::take(&mut self.in_place) {
            let _ = writeln!(std::io::stderr());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_says_state_time_cycles_error_and_overruns() {
        let p = Progress::default();
        p.state.store(2, Ordering::Relaxed);
        p.run_time_us.store(1_234_000, Ordering::Relaxed);
        p.cycles.store(1500, Ordering::Relaxed);
        p.error_um.store(42, Ordering::Relaxed);
        p.overruns.store(3, Ordering::Relaxed);
        assert_eq!(
            text(&p),
            format!(
                "{:<9} t =   1.23 s  cycles    1500  error   0.042 mm  overruns 3",
                state_of(2).name()
            )
        );
    }
}
