//! The MuJoCo plant (`python -m ctc_plant.mujoco`, python/ctc_plant) against
//! the Rust controller: the same letters as with the Rust plant and the
//! same trajectory to rounding (RK4 with the same step on the same
//! equations), a heavier payload through `[plant.model]`, a plant of
//! another robot refused at connection, a realtime run at 1 kHz, and a
//! killed MuJoCo plant. Needs `mujoco`, `iceoryx2` and `numpy` in the
//! tests' Python (./test.sh installs them): without them these tests fail.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ctc::{LaunchBuilder, LoopRun, PlantKind, ScenarioDocument};
use ctc_tests::{binaries, csv_column, ctc_binary, finish_within, python, unique, TempFile};

/// The two plants agree to rounding: measured 1.1e-16 (acrobot), 2.1e-15
/// (3D crane) and 4.4e-15 (the Panda with its fingers locked, an elastic
/// wrist and the TCP height as an output) in sigma over 10 s; a wrong damper, spring, gravity,
/// inertia or input mapping moves sigma by 1e-6 or more within a second.
const AGREEMENT: f64 = 1e-12;

fn machine(name: &str, assignments: &[&str]) -> ScenarioDocument {
    let mut doc = ScenarioDocument::load(
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../scenarios/machines/{name}.toml")),
    )
    .expect("shipped machine loads");
    for a in assignments {
        doc.assign(a).expect("test assignment is valid");
    }
    doc
}

fn launch(doc: &ScenarioDocument, plant: PlantKind, csv: &Path) -> LoopRun {
    std::env::set_var("CTC_PYTHON", python());
    LaunchBuilder::new(binaries(), doc.clone())
        .loop_name(unique("mujoco"))
        .plant(plant)
        .csv(csv)
        .run()
        .unwrap_or_else(|e| panic!("{plant:?} plant: {e}"))
}

/// The 3D crane's URDF with the payload 1.3 times as heavy (2.6 kg for 2.0).
fn heavy_crane() -> TempFile {
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/urdf/gantry_crane.urdf");
    let text = std::fs::read_to_string(&urdf).expect("the crane's URDF");
    let payload = "<mass value=\"2.0\"/>";
    assert_eq!(
        text.matches(payload).count(),
        1,
        "the payload's mass is written once"
    );
    let heavy = TempFile::new("heavy-crane", "urdf");
    std::fs::write(&heavy.0, text.replace(payload, "<mass value=\"2.6\"/>")).expect("temp dir");
    heavy
}

fn largest_difference(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "the two runs have as many rows");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Runs `doc` on both plants; returns (Rust run, MuJoCo run, largest sigma and q0 differences).
fn both_plants(doc: &ScenarioDocument) -> (LoopRun, LoopRun, f64, f64) {
    let (rust_csv, mujoco_csv) = (TempFile::new("rust", "csv"), TempFile::new("mujoco", "csv"));
    let rust = launch(doc, PlantKind::Rust, &rust_csv.0);
    let mujoco = launch(doc, PlantKind::Mujoco, &mujoco_csv.0);
    let sigma = largest_difference(
        &csv_column(&rust_csv.0, "sigma"),
        &csv_column(&mujoco_csv.0, "sigma"),
    );
    let q = largest_difference(
        &csv_column(&rust_csv.0, "q0"),
        &csv_column(&mujoco_csv.0, "q0"),
    );
    (rust, mujoco, sigma, q)
}

#[test]
fn the_mujoco_plant_gives_the_rust_plants_letter_and_trajectory_in_lockstep() {
    for name in ["acrobot-urdf", "gantry-crane-3d", "panda-elastic-wrist-tcp"] {
        let (rust, mujoco, sigma, q) = both_plants(&machine(name, &[]));
        assert_eq!(rust.plant.letter, "A", "{name}: {}", rust.plant.ending);
        assert_eq!(
            mujoco.plant.letter, rust.plant.letter,
            "{name}: {}",
            mujoco.plant.ending
        );
        assert_eq!(mujoco.plant.steps, rust.plant.steps, "{name}");
        assert!(sigma <= AGREEMENT, "{name}: sigma differs by {sigma:e}");
        assert!(q <= AGREEMENT, "{name}: q0 differs by {q:e}");
        assert_eq!(mujoco.controller.failed_steps, 0, "{name}");
    }
}

