//! MCAP recordings (`--mcap`) read back against the CSV of the same run,
//! and replayed offline (`ctc replay`): a realtime run through the real
//! processes, and a lockstep run against the in-process reference.

use std::path::Path;
use std::process::Command;

use ctc::replay::replay;
use ctc::LaunchBuilder;
use ctc_shared::periods::{Applied, Arrival};
use ctc_shared::scenario::LoopMode;
use ctc_shared::trace::{Row, Trace};
use ctc_tests::{binaries, ctc_binary, document, unique, TempFile};

/// One process pair at a time (see processes.rs).
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// Every value of every row equal to the bit (NaN equal to NaN).
fn assert_same_rows(got: &Trace, want: &Trace, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: row count");
    for (i, (a, b)) in got.rows().zip(want.rows()).enumerate() {
        let values = |r: &Row| -> Vec<f64> {
            let mut v = vec![r.t, r.sigma, r.residual, r.condition, r.iterations as f64];
            v.extend(r.q.iter().chain(r.qd.iter()).chain(r.u.iter()));
            v
        };
        let (va, vb) = (values(&a), values(&b));
        assert_eq!(va.len(), vb.len(), "{what}: row {i} sizes");
        assert!(
            va.iter().zip(&vb).all(|(x, y)| same(*x, *y)),
            "{what}: row {i} differs:\n  {va:?}\n  {vb:?}"
        );
    }
}

#[test]
fn a_realtime_recording_equals_its_csv_and_replays_bit_for_bit() {
    let _serial = serial();
    let csv = TempFile::new("rec-realtime", "csv");
    let mcap = TempFile::new("rec-realtime", "mcap");
    let run = LaunchBuilder::new(
        binaries(),
        document("canonical.toml", &["timing.horizon=2.0"]),
    )
    .loop_name(unique("rec-realtime"))
    .mode(LoopMode::Realtime)
    .csv(&csv.0)
    .mcap(&mcap.0)
    .run()
    .unwrap_or_else(|e| panic!("{e}"));
    let recording = ctc_record::read(&mcap.0).unwrap_or_else(|e| panic!("{e}"));
    let from_csv = ctc::plot::read_trace_csv(&csv.0).expect("the plant's CSV reads");
    // The state channel is the CSV, row for row and bit for bit.
    assert_eq!(recording.states.len(), from_csv.len());
    assert_same_rows(&recording.trace(), &from_csv, "MCAP vs CSV");
    // One applied record and one latency record per period, one deadline
    // event per miss, as the plant's report counts them.
    let periods = run.plant.steps as usize;
    assert_eq!(recording.applied.len(), periods);
    assert_eq!(recording.latencies.len(), periods);
    assert!(recording
        .latencies
        .iter()
        .all(|p| p.tick_lateness_ns.is_some()));
    assert_eq!(
        recording.deadline_events.len() as u64,
        run.plant.deadline_misses,
        "{:?}",
        run.plant.deadlines
    );
    let timely = recording
        .applied
        .iter()
        .filter(|a| a.source == Applied::Command)
        .count();
    assert_eq!(
        timely as u64,
        run.plant.steps - run.plant.safe_applied,
        "every period applied the controller's command or a safe one"
    );
    let late = recording
        .commands
        .iter()
        .filter(|c| c.arrival == Arrival::Late)
        .count() as u64;
    assert_eq!(late, run.plant.late_commands);
    assert_eq!(recording.meta("mode"), Some("realtime"));
    assert_eq!(recording.meta("recorder"), Some("plant"));

    // Replay: a fresh controller answers the recorded states as the process did.
    let check = replay(&mcap.0, &[]).unwrap_or_else(|e| panic!("{e}"));
    print!("{check}");
    assert!(check.reproduces(), "{check}");
    // How many answers are compared depends on how many periods the machine
    // let the controller answer in time (90 % on a quiet one, 82 % seen on a
    // loaded CI machine); what must hold on any machine is `reproduces()`:
    // every compared answer identical, or explained by a gap before it.
    assert!(check.identical() > 0, "{check}");
    // The same through the CLI: exit 0 and the count.
    let out = Command::new(ctc_binary())
        .arg("replay")
        .arg(&mcap.0)
        .output()
        .expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("identical bit for bit, 0 differ"),
        "{stdout}"
    );

    // Another gain on the same states: the answers differ, CSV and picture of both.
    let stem = TempFile::new("rec-replay-kp", "d");
    std::fs::create_dir_all(&stem.0).expect("temp dir");
    let out = Command::new(ctc_binary())
        .arg("replay")
        .arg(&mcap.0)
        .args(["--set", "controller.kp=25", "--out"])
        .arg(stem.0.join("kp25"))
        .output()
        .expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(stem.0.join("kp25.csv")).expect("the replay CSV");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("seq,t,sigma,recorded_status,recorded_u0,replayed_status,replayed_u0,replayed_iterations,replayed_condition")
    );
    assert_eq!(lines.count(), periods, "one line per published state");
    for picture in ["kp25.png", "kp25.svg"] {
        assert!(stem.0.join(picture).is_file(), "{picture}: {stdout}");
    }
    let other = replay(&mcap.0, &["controller.kp=25".to_string()]).expect("replays");
    let differ = other.compared.iter().filter(|c| !c.identical()).count();
    assert!(differ > other.compared.len() / 2, "{other}");
}

