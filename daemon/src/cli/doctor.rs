//! `quartet doctor`: what a field engineer checks before a run, one line per check with a
//! verdict, and at the end whether this host can hold the configured period and with how
//! much margin. The timer check is a cyclictest-style bare loop at the configured period and
//! priority (quartet-rt's `timer`): the floor the daemon's own loop is measured against.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Args;
use quartet_rt::timer::{measure_with, TimerConfig, TimerReport};
use quartet_rt::{make_realtime, RtRequest};
use serde::Serialize;

use super::load::load_config;

/// `quartet doctor`.
#[derive(Args)]
pub struct DoctorArgs {
    /// Configuration (TOML) whose period, priority and CPU the checks use; default: the
    /// built-in configuration.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Also report on this CAN interface (state, bit rate, error counters, bus-off restart).
    #[arg(long)]
    iface: Option<String>,
    /// How long the timer check measures (s).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Measure the timer on this CPU instead of the configuration's `[loop] cpu`.
    #[arg(long)]
    cpu: Option<usize>,
    /// Also time one step of the configured controller after each wake-up of the timer
    /// check (a fixed input, as `cargo bench --bench control` times it): the floor of the
    /// loop's compute on this host, to read its compute percentiles against.
    #[arg(long)]
    compute: bool,
    /// Print the findings as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// How a check came out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// As it should be.
    Ok,
    /// Worth knowing, nothing to do.
    Note,
    /// Costs margin; the advice says how to get it back.
    Warn,
    /// The period cannot be held like this.
    Fail,
}

impl Verdict {
    fn label(self) -> &'static str {
        match self {
            Verdict::Ok => "ok",
            Verdict::Note => "note",
            Verdict::Warn => "WARN",
            Verdict::Fail => "FAIL",
        }
    }
}

/// One line of the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Finding {
    /// What was checked.
    pub check: &'static str,
    /// What was seen.
    pub seen: String,
    /// How it came out.
    pub verdict: Verdict,
    /// What to do about it (empty when nothing).
    pub advice: String,
}

fn finding(check: &'static str, seen: String, verdict: Verdict, advice: &str) -> Finding {
    Finding {
        check,
        seen,
        verdict,
        advice: advice.to_string(),
    }
}

/// The kernel: PREEMPT_RT (`/sys/kernel/realtime` is 1) or not.
pub fn kernel(release: &str, version: &str, realtime: Option<&str>) -> Finding {
    let rt = realtime.is_some_and(|r| r.trim() == "1") || version.contains("PREEMPT_RT");
    let model = ["PREEMPT_RT", "PREEMPT_DYNAMIC", "PREEMPT"]
        .into_iter()
        .find(|m| version.contains(m))
        .unwrap_or("no preemption model named");
    let seen = format!(
        "{} ({})",
        release.trim(),
        if rt { "PREEMPT_RT" } else { model }
    );
    if rt {
        finding("kernel", seen, Verdict::Ok, "")
    } else {
        finding(
            "kernel",
            seen,
            Verdict::Warn,
            "not a real-time kernel: rare multi-millisecond latencies; on the rig install one \
             (Debian: linux-image-rt-amd64)",
        )
    }
}

/// CPU isolation: `/sys/devices/system/cpu/isolated` and `nohz_full`, against the CPU the
/// loop is pinned to.
pub fn isolation(isolated: &str, nohz_full: &str, loop_cpu: Option<usize>) -> Finding {
    let isolated = isolated.trim();
    let nohz = nohz_full.trim();
    let nohz = if nohz == "(null)" { "" } else { nohz };
    let seen = match (isolated.is_empty(), nohz.is_empty()) {
        (true, true) => "none (no isolcpus, no nohz_full)".to_string(),
        _ => format!(
            "isolated [{}], nohz_full [{}]",
            if isolated.is_empty() { "-" } else { isolated },
            if nohz.is_empty() { "-" } else { nohz }
        ),
    };
    if isolated.is_empty() {
        return finding(
            "CPU isolation",
            seen,
            Verdict::Warn,
            "boot with isolcpus=N nohz_full=N rcu_nocbs=N and set [loop] cpu = N (and the CAN \
             adapter's IRQ affinity to N)",
        );
    }
    match loop_cpu {
        Some(c) if cpu_list_contains(isolated, c) => {
            finding("CPU isolation", seen, Verdict::Ok, "")
        }
        Some(c) => finding(
            "CPU isolation",
            seen,
            Verdict::Warn,
            &format!("[loop] cpu = {c} is not an isolated CPU: pin the loop to one that is"),
        ),
        None => finding(
            "CPU isolation",
            seen,
            Verdict::Warn,
            "CPUs are isolated but the loop is not pinned: set [loop] cpu to one of them",
        ),
    }
}

