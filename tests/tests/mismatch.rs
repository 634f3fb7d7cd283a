//! A plant that differs from the controller's model, on purpose or not: the
//! loop's identity carries the model's full parameter set, a peer with
//! other parameters is refused naming the differing keys, and a controller
//! started with `--allow-model-mismatch` runs the experiment.

use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use ctc::ScenarioDocument;
use ctc_tests::{binaries, document, unique, TempFile};

/// The crane whose real payload is 1.3 kg while the controller believes 1 kg.
fn heavy_payload() -> (ScenarioDocument, TempFile) {
    let doc = document(
        "crane.toml",
        &[
            "timing.horizon=0.5",
            "plant.model.mp=1.3",
            "loop.mode=lockstep",
        ],
    );
    let file = TempFile::new("heavy-payload", "toml");
    doc.write(&file.0).expect("temp dir is writable");
    (doc, file)
}

fn start(
    binary: &std::path::Path,
    scenario: &std::path::Path,
    loop_name: &str,
    extra: &[&str],
) -> Child {
    Command::new(binary)
        .arg(scenario)
        .args(["--loop-name", loop_name, "--connect-timeout", "3"])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("binary starts")
}

fn finish(child: Child) -> Output {
    child.wait_with_output().expect("process ends")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Whichever end arrives second finds the other's parameters and refuses.
#[test]
fn a_plant_with_other_parameters_is_refused_naming_the_keys_in_either_order() {
    let (_, file) = heavy_payload();
    let b = binaries();
    for plant_first in [true, false] {
        let name = unique("mismatch-refused");
        let (first, second) = if plant_first {
            (&b.plant, &b.controller)
        } else {
            (&b.controller, &b.plant)
        };
        let a = start(first, &file.0, &name, &[]);
        std::thread::sleep(Duration::from_millis(300));
        let second_out = finish(start(second, &file.0, &name, &[]));
        let first_out = finish(a);
        let refused = &second_out;
        let message = stderr(refused);
        assert_eq!(
            refused.status.code(),
            Some(3),
            "plant first: {plant_first}: {message}"
        );
        assert!(
            message.contains("model.mp is")
                && message.contains("1.3")
                && message.contains("--allow-model-mismatch"),
            "plant first: {plant_first}: the refusal must name the differing key: {message}"
        );
        assert!(
            !first_out.status.success(),
            "the other end has no peer and must fail"
        );
    }
}

#[test]
fn allow_model_mismatch_runs_the_heavier_plant() {
    let (doc, file) = heavy_payload();
    let b = binaries();
    for plant_first in [true, false] {
        let name = unique("mismatch-allowed");
        let allow = ["--allow-model-mismatch"];
        let (plant, controller) = if plant_first {
            let p = start(&b.plant, &file.0, &name, &[]);
            std::thread::sleep(Duration::from_millis(300));
            (p, start(&b.controller, &file.0, &name, &allow))
        } else {
            let c = start(&b.controller, &file.0, &name, &allow);
            std::thread::sleep(Duration::from_millis(300));
            (start(&b.plant, &file.0, &name, &[]), c)
        };
        let (plant, controller) = (finish(plant), finish(controller));
        assert!(
            plant.status.success(),
            "plant first: {plant_first}: {}",
            stderr(&plant)
        );
        assert!(controller.status.success(), "{}", stderr(&controller));
        // The side that opened the loop says what differs.
        let warnings = stderr(&plant) + &stderr(&controller);
        assert!(warnings.contains("model.mp"), "{warnings}");
        let out = String::from_utf8_lossy(&plant.stdout);
        assert!(out.contains("500 steps"), "{out}");
    }
    // The mismatch is real: the heavier plant answers differently.
    let nominal = ctc::run(document("crane.toml", &["timing.horizon=0.5"]).scenario());
    let heavy = ctc::run(doc.scenario());
    let last = |r: &ctc::RunReport| r.trace.last().map(|row| row.sigma).unwrap_or(f64::NAN);
    assert!(
        (last(&nominal) - last(&heavy)).abs() > 1e-9,
        "{} vs {}",
        last(&nominal),
        last(&heavy)
    );
}