#[test]
fn a_heavier_payload_reaches_the_mujoco_plant_through_plant_model() {
    let heavy = heavy_crane();
    let doc = machine(
        "gantry-crane-3d",
        &[&format!("plant.model.urdf={}", heavy.0.display())],
    );
    let (rust, mujoco, sigma, q) = both_plants(&doc);
    assert_eq!(
        mujoco.plant.letter, rust.plant.letter,
        "{}",
        mujoco.plant.ending
    );
    assert!(sigma <= AGREEMENT, "sigma differs by {sigma:e}");
    assert!(q <= AGREEMENT, "q0 differs by {q:e}");
    // The mismatch is real: the nominal plant's trajectory is another one.
    let nominal_csv = TempFile::new("nominal", "csv");
    launch(
        &machine("gantry-crane-3d", &[]),
        PlantKind::Mujoco,
        &nominal_csv.0,
    );
    let heavy_csv = TempFile::new("heavy", "csv");
    launch(&doc, PlantKind::Mujoco, &heavy_csv.0);
    let moved = largest_difference(
        &csv_column(&nominal_csv.0, "sigma"),
        &csv_column(&heavy_csv.0, "sigma"),
    );
    assert!(moved > 1e-6, "a 1.3x payload moved sigma by only {moved:e}");
}

