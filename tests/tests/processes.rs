//! The two real processes (the built `plant` and `controller` binaries)
//! against the in-process reference runner, in both timing modes.

use std::process::Command;
use std::time::Duration;

use ctc::{LaunchBuilder, LoopRun, ScenarioDocument};
use ctc_shared::scenario::LoopMode;
use ctc_shared::transport::Wait;
use ctc_tests::{binaries, csv_column, document, unique, TempFile};

/// One test at a time: on two cores, spinning lockstep loops beside the
/// realtime ones made those miss so many deadlines that the plant left the
/// model's bounds, and a second controller's 1 s connect timeout ran out.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Runs `doc` through the processes in lockstep and in-process, and checks
/// that the CSV records (states, sigma, u, Newton diagnostics) are identical
/// byte for byte.
fn assert_lockstep_matches_in_process(doc: ScenarioDocument, wait: Wait) -> LoopRun {
    let processes_csv = TempFile::new("lockstep-processes", "csv");
    let reference_csv = TempFile::new("lockstep-reference", "csv");
    let run = LaunchBuilder::new(binaries(), doc.clone())
        .loop_name(unique("lockstep"))
        .mode(LoopMode::Lockstep)
        .controller_wait(wait)
        .plant_wait(wait)
        .csv(&processes_csv.0)
        .run()
        .unwrap_or_else(|e| panic!("{}: {e}", doc.scenario().name));
    let reference = ctc::run(doc.scenario());
    reference
        .trace
        .write_csv(&reference_csv.0)
        .expect("temp dir is writable");
    let got = std::fs::read(&processes_csv.0).expect("the plant wrote its CSV");
    let want = std::fs::read(&reference_csv.0).expect("reference CSV");
    assert!(
        got == want,
        "{}: the two-process trajectory differs from the in-process one",
        doc.scenario().name
    );
    assert_eq!(run.plant.letter, reference.letter.to_string());
    run
}

#[test]
fn lockstep_backward_euler_is_bit_identical_to_in_process() {
    let _serial = serial();
    let run = assert_lockstep_matches_in_process(
        document("canonical.toml", &["timing.horizon=3.0"]),
        Wait::Event,
    );
    assert_eq!(run.plant.steps, 3000);
    assert_eq!(run.controller.cycles, 3000);
}

#[test]
fn lockstep_two_step_mlm_is_bit_identical_to_in_process() {
    let _serial = serial();
    assert_lockstep_matches_in_process(
        document(
            "canonical.toml",
            &["timing.horizon=3.0", "controller.method=two-step-mlm"],
        ),
        Wait::Spin,
    );
}

#[test]
fn lockstep_one_step_mlm_is_bit_identical_to_in_process() {
    let _serial = serial();
    assert_lockstep_matches_in_process(
        document(
            "canonical.toml",
            &[
                "timing.horizon=3.0",
                "controller.method=one-step-mlm",
                "task.kind=collocated",
            ],
        ),
        Wait::Event,
    );
}

#[test]
fn lockstep_singular_one_step_mlm_ends_like_in_process() {
    let _serial = serial();
    // Absolute coordinates, non-collocated: the paper's C. The plant stops
    // on the controller's Singular status exactly where the runner does.
    let run = assert_lockstep_matches_in_process(
        document(
            "canonical.toml",
            &[
                "model.coordinates=absolute",
                "controller.method=one-step-mlm",
            ],
        ),
        Wait::Event,
    );
    assert_eq!(run.plant.letter, "C");
    assert!(
        run.plant.ending.contains("singular"),
        "{}",
        run.plant.ending
    );
}

#[test]
fn lockstep_crane_backward_euler_is_bit_identical_to_in_process() {
    let _serial = serial();
    let run = assert_lockstep_matches_in_process(document("crane.toml", &[]), Wait::Event);
    assert_eq!(run.plant.letter, "A");
}

