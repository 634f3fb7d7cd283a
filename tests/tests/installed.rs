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
    for name in [
        "canonical",
        "crane",
        "crane-file",
        "nchain",
        "machines/four-bar",
    ] {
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
        said.contains("`cranes`") && said.contains("canonical, crane, crane-file, nchain"),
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

/// `name = value` of the first line of `said` that has `key` (`final |sigma| 1.2e-3 m`).
fn number_after(said: &str, key: &str) -> String {
    said.lines()
        .find_map(|l| l.split(key).nth(1))
        .and_then(|rest| rest.split_whitespace().next())
        .unwrap_or_else(|| panic!("no `{key}` in:\n{said}"))
        .trim_end_matches(',')
        .to_string()
}

#[test]
fn an_installed_ctc_runs_model_file_scenarios_and_machines_from_any_folder() {
    let (_root, bin, work) = installed();
    // The working folder has no models/: every model file is the built-in one.
    assert!(!work.join("models").exists());
    let out = run(&bin, &work, &["scenarios"]);
    assert!(out.status.success(), "{}", text(&out));
    let listed = String::from_utf8_lossy(&out.stdout).into_owned();
    for line in [
        "crane-file",
        "file built-in:models/crane.toml",
        "machines/four-bar",
        "file built-in:models/four-bar.toml",
        "task rocker-tip",
        "machines/panda-joint-space",
        "urdf built-in:models/urdf/panda.urdf",
    ] {
        assert!(listed.contains(line), "`{line}` not listed:\n{listed}");
    }

    // A scenario naming a model file, by name, through the two installed
    // processes (which read the model from the run folder ctc writes it
    // into), and in-process: the same model, the same run.
    let out = run(
        &bin,
        &work,
        &[
            "run",
            "crane-file",
            "--mode",
            "lockstep",
            "--set",
            "timing.horizon=6",
            "--loop-name",
            &unique("installed-crane-file"),
            "--mcap",
            "crane-file.mcap",
        ],
    );
    let ran = text(&out);
    assert!(out.status.success(), "{ran}");
    assert!(ran.contains("crane-file on loop"), "{ran}");
    assert!(
        ran.contains("classification A: completed, 6000 steps"),
        "{ran}"
    );
    let out = run(
        &bin,
        &work,
        &["simulate", "crane-file", "--set", "timing.horizon=6"],
    );
    let simulated = text(&out);
    assert!(out.status.success(), "{simulated}");
    assert!(simulated.contains("letter A"), "{simulated}");
    assert_eq!(
        number_after(&ran, "final |sigma| "),
        number_after(&simulated, "final |sigma| "),
        "processes and in-process differ:\n{ran}\n{simulated}"
    );
    // The recording names the model file; the replay finds the built-in one.
    let out = run(&bin, &work, &["replay", "crane-file.mcap"]);
    let replayed = text(&out);
    assert!(out.status.success(), "{replayed}");
    assert!(
        replayed.contains("6000 of 6000 recorded answers identical bit for bit"),
        "{replayed}"
    );

    // A machine by its last part through the processes, and every machine in-process.
    let out = run(
        &bin,
        &work,
        &[
            "run",
            "four-bar",
            "--set",
            "timing.horizon=1",
            "--loop-name",
            &unique("installed-four-bar"),
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("classification A: completed, 1000 steps"),
        "{}",
        text(&out)
    );
    // A URDF robot by name: the processes read the built-in URDF ctc writes
    // into the run folder.
    let out = run(
        &bin,
        &work,
        &[
            "run",
            "panda-joint-space",
            "--mode",
            "lockstep",
            "--loop-name",
            &unique("installed-panda"),
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("classification A: completed, 10000 steps"),
        "{}",
        text(&out)
    );
    let out = run(&bin, &work, &["machines"]);
    let machines = text(&out);
    assert!(out.status.success(), "{machines}");
    let letters = |machine: &str, task: &str| -> Vec<String> {
        machines
            .lines()
            .find(|l| l.starts_with(machine) && l.contains(&format!(" {task} ")))
            .unwrap_or_else(|| panic!("no row {machine} / {task}:\n{machines}"))
            .split_whitespace()
            .rev()
            .take(3)
            .map(str::to_string)
            .collect()
    };
    // BE, 2-step MLM, 1-step MLM (reversed): as tests/model_files.rs pins them.
    assert_eq!(
        letters("elastic four-bar linkage", "rocker-tip"),
        ["C", "B", "A"]
    );
    assert_eq!(
        letters("elastic four-bar linkage", "crank-tip"),
        ["A", "A", "A"]
    );
    assert_eq!(letters("N-mass chain, N = 5", "rod-top"), ["C", "B", "B"]);
    assert_eq!(
        letters("hoisting gantry crane", "cart-and-height"),
        ["A", "A", "A"]
    );

    // check and plot take them too.
    let out = run(&bin, &work, &["check", "machines/flexible-joint-arm"]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("relative degree"), "{}", text(&out));
    let out = run(
        &bin,
        &work,
        &[
            "plot",
            "--model",
            "models/crane.toml",
            "--out",
            "crane-sketch",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("gantry crane: sketch written"),
        "{}",
        text(&out)
    );
    assert!(work.join("crane-sketch.png").is_file());

    // A scenario of the user's naming models/crane.toml, with no such file
    // near it: the built-in one.
    std::fs::write(
        work.join("mine.toml"),
        include_str!("../../scenarios/crane-file.toml")
            .replace("name = \"crane-file\"", "name = \"mine\""),
    )
    .expect("temp dir");
    let out = run(
        &bin,
        &work,
        &["simulate", "mine.toml", "--set", "timing.horizon=6"],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        number_after(&text(&out), "final |sigma| "),
        number_after(&simulated, "final |sigma| ")
    );
    // A file on disk wins over the built-in one, and is named when it is wrong.
    std::fs::create_dir_all(work.join("models")).expect("temp dir");
    std::fs::write(
        work.join("models/crane.toml"),
        "name = \"broken\"\n[[points]]\n",
    )
    .expect("temp dir");
    let out = run(&bin, &work, &["simulate", "crane-file"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        text(&out).contains("work/models/crane.toml"),
        "{}",
        text(&out)
    );
    // An unknown model file: named, with the built-in ones.
    let out = run(&bin, &work, &["plot", "--model", "cranes"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        text(&out).contains("`cranes`") && text(&out).contains("four-bar"),
        "{}",
        text(&out)
    );
}
