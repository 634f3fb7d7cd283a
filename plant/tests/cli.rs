//! The `plant` binary on its own: bad input and a missing peer end it with
//! a message and an exit code, never a panic or a hang.

use std::process::Command;
use std::time::{Duration, Instant};

const CANONICAL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/canonical.toml");

fn plant() -> Command {
    Command::new(env!("CARGO_BIN_EXE_plant"))
}

#[test]
fn bad_scenario_names_file_field_and_value() {
    let text = std::fs::read_to_string(CANONICAL).expect("canonical scenario");
    let bad = text.replace("m2 = 1.0", "m2 = -1.0");
    let path = std::env::temp_dir().join(format!("plant-cli-bad-{}.toml", std::process::id()));
    std::fs::write(&path, bad).expect("temp dir is writable");
    let out = plant().arg(&path).output().expect("plant runs");
    let _ = std::fs::remove_file(&path);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("model.m2") && stderr.contains("-1"),
        "{stderr}"
    );
    assert!(stderr.contains("plant-cli-bad"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn missing_file_is_an_error_not_a_panic() {
    let out = plant()
        .arg("/nonexistent/scenario.toml")
        .output()
        .expect("plant runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("/nonexistent/scenario.toml"), "{stderr}");
}

#[test]
fn no_controller_ends_after_the_connect_timeout() {
    let started = Instant::now();
    let loop_name = format!("plant-cli-alone-{}", std::process::id());
    let out = plant()
        .args([
            CANONICAL,
            "--loop-name",
            &loop_name,
            "--connect-timeout",
            "0.3",
        ])
        .output()
        .expect("plant runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{stderr}");
    assert!(stderr.contains("no controller connected"), "{stderr}");
    assert!(started.elapsed() < Duration::from_secs(10));
}
