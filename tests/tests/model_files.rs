//! Issue 10: model files. The chains and the crane described by files give
//! the built-in models' sigma(t) to 1e-12 and the paper's 24/24; the N-mass
//! chain's generated file gives the built-in chain's; every machine of the
//! library has its letters per task and method pinned, with the run's
//! ending and `check`'s prediction; the sketches draw.

use std::path::PathBuf;

use ctc::machines::MachineCell;
use ctc_shared::model::file::{nchain, FileModel};
use ctc_shared::model::nchain::NChainParameters;
use ctc_shared::scenario::{Letter, Method, ModelSpec, Scenario, TableSpec, Task};
use ctc_tests::{document, scenario};

fn models() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// The largest |sigma_a(t) - sigma_b(t)| of two runs, which must have the
/// same letter and the same number of records. Backward Euler's answer is
/// defined only to its Newton tolerance (1e-9 by default: two models equal
/// up to rounding can stop one iteration apart, 1e-11 m apart in sigma);
/// both runs iterate to 1e-13 here, so that what is compared is the models.
fn sigma_difference(a: &Scenario, b: &Scenario) -> (Letter, f64) {
    let tight = |s: &Scenario| {
        let mut s = s.clone();
        s.controller.newton.tolerance = 1e-13;
        s.controller.newton.max_iterations = 50;
        s
    };
    let (ra, rb) = (ctc::run(&tight(a)), ctc::run(&tight(b)));
    assert_eq!(ra.letter, rb.letter, "{} vs {}", a.name, b.name);
    if ra.letter == Letter::A {
        assert_eq!(ra.trace.len(), rb.trace.len(), "{}: records", a.name);
    }
    let mut worst = 0.0_f64;
    for i in 0..ra.trace.len().min(rb.trace.len()) {
        let (x, y) = (ra.trace.row(i).expect("row"), rb.trace.row(i).expect("row"));
        assert_eq!(x.t, y.t);
        worst = worst.max((x.sigma - y.sigma).abs());
    }
    (ra.letter, worst)
}

/// How far a file model's sigma(t) may be from the built-in one's: the
/// issue's 1e-12, in every cell. The chain files are linear, so they run
/// as the linear model `LinearModel::of` makes of them, whose matrices
/// must equal the built-in ones bit for bit, and they start from the same
/// state bit for bit (both asserted; the relative file's reference is
/// refined to the last bit through T): every cell then gives the same
/// sigma(t) exactly. Evaluated through the natural-coordinate equations
/// instead, backward Euler in absolute coordinates could not promise
/// 1e-12: one ulp on one coordinate of the built-in chain's initial state
/// (1e-16 m) moves its sigma(t) by up to 2.6e-12 and its input by up to
/// 9e-8 N (non-collocated type 2; 3e-13 to 5e-13 in the other
/// non-collocated and general tasks, 5e-15 at most in relative
/// coordinates): the loop there is only that well determined in double
/// precision, and the natural equations round differently (k (z1 - z2)
/// against k z1 - k z2), which measured 5.0e-13 and 6.2e-13.
const SIGMA_TOLERANCE: f64 = 1e-12;

#[test]
fn file_chains_give_the_built_in_sigma_and_the_papers_tables() {
    let spec = TableSpec::load(scenario("paper_tables.toml")).expect("tables load");
    let mut matches = 0;
    for cell in &spec.cells {
        let built_in = spec
            .base
            .with_cell(cell.coordinates, cell.task, cell.method);
        let file = ctc::table::file_cell(&spec, cell, &models()).expect("the chain files load");
        assert!(matches!(file.model, ModelSpec::File { .. }));
        assert!(
            file.model() == built_in.model(),
            "{}: the chain file's linear model is not the built-in one",
            built_in.name
        );
        assert_eq!(
            file.initial_state(),
            built_in.initial_state(),
            "{}",
            built_in.name
        );
        // Everything else the run reads is the built-in cell's too, so the
        // two runs are the same computation: the file cell is run once, for
        // the paper's letter (comparing it with the built-in run would only
        // test determinism).
        assert!(
            file.plant_equations() == built_in.plant_equations(),
            "{}: the plant's model",
            built_in.name
        );
        assert_eq!(file.servo(), built_in.servo(), "{}", built_in.name);
        assert_eq!(file.controller, built_in.controller, "{}", built_in.name);
        assert_eq!(
            (file.h, file.horizon, file.plant_substeps),
            (built_in.h, built_in.horizon, built_in.plant_substeps),
            "{}",
            built_in.name
        );
        assert_eq!(file.trajectory, built_in.trajectory, "{}", built_in.name);
        let letter = ctc::run(&file).letter;
        println!("{}: {letter} from the model file", built_in.name);
        matches += (letter == cell.expected) as usize;
    }
    assert_eq!(matches, 24, "the paper's 24/24 from the model files");
}