/// Whether a kernel CPU list (`1,3-5`) holds `cpu`.
fn cpu_list_contains(list: &str, cpu: usize) -> bool {
    list.split(',')
        .any(|part| match part.trim().split_once('-') {
            Some((a, b)) => match (a.parse::<usize>(), b.parse::<usize>()) {
                (Ok(a), Ok(b)) => (a..=b).contains(&cpu),
                _ => false,
            },
            None => part.trim().parse() == Ok(cpu),
        })
}

/// The frequency governors of the CPUs (`scaling_governor` of each; empty: not exposed).
pub fn governor(governors: &[(usize, String)]) -> Finding {
    if governors.is_empty() {
        return finding(
            "frequency governor",
            "not exposed (a VM: the hypervisor decides)".into(),
            Verdict::Note,
            "",
        );
    }
    let slow: Vec<String> = governors
        .iter()
        .filter(|(_, g)| g.trim() != "performance")
        .map(|(c, g)| format!("cpu{c} {}", g.trim()))
        .collect();
    if slow.is_empty() {
        finding(
            "frequency governor",
            format!("performance on all {} CPUs", governors.len()),
            Verdict::Ok,
            "",
        )
    } else {
        finding(
            "frequency governor",
            slow.join(", "),
            Verdict::Warn,
            "frequency changes add wake-up latency: cpupower frequency-set -g performance",
        )
    }
}

/// RT throttling: `sched_rt_runtime_us` of `sched_rt_period_us`.
pub fn rt_throttling(runtime_us: &str, period_us: &str) -> Finding {
    let rt: Option<i64> = runtime_us.trim().parse().ok();
    let p: Option<i64> = period_us.trim().parse().ok();
    match (rt, p) {
        (Some(-1), _) => finding(
            "RT throttling",
            "off (sched_rt_runtime_us = -1)".into(),
            Verdict::Note,
            "a runaway real-time thread can then starve the machine; the default 950000 is fine",
        ),
        (Some(r), Some(p)) if p > 0 => {
            let share = r as f64 / p as f64;
            let seen = format!("real-time threads may use {r} of every {p} µs");
            if share >= 0.5 {
                finding("RT throttling", seen, Verdict::Ok, "")
            } else {
                finding(
                    "RT throttling",
                    seen,
                    Verdict::Warn,
                    "the loop and the drives' threads may be throttled: raise sched_rt_runtime_us",
                )
            }
        }
        _ => finding("RT throttling", "not readable".into(), Verdict::Note, ""),
    }
}

fn read(path: &str) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

fn governors() -> Vec<(usize, String)> {
    (0..available_cpus())
        .filter_map(|c| {
            std::fs::read_to_string(format!(
                "/sys/devices/system/cpu/cpu{c}/cpufreq/scaling_governor"
            ))
            .ok()
            .map(|g| (c, g))
        })
        .collect()
}

fn available_cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// SCHED_FIFO at the configured priority, tried on a thread of its own.
fn sched_fifo(priority: i32) -> Finding {
    let warn = std::thread::spawn(move || {
        make_realtime(&RtRequest {
            priority,
            cpu: None,
            lock_memory: false,
        })
    })
    .join()
    .unwrap_or_else(|_| vec!["the probe thread panicked".into()]);
    match warn.first() {
        None => finding(
            "SCHED_FIFO",
            format!("permitted at priority {priority}"),
            Verdict::Ok,
            "",
        ),
        Some(w) => finding("SCHED_FIFO", w.clone(), Verdict::Fail, "run as root, or grant CAP_SYS_NICE (systemd: AmbientCapabilities=CAP_SYS_NICE, LimitRTPRIO=99)"),
    }
}

