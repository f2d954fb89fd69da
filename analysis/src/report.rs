//! The report: the same tables rendered as Markdown or HTML, linking the figures.

use std::fmt::Write;
use std::path::PathBuf;

use super::metrics::{Metrics, Percentiles};

/// A table.
struct Table {
    title: String,
    head: Vec<String>,
    rows: Vec<Vec<String>>,
}

fn t(title: &str, head: &[&str]) -> Table {
    Table {
        title: title.into(),
        head: head.iter().map(|s| s.to_string()).collect(),
        rows: vec![],
    }
}

impl Table {
    /// The table's head and rows as Markdown (no title).
    fn markdown(&self, s: &mut String) {
        let _ = writeln!(s, "| {} |", self.head.join(" | "));
        let _ = writeln!(s, "|{}", "---|".repeat(self.head.len()));
        for r in &self.rows {
            let _ = writeln!(s, "| {} |", r.join(" | "));
        }
    }

    /// The table's head and rows as an HTML table (no title).
    fn html(&self, s: &mut String) {
        let cells = |tag: &str, r: &[String]| -> String {
            r.iter()
                .map(|c| format!("<{tag}>{}</{tag}>", esc(c)))
                .collect()
        };
        let _ = writeln!(s, "<table>\n<tr>{}</tr>", cells("th", &self.head));
        for r in &self.rows {
            let _ = writeln!(s, "<tr>{}</tr>", cells("td", r));
        }
        s.push_str("</table>\n");
    }
}

fn pct_row(name: &str, p: &Percentiles) -> Vec<String> {
    vec![
        name.into(),
        p.n.to_string(),
        format!("{:.1}", p.p50),
        format!("{:.1}", p.p99),
        format!("{:.1}", p.p999),
        format!("{:.1}", p.max),
    ]
}

/// The run: which, what ran, how it ended, the file.
fn run_tables(m: &Metrics) -> Vec<Table> {
    let mut out = Vec::new();
    let mut run = t("Run", &["", ""]);
    let f = &m.file;
    run.rows.extend([
        vec![
            "controllers".into(),
            m.run.describe_controllers(m.daemon_summary.as_ref()),
        ],
        vec!["trajectory".into(), m.run.identity.trajectory_name.clone()],
        vec![
            "timing".into(),
            match m.run.identity.mode.as_str() {
                "lockstep" => "lockstep (as fast as the drives answer: no real-time figure)".into(),
                "wall-clock" => "wall clock (the loop at its period on the host's clock)".into(),
                other => other.to_string(),
            },
        ],
        vec!["drive profile".into(), m.run.identity.profile.clone()],
        vec!["quartet version".into(), m.run.version.clone()],
        vec![
            "cycles (running)".into(),
            format!("{} ({})", m.run.cycles, m.run.running_cycles),
        ],
        vec!["running time".into(), format!("{:.3} s", m.run.running_s)],
        vec!["final state".into(), m.run.final_state.clone()],
        vec![
            "run id".into(),
            match m.run.identity.derived {
                true => format!(
                    "{} (derived: the recording has none)",
                    m.run.identity.run_id
                ),
                false => m.run.identity.run_id.clone(),
            },
        ],
        vec![
            "rig, host, kernel".into(),
            format!(
                "{}, {}, {}",
                m.run.identity.rig, m.run.identity.host, m.run.identity.kernel
            ),
        ],
        vec!["commit".into(), m.run.identity.commit.clone()],
        vec!["started (UTC)".into(), m.run.identity.start_utc.clone()],
        vec![
            "file".into(),
            if f.complete {
                format!("complete, {} bytes, {} chunks", f.bytes, f.chunks)
            } else {
                format!(
                    "TRUNCATED: recovered {} of {} bytes ({} chunks, {} messages)",
                    f.bytes_read, f.bytes, f.chunks, f.messages
                )
            },
        ],
    ]);
    out.push(run);
    out
}

