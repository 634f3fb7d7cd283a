use super::*;

use ctc_shared::periods::{Applied, Arrival, Period, Received};
use ctc_shared::sample::CommandSample;
use ctc_shared::scenario::SafeCommand;
use ctc_shared::trace::Row;
use ctc_shared::Coordinates;

const CANONICAL: &str = include_str!("../../scenarios/canonical.toml");

fn temp(tag: &str) -> PathBuf {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    std::env::temp_dir().join(format!("ctc-record-{tag}-{}-{k}.mcap", std::process::id()))
}

/// A small run by hand: three rows, two periods, an in-time, a late and a
/// stale command (of an unknown status), a missed deadline, non-finite numbers.
fn sample_run() -> (Scenario, Trace, PeriodLog) {
    let scenario = Scenario::from_toml(CANONICAL, "canonical.toml").expect("canonical loads");
    let (n, l) = (scenario.sizes().n, scenario.sizes().l);
    let mut trace = Trace::with_capacity(3, n, l);
    let mut log = PeriodLog::with_capacity(3);
    for seq in 0..3u64 {
        let t = seq as f64 * 1e-3;
        let q: Vec<f64> = (0..n).map(|i| 0.1 * i as f64 + t / 3.0).collect();
        let qd: Vec<f64> = (0..n).map(|i| -(i as f64) * 1e-7 - t).collect();
        let u = match seq {
            0 => Inputs::from_slice(&[1.0 / 3.0]).expect("l = 1"),
            1 => Inputs::from_slice(&[-0.0]).expect("l = 1"),
            _ => Inputs::repeat(l, f64::NAN),
        };
        trace.push(&Row {
            t,
            q: Coordinates::from_slice(&q).expect("n fits"),
            qd: Coordinates::from_slice(&qd).expect("n fits"),
            sigma: 0.05 - t,
            u,
            iterations: if seq == 0 { 3 } else { 0 },
            residual: if seq == 0 { 1.5e-13 } else { f64::NAN },
            condition: if seq == 0 { 42.0 } else { f64::NAN },
        });
        if seq == 2 {
            break;
        }
        log.period(Period {
            seq,
            t,
            tick_lateness_ns: Some(1234 + seq),
            round_trip_ns: (seq == 0).then_some(9876),
            compute_ns: (seq == 0).then_some(555),
            deadline_missed: seq == 1,
            machine_stall: false,
            applied: if seq == 0 {
                Applied::Command
            } else {
                Applied::LatePolicy(SafeCommand::HoldLast)
            },
        });
    }
    let mut command = CommandSample::EMPTY;
    command.l = 1;
    command.u[0] = 1.0 / 3.0;
    command.iterations = 3;
    command.residual = 1.5e-13;
    command.condition = 42.0;
    command.rank = 4;
    command.compute_ns = 555;
    log.command(Received {
        period: 0,
        t: 0.0,
        arrival: Arrival::InTime,
        command,
    });
    let mut late = CommandSample::EMPTY;
    late.status = CommandStatus::Singular as u32;
    late.condition = f64::INFINITY;
    late.residual = f64::NAN;
    log.command(Received {
        period: 1,
        t: 1e-3,
        arrival: Arrival::Late,
        command: late,
    });
    // A status no controller sends (a peer's garbage): recorded as received.
    let mut garbage = CommandSample::EMPTY;
    garbage.status = 1000;
    garbage.seq = u64::MAX;
    log.command(Received {
        period: 1,
        t: 1e-3,
        arrival: Arrival::Stale,
        command: garbage,
    });
    (scenario, trace, log)
}