#[test]
fn lockstep_nchain_of_six_masses_is_bit_identical_to_in_process() {
    // Issue 9: a model of another size (n = 6) through the same binaries.
    // (Backward Euler on this deep chain ends early, in both runners alike:
    // the byte comparison covers however far it gets.)
    let doc = document("nchain.toml", &["timing.horizon=3.0"]);
    assert_eq!(doc.scenario().sizes().n, 6);
    let run = assert_lockstep_matches_in_process(doc, Wait::Event);
    assert!(run.plant.steps > 0, "{:?}", run.plant);
    // And a size that runs to the horizon: N = 4, an A.
    let doc = document("nchain.toml", &["timing.horizon=3.0", "model.masses=4"]);
    assert_eq!(doc.scenario().sizes().n, 4);
    let run = assert_lockstep_matches_in_process(doc, Wait::Event);
    assert_eq!(run.plant.steps, 3000);
    assert_eq!(run.controller.cycles, 3000);
}

#[test]
fn lockstep_with_plant_model_overrides_is_bit_identical_to_in_process() {
    // The plant process integrates the [plant.model] parameters, as the
    // in-process runner does; that they took effect shows against the run
    // without them.
    let assignments = ["timing.horizon=2.0", "loop.mode=lockstep"];
    let plain = document("canonical.toml", &assignments);
    let mut overridden = plain.clone();
    overridden
        .assign("plant.model.m3=1.3")
        .expect("a plant-side override is valid");
    assert!(overridden.scenario().has_plant_overrides());
    assert!(!plain.scenario().has_plant_overrides());
    assert_lockstep_matches_in_process(overridden.clone(), Wait::Event);
    let nominal = ctc::run(plain.scenario());
    let mismatched = ctc::run(overridden.scenario());
    assert_eq!(nominal.trace.len(), mismatched.trace.len());
    assert_ne!(
        nominal.trace.last().map(|r| r.q),
        mismatched.trace.last().map(|r| r.q),
        "the plant-side override changed nothing"
    );
}

#[test]
fn two_loops_side_by_side_do_not_cross_talk() {
    let _serial = serial();
    // Different scenarios on different loops at the same time: each matches
    // its own reference, so no sample crossed over.
    let a = std::thread::spawn(|| {
        assert_lockstep_matches_in_process(
            document("canonical.toml", &["timing.horizon=4.0"]),
            Wait::Event,
        )
    });
    let b = std::thread::spawn(|| {
        assert_lockstep_matches_in_process(
            document(
                "canonical.toml",
                &[
                    "timing.horizon=4.0",
                    "model.coordinates=absolute",
                    "task.kind=general",
                    "controller.method=two-step-mlm",
                ],
            ),
            Wait::Event,
        )
    });
    let a = a.join().expect("loop a");
    let b = b.join().expect("loop b");
    assert_ne!(a.loop_name, b.loop_name);
    assert_eq!(a.plant.steps, 4000);
    assert_eq!(b.plant.steps, 4000);
}

fn hgrm_total_count(path: &std::path::Path) -> u64 {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let line = text
        .lines()
        .find(|l| l.contains("Total count"))
        .unwrap_or_else(|| panic!("{}: no total count", path.display()));
    line.rsplit('=')
        .next()
        .and_then(|n| n.trim().trim_end_matches(']').trim().parse().ok())
        .unwrap_or_else(|| panic!("{}: bad total count line `{line}`", path.display()))
}