/// Tracking, the drives and their load.
fn tracking_tables(m: &Metrics, out: &mut Vec<Table>) {
    let mut tr = t("Tracking error (running)", &["axis", "RMS", "max", "final"]);
    let tk = &m.tracking;
    for (name, s, unit) in [
        ("x", tk.x_mm, "mm"),
        ("y", tk.y_mm, "mm"),
        ("ψ", tk.psi_mrad, "mrad"),
        ("‖(x, y)‖", tk.position_mm, "mm"),
    ] {
        tr.rows.push(vec![
            name.into(),
            format!("{:.4} {unit}", s.rms),
            format!("{:.4} {unit}", s.max_abs),
            format!("{:.4} {unit}", s.last),
        ]);
    }
    if tk.path_lag_max_s > 0.0 {
        // Errors against the reference followed; the time given up for it.
        tr.rows.push(vec![
            "path lag (time scaling)".into(),
            "".into(),
            format!("{:.1} ms", tk.path_lag_max_s * 1e3),
            format!("{:.1} ms", tk.path_lag_final_s * 1e3),
        ]);
    }
    out.push(tr);
    let mut dr = t(
        "Drives (running)",
        &[
            "drive",
            "i_cmd RMS (A)",
            "i_cmd max (A)",
            "i_meas RMS (A)",
            "u RMS (N m)",
            "u max (N m)",
            "missing feedback",
        ],
    );
    for d in &m.drives {
        dr.rows.push(vec![
            d.node.to_string(),
            format!("{:.3}", d.current_cmd_a.rms),
            format!("{:.3}", d.current_cmd_a.max_abs),
            format!("{:.3}", d.current_meas_a.rms),
            format!("{:.4}", d.torque_nm.rms),
            format!("{:.4}", d.torque_nm.max_abs),
            d.feedback_missing_cycles.to_string(),
        ]);
    }
    out.push(dr);
    let mut ld = t("Load and redundancy", &["", ""]);
    ld.rows.extend([
        vec![
            "motor load ∫Σuᵢ² dt".into(),
            format!("{:.4} N² m² s", m.motor_load_n2m2s),
        ],
        vec![
            "‖(I − P)S‖ RMS / max / final".into(),
            format!(
                "{:.4} / {:.4} / {:.4} N m",
                m.unproductive.rms_nm, m.unproductive.max_nm, m.unproductive.final_nm
            ),
        ],
    ]);
    out.push(ld);
}

/// The deadlines and the bus.
fn timing_tables(m: &Metrics, out: &mut Vec<Table>) {
    let deadlines = if m.run.identity.mode == "lockstep" {
        "Deadlines (µs; lockstep: not real-time figures)"
    } else {
        "Deadlines (µs)"
    };
    let mut tm = t(deadlines, &["", "n", "p50", "p99", "p99.9", "max"]);
    tm.rows
        .push(pct_row("wake-up lateness", &m.timing.lateness_us));
    tm.rows.push(pct_row("compute", &m.timing.compute_us));
    tm.rows
        .push(pct_row("feedback age", &m.timing.feedback_age_us));
    tm.rows.push(vec![
        "overruns".into(),
        m.timing.overruns.to_string(),
        String::new(),
        String::new(),
        String::new(),
        String::new(),
    ]);
    out.push(tm);
    let mut bus = t(
        &(format!(
            "Bus: {:.2} % of {} kbit/s; rx {} frames ({} bad CRC, {} not in the DBC), tx {}",
            m.bus.load_percent,
            m.bus.bitrate / 1000,
            m.bus.rx_frames,
            m.bus.rx_crc_errors,
            m.bus.rx_foreign,
            m.bus.tx_frames
        ) + &m
            .bus
            .implausible
            .as_ref()
            .map_or(String::new(), |w| format!(" — IMPLAUSIBLE: {w}"))),
        &[
            "dir",
            "id",
            "message",
            "frames",
            "rate (Hz)",
            "bad CRC",
            "foreign",
        ],
    );
    for r in &m.bus.ids {
        bus.rows.push(vec![
            r.dir.clone(),
            if r.extended {
                format!("{:#010X} (ext)", r.id)
            } else {
                format!("{:#05X}", r.id)
            },
            r.name.clone(),
            r.frames.to_string(),
            format!("{:.1}", r.rate_hz),
            r.crc_errors.to_string(),
            r.foreign.to_string(),
        ]);
    }
    out.push(bus);
}