/// mlockall, tried and undone.
fn mlockall(wanted: bool) -> Finding {
    // SAFETY: mlockall/munlockall take flags only; locking and unlocking the current
    // mappings has no effect on this process's memory contents.
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT) };
    let err = std::io::Error::last_os_error();
    if r == 0 {
        // SAFETY: as above.
        unsafe { libc::munlockall() };
    }
    match (r == 0, wanted) {
        (true, true) => finding("mlockall", "permitted".into(), Verdict::Ok, ""),
        (true, false) => finding(
            "mlockall",
            "permitted, but [loop] lock_memory = false".into(),
            Verdict::Warn,
            "set [loop] lock_memory = true: a page fault in the loop costs milliseconds",
        ),
        (false, _) => finding(
            "mlockall",
            format!("not permitted ({err})"),
            if wanted { Verdict::Fail } else { Verdict::Warn },
            "grant CAP_IPC_LOCK or raise the memlock limit (systemd: LimitMEMLOCK=infinity)",
        ),
    }
}

/// The timer check's finding from what the bare loop saw.
pub fn timer(r: &TimerReport, seconds: f64) -> Finding {
    let q = r.lateness.quantiles_us();
    let period_us = r.period_ns as f64 * 1e-3;
    let seen = format!(
        "lateness µs {q}; {} of {} wake-ups later than a period ({} periods skipped) in {seconds:.0} s",
        r.late_periods,
        r.lateness.len(),
        r.skipped_periods
    );
    if !r.was_realtime() {
        return finding(
            "timer at the period",
            seen,
            Verdict::Fail,
            "measured without SCHED_FIFO: see the SCHED_FIFO line",
        );
    }
    let stall_share = r.late_periods as f64 / r.lateness.len().max(1) as f64;
    if q.p99 > 0.5 * period_us || stall_share > 1e-3 {
        finding(
            "timer at the period",
            seen,
            Verdict::Fail,
            "the host wakes too late too often for this period: isolate a CPU, use PREEMPT_RT, or lengthen [loop] period_us",
        )
    } else if r.late_periods > 0 || q.p999 > 0.5 * period_us {
        finding(
            "timer at the period",
            seen,
            Verdict::Warn,
            "rare stalls longer than a period: the safety policy rides out isolated ones (docs/realtime.md); PREEMPT_RT and isolcpus remove most",
        )
    } else {
        finding("timer at the period", seen, Verdict::Ok, "")
    }
}

/// The CAN interface's lines.
pub fn can_interface(
    iface: &str,
    f: &quartet_can::transport::socketcan::InterfaceFacts,
) -> Vec<Finding> {
    let mut out = vec![];
    let virt = f.bitrate.is_none();
    out.push(if f.up {
        finding(
            "CAN link",
            format!(
                "{iface} up, {}{}",
                match f.mtu {
                    Some(16) => "classical CAN (mtu 16)".to_string(),
                    Some(72) => "CAN FD capable (mtu 72; quartet sends classical frames)".into(),
                    Some(m) => format!("mtu {m}"),
                    None => "mtu unknown".into(),
                },
                if virt { ", virtual: no bit timing" } else { "" }
            ),
            Verdict::Ok,
            "",
        )
    } else {
        finding(
            "CAN link",
            format!("{iface} down"),
            Verdict::Fail,
            &format!("ip link set up {iface}"),
        )
    });
    if let Some(b) = f.bitrate {
        out.push(finding(
            "CAN bit rate",
            format!("{b} bit/s"),
            if b == 1_000_000 {
                Verdict::Ok
            } else {
                Verdict::Warn
            },
            "quartet.dbc is laid out for 1 Mbit/s (one cycle's frames take 60 % of it): ip link set can0 type can bitrate 1000000",
        ));
    }
    if let Some(s) = f.state {
        out.push(finding(
            "CAN controller state",
            s.to_string(),
            match s {
                "error-active" => Verdict::Ok,
                "error-warning" | "error-passive" => Verdict::Warn,
                _ => Verdict::Fail,
            },
            "errors on the bus: check termination (2 × 120 Ω), wiring and every node's bit rate",
        ));
    }
    if let Some((tx, rx)) = f.error_counters {
        out.push(finding(
            "CAN error counters",
            format!("tx {tx}, rx {rx}"),
            if tx == 0 && rx == 0 {
                Verdict::Ok
            } else {
                Verdict::Warn
            },
            "errors since the interface came up: check termination and wiring",
        ));
    }
    if !virt {
        let r = f.restart_ms.unwrap_or(0);
        out.push(finding(
            "bus-off restart",
            if r == 0 {
                "off (restart-ms 0)".into()
            } else {
                format!("after {r} ms")
            },
            Verdict::Note,
            if r == 0 {
                "the daemon safe-stops at bus-off and the link stays down until: ip link set can0 type can restart"
            } else {
                "the daemon safe-stops at bus-off either way; the controller then rejoins the bus by itself"
            },
        ));
    }
    if let Some(q) = f.txqueuelen {
        out.push(finding(
            "transmit queue",
            format!("txqueuelen {q}"),
            if virt {
                Verdict::Note // a virtual interface delivers at once, queue or not
            } else if (2..=100).contains(&q) {
                Verdict::Ok
            } else {
                Verdict::Warn
            },
            "a long queue delivers stale commands after a stall, a queue of 1 drops them: ip link set can0 txqueuelen 10",
        ));
    }
    out
}

