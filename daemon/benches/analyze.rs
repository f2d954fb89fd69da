//! `cargo bench -p quartet --bench analyze`: how long `quartet analyze` takes on a one-hour
//! 1 kHz recording (target: under a minute on a 2-core machine). The recording is made once
//! by `quartet demo --lockstep --duration 3600` and kept in target/bench-data/; then the
//! read (parallel chunk decompression and JSON parsing), the metrics, and the figures are
//! timed separately, three runs each, and printed as a table with medians.
//! `QUARTET_BENCH_SECONDS` sets a shorter recording for a quick look.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use quartet_analysis::{figures, metrics};
use quartet_record::read::{read, ReadOptions};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let seconds: u64 = std::env::var("QUARTET_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3600);
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/bench-data");
    std::fs::create_dir_all(&dir).unwrap();
    let rec = dir.join(format!("demo-{seconds}s.mcap"));
    if !rec.exists() {
        eprintln!("making a {seconds} s recording (lockstep demo, psd-projection) …");
        let t = Instant::now();
        let tmp = rec.with_extension("partial");
        let ok = Command::new(env!("CARGO_BIN_EXE_quartet"))
            .args([
                "demo",
                "--lockstep",
                "--controller",
                "psd-projection",
                "--duration",
            ])
            .arg(seconds.to_string())
            .arg("--record")
            .arg(&tmp)
            .status()
            .unwrap()
            .success();
        assert!(ok, "the demo failed");
        std::fs::rename(&tmp, &rec).unwrap();
        eprintln!("recorded in {:.0} s", t.elapsed().as_secs_f64());
    }
    let size = std::fs::metadata(&rec).unwrap().len();
    let (mut t_read, mut t_metrics, mut t_figures) = (vec![], vec![], vec![]);
    let mut cycles = 0;
    let out = dir.join("analysis");
    std::fs::create_dir_all(&out).unwrap();
    for _ in 0..3 {
        let t = Instant::now();
        let r = read(&rec, ReadOptions::default()).unwrap();
        t_read.push(t.elapsed().as_secs_f64());
        cycles = r.cycles.len();
        let t = Instant::now();
        let m = metrics::compute(&r, r.period_s().unwrap(), None);
        t_metrics.push(t.elapsed().as_secs_f64());
        assert!(m.run.running_cycles > 0);
        let t = Instant::now();
        figures::single(&r, &out).unwrap();
        t_figures.push(t.elapsed().as_secs_f64());
    }
    let total: Vec<f64> = (0..3)
        .map(|i| t_read[i] + t_metrics[i] + t_figures[i])
        .collect();
    println!(
        "analyze: {:.1} s recording, {} cycles, {:.0} MB, {} threads",
        seconds as f64,
        cycles,
        size as f64 / 1e6,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!("| stage | median (s) | runs (s) |\n|---|---|---|");
    for (name, v) in [
        ("read", &t_read),
        ("metrics", &t_metrics),
        ("figures", &t_figures),
        ("total", &total),
    ] {
        let runs: Vec<String> = v.iter().map(|x| format!("{x:.2}")).collect();
        println!(
            "| {name} | {:.2} | {} |",
            median(v.clone()),
            runs.join(", ")
        );
    }
    println!(
        "throughput: {:.0} MB/s, {:.0}x faster than the recording's real time",
        size as f64 / 1e6 / median(total.clone()),
        seconds as f64 / median(total)
    );
}
