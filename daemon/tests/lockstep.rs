//! A lockstep demo steps the emulated drives in the loop's own thread (one core); the same
//! run with the drives on a thread of their own (`--drives-thread`, the form before) records
//! the same cycles and the same frames, bit for bit: quartet's drives, and CiA 402 nodes
//! (whose start-up is answered on a thread of their own in both forms, then handed over).

use std::path::{Path, PathBuf};
use std::time::Duration;

use quartet_record::read::{read, FrameRow, ReadOptions};

fn quartet(args: &[&str]) -> std::process::Output {
    quartet_testkit::run_program(
        env!("CARGO_BIN_EXE_quartet"),
        args,
        Duration::from_secs(120),
    )
}

fn dir(name: &str) -> PathBuf {
    quartet_testkit::fresh_dir("lockstep", name)
}

fn record(d: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let rec = d.join(name);
    let mut args = vec![
        "demo",
        "--lockstep",
        "--controller",
        "psd-projection",
        "--duration",
        "1.5",
        "--record",
    ];
    args.push(rec.to_str().unwrap());
    args.extend_from_slice(extra);
    let o = quartet(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    rec
}

/// The heartbeats (node ids 1..4, both profiles) apart from the other frames.
fn split(frames: &[FrameRow]) -> (Vec<&FrameRow>, Vec<&FrameRow>) {
    frames
        .iter()
        .partition(|f| (0x701..=0x704).contains(&f.frame.id()))
}

/// The demo with `profile` in both forms: the same cycles, the same frames.
fn one_thread_records_what_two_threads_record(profile: &str) {
    let d = dir(profile);
    let one = record(&d, "one.mcap", &["--profile", profile]);
    let two = record(&d, "two.mcap", &["--profile", profile, "--drives-thread"]);
    let opts = ReadOptions {
        keep_frames: true,
        progress: None,
    };
    let (a, b) = (read(&one, opts).unwrap(), read(&two, opts).unwrap());
    assert_eq!(a.cycles.len(), b.cycles.len());
    assert!(a.cycles.len() > 1500, "{} cycles", a.cycles.len());
    for (x, y) in a.cycles.iter().zip(&b.cycles) {
        // Everything the loop computed and received; not its own timing.
        assert_eq!(
            (
                x.k,
                x.state,
                x.x_ref,
                x.x_est,
                x.u,
                x.i_cmd,
                x.fb_current,
                x.fb_counts
            ),
            (
                y.k,
                y.state,
                y.x_ref,
                y.x_est,
                y.u,
                y.i_cmd,
                y.fb_current,
                y.fb_counts
            ),
            "cycle {}",
            x.k
        );
    }
    // The commands and the answers, frame for frame in their cycles; the heartbeats (sent
    // every 100 ms after the period's answers) the same frames, but with their own thread
    // the drives' last one may come after the cycle's four answers were taken: a cycle later.
    let ((hb_a, rest_a), (hb_b, rest_b)) = (split(&a.frames), split(&b.frames));
    assert!(rest_a.len() > 4 * 1500, "{} frames", rest_a.len());
    assert_eq!(rest_a.len(), rest_b.len());
    for (x, y) in rest_a.iter().zip(&rest_b) {
        assert_eq!(
            (x.k, x.dir, &x.frame),
            (y.k, y.dir, &y.frame),
            "frame of cycle {}",
            x.k
        );
    }
    assert_eq!(hb_a.len(), hb_b.len());
    for (x, y) in hb_a.iter().zip(&hb_b) {
        assert_eq!(&x.frame, &y.frame);
        assert!(
            y.k == x.k || y.k == x.k + 1,
            "heartbeat in cycle {} and {}",
            x.k,
            y.k
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn one_thread_lockstep_records_what_two_threads_record() {
    one_thread_records_what_two_threads_record("quartet");
}

#[test]
fn one_thread_lockstep_of_cia402_drives_records_what_two_threads_record() {
    one_thread_records_what_two_threads_record("cia402");
}
