//! `read::stream` hands over, chunk by chunk, exactly what `read` gives at once: every
//! cycle and frame in order, and the same metadata, identity, events, summary and recovery,
//! for every layout a recording has had (JSON before 2026-12-15, per-topic protobuf until
//! 2026-12-18, one message a cycle since) and for a file cut short.

use std::path::{Path, PathBuf};

use quartet_record::read::{read, stream, ReadOptions};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures")
        .join(rel)
}

fn same_as_read(path: &Path) -> (usize, usize) {
    let opts = ReadOptions {
        keep_frames: true,
        progress: None,
    };
    let whole = read(path, opts).unwrap();
    let (mut cycles, mut frames, mut batches) = (Vec::new(), Vec::new(), 0);
    let rest = stream(path, opts, &mut |b| {
        batches += 1;
        cycles.extend_from_slice(b.cycles);
        frames.extend_from_slice(b.frames);
        Ok(())
    })
    .unwrap();
    let name = path.display();
    assert_eq!(cycles.len(), whole.cycles.len(), "{name}");
    // Compared as printed: a feedback age is NaN before the first feedback (NaN ≠ NaN).
    assert!(
        format!("{cycles:?}") == format!("{:?}", whole.cycles),
        "{name}: cycles differ"
    );
    assert!(frames == whole.frames, "{name}: frames differ");
    assert!(rest.cycles.is_empty() && rest.frames.is_empty());
    assert_eq!(rest.metadata, whole.metadata, "{name}");
    assert_eq!(rest.identity, whole.identity, "{name}");
    assert_eq!(rest.events, whole.events, "{name}");
    assert_eq!(rest.summary, whole.summary, "{name}");
    assert_eq!(rest.ids, whole.ids, "{name}");
    assert_eq!(rest.recovery, whole.recovery, "{name}");
    (batches, cycles.len())
}

#[test]
fn streaming_reads_every_layout_as_read_does() {
    for rel in [
        "f082af7/demo-gpc.mcap",
        "f082af7/demo-psd.mcap",
        "5fb7976/demo-gpc.mcap",
        "5fb7976/demo-cia402-gpc.mcap",
    ] {
        let (batches, cycles) = same_as_read(&fixture(rel));
        assert!(
            cycles > 1000 && batches >= 1,
            "{rel}: {batches} batches, {cycles} cycles"
        );
    }
}

#[test]
fn a_recording_cut_short_streams_what_it_holds() {
    let src = std::fs::read(fixture("5fb7976/demo-gpc.mcap")).unwrap();
    let dir = quartet_testkit::fresh_dir("record", "stream-cut");
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &src[..src.len() * 2 / 3]).unwrap();
    let (_, cycles) = same_as_read(&cut);
    assert!(cycles > 100, "{cycles}");
    let whole = read(&cut, ReadOptions::default()).unwrap();
    assert!(!whole.recovery.complete);
}

#[test]
fn the_caller_can_stop_a_stream_with_its_reason() {
    let path = fixture("5fb7976/demo-gpc.mcap");
    let mut seen = 0;
    let e = stream(&path, ReadOptions::default(), &mut |b| {
        seen += b.cycles.len();
        match b.cycles.is_empty() {
            true => Ok(()),
            false => Err("disk full".into()),
        }
    })
    .unwrap_err();
    assert_eq!(e.to_string(), "disk full");
    assert!(seen > 0);
}
