//! An installed `ctc`: the three binaries alone in a folder, as `cargo
//! install --path ctc` (and `--path plant`, `--path controller`) leaves
//! them, run from another folder. The binaries are copied from this build
//! rather than installed here: `cargo install` from inside `cargo test`
//! would wait on the build folder's lock this test run holds, or rebuild
//! the workspace in a folder of its own; the installed layout is the same
//! (cargo install copies these executables into `ROOT/bin`).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use ctc_tests::{binaries, ctc_binary, unique, TempFile};

/// `ROOT/bin` with the three binaries, and an unrelated working folder.
fn installed() -> (TempFile, PathBuf, PathBuf) {
    let root = TempFile::new("installed", "d");
    let bin = root.0.join("bin");
    let work = root.0.join("work");
    for dir in [&bin, &work] {
        std::fs::create_dir_all(dir).expect("temp dir");
    }
    let b = binaries();
    for from in [ctc_binary(), b.plant, b.controller] {
        let to = bin.join(from.file_name().expect("a binary's name"));
        std::fs::copy(&from, &to).expect("copy a binary");
    }
    (root, bin, work)
}

fn run(bin: &Path, work: &Path, args: &[&str]) -> Output {
    Command::new(bin.join("ctc"))
        .args(args)
        .current_dir(work)
        // Nothing may point back into the build: no bin folder override,
        // no cargo variables.
        .env_remove("CTC_BIN_DIR")
        .env_remove("CARGO_MANIFEST_DIR")
        .env_remove("CARGO_TARGET_DIR")
        .output()
        .expect("the installed ctc starts")
}

fn text(out: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn an_installed_ctc_runs_shipped_scenarios_by_name_from_any_folder() {
    let (_root, bin, work) = installed();
    let out = run(&bin, &work, &["scenarios"]);
    assert!(out.status.success(), "{}", text(&out));
    let listed = String::from_utf8_lossy(&out.stdout);
    for name in ["canonical", "crane", "nchain"] {
        assert!(listed.contains(name), "{listed}");
    }

    // By name, through the two installed processes (found beside ctc).
    let out = run(
        &bin,
        &work,
        &[
            "run",
            "crane",
            "--mode",
            "lockstep",
            "--set",
            "timing.horizon=0.5",
            "--loop-name",
            &unique("installed-crane"),
            "--mcap",
            "crane.mcap",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("500 steps"), "{}", text(&out));
    // The relative path is the working folder's.
    assert!(work.join("crane.mcap").is_file());
    let out = run(&bin, &work, &["replay", "crane.mcap"]);
    assert!(out.status.success(), "{}", text(&out));

    // No scenario: the canonical one, built in.
    let out = run(&bin, &work, &["simulate", "--set", "timing.horizon=0.2"]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("canonical"), "{}", text(&out));
    // The tables without a tables file.
    let out = run(&bin, &work, &["check", "--tables"]);
    assert!(out.status.success(), "{}", text(&out));

    // A path still works, and wins over a shipped name.
    std::fs::write(
        work.join("crane"),
        include_str!("../../scenarios/crane.toml")
            .replace("name = \"crane\"", "name = \"my-crane\""),
    )
    .expect("temp dir");
    let out = run(
        &bin,
        &work,
        &["simulate", "crane", "--set", "timing.horizon=0.2"],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("my-crane"), "{}", text(&out));

    // An unknown name: exit 2, the name and the shipped list.
    let out = run(&bin, &work, &["run", "cranes"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let said = text(&out);
    assert!(
        said.contains("`cranes`") && said.contains("canonical, crane, nchain"),
        "{said}"
    );
}

#[test]
fn an_installed_ctc_without_its_processes_says_how_to_install_them() {
    let (_root, bin, work) = installed();
    std::fs::remove_file(bin.join("controller")).expect("remove");
    let out = run(
        &bin,
        &work,
        &["run", "crane", "--set", "timing.horizon=0.2"],
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        text(&out).contains("cargo install --path controller"),
        "{}",
        text(&out)
    );
}