fn same_bits(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

#[test]
fn a_recording_reads_back_as_written() {
    let (scenario, trace, log) = sample_run();
    let path = temp("round-trip");
    let info = RunInfo {
        recorder: "test",
        mode: "realtime",
        scenario_text: CANONICAL,
    };
    let written = write(&path, &scenario, &info, &trace, &log).expect("written");
    assert_eq!(
        written,
        Written {
            states: 3,
            commands: 3,
            applied: 2,
            latencies: 2,
            deadline_events: 1
        }
    );
    let back = read(&path).expect("reads back");
    let _ = std::fs::remove_file(&path);
    assert_eq!(back.scenario_text, CANONICAL);
    assert_eq!(back.meta("method"), Some("backward-euler"));
    assert_eq!(back.meta("recorder"), Some("test"));
    let rows: Vec<Row> = back.trace().rows().collect();
    assert_eq!(rows.len(), 3);
    for (a, b) in rows.iter().zip(trace.rows()) {
        assert!(same_bits(a.t, b.t) && same_bits(a.sigma, b.sigma));
        for (x, y) in
            a.q.iter()
                .chain(a.qd.iter())
                .chain(a.u.iter())
                .zip(b.q.iter().chain(b.qd.iter()).chain(b.u.iter()))
        {
            assert!(same_bits(*x, *y), "{x} vs {y}");
        }
        assert_eq!(a.iterations, b.iterations);
        assert!(same_bits(a.residual, b.residual) && same_bits(a.condition, b.condition));
    }
    // -0.0 keeps its sign.
    assert_eq!(rows[1].u[0].to_bits(), (-0.0f64).to_bits());
    assert_eq!(back.commands.len(), 3);
    assert_eq!(
        (
            back.commands[2].command.status,
            back.commands[2].command.seq
        ),
        (1000, u64::MAX)
    );
    assert_eq!(back.commands[1].arrival, Arrival::Late);
    assert_eq!(back.commands[1].command.condition, f64::INFINITY);
    assert_eq!(back.commands[0].command.rank, 4);
    assert_eq!(back.latencies[0].round_trip_ns, Some(9876));
    assert_eq!(back.latencies[1].round_trip_ns, None);
    assert_eq!(back.deadline_events.len(), 1);
    assert_eq!(
        back.deadline_events[0].applied,
        Applied::LatePolicy(SafeCommand::HoldLast)
    );
}

fn error_of(bytes: &[u8]) -> String {
    let path = PathBuf::from("broken.mcap");
    match parse(&path, bytes) {
        Ok(_) => panic!("{} bytes were accepted", bytes.len()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn broken_and_foreign_files_are_refused_by_name() {
    let (scenario, trace, log) = sample_run();
    let path = temp("broken");
    let info = RunInfo {
        recorder: "test",
        mode: "realtime",
        scenario_text: CANONICAL,
    };
    write(&path, &scenario, &info, &trace, &log).expect("written");
    let good = std::fs::read(&path).expect("readable");
    let _ = std::fs::remove_file(&path);

    // Not MCAP at all: a CSV under another name, an empty file.
    let e = error_of(b"t,q0,q1\n0,1,2\n");
    assert!(
        e.contains("broken.mcap") && e.contains("not a readable MCAP file"),
        "{e}"
    );
    assert!(error_of(b"").contains("broken.mcap"));
    // Truncated anywhere: never a panic, always the file's name.
    for cut in [
        8,
        9,
        40,
        good.len() / 3,
        good.len() / 2,
        good.len() - 9,
        good.len() - 1,
    ] {
        let e = error_of(&good[..cut]);
        assert!(e.contains("broken.mcap"), "cut at {cut}: {e}");
    }
    // A flipped byte inside a message is caught by its chunk's CRC.
    let mut flipped = good.clone();
    // (A message, not the schema: messages are compact JSON.)
    let at = good
        .windows(9)
        .position(|w| &w[..8] == b"\"sigma\":" && w[8] != b' ')
        .expect("a state message");
    flipped[at + 1] = b'X';
    let e = error_of(&flipped);
    assert!(
        e.contains("broken.mcap: damaged from byte") && e.contains("fails its CRC"),
        "{e}"
    );

    // A valid MCAP file from somewhere else.
    let mut foreign = mcap::Writer::new(std::io::Cursor::new(Vec::new())).expect("writer");
    let schema = foreign
        .add_schema("Pose", "jsonschema", b"{}")
        .expect("schema");
    let channel = foreign
        .add_channel(schema, "/pose", "json", &BTreeMap::new())
        .expect("channel");
    foreign
        .write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: 1,
                log_time: 1,
                publish_time: 1,
            },
            b"{\"x\": 1}",
        )
        .expect("message");
    foreign.finish().expect("finished");
    let bytes = foreign.into_inner().into_inner();
    let e = error_of(&bytes);
    assert!(
        e.contains("not a ctc recording") && e.contains("/pose"),
        "{e}"
    );
}

#[test]
fn an_altered_scenario_or_message_is_named() {
    let (scenario, trace, log) = sample_run();
    let path = temp("altered");
    let info = RunInfo {
        recorder: "test",
        mode: "realtime",
        scenario_text: CANONICAL,
    };
    write(&path, &scenario, &info, &trace, &log).expect("written");
    let good = std::fs::read(&path).expect("readable");
    let _ = std::fs::remove_file(&path);
    // Same length, other text: the attachment's CRC or the hash catches it.
    let mut altered = good.clone();
    let at = good
        .windows(4)
        .position(|w| w == b"kp =")
        .expect("the scenario's kp");
    altered[at + 5] = b'9';
    let e = error_of(&altered);
    assert!(e.contains("broken.mcap"), "{e}");
}