/// The description of `plant_doc`'s plant, written to a file.
fn description(doc: &ScenarioDocument) -> TempFile {
    let scenario = TempFile::new("described", "toml");
    doc.write(&scenario.0).expect("temp dir is writable");
    let out = Command::new(ctc_binary())
        .arg("plant-description")
        .arg(&scenario.0)
        .output()
        .expect("ctc runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let file = TempFile::new("description", "toml");
    std::fs::write(&file.0, &out.stdout).expect("temp dir is writable");
    file
}

fn mujoco_plant(description: &Path, loop_name: &str, extra: &[&str]) -> Command {
    let mut command = Command::new(python());
    command
        .env(
            "PYTHONPATH",
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../python"),
        )
        .args(["-m", "ctc_plant.mujoco", "--description"])
        .arg(description)
        .args(["--loop-name", loop_name])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    command
}

fn controller(doc: &ScenarioDocument, file: &TempFile, loop_name: &str, extra: &[&str]) -> Command {
    doc.write(&file.0).expect("temp dir is writable");
    let mut command = Command::new(binaries().controller);
    command
        .arg(&file.0)
        .args(["--loop-name", loop_name])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    command
}

/// A MuJoCo plant of `described` waiting for a controller (5 s), then a
/// controller of `doc` on the same loop; the controller's output and the
/// plant still running.
fn controller_beside(
    described: &TempFile,
    doc: &ScenarioDocument,
    tag: &str,
) -> (std::process::Output, std::process::Child) {
    let loop_name = unique(tag);
    let plant = mujoco_plant(&described.0, &loop_name, &["--connect-timeout", "5"])
        .spawn()
        .expect("python starts");
    std::thread::sleep(Duration::from_millis(1500));
    let file = TempFile::new(tag, "toml");
    let out = controller(doc, &file, &loop_name, &["--connect-timeout", "5"])
        .output()
        .expect("controller runs");
    (out, plant)
}

#[test]
fn a_mujoco_plant_of_another_robot_is_refused_with_what_differs() {
    let crane = description(&machine("gantry-crane-3d", &[]));
    let (out, plant) = controller_beside(&crane, &machine("acrobot-urdf", &[]), "mujoco-other");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("different scenario"), "{stderr}");
    assert!(
        stderr.contains("sizes is n=4,m=0,l=2 there, n=2,m=0,l=1 here"),
        "{stderr}"
    );
    let plant = finish_within(plant, Duration::from_secs(20), "the MuJoCo plant");
    assert_eq!(plant.status.code(), Some(4), "no controller came");

    // The same crane with a heavier payload: the same structure, other
    // parameters, refused unless the controller accepts a mismatch.
    let heavy = heavy_crane();
    let heavy_crane = description(&machine(
        "gantry-crane-3d",
        &[&format!("model.urdf={}", heavy.0.display())],
    ));
    let (out, plant) = controller_beside(
        &heavy_crane,
        &machine("gantry-crane-3d", &[]),
        "mujoco-heavy",
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    // The payload's mass is past the first 256 bytes of the listed
    // parameters: the hash tells them apart.
    assert!(
        stderr.contains("other parameters") && stderr.contains("model-hash"),
        "{stderr}"
    );
    let _ = finish_within(plant, Duration::from_secs(20), "the MuJoCo plant");
}

#[test]
fn realtime_three_seconds_at_1_khz_against_mujoco_ends_a_with_every_period_recorded() {
    let doc = machine(
        "gantry-crane-3d",
        &["timing.horizon=3.0", "loop.mode=realtime"],
    );
    let csv = TempFile::new("mujoco-realtime", "csv");
    let run = launch(&doc, PlantKind::Mujoco, &csv.0);
    let p = &run.plant;
    assert_eq!(p.mode, "realtime");
    assert_eq!(p.letter, "A", "{} ({} misses)", p.ending, p.deadline_misses);
    assert_eq!(p.steps, 3000);
    // Every period either got its command in time (a round trip) or missed.
    assert_eq!(p.round_trip.count + p.deadline_misses, 3000, "{p:?}");
    assert_eq!(csv_column(&csv.0, "t").len(), 3001);
    let wake = p
        .tick_wake_up
        .as_ref()
        .expect("the ticks' wake-ups are recorded");
    assert_eq!(wake.count, 3001);
}

#[test]
fn a_killed_mujoco_plant_makes_the_controller_exit_as_a_killed_rust_plant_does() {
    let doc = machine(
        "gantry-crane-3d",
        &["timing.horizon=20.0", "loop.mode=realtime"],
    );
    let described = description(&doc);
    let loop_name = unique("mujoco-killed");
    let mut plant = mujoco_plant(&described.0, &loop_name, &[])
        .spawn()
        .expect("python starts");
    let file = TempFile::new("killed", "toml");
    let controller = controller(&doc, &file, &loop_name, &["--state-timeout", "0.5"])
        .spawn()
        .expect("controller starts");
    std::thread::sleep(Duration::from_millis(2500));
    plant.kill().expect("SIGKILL the MuJoCo plant");
    let _ = plant.wait();
    let killed = Instant::now();
    let out = finish_within(controller, Duration::from_secs(5), "controller");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(killed.elapsed() < Duration::from_secs(3));
    assert_eq!(out.status.code(), Some(5), "{stderr}");
    assert!(stderr.contains("the plant is gone"), "{stderr}");
}

#[test]
fn python_ctc_plant_unit_tests_pass() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new(python())
        .current_dir(&root)
        .env("PYTHONPATH", root.join("python"))
        .env("CTC", ctc_binary())
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "python/tests",
        ])
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "pytest python/tests failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_mujoco_plant_run_recorded_as_mcap_replays_bit_for_bit() {
    let doc = machine("acrobot-urdf", &["timing.horizon=3.0"]);
    let mcap = TempFile::new("mujoco-recording", "mcap");
    std::env::set_var("CTC_PYTHON", python());
    let run = LaunchBuilder::new(binaries(), doc)
        .loop_name(unique("mujoco-mcap"))
        .plant(PlantKind::Mujoco)
        .mcap(&mcap.0)
        .run()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(run.plant.letter, "A", "{}", run.plant.ending);
    let out = Command::new(ctc_binary())
        .arg("replay")
        .arg(&mcap.0)
        .output()
        .expect("ctc runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("recorded by mujoco plant"), "{stdout}");
    assert!(
        stdout.contains("3000 of 3000 recorded answers identical bit for bit, 0 differ"),
        "{stdout}"
    );
}