#[test]
fn realtime_at_one_khz_completes_and_records_every_cycle() {
    let _serial = serial();
    let hgrm = TempFile::new("realtime-hgrm", "d");
    std::fs::create_dir_all(&hgrm.0).expect("temp dir is writable");
    let doc = document(
        "canonical.toml",
        &["timing.horizon=3.0", "loop.mode=realtime"],
    );
    let csv = TempFile::new("realtime", "csv");
    let run = LaunchBuilder::new(binaries(), doc)
        .loop_name(unique("realtime"))
        .hgrm_dir(&hgrm.0)
        .csv(&csv.0)
        .run()
        .unwrap_or_else(|e| panic!("{e}"));
    let p = &run.plant;
    let c = &run.controller;
    assert_eq!(p.mode, "realtime");
    assert_eq!(
        p.steps, 3000,
        "every period was served (by a command or the safe one)"
    );
    // The trajectory is written from the trace, apart from the counters and
    // the deadline record: one row per period at t = k h and the final
    // state, and a row carries the controller's residual exactly when its
    // command was applied (the final row has none).
    let (times, residuals) = (csv_column(&csv.0, "t"), csv_column(&csv.0, "residual"));
    assert_eq!(times.len(), 3001);
    assert!(
        times
            .iter()
            .enumerate()
            .all(|(k, t)| *t == k as f64 * 0.001),
        "{times:?}"
    );
    let without: Vec<u64> = (0..3000u64)
        .filter(|k| residuals[*k as usize].is_nan())
        .collect();
    assert!(residuals[3000].is_nan());
    // The safe command stood in for exactly the misses, the rejected and the
    // failed commands (the canonical controller fails none): nothing else.
    assert_eq!(
        p.safe_applied,
        p.deadline_misses + p.rejected_commands + p.failed_commands,
        "{p:?}"
    );
    // The deadline record agrees with the counters and itemises every miss
    // (fewer than its bound here) in period order.
    let d = p.deadlines.as_ref().expect("realtime records deadlines");
    assert_eq!(d.periods, 3000, "{d:?}");
    assert_eq!(d.misses, p.deadline_misses, "{d:?}");
    // The periods without a command in the trajectory are the misses the
    // record itemises (the canonical controller fails and is refused none),
    // their count is the counters', and the rest are the round trips.
    let itemised: Vec<u64> = d.misses_itemised.iter().map(|m| m.seq).collect();
    assert_eq!(without, itemised, "{d:?}");
    assert_eq!(without.len() as u64, p.deadline_misses);
    assert_eq!(p.round_trip.count, 3000 - without.len() as u64, "{p:?}");
    // The controller is another process: every state it did not read is a
    // miss, and every round trip the plant timed is one of its cycles.
    assert!(3000 - c.cycles <= p.deadline_misses, "{c:?} {p:?}");
    assert!(p.round_trip.count <= c.cycles, "{c:?} {p:?}");
    let longest = without
        .iter()
        .fold((0u64, 0u64, None::<u64>), |(best, run, last), k| {
            let run = if last == Some(k.wrapping_sub(1)) {
                run + 1
            } else {
                1
            };
            (best.max(run), run, Some(*k))
        })
        .0;
    assert_eq!(d.longest_miss_run, longest, "{d:?}");
    // Each miss keeps its deadline on the clock both processes share: the
    // plant's absolute ticks, one period (1 ms) per sequence number apart.
    assert!(d.misses_itemised.iter().all(|m| m.deadline_ns > 0), "{d:?}");
    assert!(
        d.misses_itemised
            .windows(2)
            .all(|w| w[1].deadline_ns - w[0].deadline_ns == (w[1].seq - w[0].seq) * 1_000_000),
        "{d:?}"
    );
    // The time each process says it was held off its CPU in its gaps cannot
    // exceed the time it was off its CPU by the kernel's accounting (wall
    // time less the process's CPU time over the run); its gaps are in time order.
    for w in [&p.waiting, &run.controller.waiting] {
        let off = &w.off_cpu;
        assert!(
            off.total_ms / 1e3 <= w.wall_seconds - w.cpu_seconds + 1e-3,
            "{} s in gaps, {} s off the CPU: {w:?}",
            off.total_ms / 1e3,
            w.wall_seconds - w.cpu_seconds
        );
        assert!(
            off.itemised.windows(2).all(|w| w[0].to_ns <= w[1].from_ns),
            "{off:?}"
        );
    }
    // An outage is a run of at least OUTAGE_AFTER_MISSES misses, and only that.
    let outage_after = ctc_plant::serve::OUTAGE_AFTER_MISSES;
    assert_eq!(
        p.outages.is_empty(),
        d.longest_miss_run < outage_after,
        "{d:?} {:?}",
        p.outages
    );
    // Both processes waited the default way and measured their CPU use.
    for w in [&p.waiting, &run.controller.waiting] {
        assert_eq!(w.wait, "hybrid");
        assert!(w.cpu_seconds > 0.0 && w.wall_seconds > 2.5, "{w:?}");
        assert!(!w.throttling.is_empty());
    }
    // One tick per period, plus the final measurement at the horizon.
    let jitter = p
        .tick_jitter
        .as_ref()
        .expect("realtime records tick jitter");
    assert_eq!(jitter.count, 3001);
    // The controller served every state it received, and timed each.
    assert_eq!(c.compute.count, c.cycles);
    assert_eq!(c.wake_up.count, c.cycles);
    assert!(c.cycles >= p.round_trip.count && c.cycles <= 3000);
    // The histogram files hold the same counts.
    assert_eq!(
        hgrm_total_count(&hgrm.0.join("plant_round_trip.hgrm")),
        p.round_trip.count
    );
    assert_eq!(
        hgrm_total_count(&hgrm.0.join("plant_tick_jitter.hgrm")),
        3001
    );
    assert_eq!(
        hgrm_total_count(&hgrm.0.join("controller_compute.hgrm")),
        c.cycles
    );
    assert_eq!(
        hgrm_total_count(&hgrm.0.join("controller_wake_up.hgrm")),
        c.cycles
    );
    // Still converging after 3 s (sigma ~ 0.05 (1 + 2t) e^{-2t} = 8.7e-4 m at
    // t = 3 s); a few held commands must not change that much.
    assert!(p.final_sigma.abs() < 5e-3, "{p:?}");
}