/// The last line: can this host hold the period, and with how much margin.
/// The compute floor's line (`--compute`): the fixed step's time after each wake-up. The
/// period must hold a late wake-up and a long step together.
pub fn compute(r: &TimerReport, what: &str) -> Option<Finding> {
    let w = r.work.as_ref()?;
    let c = w.quantiles_us();
    let period_us = r.period_ns as f64 * 1e-3;
    let late = r.lateness.quantiles_us().p999;
    let seen = format!("{what}: µs {c} ({} steps)", w.len());
    Some(if late + c.p999 > period_us {
        finding(
            "compute floor",
            seen,
            Verdict::Fail,
            "wake-up lateness p99.9 and this step's p99.9 together exceed the period: lengthen [loop] period_us, shorten the horizon, or give the loop a quieter CPU",
        )
    } else if c.p999 > 0.5 * period_us {
        finding(
            "compute floor",
            seen,
            Verdict::Warn,
            "the step alone takes more than half the period at p99.9",
        )
    } else {
        finding("compute floor", seen, Verdict::Ok, "")
    })
}

pub fn verdict(findings: &[Finding], r: &TimerReport) -> (bool, String) {
    let period_us = r.period_ns as f64 * 1e-3;
    let q = r.lateness.quantiles_us();
    let step = r.work.as_ref().map(|w| w.quantiles_us().p999);
    let fails: Vec<&str> = findings
        .iter()
        .filter(|f| f.verdict == Verdict::Fail)
        .map(|f| f.check)
        .collect();
    if !fails.is_empty() {
        return (
            false,
            format!(
                "this host cannot hold {period_us:.0} µs as configured: {}",
                fails.join(", ")
            ),
        );
    }
    let margin = 100.0 * (1.0 - (q.p999 + step.unwrap_or(0.0)) / period_us);
    let warns = findings
        .iter()
        .filter(|f| f.verdict == Verdict::Warn)
        .count();
    (
        true,
        format!(
            "this host can hold {period_us:.0} µs: wake-up lateness p99.9 {:.0} µs{} leaves {margin:.0} % of the period; {} stall(s) longer than a period{}",
            q.p999,
            step.map_or(String::new(), |c| format!(" + the step's p99.9 {c:.0} µs")),
            r.late_periods,
            if warns > 0 {
                format!("; {warns} warning(s) cost margin")
            } else {
                String::new()
            }
        ),
    )
}

#[derive(Serialize)]
struct TimerJson {
    period_us: f64,
    priority: i32,
    cpu: Option<usize>,
    seconds: f64,
    wakeups: u64,
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
    late_periods: u64,
    skipped_periods: u64,
    stall_seconds: Vec<usize>,
}

