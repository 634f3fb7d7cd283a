//! The `controller` binary on its own: bad input and a missing peer end it
//! with a message and an exit code, never a panic or a hang.

use std::process::Command;

const CANONICAL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/canonical.toml");

fn controller() -> Command {
    Command::new(env!("CARGO_BIN_EXE_controller"))
}

#[test]
fn bad_scenario_names_file_field_and_value() {
    let text = std::fs::read_to_string(CANONICAL).expect("canonical scenario");
    let bad = text.replace("method = \"backward-euler\"", "method = \"forward-euler\"");
    let path = std::env::temp_dir().join(format!("controller-cli-bad-{}.toml", std::process::id()));
    std::fs::write(&path, bad).expect("temp dir is writable");
    let out = controller().arg(&path).output().expect("controller runs");
    let _ = std::fs::remove_file(&path);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("controller.method") && stderr.contains("forward-euler"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn no_plant_ends_after_the_connect_timeout() {
    let loop_name = format!("controller-cli-alone-{}", std::process::id());
    let out = controller()
        .args([
            CANONICAL,
            "--loop-name",
            &loop_name,
            "--connect-timeout",
            "0.3",
        ])
        .output()
        .expect("controller runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{stderr}");
    assert!(stderr.contains("no plant connected"), "{stderr}");
}