/// A linear model file runs as `LinearModel::of` its natural-coordinate
/// equations: both give the same M, C, Q, H and phi (to rounding) at
/// states away from the reference, and a file with a nonlinear element
/// has no linear model.
#[test]
fn linear_model_files_evaluate_as_their_natural_equations() {
    use ctc_shared::{AnyModel, ModelData};
    let mut linear = 0;
    for entry in std::fs::read_dir(models()).expect("models/") {
        let path = entry.expect("entry").path();
        // The model files (models/urdf/ holds URDFs, tested in pinocchio.rs).
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let file = FileModel::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let natural = AnyModel::Natural(file.equations.clone());
        let Some(lin) = file.linear.clone() else {
            assert!(!file.equations.is_linear(), "{}", path.display());
            continue;
        };
        linear += 1;
        assert!(file.equations.is_linear(), "{}", path.display());
        let lin = AnyModel::Linear(lin);
        let n = file.reference.len();
        let (mut a, mut b) = (ModelData::new(&natural), ModelData::new(&lin));
        for k in 0..5 {
            let q: Vec<f64> = (0..n)
                .map(|i| file.reference[i] + 0.1 * ((3 * i + 7 * k) as f64).sin())
                .collect();
            let qd: Vec<f64> = (0..n).map(|i| ((5 * i + k) as f64).cos()).collect();
            a.dynamics(&natural, &q, &qd);
            b.dynamics(&lin, &q, &qd);
            // Both sides as Q - C (a constant C(0, 0) moves to Q in the linear model).
            let net = |d: &ModelData| &d.applied - &d.coupling;
            let terms = [
                ("M", a.mass.as_slice().to_vec(), b.mass.as_slice().to_vec()),
                (
                    "Q - C",
                    net(&a).as_slice().to_vec(),
                    net(&b).as_slice().to_vec(),
                ),
                (
                    "H",
                    a.input.as_slice().to_vec(),
                    b.input.as_slice().to_vec(),
                ),
                (
                    "phi",
                    a.constraint.as_slice().to_vec(),
                    b.constraint.as_slice().to_vec(),
                ),
                (
                    "phi_q",
                    a.constraint_jacobian.as_slice().to_vec(),
                    b.constraint_jacobian.as_slice().to_vec(),
                ),
            ];
            for (name, x, y) in terms {
                for (i, (x, y)) in x.iter().zip(&y).enumerate() {
                    assert!(
                        (x - y).abs() <= 1e-12 * (1.0 + x.abs()),
                        "{}: {name}[{i}] {x} (natural) vs {y} (linear)",
                        path.display()
                    );
                }
            }
        }
    }
    // The two chains and the N-mass chain.
    assert_eq!(linear, 3, "linear model files");
}

#[test]
fn file_crane_gives_the_built_in_sigma() {
    for task in ["cart-position", "payload-position"] {
        for method in Method::ALL {
            let m = format!("controller.method={}", method.key());
            let t = format!("task.kind={task}");
            let built_in = document("crane.toml", &[&m, &t]).scenario().clone();
            let file = document("crane-file.toml", &[&m, &t]).scenario().clone();
            let (letter, worst) = sigma_difference(&built_in, &file);
            println!("crane {task} {}: {letter}, {worst:.1e}", method.key());
            assert!(
                worst <= SIGMA_TOLERANCE,
                "crane {task} {}: {worst:e}",
                method.key()
            );
        }
    }
}

