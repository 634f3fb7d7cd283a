//! Pictures checked by their content: files written, PNG sizes, the labels
//! and series in the SVG, and the data behind them (trajectory CSV and .hgrm
//! parsers, the sweep's cells against `ctc::run`).

use std::path::{Path, PathBuf};
use std::process::Command;

use ctc::latency_plot::{write_latency, Hgrm};
use ctc::plot::{fig2_columns, parse_trace_csv, read_trace_csv, write_runs, RunColumn};
use ctc::sweep::{sweep, Axis};
use ctc::ScenarioDocument;
use ctc_shared::latency::Latency;
use ctc_shared::scenario::Letter;

const CANONICAL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/canonical.toml");

/// A fresh folder for one test.
fn folder(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ctc-pictures-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir is writable");
    dir
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).expect("PNG written");
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is a PNG",
        path.display()
    );
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

/// The text of every `<text>` element of an SVG.
fn svg_texts(path: &Path) -> Vec<String> {
    let svg = std::fs::read_to_string(path).expect("SVG written");
    assert!(svg.contains("<svg"), "{} is an SVG", path.display());
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = &t[t.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim().to_string())
        })
        .collect()
}

fn polylines(path: &Path) -> usize {
    std::fs::read_to_string(path)
        .expect("SVG written")
        .matches("<polyline")
        .count()
}

fn document(assignments: &[&str]) -> ScenarioDocument {
    let mut d = ScenarioDocument::load(CANONICAL).expect("canonical scenario loads");
    for a in assignments {
        d.assign(a).expect("valid assignment");
    }
    d
}