/// The daemon's counters, the safety timeline and the drives' ground truth.
fn outcome_tables(m: &Metrics, out: &mut Vec<Table>) {
    if let Some(s) = &m.daemon_summary {
        let mut d = t("The daemon's counters", &["", ""]);
        let a = |v: [u64; 4]| format!("{v:?}");
        d.rows.extend([
            vec!["final".into(), format!("{}: {}", s.state, s.reason)],
            vec!["feedback accepted".into(), s.feedback_ok.to_string()],
            vec!["feedback missing per drive".into(), a(s.feedback_missing)],
            vec![
                "… of which after a late loop (no time to answer)".into(),
                a(s.feedback_missing_after_stall),
            ],
            vec!["CRC errors per drive".into(), a(s.crc_errors)],
            vec!["counter errors per drive".into(), a(s.counter_errors)],
            vec!["foreign frames".into(), s.foreign.to_string()],
            vec!["bus events".into(), s.bus_events.to_string()],
            vec![
                "overruns / late wake-ups / skipped periods".into(),
                format!(
                    "{} / {} / {}",
                    s.overruns, s.late_wakeups, s.skipped_periods
                ),
            ],
            vec![
                "stalls of the host (longest)".into(),
                format!("{} ({} µs)", s.stalls, s.longest_stall_us),
            ],
            vec!["records dropped".into(), s.records_dropped.to_string()],
        ]);
        if s.rx_dropped > 0 {
            // Only where there were any: the reports of earlier recordings read as then.
            d.rows.push(vec![
                "frames dropped by the receive queue".into(),
                s.rx_dropped.to_string(),
            ]);
        }
        out.push(d);
    }
    let mut sf = t("Safety-state timeline", &["k", "t (s)", "transition"]);
    for e in &m.safety {
        sf.rows.push(vec![
            e.k.to_string(),
            format!("{:.3}", e.t_s),
            if e.fault {
                format!("**{}**", e.message)
            } else {
                e.message.clone()
            },
        ]);
    }
    out.push(sf);
    if let Some(tr) = &m.truth {
        let mut x = t(
            &format!(
                "Ground truth: {} samples over {:.3} s; max |i| per drive {:?} A",
                tr.samples, tr.duration_s, tr.max_abs_current_a
            ),
            &["t (s)", "drive", "from", "to", "current zero after (ms)"],
        );
        for d in &tr.transitions {
            x.rows.push(vec![
                format!("{:.4}", d.t_s),
                d.drive.to_string(),
                d.from.clone(),
                d.to.clone(),
                d.current_zero_after_ms
                    .map_or("—".into(), |v| format!("{v:.2}")),
            ]);
        }
        out.push(x);
    }
}

fn tables(m: &Metrics) -> Vec<Table> {
    let mut out = run_tables(m);
    tracking_tables(m, &mut out);
    timing_tables(m, &mut out);
    outcome_tables(m, &mut out);
    out
}

/// Two runs side by side: the comparison's table, and a warning when they followed different
/// trajectories (an overlay of two different motions compares nothing).
pub struct Comparison {
    table: Table,
    /// Why the comparison may mislead, if it may.
    pub warning: Option<String>,
}

