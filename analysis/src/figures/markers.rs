//! What happened when, for the figures' markers: the motion's start (the start-up approach's
//! end), the operator's requests, the safety transitions, at their cycle's time since
//! Running began.

use quartet_record::read::Recording;

use super::series::{Marker, MarkerKind};

/// Longest marker label (characters); longer ones are cut with "…".
const LABEL_CHARS: usize = 28;

/// `s` with every path shortened to its file name, at most [`LABEL_CHARS`] long.
fn short(s: &str) -> String {
    let s: Vec<&str> = s
        .split(' ')
        .map(|w| match w.rsplit_once('/') {
            Some((_, name)) if !name.is_empty() => name,
            _ => w,
        })
        .collect();
    let s = s.join(" ");
    if s.chars().count() <= LABEL_CHARS {
        return s.to_string();
    }
    s.chars().take(LABEL_CHARS - 1).chain(['…']).collect()
}

/// Cycles after the last running one that a marker may stand at (the transition out of
/// Running is in the cycle after it).
const AFTER_RUNNING: u64 = 3;

/// The cycles whose times the markers of `rec` need: its events' and the motion's start.
pub fn wanted(rec: &Recording) -> Vec<u64> {
    rec.events
        .iter()
        .map(|e| e.k)
        .chain(rec.summary.as_ref().and_then(|s| s.motion_from_cycle))
        .collect()
}

/// The markers of `rec`, in time order: the motion's start when an approach came before it,
/// the operator's requests ("controller psd: accepted"), and every transition after Running
/// began ("safe-stop", "stopping"). `last_running(k)` is the last running cycle at or before
/// cycle `k` and its time since Running began; a marker stands at that time, or for one of
/// the few cycles after Running (`AFTER_RUNNING`), that time plus the periods since.
pub fn of(rec: &Recording, last_running: &dyn Fn(u64) -> Option<(u64, f64)>) -> Vec<Marker> {
    let mut out = Vec::new();
    let period = rec.period_s().unwrap_or(1e-3);
    let t_of = |k: u64| {
        let (k0, t0) = last_running(k)?;
        (k - k0 <= AFTER_RUNNING).then(|| t0 + (k - k0) as f64 * period)
    };
    let motion = rec.summary.as_ref().and_then(|s| s.motion_from_cycle);
    let running = rec.events.iter().find(|e| e.to == "running").map(|e| e.k);
    if let (Some(k), Some(k0)) = (motion, running) {
        if k > k0 {
            if let Some(t) = t_of(k) {
                out.push(Marker {
                    t,
                    label: "motion (approach done)".into(),
                    kind: MarkerKind::Motion,
                });
            }
        }
    }
    for e in &rec.events {
        let Some(t) = t_of(e.k) else { continue };
        if let Some(req) = e.message.strip_prefix("operator: ") {
            out.push(Marker {
                t,
                label: short(req),
                kind: MarkerKind::Operator,
            });
        } else if !e.to.is_empty() && Some(e.k) != running && running.is_some_and(|k0| e.k > k0) {
            out.push(Marker {
                t,
                label: short(&e.to),
                kind: MarkerKind::Safety,
            });
        }
    }
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    out
}
