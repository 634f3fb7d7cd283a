//! The `ctc` launcher end to end: it starts the real `plant` and
//! `controller` binaries (built next to it by cargo).

use std::process::Command;

fn ctc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ctc"))
}

#[test]
fn table_through_the_processes_gives_the_papers_24_letters() {
    let out = ctc().arg("table").output().expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("two processes, lockstep"), "{stdout}");
    assert!(
        stdout.contains("24 of 24 cells match the paper"),
        "{stdout}"
    );
}

#[test]
fn run_prints_one_summary() {
    let out = ctc()
        .args(["run", "--mode", "lockstep", "--set", "timing.horizon=2.0"])
        .output()
        .expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    for expected in [
        "classification",
        "2000 steps",
        "final |sigma|",
        "plant round trip",
        "controller compute",
    ] {
        assert!(
            stdout.contains(expected),
            "missing `{expected}` in\n{stdout}"
        );
    }
}

#[test]
fn a_realtime_run_keeps_its_reports_and_a_timeline_with_controller_stalls_marked() {
    let dir = std::env::temp_dir().join(format!("ctc-run-reports-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // Neither folder exists yet: `ctc run` makes them.
    let timeline = dir.join("timeline.csv");
    let reports = dir.join("reports");
    let out = ctc()
        .args(["run", "--mode", "realtime", "--set", "timing.horizon=0.5"])
        .arg("--reference")
        .arg("--timeline")
        .arg(&timeline)
        .arg("--reports")
        .arg(&reports)
        .output()
        .expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("(controller stalls marked)"),
        "{stdout}\n{stderr}"
    );
    let text = std::fs::read_to_string(&timeline).expect("the timeline is written");
    let points = ctc_shared::deadline::parse_timeline_csv(&text).expect("it parses");
    assert!(text.starts_with(ctc_shared::deadline::TIMELINE_HEADER_MARKED));
    assert_eq!(points.len(), 500, "one line per period");
    assert!(points.iter().all(|p| p.controller_stall.is_some()));
    for report in ["plant.toml", "controller.toml"] {
        let text = std::fs::read_to_string(reports.join(report)).expect("the report is written");
        assert!(text.contains("[waiting"), "{report}: {text}");
    }
    // The timeline's misses are the plant report's, period by period, and
    // its controller stalls are the ones the summary counts (marked point by
    // point from the reports, counted from the itemised misses).
    let plant: ctc_plant::serve::PlantReport =
        toml::from_str(&std::fs::read_to_string(reports.join("plant.toml")).expect("read"))
            .expect("the plant's report parses");
    let d = plant.deadlines.expect("realtime records deadlines");
    let missed: Vec<u64> = points.iter().filter(|p| p.missed).map(|p| p.seq).collect();
    let itemised: Vec<u64> = d.misses_itemised.iter().map(|m| m.seq).collect();
    assert_eq!(missed, itemised);
    let marked = points
        .iter()
        .filter(|p| p.controller_stall == Some(true))
        .count();
    let counted = stdout
        .split_once(" in periods the controller was off its CPU near the deadline")
        .and_then(|(before, _)| before.rsplit(' ').next())
        .map_or(0, |n| n.parse::<usize>().expect("a count"));
    assert_eq!(marked, counted, "{stdout}");
    // The reference loop ran for as many periods as the run, and its
    // misses are beside the run's.
    let reference = stdout
        .split_once("reference loop (same rate, waits, cores and priority, right after the run): ")
        .map(|(_, rest)| rest.split_whitespace().collect::<Vec<_>>())
        .unwrap_or_else(|| panic!("no reference line: {stdout}"));
    assert_eq!(&reference[1..3], ["missed", "of"], "{stdout}");
    assert_eq!(
        reference[3].parse::<u64>().ok(),
        Some(d.periods),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("this run's {} misses are", d.misses)),
        "{stdout}"
    );
    // A folder that cannot be made is refused before the run, by name.
    let out = ctc()
        .args(["run", "--mode", "realtime", "--set", "timing.horizon=0.1"])
        .args(["--timeline", "/dev/null/below-a-file/timeline.csv"])
        .output()
        .expect("ctc runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("/dev/null/below-a-file")
            && stderr.contains("cannot create the folder for the plant's deadline timeline"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("plant failed"),
        "refused before the run: {stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_assignment_names_the_field() {
    let out = ctc()
        .args(["run", "--set", "controller.kd=-3"])
        .output()
        .expect("ctc runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("controller.kd") && stderr.contains("-3"),
        "{stderr}"
    );
}

#[test]
fn doctor_reports_findings_and_a_measured_floor() {
    let out = ctc()
        .args(["doctor", "--cores", "0", "--seconds", "0.2"])
        .output()
        .expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for topic in [
        "kernel:",
        "RT throttling:",
        "CPU frequency governor:",
        "isolated cores:",
        "SMT siblings:",
        "memlock limit:",
        "rtprio limit:",
        "timer slack:",
        "clocksource:",
        "core 0",
        "p99.9",
        "stalls of a thread spinning on each core",
        "stalls over 20 us in",
        "CPU clock ran on through",
        // One core: nothing to wake across.
        "event wake-ups",
        "not measured: needs two cores",
    ] {
        assert!(stdout.contains(topic), "`{topic}` missing:\n{stdout}");
    }
    // Every warning says what to change.
    let lines: Vec<&str> = stdout.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        if line.starts_with("[WARN]") {
            assert!(
                lines
                    .get(i + 1)
                    .is_some_and(|next| next.trim_start().starts_with("->")),
                "a warning without advice: {line}"
            );
        }
    }
    // With a rate: the reference loop, every one of its periods counted.
    let out = ctc()
        .args([
            "doctor",
            "--cores",
            "0",
            "--seconds",
            "0.2",
            "--rate",
            "1000",
        ])
        .output()
        .expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(
        stdout.contains("reference loop at 1000 Hz") && stdout.contains(" missed of 200 "),
        "{stdout}"
    );
    let out = ctc()
        .args(["doctor", "--seconds", "0.1", "--rate", "0"])
        .output()
        .expect("ctc runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rate 0"));
    // A core that does not exist: nothing measured, exit code 1.
    let out = ctc()
        .args([
            "doctor",
            "--cores",
            "4096",
            "--seconds",
            "0.1",
            "--rate",
            "1000",
        ])
        .output()
        .expect("ctc runs");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stdout).contains("not measured"));
}

#[test]
fn ctc_run_says_what_it_took_from_the_machine_and_what_was_declined() {
    let out = ctc()
        .args([
            "run",
            "--set",
            "timing.horizon=0.3",
            "--no-rt",
            "--no-pin",
            "--no-latency-hold",
        ])
        .output()
        .expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    let machine = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("machine:"))
        .unwrap_or_else(|| panic!("no machine line in\n{stdout}"));
    for declined in ["(--no-pin)", "(--no-rt)", "(--no-latency-hold)"] {
        assert!(machine.contains(declined), "{machine}");
    }
    // Declined, the processes are not pinned and not under SCHED_FIFO.
    assert!(
        stdout.contains("does not apply: not running under SCHED_FIFO"),
        "{stdout}"
    );
    let out = ctc()
        .args([
            "run",
            "--set",
            "timing.horizon=0.3",
            "--cores",
            "1,0",
            "--no-rt",
        ])
        .output()
        .expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(
        stdout.contains("plant on core 1, controller on core 0 (--cores)"),
        "{stdout}"
    );
}