/// The comparison of run `a` with run `b`.
pub fn comparison(a: &Metrics, b: &Metrics) -> Comparison {
    let mut tb = t("Comparison", &["", "first", "second", "second / first"]);
    let ratio = |x: f64, y: f64| {
        if x != 0.0 && x.is_finite() && y.is_finite() {
            format!("{:.2}", y / x)
        } else {
            "—".into()
        }
    };
    let text = |name: &str, f: &dyn Fn(&Metrics) -> String| {
        vec![name.to_string(), f(a), f(b), String::new()]
    };
    let num = |name: &str, unit: &str, digits: usize, f: &dyn Fn(&Metrics) -> f64| {
        vec![
            name.to_string(),
            format!("{:.*} {unit}", digits, f(a)),
            format!("{:.*} {unit}", digits, f(b)),
            ratio(f(a), f(b)),
        ]
    };
    tb.rows.extend([
        text("controllers", &|m| {
            m.run.describe_controllers(m.daemon_summary.as_ref())
        }),
        text("trajectory", &|m| m.run.identity.trajectory_name.clone()),
        text("timing", &|m| m.run.identity.mode.clone()),
        num("running time", "s", 3, &|m| m.run.running_s),
        num("RMS error ‖(x, y)‖", "mm", 4, &|m| {
            m.tracking.position_mm.rms
        }),
        num("max error ‖(x, y)‖", "mm", 4, &|m| {
            m.tracking.position_mm.max_abs
        }),
        num("RMS error ψ", "mrad", 4, &|m| m.tracking.psi_mrad.rms),
        num("motor load ∫Σu² dt", "N² m² s", 4, &|m| {
            m.motor_load_n2m2s
        }),
        num("unproductive part, mean", "N m", 4, &|m| {
            m.unproductive.mean_nm
        }),
        num("compute p99.9", "µs", 1, &|m| m.timing.compute_us.p999),
        num("overruns", "", 0, &|m| m.timing.overruns as f64),
    ]);
    let (ta, tb_) = (
        &a.run.identity.trajectory_sha256,
        &b.run.identity.trajectory_sha256,
    );
    let warning = (ta != tb_).then(|| {
        format!(
            "the two runs followed different trajectories ({} and {}): the overlay and the \
             table compare different motions",
            a.run.identity.trajectory_name, b.run.identity.trajectory_name
        )
    });
    Comparison { table: tb, warning }
}

impl Comparison {
    /// Markdown, figure included.
    pub fn markdown(&self, figure: Option<&str>) -> String {
        let mut s = "# Comparison\n\n".to_string();
        if let Some(w) = &self.warning {
            let _ = writeln!(s, "**Warning:** {w}.\n");
        }
        self.table.markdown(&mut s);
        if let Some(f) = figure {
            let _ = writeln!(s, "\n![comparison]({f})");
        }
        s
    }

    /// HTML, figure included.
    pub fn html(&self, figure: Option<&str>) -> String {
        let mut s = "<h1>Comparison</h1>\n".to_string();
        if let Some(w) = &self.warning {
            let _ = writeln!(s, "<p><strong>Warning:</strong> {}.</p>", esc(w));
        }
        self.table.html(&mut s);
        if let Some(f) = figure {
            let _ = writeln!(s, "<p><img src=\"{}\" width=\"800\"></p>", esc(f));
        }
        s
    }
}

fn file_name(p: &std::path::Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Markdown.
pub fn markdown(m: &Metrics, figures: &[PathBuf]) -> String {
    let mut s = format!("# quartet analysis: {}\n\n", m.run.controller);
    for tb in tables(m) {
        let _ = writeln!(s, "## {}\n", tb.title);
        tb.markdown(&mut s);
        s.push('\n');
    }
    s += "## Figures\n\n";
    for f in figures
        .iter()
        .filter(|f| f.extension().is_some_and(|e| e == "png"))
    {
        let n = file_name(f);
        let _ = writeln!(s, "![{n}]({n})\n");
    }
    s
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace("**", "")
}

/// HTML (self-contained apart from the figures beside it).
pub fn html(m: &Metrics, figures: &[PathBuf]) -> String {
    let mut s = format!(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>quartet analysis: {0}</title>\
         <style>body{{font-family:sans-serif;max-width:60em;margin:auto}}table{{border-collapse:collapse}}\
         td,th{{border:1px solid #999;padding:2px 8px;text-align:right}}</style></head><body>\n<h1>quartet analysis: {0}</h1>\n",
        esc(&m.run.controller)
    );
    for tb in tables(m) {
        let _ = writeln!(s, "<h2>{}</h2>", esc(&tb.title));
        tb.html(&mut s);
    }
    s += "<h2>Figures</h2>\n";
    for f in figures
        .iter()
        .filter(|f| f.extension().is_some_and(|e| e == "svg"))
    {
        let _ = writeln!(
            s,
            "<p><img src=\"{}\" width=\"800\"></p>",
            esc(&file_name(f))
        );
    }
    s + "</body></html>\n"
}