/// Starts a plant with `plant_doc` and then a controller with
/// `controller_doc` on one loop; returns the controller's exit code and stderr.
fn connect_mismatched(
    plant_doc: &ScenarioDocument,
    controller_doc: &ScenarioDocument,
) -> (Option<i32>, String) {
    let plant_file = TempFile::new("mismatch-plant", "toml");
    let controller_file = TempFile::new("mismatch-controller", "toml");
    plant_doc
        .write(&plant_file.0)
        .expect("temp dir is writable");
    controller_doc
        .write(&controller_file.0)
        .expect("temp dir is writable");
    let loop_name = unique("mismatch");
    let b = binaries();
    let mut plant = Command::new(&b.plant)
        .arg(&plant_file.0)
        .args(["--loop-name", &loop_name, "--connect-timeout", "3"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("plant starts");
    std::thread::sleep(Duration::from_millis(200));
    let out = Command::new(&b.controller)
        .arg(&controller_file.0)
        .args(["--loop-name", &loop_name, "--connect-timeout", "3"])
        .output()
        .expect("controller runs");
    let _ = plant.kill();
    let _ = plant.wait();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn controller_with_another_scenario_is_refused_with_what_differs() {
    let _serial = serial();
    let plant = document("canonical.toml", &[]);
    let other = document(
        "canonical.toml",
        &["model.coordinates=absolute", "timing.h=0.002"],
    );
    let (code, stderr) = connect_mismatched(&plant, &other);
    assert_eq!(code, Some(3), "{stderr}");
    assert!(stderr.contains("different scenario"), "{stderr}");
    assert!(
        stderr.contains("coordinates") && stderr.contains("h"),
        "{stderr}"
    );

    let crane = document("crane.toml", &[]);
    let (code, stderr) = connect_mismatched(&plant, &crane);
    assert_eq!(code, Some(3), "{stderr}");
    assert!(stderr.contains("model"), "{stderr}");
}

#[test]
fn second_controller_or_plant_on_a_running_loop_is_refused() {
    let _serial = serial();
    let doc = document("canonical.toml", &["timing.horizon=3.0"]);
    let file = TempFile::new("second-controller", "toml");
    doc.write(&file.0).expect("temp dir is writable");
    let loop_name = unique("second");
    let b = binaries();
    let start = |bin: &std::path::Path| {
        Command::new(bin)
            .arg(&file.0)
            .args(["--loop-name", &loop_name])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("process starts")
    };
    let plant = start(&b.plant);
    let first = start(&b.controller);
    std::thread::sleep(Duration::from_millis(500));
    let run = |bin: &std::path::Path| {
        Command::new(bin)
            .arg(&file.0)
            .args(["--loop-name", &loop_name, "--connect-timeout", "1"])
            .output()
            .expect("process runs")
    };
    let second = run(&b.controller);
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("already has a controller"), "{stderr}");
    let second_plant = run(&b.plant);
    let stderr = String::from_utf8_lossy(&second_plant.stderr);
    assert_eq!(second_plant.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("already has a plant"), "{stderr}");
    // The first pair is undisturbed and finishes its run.
    let plant = plant.wait_with_output().expect("plant ends");
    let first = first.wait_with_output().expect("controller ends");
    assert!(
        plant.status.success(),
        "{}",
        String::from_utf8_lossy(&plant.stderr)
    );
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
}

/// Issue 10: model-file scenarios through the two processes. The crane
/// described by `models/crane.toml` (crane-file.toml), and the canonical
/// cell of the paper's tables with the chain of `models/chain-relative.toml`
/// (as `ctc table --model-files` sets it up), each with all three methods:
/// the processes load the model file themselves, and their records are
/// byte-identical to the in-process run's.
#[test]
fn lockstep_model_file_scenarios_are_bit_identical_to_in_process() {
    let _serial = serial();
    let models = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models");
    for method in ["backward-euler", "two-step-mlm", "one-step-mlm"] {
        let m = format!("controller.method={method}");
        let crane = document("crane-file.toml", &["timing.horizon=2.0", &m]);
        assert!(matches!(
            crane.scenario().model,
            ctc_shared::scenario::ModelSpec::File { .. }
        ));
        assert_lockstep_matches_in_process(crane, Wait::Event);
        let mut chain = document("canonical.toml", &["timing.horizon=2.0", &m]);
        chain
            .set_model_file(&models.join("chain-relative.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(matches!(
            chain.scenario().model,
            ctc_shared::scenario::ModelSpec::File { .. }
        ));
        assert_lockstep_matches_in_process(chain, Wait::Event);
    }
}

/// The URDF robots of the machines: the Panda of
/// `scenarios/machines/panda-joint-space.toml` (seven actuated joints, its
/// fingers locked), the four-bar of `four-bar-urdf.toml` (a loop closed
/// by the scenario), the acrobot (one input, the passive shoulder's
/// angle as output), the Panda with an elastic wrist (a spring on a
/// passive joint), and the acrobot, the 3D gantry crane and the elastic
/// Panda with frame coordinates as outputs (nonlinear s(q)): the processes read the URDF themselves, and their
/// records are byte-identical to the in-process run's with each method.
#[test]
fn lockstep_urdf_robot_is_bit_identical_to_in_process() {
    let _serial = serial();
    for machine in [
        "machines/panda-joint-space.toml",
        "machines/four-bar-urdf.toml",
        "machines/acrobot-urdf.toml",
        "machines/panda-elastic-wrist.toml",
        "machines/acrobot-tip-urdf.toml",
        "machines/gantry-crane-3d.toml",
        "machines/panda-elastic-wrist-tcp.toml",
    ] {
        for method in ["backward-euler", "two-step-mlm", "one-step-mlm"] {
            let m = format!("controller.method={method}");
            let doc = document(machine, &["timing.horizon=2.0", &m]);
            assert!(matches!(
                doc.scenario().model,
                ctc_shared::scenario::ModelSpec::Robot { .. }
            ));
            let run = assert_lockstep_matches_in_process(doc, Wait::Event);
            assert_eq!(run.plant.steps, 2000, "{machine} {method}");
        }
    }
}