#[test]
fn generated_nchain_file_gives_the_built_in_sigma() {
    for masses in [3, 5, 8] {
        let text = nchain::model_file(&NChainParameters::canonical(masses)).expect("N in range");
        let model =
            FileModel::from_toml(&text, "nchain-generated.toml").unwrap_or_else(|e| panic!("{e}"));
        for method in Method::ALL {
            let m = format!("controller.method={}", method.key());
            let n = format!("model.masses={masses}");
            let built_in = document("nchain.toml", &[&m, &n]).scenario().clone();
            let mut file = built_in.clone();
            let index = model.task("rod-top").expect("the rod-top output");
            file.model = ModelSpec::File {
                model: std::sync::Arc::new(model.clone()),
            };
            file.plant_model = file.model.clone();
            file.task = Task::File(index);
            assert_eq!(file.initial_state(), built_in.initial_state());
            let (letter, worst) = sigma_difference(&built_in, &file);
            println!("nchain N={masses} {}: {letter}, {worst:.1e}", method.key());
            // Diverging runs (B) part at the end; compare those to where they stay bounded.
            if letter == Letter::A {
                assert!(
                    worst <= SIGMA_TOLERANCE,
                    "N = {masses} {}: {worst:e}",
                    method.key()
                );
            }
        }
    }
    assert!(nchain::model_file(&NChainParameters::canonical(2)).is_err());
    assert!(nchain::model_file(&NChainParameters::canonical(33)).is_err());
}

/// (machine file, task, letters BE / 2-step / 1-step, how each run ends:
/// "tail" completed, "failed", "singular").
const PINNED: &[(&str, &str, &str, [&str; 3])] = &[
    (
        "double-pendulum-crane.toml",
        "cart-position",
        "AAA",
        ["tail", "tail", "tail"],
    ),
    (
        "double-pendulum-crane.toml",
        "payload-position",
        "BBC",
        ["failed", "tail", "singular"],
    ),
    (
        "flexible-joint-arm.toml",
        "tip",
        "ABC",
        ["tail", "tail", "singular"],
    ),
    (
        "flexible-joint-arm.toml",
        "rotor",
        "BAA",
        ["failed", "tail", "tail"],
    ),
    (
        "four-bar.toml",
        "crank-tip",
        "AAA",
        ["tail", "tail", "tail"],
    ),
    (
        "four-bar.toml",
        "rocker-tip",
        "ABC",
        ["tail", "tail", "singular"],
    ),
    (
        "hoisting-crane.toml",
        "cart-and-height",
        "AAA",
        ["tail", "tail", "tail"],
    ),
    (
        "hoisting-crane.toml",
        "payload-and-height",
        "ABC",
        ["tail", "tail", "singular"],
    ),
    (
        "nchain-5.toml",
        "rod-top",
        "BBC",
        ["failed", "tail", "singular"],
    ),
    (
        "nchain-5.toml",
        "collocated",
        "AAA",
        ["tail", "tail", "tail"],
    ),
    (
        "acrobot-urdf.toml",
        "outputs",
        "AAA",
        ["tail", "tail", "tail"],
    ),
    (
        "acrobot-tip-urdf.toml",
        "outputs",
        "AAA",
        ["tail", "tail", "tail"],
    ),
    (
        "gantry-crane-3d.toml",
        "outputs",
        "ABB",
        ["tail", "failed", "failed"],
    ),
    (
        "four-bar-urdf.toml",
        "outputs",
        "AAA",
        ["tail", "tail", "tail"],
    ),
    (
        "panda-elastic-wrist.toml",
        "outputs",
        "AAA",
        ["tail", "tail", "tail"],
    ),
    (
        "panda-elastic-wrist-noncollocated.toml",
        "outputs",
        "BBB",
        ["failed", "failed", "failed"],
    ),
    (
        "panda-elastic-wrist-tcp.toml",
        "outputs",
        "AAA",
        ["tail", "tail", "tail"],
    ),
    (
        "panda-joint-space.toml",
        "outputs",
        "AAA",
        ["tail", "tail", "tail"],
    ),
];