#[test]
fn fig2_is_an_a_beside_a_b_with_the_papers_panels() {
    let dir = folder("fig2");
    let columns = fig2_columns(document(&[]).scenario());
    assert_eq!(columns.len(), 2);
    assert!(
        columns[0].title.starts_with("relative coordinates"),
        "{}",
        columns[0].title
    );
    assert!(columns[0].title.ends_with(": A"), "{}", columns[0].title);
    assert!(
        columns[1].title.starts_with("absolute coordinates"),
        "{}",
        columns[1].title
    );
    assert!(columns[1].title.ends_with(": B"), "{}", columns[1].title);
    for c in &columns {
        assert!(c.title.contains("2-step MLM") && c.title.contains("non-collocated-1"));
        assert_eq!(c.trace.len(), 15_001);
    }
    let written = write_runs(&columns, &dir.join("fig2")).expect("pictures written");
    assert_eq!(written.png, dir.join("fig2.png"));
    assert_eq!(png_size(&written.png), (1280, 960));
    let texts = svg_texts(&written.svg);
    for label in [
        columns[0].title.as_str(),
        columns[1].title.as_str(),
        "z1",
        "z2",
        "z3",
        "ẑ2 = z2 − z1",
        "ẑ3 = z3 − z2",
        "q  [m]",
        "σ  [m]",
        "u  [N]",
        "t  [s]",
    ] {
        assert!(
            texts.iter().any(|t| t == label),
            "no `{label}` in {texts:?}"
        );
    }
    // 3 coordinates + sigma + u per column, plus the legends' samples.
    assert!(polylines(&written.svg) >= 10, "{}", polylines(&written.svg));
    // Decimated: a 15 s trace stays a small file.
    let svg_bytes = std::fs::metadata(&written.svg)
        .map(|m| m.len())
        .unwrap_or(0);
    assert!(svg_bytes < 600_000, "{svg_bytes} bytes");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn trajectory_csv_round_trips_and_plots() {
    let dir = folder("csv");
    let d = document(&["timing.horizon=1.0", "controller.method=two-step-mlm"]);
    let report = ctc::run(d.scenario());
    let csv = dir.join("run.csv");
    report.trace.write_csv(&csv).expect("CSV written");
    let back = read_trace_csv(&csv).expect("CSV reads back");
    assert_eq!(back.len(), report.trace.len());
    for (a, b) in back.rows().zip(report.trace.rows()) {
        // Written with {:e}: exact; NaN (the last row's u) stays NaN.
        let same = |x: f64, y: f64| x == y || (x.is_nan() && y.is_nan());
        assert!(same(a.t, b.t) && same(a.sigma, b.sigma) && same(a.u[0], b.u[0]));
        assert!((0..3).all(|i| same(a.q[i], b.q[i]) && same(a.qd[i], b.qd[i])));
        assert_eq!(a.iterations, b.iterations);
    }
    let column = RunColumn {
        title: "run.csv".to_string(),
        coordinates: ["q0", "q1", "q2"].map(String::from).to_vec(),
        trace: back,
    };
    let written = write_runs(&[column], &dir.join("run")).expect("pictures written");
    assert_eq!(png_size(&written.png), (640, 960));
    let texts = svg_texts(&written.svg);
    for label in ["run.csv", "q0", "q1", "q2", "σ  [m]"] {
        assert!(
            texts.iter().any(|t| t == label),
            "no `{label}` in {texts:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn broken_trajectory_csv_is_refused_with_file_and_line() {
    let path = Path::new("broken.csv");
    let header = "t,q0,q1,q2,qd0,qd1,qd2,sigma,u0,iterations,residual,condition";
    let row = "0,1e0,2e0,3e0,0e0,0e0,0e0,5e-2,2.9e1,0,NaN,NaN";
    let bad_number = format!("{header}\n{row}\n0.001,1e0,x,3e0,0e0,0e0,0e0,5e-2,2.9e1,0,NaN,NaN\n");
    let e = parse_trace_csv(&bad_number, path).expect_err("bad number");
    assert!(e.to_string().starts_with("broken.csv:3:"), "{e}");
    assert!(e.to_string().contains("`x`"), "{e}");
    let short = format!("{header}\n{row}\n0.001,1e0\n");
    let e = parse_trace_csv(&short, path).expect_err("short row");
    assert!(e.to_string().starts_with("broken.csv:3:"), "{e}");
    let e = parse_trace_csv("t,q0,q1\n0,1,2\n", path).expect_err("missing columns");
    assert!(e.to_string().starts_with("broken.csv:1:"), "{e}");
    let e = parse_trace_csv("", path).expect_err("empty");
    assert!(e.to_string().contains("broken.csv"), "{e}");
    let e = parse_trace_csv(&format!("{header}\n"), path).expect_err("no rows");
    assert!(e.to_string().contains("broken.csv"), "{e}");
    let e = read_trace_csv(Path::new("/nonexistent/run.csv")).expect_err("missing file");
    assert!(e.to_string().contains("/nonexistent/run.csv"), "{e}");
}

/// A histogram of known values (ns): 1..=1000 us, plus a 5 ms outlier.
fn histogram(name: &'static str, scale: u64) -> Latency {
    let mut l = Latency::new(name);
    for i in 1..=1000u64 {
        l.record(i * 1000 * scale);
    }
    l.record(5_000_000 * scale);
    l
}

#[test]
fn hgrm_written_by_latency_parses_back() {
    let dir = folder("hgrm");
    let path = dir.join("round_trip.hgrm");
    let latency = histogram("round trip", 1);
    latency.write_hgrm(&path).expect("hgrm written");
    let h = Hgrm::load(&path).expect("hgrm parses");
    let summary = latency.summary();
    assert_eq!(h.total_count, Some(1001));
    assert_eq!(h.points.last().map(|p| p.total_count), Some(1001));
    assert_eq!(h.points.last().map(|p| p.percentile), Some(1.0));
    let max = h.max.expect("footer read");
    assert!(
        (max - summary.max_us).abs() <= 1e-3 * summary.max_us,
        "{max} vs {}",
        summary.max_us
    );
    // The median row: the first at or past p = 0.5 has the histogram's p50.
    let median = h
        .points
        .iter()
        .find(|p| p.percentile >= 0.5)
        .expect("a median row");
    assert!(
        (median.value - summary.p50_us).abs() <= 0.01 * summary.p50_us,
        "{median:?}"
    );
    assert!(h
        .points
        .windows(2)
        .all(|w| w[0].percentile <= w[1].percentile));
    assert_eq!(
        h.label,
        format!(
            "{}/round_trip",
            dir.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        )
    );
    let labelled = Hgrm::load_labelled(&format!("spin={}", path.display())).expect("label=path");
    assert_eq!(labelled.label, "spin");
    assert_eq!(labelled.points, h.points);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn broken_hgrm_is_refused_naming_the_file_and_line() {
    let dir = folder("hgrm-broken");
    let good = dir.join("good.hgrm");
    histogram("x", 1).write_hgrm(&good).expect("hgrm written");
    let text = std::fs::read_to_string(&good).expect("readable");
    let lines: Vec<&str> = text.lines().collect();
    // Line 5 is a data row (header, blank line, rows...): garble it.
    let mut garbled = lines.clone();
    garbled[4] = "     12.000 notanumber 3 1.00";
    let bad = dir.join("bad.hgrm");
    std::fs::write(&bad, garbled.join("\n")).expect("writable");
    let e = Hgrm::load(&bad).expect_err("garbled row");
    let message = e.to_string();
    assert!(
        message.contains(&format!("{}:5:", bad.display())),
        "{message}"
    );
    assert!(message.contains("notanumber"), "{message}");
    // Rows out of order.
    let mut swapped = lines.clone();
    swapped.swap(4, 8);
    std::fs::write(&bad, swapped.join("\n")).expect("writable");
    assert!(Hgrm::load(&bad)
        .expect_err("decreasing")
        .to_string()
        .contains("bad.hgrm:"));
    // Not a histogram at all.
    std::fs::write(&bad, "hello world\n").expect("writable");
    let e = Hgrm::load(&bad).expect_err("not an hgrm").to_string();
    assert!(e.contains("bad.hgrm:1:"), "{e}");
    std::fs::write(&bad, "").expect("writable");
    assert!(Hgrm::load(&bad)
        .expect_err("empty")
        .to_string()
        .contains("bad.hgrm"));
    std::fs::write(&bad, [0xff, 0xfe, 0x00]).expect("writable");
    assert!(Hgrm::load(&bad)
        .expect_err("binary")
        .to_string()
        .contains("bad.hgrm"));
    let missing = dir.join("missing.hgrm");
    assert!(Hgrm::load(&missing)
        .expect_err("missing")
        .to_string()
        .contains("missing.hgrm"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn latency_overlay_has_a_line_and_a_legend_entry_per_run() {
    let dir = folder("latency");
    let (a, b) = (dir.join("a.hgrm"), dir.join("b.hgrm"));
    histogram("a", 1).write_hgrm(&a).expect("written");
    histogram("b", 20).write_hgrm(&b).expect("written");
    let mut runs = vec![
        Hgrm::load(&a).expect("parses"),
        Hgrm::load(&b).expect("parses"),
    ];
    runs[0].label = "spin".to_string();
    runs[1].label = "event".to_string();
    let written = write_latency(&runs, "spin vs event", &dir.join("latency")).expect("written");
    assert_eq!(png_size(&written.png), (960, 600));
    let texts = svg_texts(&written.svg);
    assert!(texts.iter().any(|t| t == "spin vs event"), "{texts:?}");
    assert!(
        texts.iter().any(|t| t.starts_with("spin  (n = 1001")),
        "{texts:?}"
    );
    assert!(
        texts.iter().any(|t| t.starts_with("event  (n = 1001")),
        "{texts:?}"
    );
    // The x axis is labelled in percentiles.
    for tick in ["90%", "99%", "99.9%"] {
        assert!(texts.iter().any(|t| t == tick), "no `{tick}` in {texts:?}");
    }
    // Values span 1 us .. 100 ms: a log latency axis.
    assert!(
        texts
            .iter()
            .any(|t| t.contains("(log)") && t.contains("latency")),
        "{texts:?}"
    );
    assert!(polylines(&written.svg) >= 2);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sweep_cells_agree_with_single_runs() {
    let dir = folder("sweep");
    // The relative 2-step case: A at the canonical gains, diverging at
    // K_P = 100, K_D = 20 (SPEC §3).
    let base = document(&["controller.method=two-step-mlm"]);
    let x: Axis = "controller.kp=4:100:2".parse().expect("axis");
    let y: Axis = "controller.kd=4:20:2".parse().expect("axis");
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let s = sweep(&base, &x, &y, &|done, total| {
        assert!(done >= 1 && done <= total && total == 4);
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .expect("sweep runs");
    assert_eq!(calls.into_inner(), 4);
    assert_eq!(s.cells.len(), 4);
    let at = |kp: f64, kd: f64| {
        s.cells
            .iter()
            .find(|c| c.x == kp && c.y == kd)
            .unwrap_or_else(|| panic!("no cell {kp}, {kd}"))
    };
    assert_eq!(at(4.0, 4.0).letter, Letter::A);
    assert_eq!(at(100.0, 20.0).letter, Letter::B);
    for c in &s.cells {
        let mut d = base.clone();
        d.set("controller.kp", &c.x.to_string()).expect("valid");
        d.set("controller.kd", &c.y.to_string()).expect("valid");
        let r = ctc::run(d.scenario());
        assert_eq!(
            (c.letter, c.ending, c.steps),
            (r.letter, r.ending, r.steps),
            "{c:?}"
        );
    }

    let csv = dir.join("sweep.csv");
    s.write_csv(&csv).expect("CSV written");
    let text = std::fs::read_to_string(&csv).expect("readable");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 5, "{text}");
    assert!(
        lines[0].starts_with("controller.kp,controller.kd,letter,"),
        "{}",
        lines[0]
    );
    for c in &s.cells {
        let prefix = format!("{},{},{},", c.x, c.y, c.letter);
        assert!(
            lines.iter().any(|l| l.starts_with(&prefix)),
            "no `{prefix}` in {text}"
        );
    }

    let written = s
        .write_picture(&dir.join("sweep"))
        .expect("heat map written");
    assert_eq!(png_size(&written.png), (890, 600));
    let svg = std::fs::read_to_string(&written.svg).expect("SVG written");
    // One filled rectangle per cell in the letter's colour (A green, B diverged red).
    assert!(svg.contains("fill=\"#2CA02C\""), "no A cell");
    assert!(svg.contains("fill=\"#D73027\""), "no diverged B cell");
    let texts = svg_texts(&written.svg);
    let a_cells = format!("A: {} cells", s.counts()[0]);
    for label in [
        "controller.kp",
        "controller.kd",
        "2 × 2 cells",
        a_cells.as_str(),
    ] {
        assert!(
            texts.iter().any(|t| t == label),
            "no `{label}` in {texts:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sweep_refuses_a_bad_field_naming_it() {
    let base = document(&[]);
    let x: Axis = "controller.kpp=1:2:2".parse().expect("axis syntax is fine");
    let y: Axis = "controller.kd=1:2:2".parse().expect("axis");
    let e = sweep(&base, &x, &y, &|_, _| {}).expect_err("unknown field");
    assert!(e.to_string().contains("controller.kpp"), "{e}");
    let same: Axis = "controller.kd=1:3:2".parse().expect("axis");
    assert!(sweep(&base, &y, &same, &|_, _| {}).is_err());
}

fn ctc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ctc"))
}

#[test]
fn ctc_plot_and_sweep_write_their_files() {
    let dir = folder("cli");
    let stem = dir.join("fig2");
    let out = ctc()
        .args(["plot", "--fig2", "--out"])
        .arg(&stem)
        .output()
        .expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains(": A") && stdout.contains(": B"), "{stdout}");
    assert_eq!(png_size(&dir.join("fig2.png")), (1280, 960));

    let stem = dir.join("gains");
    let out = ctc()
        .args([
            "sweep",
            "--set",
            "controller.method=two-step-mlm",
            "--x",
            "controller.kp=2:50:3:log",
            "--y",
            "controller.kd=2:8:2",
            "--horizon",
            "5",
            "--out",
        ])
        .arg(&stem)
        .output()
        .expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}{stderr}");
    assert!(stderr.contains("6/6 cells"), "progress: {stderr}");
    assert!(
        stdout.contains("horizon 5 s") && stdout.contains("6 cells in"),
        "{stdout}"
    );
    let csv = std::fs::read_to_string(dir.join("gains.csv")).expect("CSV written");
    assert_eq!(csv.lines().count(), 7, "{csv}");
    // The horizon was shortened: a completed cell ran 5 s at h = 1 ms.
    let completed: Vec<&str> = csv.lines().filter(|l| l.contains(",completed,")).collect();
    assert!(!completed.is_empty(), "{csv}");
    assert!(
        completed
            .iter()
            .all(|l| l.split(',').nth(7) == Some("5000")),
        "{csv}"
    );
    assert!(png_size(&dir.join("gains.png")).0 > 0);

    let bad = dir.join("bad.hgrm");
    std::fs::write(&bad, "  1.0 0.5 2 2.00\n  oops\n").expect("writable");
    let out = ctc()
        .args(["plot", "--hgrm"])
        .arg(&bad)
        .arg("--out")
        .arg(dir.join("latency"))
        .output()
        .expect("ctc runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!("{}:2:", bad.display())),
        "{stderr}"
    );

    let out = ctc()
        .args(["sweep", "--x", "controller.kp=1:2", "--out"])
        .arg(dir.join("never"))
        .output()
        .expect("ctc runs");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("controller.kp=1:2"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn deadline_timeline_plots_with_its_misses_and_refuses_a_broken_file() {
    use ctc::timeline_plot::{write_timeline, Timeline};
    use ctc_shared::deadline::DeadlineRecord;
    let dir = folder("timeline");
    let h = 1_000_000;
    let mut record = DeadlineRecord::new(h);
    record.keep_timeline(2000);
    for seq in 0..2000u64 {
        let tick = 5_000_000_000 + seq * h;
        let woke = tick
            + if seq == 700 {
                900_000
            } else {
                2_000 + seq % 7 * 1000
            };
        let answered = (!(1000..1012).contains(&seq) && seq != 700).then_some(woke + 10_000);
        record.period(
            seq,
            seq as f64 * 1e-3,
            tick,
            woke,
            woke + 500,
            woke + 1_500,
            tick + 800_000,
            answered,
            false,
        );
    }
    let csv = dir.join("run.csv");
    record.write_timeline_csv(&csv).expect("written");
    let timeline = Timeline::load(&csv).expect("parses");
    assert_eq!(timeline.points.len(), 2000);
    assert_eq!((timeline.misses(), timeline.stalls()), (13, 1));
    let written = write_timeline(&timeline, Some(800.0), &dir.join("run")).expect("drawn");
    assert_eq!(png_size(&written.png), (1100, 560));
    let texts = svg_texts(&written.svg).join("\n");
    for expected in [
        "2000 periods, 13 missed (1 machine stalls)",
        "plant tick lateness",
        "round trip",
        "deadline (800 µs after the tick)",
        "machine stall",
    ] {
        assert!(texts.contains(expected), "`{expected}` not in\n{texts}");
    }
    assert_eq!(timeline.controller_stalls(), None);
    // Marked by `ctc run`: four of the twelve controller misses were its stalls.
    let mut points = record.timeline().to_vec();
    for p in &mut points {
        p.controller_stall = Some(p.missed && (1000..1004).contains(&p.seq));
    }
    let marked = dir.join("marked.csv");
    ctc_shared::deadline::write_timeline_csv(&points, &marked).expect("written");
    let timeline = Timeline::load(&marked).expect("parses");
    assert_eq!(timeline.controller_stalls(), Some(4));
    let written = write_timeline(&timeline, Some(800.0), &dir.join("marked")).expect("drawn");
    let texts = svg_texts(&written.svg).join("\n");
    for expected in [
        "2000 periods, 13 missed (1 machine stalls, 4 controller stalls)",
        "missed deadline (loop alone)",
        "controller stall (held off its CPU)",
    ] {
        assert!(texts.contains(expected), "`{expected}` not in\n{texts}");
    }
    let broken = dir.join("broken.csv");
    std::fs::write(&broken, "seq,t\n1,2\n").expect("temp dir is writable");
    let e = Timeline::load(&broken).unwrap_err().to_string();
    assert!(e.contains("broken.csv") && e.contains("header"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