#[test]
fn a_lockstep_recording_equals_the_in_process_one() {
    let _serial = serial();
    let doc = document("crane.toml", &["timing.horizon=2.0", "loop.mode=lockstep"]);
    let processes = TempFile::new("rec-lockstep", "mcap");
    let run = LaunchBuilder::new(binaries(), doc.clone())
        .loop_name(unique("rec-lockstep"))
        .mcap(&processes.0)
        .run()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(run.plant.steps, 2000, "{}", run.plant.ending);
    // `ctc simulate --mcap` of the same document, through the CLI.
    let scenario_file = TempFile::new("rec-lockstep-scenario", "toml");
    doc.write(&scenario_file.0).expect("temp dir");
    let in_process = TempFile::new("rec-in-process", "mcap");
    let out = Command::new(ctc_binary())
        .arg("simulate")
        .arg(&scenario_file.0)
        .arg("--mcap")
        .arg(&in_process.0)
        .output()
        .expect("ctc runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let a = ctc_record::read(&processes.0).unwrap_or_else(|e| panic!("{e}"));
    let b = ctc_record::read(&in_process.0).unwrap_or_else(|e| panic!("{e}"));
    assert_same_rows(&a.trace(), &b.trace(), "processes vs in-process");
    assert_eq!(a.commands.len(), b.commands.len());
    assert_eq!(a.commands.len(), 2000);
    for (x, y) in a.commands.iter().zip(&b.commands) {
        let (x, y) = (&x.command, &y.command);
        assert_eq!(
            (x.seq, x.status, x.l, x.iterations),
            (y.seq, y.status, y.l, y.iterations)
        );
        assert!(x.u.iter().zip(&y.u).all(|(p, q)| same(*p, *q)));
        assert!(same(x.residual, y.residual) && same(x.condition, y.condition));
    }
    // Lockstep has no tick, the in-process run no round trip; both time the step.
    assert!(a
        .latencies
        .iter()
        .all(|p| p.tick_lateness_ns.is_none() && p.round_trip_ns.is_some()));
    assert!(b
        .latencies
        .iter()
        .all(|p| p.round_trip_ns.is_none() && p.compute_ns.is_some()));
    assert!(a.deadline_events.is_empty());
    for file in [&processes.0, &in_process.0] {
        let check = replay(file, &[]).unwrap_or_else(|e| panic!("{e}"));
        assert!(check.reproduces(), "{check}");
        assert_eq!((check.identical(), check.unanswered), (2000, 0), "{check}");
    }
    // `ctc plot --mcap` draws it as it draws the CSV.
    let stem = TempFile::new("rec-plot", "d");
    let out = Command::new(ctc_binary())
        .args(["plot", "--mcap"])
        .arg(&processes.0)
        .arg("--out")
        .arg(&stem.0)
        .output()
        .expect("ctc runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let png = ctc::picture::with_suffix(&stem.0, "png");
    assert!(png.is_file());
    let _ = std::fs::remove_file(&png);
    let _ = std::fs::remove_file(ctc::picture::with_suffix(&stem.0, "svg"));
}

#[test]
fn a_foreign_or_broken_recording_is_refused_by_the_cli() {
    let csv = TempFile::new("rec-foreign", "mcap");
    std::fs::write(&csv.0, "t,q0\n0,1\n").expect("temp dir");
    for args in [vec!["replay"], vec!["plot", "--mcap"]] {
        let out = Command::new(ctc_binary())
            .args(&args)
            .arg(&csv.0)
            .output()
            .expect("ctc runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains(&*csv.0.to_string_lossy())
                && stderr.contains("not a readable MCAP file"),
            "{args:?}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    let missing = Path::new("/nonexistent/run.mcap");
    let out = Command::new(ctc_binary())
        .arg("replay")
        .arg(missing)
        .output()
        .expect("ctc runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/run.mcap"));
}