#[test]
fn every_machine_has_its_letters_per_task_and_method() {
    let mut cells: Vec<(String, MachineCell)> = Vec::new();
    for s in ctc::machines::load(&scenario("machines")).expect("machines load") {
        let file = s
            .file
            .file_name()
            .expect("a file")
            .to_string_lossy()
            .into_owned();
        for c in ctc::machines::evaluate(&s) {
            cells.push((file.clone(), c));
        }
    }
    assert_eq!(
        cells.len(),
        3 * PINNED.len(),
        "a machine or task without a pinned letter"
    );
    let mut failures = Vec::new();
    for (file, task, letters, endings) in PINNED {
        for (k, method) in Method::ALL.into_iter().enumerate() {
            let Some((_, c)) = cells
                .iter()
                .find(|(f, c)| f == file && c.task == *task && c.method == method)
            else {
                failures.push(format!("{file} {task} {}: not run", method.key()));
                continue;
            };
            let want = letters[k..=k].parse::<Letter>().expect("a letter");
            if c.letter != want || !c.detail.starts_with(endings[k]) {
                failures.push(format!(
                    "{file} {task} {}: got {} ({}), pinned {want} ({})",
                    method.key(),
                    c.letter,
                    c.detail,
                    endings[k]
                ));
            }
            // check's reason names its criterion; a C is predicted from the singular matrix.
            assert!(!c.reason.is_empty());
            if want == Letter::C {
                assert!(c.reason.contains("singular"), "{}", c.reason);
            }
            // check agrees with every run, each by its stated criterion.
            if c.predicted != Some(c.letter) {
                failures.push(format!(
                    "{file} {task} {}: run {}, check {}: {}",
                    method.key(),
                    c.letter,
                    ctc::check::verdict(c.predicted),
                    c.reason
                ));
            }
            println!(
                "{file} {task} {}: {} ({}); check {}: {}",
                method.key(),
                c.letter,
                c.detail,
                ctc::check::verdict(c.predicted),
                c.reason
            );
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn double_pendulum_crane_is_the_issues_machine() {
    let model = FileModel::load(models().join("double-pendulum-crane.toml")).expect("loads");
    use ctc_shared::Equations;
    let sizes = model.equations.sizes();
    assert_eq!((sizes.n, sizes.m, sizes.l), (5, 2, 1));
    assert_eq!(model.reference, vec![0.0, 0.0, -1.0, 0.0, -1.5]);
    let s = ctc_shared::scenario::Scenario::load(scenario("machines/double-pendulum-crane.toml"))
        .expect("loads");
    let (q0, qd0) = s.initial_state();
    assert_eq!(q0, model.reference);
    assert!(qd0.iter().all(|v| *v == 0.0));
    assert_eq!(s.servo().error(&q0, 0.0), 0.0, "sigma(0) = 0");
    assert_eq!(
        (s.h, s.horizon, s.controller.kp, s.controller.kd),
        (0.001, 10.0, 4.0, 4.0)
    );
}

#[test]
fn every_model_file_draws_a_sketch() {
    let dir = std::env::temp_dir().join(ctc_tests::unique("sketch"));
    std::fs::create_dir_all(&dir).expect("temp dir");
    for entry in std::fs::read_dir(models()).expect("models/") {
        let path = entry.expect("entry").path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let model = FileModel::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let stem = dir.join(path.file_stem().expect("stem"));
        let written = ctc::sketch::write_sketch(&model, &stem).unwrap_or_else(|e| panic!("{e}"));
        for f in [written.png, written.svg] {
            let size = std::fs::metadata(&f).expect("written").len();
            assert!(size > 1000, "{}: {size} bytes", f.display());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_written_scenario_finds_its_model_file_from_anywhere() {
    let doc = document("crane-file.toml", &[]);
    let dir = std::env::temp_dir().join(ctc_tests::unique("model-file"));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let copy = dir.join("cell.toml");
    doc.write(&copy).expect("writes");
    let loaded = Scenario::load(&copy).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(loaded.model, doc.scenario().model);
    let _ = std::fs::remove_dir_all(&dir);
}