/// `--compute`: the fixed step's time after each wake-up (µs).
#[derive(Serialize)]
struct ComputeJson {
    what: String,
    steps: u64,
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
}

#[derive(Serialize)]
struct Report<'a> {
    findings: &'a [Finding],
    timer: TimerJson,
    compute: Option<ComputeJson>,
    can_hold: bool,
    verdict: &'a str,
}

pub fn doctor(a: DoctorArgs) -> Result<ExitCode> {
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 3600.0) {
        bail!("--seconds must be in (0, 3600], got {}", a.seconds);
    }
    let (cfg, _) = load_config(a.config.as_ref())?;
    let cpu = a.cpu.or(cfg.loop_.cpu);
    if let Some(c) = cpu {
        if c >= available_cpus() {
            bail!("--cpu {c}: this host has CPUs 0..{}", available_cpus() - 1);
        }
    }
    let l = &cfg.loop_;
    let mut findings = vec![
        kernel(
            &read("/proc/sys/kernel/osrelease"),
            &read("/proc/sys/kernel/version"),
            std::fs::read_to_string("/sys/kernel/realtime")
                .ok()
                .as_deref(),
        ),
        isolation(
            &read("/sys/devices/system/cpu/isolated"),
            &read("/sys/devices/system/cpu/nohz_full"),
            cpu,
        ),
        governor(&governors()),
        rt_throttling(
            &read("/proc/sys/kernel/sched_rt_runtime_us"),
            &read("/proc/sys/kernel/sched_rt_period_us"),
        ),
        sched_fifo(l.rt_priority),
        mlockall(l.lock_memory),
    ];
    if let Some(iface) = &a.iface {
        match quartet_can::transport::socketcan::interface_facts(iface) {
            Ok(f) => findings.extend(can_interface(iface, &f)),
            Err(e) => findings.push(finding(
                "CAN link",
                e,
                Verdict::Fail,
                "create or bring up the interface (ip link)",
            )),
        }
    }
    if !a.json {
        let _ = writeln!(
            std::io::stderr(),
            "quartet doctor: measuring the timer at {} µs, SCHED_FIFO {}{} for {:.0} s …",
            l.period_us,
            l.rt_priority,
            cpu.map_or(String::new(), |c| format!(", CPU {c}")),
            a.seconds
        );
    }
    let work = if a.compute {
        let (desc, _) = super::load::load_robot(&cfg)?;
        Some(super::floor::controller_step(&cfg, &desc)?)
    } else {
        None
    };
    let what = work.as_ref().map(|(_, w)| w.clone());
    let report = measure_with(
        &TimerConfig {
            period_ns: l.period_us * 1000,
            duration_ns: (a.seconds * 1e9) as u64,
            rt: RtRequest {
                priority: l.rt_priority,
                cpu,
                lock_memory: false,
            },
            spin_ns: l.spin_us * 1000,
        },
        work.map(|(w, _)| w),
    )
    .context("the timer check")?;
    findings.push(timer(&report, a.seconds));
    findings.extend(what.as_deref().and_then(|w| compute(&report, w)));
    let (ok, line) = verdict(&findings, &report);
    let mut out = std::io::stdout().lock();
    if a.json {
        let q = report.lateness.quantiles_us();
        let j = Report {
            findings: &findings,
            timer: TimerJson {
                period_us: l.period_us as f64,
                priority: l.rt_priority,
                cpu,
                seconds: a.seconds,
                wakeups: report.lateness.len(),
                p50_us: q.p50,
                p99_us: q.p99,
                p999_us: q.p999,
                max_us: q.max,
                late_periods: report.late_periods,
                skipped_periods: report.skipped_periods,
                stall_seconds: report.stall_seconds(),
            },
            compute: report.work.as_ref().map(|w| {
                let c = w.quantiles_us();
                ComputeJson {
                    what: what.clone().unwrap_or_default(),
                    steps: w.len(),
                    p50_us: c.p50,
                    p99_us: c.p99,
                    p999_us: c.p999,
                    max_us: c.max,
                }
            }),
            can_hold: ok,
            verdict: &line,
        };
        writeln!(out, "{}", serde_json::to_string_pretty(&j)?)
    } else {
        let w = findings.iter().map(|f| f.check.len()).max().unwrap_or(0);
        for f in &findings {
            writeln!(out, "{:<4}  {:<w$}  {}", f.verdict.label(), f.check, f.seen)?;
            if f.verdict != Verdict::Ok && !f.advice.is_empty() {
                writeln!(out, "      {:<w$}  → {}", "", f.advice)?;
            }
        }
        writeln!(out, "verdict: {line}")
    }
    .and_then(|()| out.flush())
    .context("writing standard output")?;
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use quartet_rt::Histogram;

    #[test]
    fn the_kernel_line_names_the_preemption_model() {
        let k = kernel("6.18.44\n", "#1 SMP PREEMPT_DYNAMIC @0\n", None);
        assert_eq!(
            (k.seen.as_str(), k.verdict),
            ("6.18.44 (PREEMPT_DYNAMIC)", Verdict::Warn)
        );
        let k = kernel("6.12.0-rt-amd64", "#1 SMP PREEMPT_RT Debian", Some("1\n"));
        assert_eq!(
            (k.seen.as_str(), k.verdict),
            ("6.12.0-rt-amd64 (PREEMPT_RT)", Verdict::Ok)
        );
    }

    #[test]
    fn isolation_is_judged_against_the_loops_cpu() {
        assert_eq!(isolation("\n", "(null)\n", None).verdict, Verdict::Warn);
        assert_eq!(
            isolation("\n", "(null)\n", None).seen,
            "none (no isolcpus, no nohz_full)"
        );
        let ok = isolation("1,3-5\n", "3-5\n", Some(4));
        assert_eq!(
            (ok.verdict, ok.seen.as_str()),
            (Verdict::Ok, "isolated [1,3-5], nohz_full [3-5]")
        );
        assert_eq!(isolation("1,3-5", "", Some(2)).verdict, Verdict::Warn);
        assert!(isolation("1,3-5", "", Some(2))
            .advice
            .contains("cpu = 2 is not an isolated CPU"));
        assert_eq!(isolation("1", "", None).verdict, Verdict::Warn);
    }

    #[test]
    fn governors_throttling_and_their_verdicts() {
        assert_eq!(governor(&[]).verdict, Verdict::Note);
        let g = governor(&[(0, "performance\n".into()), (1, "powersave\n".into())]);
        assert_eq!(
            (g.verdict, g.seen.as_str()),
            (Verdict::Warn, "cpu1 powersave")
        );
        assert_eq!(governor(&[(0, "performance".into())]).verdict, Verdict::Ok);
        let t = rt_throttling("950000\n", "1000000\n");
        assert_eq!(
            (t.verdict, t.seen.as_str()),
            (
                Verdict::Ok,
                "real-time threads may use 950000 of every 1000000 µs"
            )
        );
        assert_eq!(rt_throttling("-1", "1000000").verdict, Verdict::Note);
        assert_eq!(rt_throttling("100000", "1000000").verdict, Verdict::Warn);
        assert_eq!(rt_throttling("", "").seen, "not readable");
    }

    fn report(lateness_us: &[u64], late_periods: u64, fifo: bool) -> TimerReport {
        let mut h = Histogram::new();
        for v in lateness_us {
            h.record(v * 1000);
        }
        TimerReport {
            period_ns: 1_000_000,
            worst_per_second_ns: vec![h.max()],
            lateness: h,
            late_periods,
            skipped_periods: late_periods,
            warnings: vec![],
            policy: (
                if fifo {
                    libc::SCHED_FIFO
                } else {
                    libc::SCHED_OTHER
                },
                80,
            ),
            work: None,
        }
    }

    #[test]
    fn the_compute_floor_must_fit_in_the_period_beside_a_late_wake_up() {
        let with_step = |step_us: u64| {
            let late: Vec<u64> = [20; 998].iter().chain(&[300, 300]).copied().collect();
            let mut r = report(&late, 0, true);
            let mut w = Histogram::new();
            for _ in 0..1000 {
                w.record(step_us * 1000);
            }
            r.work = Some(w);
            r
        };
        assert!(
            compute(&report(&[20], 0, true), "gpc step").is_none(),
            "no --compute, no line"
        );
        let ok = compute(&with_step(50), "gpc step, N = 20").unwrap();
        assert_eq!(ok.verdict, Verdict::Ok);
        assert!(
            ok.seen.starts_with("gpc step, N = 20: µs p50 50.0"),
            "{}",
            ok.seen
        );
        assert_eq!(
            compute(&with_step(600), "s").unwrap().verdict,
            Verdict::Warn
        );
        // 300 µs late and 750 µs of work do not fit in 1000 µs.
        let fail = compute(&with_step(750), "s").unwrap();
        assert_eq!(fail.verdict, Verdict::Fail);
        let (can, line) = verdict(&[fail], &with_step(750));
        assert!(!can && line.contains("compute floor"), "{line}");
        // The margin counts both.
        let r = with_step(100);
        let (can, line) = verdict(&[compute(&r, "s").unwrap()], &r);
        assert!(can, "{line}");
        assert!(
            line.contains("wake-up lateness p99.9 300 µs + the step's p99.9 100 µs leaves 60 %"),
            "{line}"
        );
    }

    #[test]
    fn the_timer_verdict_and_the_last_line() {
        // 10 000 wake-ups around 40 µs and one stall of 3 ms: holds, with a warning.
        let mut v = vec![40; 9_999];
        v.push(3_000);
        let r = report(&v, 1, true);
        let f = timer(&r, 10.0);
        assert_eq!(f.verdict, Verdict::Warn, "{f:?}");
        let (ok, line) = verdict(&[f], &r);
        assert!(ok);
        assert!(line.starts_with("this host can hold 1000 µs: wake-up lateness p99.9 40 µs leaves 96 % of the period; 1 stall(s) longer than a period; 1 warning(s)"), "{line}");
        // Every hundredth wake-up a period late: cannot hold.
        let mut v = vec![40; 9_900];
        v.extend([1_500; 100]);
        let r = report(&v, 100, true);
        let f = timer(&r, 10.0);
        assert_eq!(f.verdict, Verdict::Fail);
        let (ok, line) = verdict(&[f], &r);
        assert_eq!(
            (ok, line.as_str()),
            (
                false,
                "this host cannot hold 1000 µs as configured: timer at the period"
            )
        );
        // Punctual but without SCHED_FIFO: the measurement says nothing of a real-time loop.
        assert_eq!(
            timer(&report(&[40; 100], 0, false), 1.0).verdict,
            Verdict::Fail
        );
        assert_eq!(
            timer(&report(&[40; 100], 0, true), 1.0).verdict,
            Verdict::Ok
        );
    }

    #[test]
    fn a_can_interface_is_judged_line_by_line() {
        use quartet_can::transport::socketcan::InterfaceFacts;
        let vcan = InterfaceFacts {
            up: true,
            mtu: Some(16),
            txqueuelen: Some(1000),
            ..InterfaceFacts::default()
        };
        let f = can_interface("vcan0", &vcan);
        let lines: Vec<(&str, &str, Verdict)> = f
            .iter()
            .map(|f| (f.check, f.seen.as_str(), f.verdict))
            .collect();
        assert_eq!(
            lines,
            [
                (
                    "CAN link",
                    "vcan0 up, classical CAN (mtu 16), virtual: no bit timing",
                    Verdict::Ok
                ),
                ("transmit queue", "txqueuelen 1000", Verdict::Note),
            ]
        );
        let can = InterfaceFacts {
            up: true,
            mtu: Some(16),
            state: Some("error-passive"),
            bitrate: Some(500_000),
            restart_ms: Some(0),
            error_counters: Some((130, 0)),
            txqueuelen: Some(10),
        };
        let v: Vec<Verdict> = can_interface("can0", &can)
            .iter()
            .map(|f| f.verdict)
            .collect();
        assert_eq!(
            v,
            [
                Verdict::Ok,
                Verdict::Warn,
                Verdict::Warn,
                Verdict::Warn,
                Verdict::Note,
                Verdict::Ok
            ]
        );
        let down = InterfaceFacts::default();
        assert_eq!(can_interface("can0", &down)[0].verdict, Verdict::Fail);
    }
}
