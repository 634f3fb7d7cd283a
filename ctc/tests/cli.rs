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
