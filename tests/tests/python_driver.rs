//! The Python plant driver (`examples/python/plant_driver.py`, the official
//! iceoryx2 Python package and numpy) against the real Rust controller: its
//! samples have the Rust layout and type names, it closes the canonical loop
//! in lockstep with the Rust plant's sigma(t), and malformed samples from it
//! are refused at connection or answered with `rejected-input`, never a crash
//! of the Rust side.
//!
//! Needs Python with `iceoryx2==0.10.0` and `numpy`: `./test.sh` makes a
//! virtual environment with them (`ctc_tests::python()` finds it); without
//! them these tests fail and say so.

use std::mem::{align_of, offset_of, size_of};
use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use ctc_shared::classify::{classify, Ending, TAIL_FRACTION};
use ctc_shared::sample::{CommandSample, StateSample};
use ctc_shared::scenario::Letter;
use ctc_shared::transport::{sample_type_detail, LoopIdentity};
use ctc_tests::{binaries, document, finish_within, python, unique, TempFile};
use iceoryx2::prelude::*;

/// One loop at a time: the lockstep runs want the machine's two cores.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn driver() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../examples/python/plant_driver.py")
}

/// `python plant_driver.py ...`, after checking that the packages are there.
fn python_driver() -> Command {
    let python = python();
    let check = Command::new(&python)
        .args(["-c", "import iceoryx2, numpy"])
        .output()
        .unwrap_or_else(|e| panic!("{} does not run ({e}): run ./test.sh", python.display()));
    assert!(
        check.status.success(),
        "{} lacks iceoryx2 or numpy: run ./test.sh, which installs them into target/venv\n{}",
        python.display(),
        String::from_utf8_lossy(&check.stderr)
    );
    let mut command = Command::new(&python);
    command.arg(driver());
    command
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Waits until the loop's state service exists (its first process is up).
fn wait_for_service(loop_name: &str) {
    set_log_level(LogLevel::Error);
    let name = ServiceName::new(&format!("ctc/{loop_name}/state")).expect("service name");
    let end = Instant::now() + Duration::from_secs(20);
    while !ipc::Service::does_exist(
        &name,
        iceoryx2::config::Config::global_config(),
        MessagingPattern::PublishSubscribe,
    )
    .expect("iceoryx2 service lookup")
    {
        assert!(Instant::now() < end, "loop `{loop_name}` never appeared");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A loop of the Python driver and the Rust controller on one scenario file.
struct PythonLoop {
    name: String,
    file: TempFile,
    csv: TempFile,
    report: TempFile,
}

impl PythonLoop {
    fn new(tag: &str, assignments: &[&str]) -> (Self, ctc::ScenarioDocument) {
        let doc = document("canonical.toml", assignments);
        let file = TempFile::new(tag, "toml");
        doc.write(&file.0).expect("temp dir is writable");
        let lp = PythonLoop {
            name: unique(tag),
            file,
            csv: TempFile::new(tag, "csv"),
            report: TempFile::new(tag, "report.toml"),
        };
        (lp, doc)
    }

    fn driver(&self, extra: &[&str]) -> Child {
        python_driver()
            .arg(&self.file.0)
            .args(["--loop-name", &self.name])
            .arg("--csv")
            .arg(&self.csv.0)
            .arg("--report")
            .arg(&self.report.0)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the Python driver starts")
    }

    fn controller(&self, extra: &[&str]) -> Child {
        Command::new(binaries().controller)
            .arg(&self.file.0)
            .args(["--loop-name", &self.name])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("controller starts")
    }

    /// Runs the driver and the controller to the end; both must succeed.
    fn run(&self, driver_args: &[&str], limit: Duration) -> (Output, Output) {
        let driver = self.driver(driver_args);
        let controller = self.controller(&[]);
        let controller = finish_within(controller, limit, "controller");
        let driver = finish_within(driver, limit, "Python driver");
        assert!(
            driver.status.success(),
            "Python driver: {:?}\n{}\n{}",
            driver.status,
            text(&driver.stdout),
            text(&driver.stderr)
        );
        assert!(
            controller.status.success(),
            "controller: {:?}\n{}",
            controller.status,
            text(&controller.stderr)
        );
        (driver, controller)
    }

    fn report(&self) -> toml::Table {
        let text = std::fs::read_to_string(&self.report.0).expect("the driver wrote its report");
        text.parse().expect("the driver's report is TOML")
    }
}

fn integer(table: &toml::Table, key: &str) -> i64 {
    table
        .get(key)
        .and_then(|v| v.as_integer())
        .unwrap_or_else(|| panic!("no integer `{key}` in {table:?}"))
}

/// The columns and rows of a trajectory CSV (the Rust plant's columns).
fn read_csv(path: &std::path::Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines
        .next()
        .expect("a header")
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|line| {
            line.split(',')
                .map(|v| {
                    v.parse::<f64>()
                        .unwrap_or_else(|e| panic!("`{v}` in `{line}`: {e}"))
                })
                .collect()
        })
        .collect();
    (header, rows)
}

#[test]
fn python_samples_have_the_rust_layout_and_type_names() {
    let out = python_driver()
        .arg("--layout")
        .output()
        .expect("the driver runs");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let layout: toml::Table = text(&out.stdout).parse().expect("the layout is TOML");
    let state_fields = [
        ("seq", offset_of!(StateSample, seq)),
        ("t", offset_of!(StateSample, t)),
        ("sent_ns", offset_of!(StateSample, sent_ns)),
        ("n", offset_of!(StateSample, n)),
        ("status", offset_of!(StateSample, status)),
        ("m", offset_of!(StateSample, m)),
        ("l", offset_of!(StateSample, l)),
        ("q", offset_of!(StateSample, q)),
        ("qd", offset_of!(StateSample, qd)),
    ];
    let command_fields = [
        ("seq", offset_of!(CommandSample, seq)),
        ("compute_ns", offset_of!(CommandSample, compute_ns)),
        ("l", offset_of!(CommandSample, l)),
        ("status", offset_of!(CommandSample, status)),
        ("iterations", offset_of!(CommandSample, iterations)),
        ("rank", offset_of!(CommandSample, rank)),
        ("residual", offset_of!(CommandSample, residual)),
        ("condition", offset_of!(CommandSample, condition)),
        ("u", offset_of!(CommandSample, u)),
    ];
    // What the Rust side registers with iceoryx2 (the services compare these).
    let state = sample_type_detail::<StateSample>();
    let command = sample_type_detail::<CommandSample>();
    let cases = [
        (
            "StateSample",
            state.type_name().to_string(),
            size_of::<StateSample>(),
            align_of::<StateSample>(),
            &state_fields[..],
        ),
        (
            "CommandSample",
            command.type_name().to_string(),
            size_of::<CommandSample>(),
            align_of::<CommandSample>(),
            &command_fields[..],
        ),
    ];
    assert_eq!(state.type_name().to_string(), "ctc::StateSample.v2");
    assert_eq!(command.type_name().to_string(), "ctc::CommandSample.v2");
    assert_eq!((state.size(), state.alignment()), (552, 8));
    for (name, type_name, size, alignment, fields) in cases {
        let python = layout[name]
            .as_table()
            .unwrap_or_else(|| panic!("no [{name}] in the Python layout"));
        assert_eq!(
            python["type_name"].as_str(),
            Some(type_name.as_str()),
            "{name}"
        );
        assert_eq!(integer(python, "size"), size as i64, "{name}: size");
        assert_eq!(integer(python, "alignment"), alignment as i64, "{name}");
        let offsets = python["offsets"].as_table().expect("offsets");
        // The same fields in the same order at the same offsets.
        let python_fields: Vec<(&str, i64)> = offsets
            .iter()
            .map(|(k, v)| (k.as_str(), v.as_integer().expect("an offset")))
            .collect();
        let mut python_sorted = python_fields.clone();
        python_sorted.sort_by_key(|(_, offset)| *offset);
        let rust: Vec<(&str, i64)> = fields.iter().map(|(k, o)| (*k, *o as i64)).collect();
        assert_eq!(python_sorted, rust, "{name}: fields and offsets");
    }
}

#[test]
fn python_driver_announces_the_rust_plants_loop_identity() {
    // The canonical cell, and one whose h, coordinates and plant-side
    // parameters print differently (1.3 vs 1, 0.002, a 1e-7 damper).
    let cases: [&[&str]; 2] = [
        &[],
        &[
            "model.coordinates=absolute",
            "task.kind=general",
            "timing.h=0.002",
            "model.d=0.0000001",
            "plant.model.m3=1.3",
            "plant.model.k=250.5",
        ],
    ];
    for assignments in cases {
        let doc = document("canonical.toml", assignments);
        let file = TempFile::new("python-identity", "toml");
        doc.write(&file.0).expect("temp dir is writable");
        let out = python_driver()
            .arg(&file.0)
            .arg("--identity")
            .output()
            .expect("the driver runs");
        assert!(out.status.success(), "{}", text(&out.stderr));
        let python: toml::Table = text(&out.stdout).parse().expect("the identity is TOML");
        let rust = LoopIdentity::of_plant(doc.scenario());
        let mut want: Vec<(String, String)> = rust
            .entries
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect();
        let parameters: Vec<String> = rust
            .parameters
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        want.push(("model-parameters".into(), parameters.join(";")));
        want.push(("model-hash".into(), rust.parameter_hash.clone()));
        let mut got: Vec<(String, String)> = python
            .iter()
            .map(|(k, v)| (k.clone(), v.as_str().expect("a string").to_string()))
            .collect();
        got.sort();
        want.sort();
        assert_eq!(got, want, "{assignments:?}");
    }
}

#[test]
fn python_driver_closes_the_canonical_loop_in_lockstep_with_the_rust_plants_sigma() {
    let _serial = serial();
    // The canonical cell (relative, non-collocated 1, backward Euler) for its
    // whole 15 s horizon, in lockstep.
    let (lp, doc) = PythonLoop::new("python-lockstep", &["loop.mode=lockstep"]);
    let scenario = doc.scenario();
    let steps = scenario.steps();
    let (driver, controller) = lp.run(&[], Duration::from_secs(300));
    let stdout = text(&controller.stdout);
    assert!(
        stdout.contains(&format!(
            "{steps} cycles, 0 rejected inputs, 0 out-of-sequence states, 0 failed steps"
        )),
        "{stdout}"
    );
    let report = lp.report();
    assert_eq!(
        report["letter"].as_str(),
        Some("A"),
        "{}",
        text(&driver.stdout)
    );
    assert_eq!(integer(&report, "steps"), steps as i64);
    for counter in [
        "out_of_sequence_commands",
        "rejected_commands",
        "failed_commands",
        "safe_applied",
    ] {
        assert_eq!(integer(&report, counter), 0, "{counter}");
    }

    // The states agree less tightly than sigma: the Rust plant advances a
    // linear model by its affine period map (plant/src/period_map.rs, equal
    // to its RK4 sub-steps to rounding), the driver by the sub-steps, and
    // the closed loop carries those rounding differences along: measured
    // 1.2e-9 at t = 12.8 s, with sigma still within 3e-14.
    const STATE_TOLERANCE: f64 = 1e-8;
    // The Rust plant's trajectory of the same scenario (the in-process
    // runner, which the Rust processes reproduce bit for bit in lockstep).
    let reference = ctc::run(scenario);
    assert_eq!(reference.letter, Letter::A);
    let reference_csv = TempFile::new("python-lockstep-reference", "csv");
    reference
        .trace
        .write_csv(&reference_csv.0)
        .expect("temp dir is writable");
    let (header, rows) = read_csv(&lp.csv.0);
    let (want_header, want) = read_csv(&reference_csv.0);
    assert_eq!(header, want_header, "the Rust plant's CSV columns");
    assert_eq!(rows.len(), steps + 1);
    assert_eq!(rows.len(), want.len());
    let column = |name: &str| header.iter().position(|c| c == name).expect(name);
    let (t, sigma) = (column("t"), column("sigma"));
    let servo = scenario.servo();
    let n = scenario.sizes().n;
    let mut worst = [0.0_f64; 3];
    let mut tail_max = 0.0_f64;
    for (i, (got, want)) in rows.iter().zip(&want).enumerate() {
        assert!((got[t] - want[t]).abs() < 1e-12, "row {i}: t");
        // sigma as the driver wrote it, and from its q through the Rust servo.
        let own = servo.error(&got[1..1 + n], got[t]);
        let d_sigma = (got[sigma] - want[sigma]).abs();
        let d_own = (own - want[sigma]).abs();
        let d_state = (1..1 + 2 * n)
            .map(|j| (got[j] - want[j]).abs())
            .fold(0.0, f64::max);
        assert!(
            d_sigma <= 1e-9 && d_own <= 1e-9 && d_state <= STATE_TOLERANCE,
            "row {i} (t = {}): sigma {} vs {} (from q {own}), state off by {d_state:e}",
            got[t],
            got[sigma],
            want[sigma]
        );
        worst = [
            worst[0].max(d_sigma),
            worst[1].max(d_own),
            worst[2].max(d_state),
        ];
        if got[t] >= scenario.horizon * (1.0 - TAIL_FRACTION) - 1e-12 {
            tail_max = tail_max.max(own.abs());
        }
    }
    // The letter of the Python run as the Rust side judges it.
    assert_eq!(classify(Ending::Completed, tail_max), Letter::A);
    eprintln!(
        "python driver vs Rust plant over {} rows: |d sigma| <= {:e}, from q {:e}, |d state| <= {:e}",
        rows.len(),
        worst[0],
        worst[1],
        worst[2]
    );
}

#[test]
fn python_driver_nan_in_q_is_counted_and_answered_with_rejected_input() {
    let _serial = serial();
    let (lp, _) = PythonLoop::new("python-nan", &["loop.mode=lockstep", "timing.horizon=2.0"]);
    // States 50, 150, ..., 1950 carry NaN in q[1].
    let (driver, controller) = lp.run(
        &["--fault", "nan-q", "--fault-every", "100"],
        Duration::from_secs(120),
    );
    let stdout = text(&controller.stdout);
    assert!(
        stdout
            .contains("2000 cycles, 20 rejected inputs, 0 out-of-sequence states, 0 failed steps"),
        "{stdout}"
    );
    let report = lp.report();
    assert_eq!(integer(&report, "faults_injected"), 20);
    assert_eq!(
        integer(&report, "fault_answers_rejected"),
        20,
        "each NaN state was answered with rejected-input, l = 0 and no force\n{}",
        text(&driver.stdout)
    );
    assert_eq!(integer(&report, "fault_answers_unexpected"), 0);
    assert_eq!(integer(&report, "fault_answers_missing"), 0);
    assert_eq!(integer(&report, "safe_applied"), 20);
    assert_eq!(integer(&report, "steps"), 2000);
}

#[test]
fn python_driver_wrong_sequence_is_counted_and_answered_with_rejected_input() {
    let _serial = serial();
    let (lp, _) = PythonLoop::new(
        "python-sequence",
        &["loop.mode=lockstep", "timing.horizon=2.0"],
    );
    // States 50, 150, ... carry the sequence number of the state before them.
    let (driver, controller) = lp.run(
        &["--fault", "wrong-sequence", "--fault-every", "100"],
        Duration::from_secs(120),
    );
    let stdout = text(&controller.stdout);
    assert!(
        stdout
            .contains("2000 cycles, 0 rejected inputs, 20 out-of-sequence states, 0 failed steps"),
        "{stdout}"
    );
    let report = lp.report();
    assert_eq!(integer(&report, "faults_injected"), 20);
    assert_eq!(
        integer(&report, "fault_answers_rejected"),
        20,
        "{}",
        text(&driver.stdout)
    );
    assert_eq!(integer(&report, "fault_answers_unexpected"), 0);
    assert_eq!(integer(&report, "fault_answers_missing"), 0);
    assert_eq!(integer(&report, "steps"), 2000);
    // The controller went on serving the states after each one.
    assert_eq!(integer(&report, "out_of_sequence_commands"), 0);
}

#[test]
fn python_driver_with_another_sample_type_is_refused_at_connection() {
    let _serial = serial();
    let cases = [
        ("wrong-size", "`ctc::StateSample.v2` (536 bytes"),
        ("wrong-type-name", "`ctc::StateSample.v1` (552 bytes"),
    ];
    for (fault, there) in cases {
        // The driver first: it creates the state service with its own type;
        // the Rust controller is refused naming both types.
        let (lp, _) = PythonLoop::new(&format!("python-{fault}"), &["loop.mode=lockstep"]);
        let driver = lp.driver(&["--fault", fault, "--connect-timeout", "20"]);
        wait_for_service(&lp.name);
        let controller = lp.controller(&["--connect-timeout", "2"]);
        let controller = finish_within(controller, Duration::from_secs(20), "controller");
        let stderr = text(&controller.stderr);
        assert_eq!(controller.status.code(), Some(3), "{fault}: {stderr}");
        assert!(stderr.contains("carries another sample type"), "{stderr}");
        assert!(stderr.contains(there), "{fault}: {stderr}");
        assert!(
            stderr.contains("`ctc::StateSample.v2` (552 bytes, alignment 8"),
            "{fault}: {stderr}"
        );
        // SIGTERM: the driver stops waiting for a controller.
        let status = Command::new("kill")
            .args(["-TERM", &driver.id().to_string()])
            .status()
            .expect("kill runs");
        assert!(status.success());
        let driver = finish_within(driver, Duration::from_secs(20), "Python driver");
        assert_eq!(driver.status.code(), Some(4), "{}", text(&driver.stderr));

        // The controller first: the driver is refused, and the controller
        // waits for a plant as with none at all.
        let (lp, _) = PythonLoop::new(&format!("python-{fault}-late"), &["loop.mode=lockstep"]);
        let controller = lp.controller(&["--connect-timeout", "3"]);
        wait_for_service(&lp.name);
        let driver = lp.driver(&["--fault", fault]);
        let driver = finish_within(driver, Duration::from_secs(20), "Python driver");
        let stderr = text(&driver.stderr);
        assert_eq!(driver.status.code(), Some(3), "{fault}: {stderr}");
        assert!(stderr.contains("carries another sample type"), "{stderr}");
        let controller = finish_within(controller, Duration::from_secs(20), "controller");
        let stderr = text(&controller.stderr);
        assert_eq!(controller.status.code(), Some(4), "{fault}: {stderr}");
        assert!(stderr.contains("no plant connected"), "{stderr}");
    }
}
