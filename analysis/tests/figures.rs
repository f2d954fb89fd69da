//! The figures as a person would check them: a reference image per figure kind, rendered
//! from fixture recordings (a PSD with the projection and a GPC run of 5fb7976) and compared
//! pixel by pixel, so that a broken figure fails; and the series as drawn: no gaps in a run
//! that has none, the extremes kept, the unproductive part only where a PSD ran.
//!
//! After an intended change: `UPDATE_SNAPSHOTS=1 cargo test -p quartet-analysis --test figures`
//! and look at `analysis/tests/figures/*.png` before committing them.

use std::path::{Path, PathBuf};

use quartet_analysis::figures;
use quartet_record::read::{read, ReadOptions, Recording};

fn fixture(name: &str) -> Recording {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/5fb7976")
        .join(name);
    read(
        &p,
        ReadOptions {
            keep_frames: false,
            progress: None,
        },
    )
    .unwrap()
}

fn out(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("quartet-figures-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// RGB pixels and size of a PNG.
fn pixels(p: &Path) -> (u32, u32, Vec<u8>) {
    let file = std::fs::File::open(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let mut r = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// Pixels whose colour differs by more than a rasteriser's rounding.
fn differing(a: &[u8], b: &[u8]) -> usize {
    a.chunks(3)
        .zip(b.chunks(3))
        .filter(|(p, q)| p.iter().zip(q.iter()).any(|(x, y)| x.abs_diff(*y) > 24))
        .count()
}

fn check_against_reference(dir: &Path, kind: &str, reference: &str) {
    let got = dir.join(format!("{kind}.png"));
    let want = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/figures")
        .join(reference);
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        std::fs::create_dir_all(want.parent().unwrap()).unwrap();
        std::fs::copy(&got, &want).unwrap();
    }
    let (w, h, a) = pixels(&got);
    let (w0, h0, b) = pixels(&want);
    assert_eq!((w, h), (w0, h0), "{kind}: size");
    let n = differing(&a, &b);
    // At most 0.1 % of the pixels: the same drawing, whatever a font rasteriser rounds.
    assert!(
        n * 1000 <= (w * h) as usize,
        "{kind}: {n} of {} pixels differ from {} (UPDATE_SNAPSHOTS=1 after an intended change, and look)",
        w * h,
        want.display()
    );
}

#[test]
fn every_figure_kind_matches_its_reference_image() {
    let psd = fixture("demo-psd-projection.mcap");
    let d = out("psd");
    let files = figures::single(&psd, &d).unwrap();
    let names: Vec<String> = files
        .iter()
        .filter(|f| f.extension().is_some_and(|e| e == "png"))
        .map(|f| f.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "torques",
            "currents",
            "unproductive",
            "path",
            "reference",
            "error",
            "error_axes",
            "timing"
        ]
    );
    for kind in &names {
        check_against_reference(&d, kind, &format!("psd-projection-{kind}.png"));
        let svg = std::fs::read_to_string(d.join(format!("{kind}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"), "{kind}.svg");
    }
    let gpc = fixture("demo-gpc.mcap");
    let c = out("cmp");
    figures::comparison(&psd, &gpc, &c).unwrap();
    check_against_reference(&c, "comparison", "comparison-psd-projection-gpc.png");
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::remove_dir_all(&c);
}

#[test]
fn the_unproductive_part_is_drawn_only_where_a_psd_ran() {
    let gpc = fixture("demo-gpc.mcap");
    let d = out("gpc");
    let files = figures::single(&gpc, &d).unwrap();
    assert!(
        files
            .iter()
            .all(|f| !f.to_string_lossy().contains("unproductive")),
        "{files:?}"
    );
    assert!(d.join("torques.png").exists() && d.join("currents.png").exists());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_dense_series_is_drawn_without_gaps_and_keeps_its_extremes() {
    let rec = fixture("demo-gpc.mcap");
    let running: Vec<(f64, f64)> = rec
        .cycles
        .iter()
        .filter(|c| c.state == quartet_record::read::RUNNING)
        .map(|c| (c.t_run_s, c.u[0]))
        .collect();
    let range = (running[0].0, running.last().unwrap().0);
    // More samples than columns: every column holds some, and the band's extremes are the
    // series' own (a decimation that drops samples would lose a spike).
    let n = running.len() / 3;
    let e = figures::draw::envelope("u1", &running, range, n);
    let max = running
        .iter()
        .map(|p| p.1)
        .fold(f64::NEG_INFINITY, f64::max);
    let min = running.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let bmax = e
        .bins
        .iter()
        .map(|b| b.max)
        .fold(f64::NEG_INFINITY, f64::max);
    let bmin = e.bins.iter().map(|b| b.min).fold(f64::INFINITY, f64::min);
    assert_eq!((bmin, bmax), (min, max));
    assert_eq!(e.bins.len(), n, "a sample or more in every column");
    assert!(e.bins.windows(2).all(|w| w[1].i == w[0].i + 1), "no gap");
    for b in &e.bins {
        assert!(b.min <= b.mean && b.mean <= b.max, "{b:?}");
    }
}

#[test]
fn the_streamed_passes_give_what_the_recording_read_whole_gives() {
    use quartet_analysis::figures::collect::data_of;
    use quartet_analysis::metrics::compute;
    use quartet_analysis::streamed::{first_pass, second_pass};
    for name in [
        "demo-psd-projection.mcap",
        "demo-gpc.mcap",
        "demo-cia402-gpc.mcap",
    ] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/5fb7976")
            .join(name);
        let whole = fixture(name);
        let (rec, m, plan) = first_pass(&path, None).unwrap();
        let m_whole = compute(&whole, whole.period_s().unwrap(), None);
        assert_eq!(
            serde_json::to_value(&m).unwrap(),
            serde_json::to_value(&m_whole).unwrap(),
            "{name}: metrics"
        );
        assert!(rec.cycles.is_empty(), "{name}: the stream keeps no cycle");
        let span = Some((plan.t_range.0 - 1.0, plan.t_range.1 + 1.0));
        let streamed = second_pass(&path, &rec, &plan, span).unwrap();
        assert_eq!(streamed, data_of(&whole, span), "{name}: the figures' data");
    }
}
