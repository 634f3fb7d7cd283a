//! `check` predicts the letters the runs produce: on the 24 cells of the
//! paper's tables and on a gain grid of the linear benchmark.

use ctc::check::check;
use ctc::ScenarioDocument;
use ctc_shared::scenario::{Letter, Method, TableSpec};

const SCENARIOS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");

fn predicted(report: &ctc::check::CheckReport, method: Method) -> Letter {
    report
        .methods
        .iter()
        .find(|m| m.method == method)
        .map(|m| m.predicted)
        .expect("every method is checked")
}

#[test]
fn predictions_agree_with_the_paper_and_the_runs_on_all_24_cells() {
    let spec = TableSpec::load(format!("{SCENARIOS}/paper_tables.toml")).expect("tables load");
    let mut disagreements = Vec::new();
    for cell in &spec.cells {
        let scenario = spec
            .base
            .with_cell(cell.coordinates, cell.task, cell.method);
        let letter = predicted(&check(&scenario), cell.method);
        let ran = ctc::run(&scenario).letter;
        if letter != cell.expected || letter != ran {
            disagreements.push(format!(
                "{}: predicted {letter}, paper {}, run {ran}",
                scenario.name, cell.expected
            ));
        }
    }
    assert!(disagreements.is_empty(), "{disagreements:#?}");
}

#[test]
fn predictions_agree_with_the_runs_on_a_gain_grid() {
    // The relative-coordinate 2-step non-collocated case, whose stability
    // depends on the gains (SPEC: it diverges at K_P = 100, K_D = 20), and
    // backward Euler on the same cell. A 10 s horizon keeps the grid quick.
    let mut disagreements = Vec::new();
    let mut letters = Vec::new();
    for method in ["two-step-mlm", "backward-euler"] {
        for kp in [1.0, 4.0, 25.0, 100.0] {
            for kd in [1.0, 4.0, 20.0] {
                let mut doc =
                    ScenarioDocument::load(format!("{SCENARIOS}/canonical.toml")).expect("loads");
                for (key, value) in [
                    ("controller.method", format!("\"{method}\"")),
                    ("controller.kp", kp.to_string()),
                    ("controller.kd", kd.to_string()),
                    ("timing.horizon", "10.0".to_string()),
                ] {
                    doc.set(key, &value).expect("valid assignment");
                }
                let scenario = doc.scenario();
                let letter = predicted(&check(scenario), scenario.controller.method);
                let ran = ctc::run(scenario).letter;
                letters.push(ran);
                if letter != ran {
                    disagreements.push(format!(
                        "{method} kp {kp} kd {kd}: predicted {letter}, run {ran}"
                    ));
                }
            }
        }
    }
    assert!(disagreements.is_empty(), "{disagreements:#?}");
    // The grid holds both outcomes, so the agreement means something.
    assert!(
        letters.contains(&Letter::A) && letters.contains(&Letter::B),
        "{letters:?}"
    );
}

#[test]
fn crane_predictions_follow_the_cable_geometry() {
    let base = ScenarioDocument::load(format!("{SCENARIOS}/crane.toml")).expect("loads");
    let payload = check(base.scenario());
    // Vertical cable at rest: the payload acceleration does not depend on u.
    assert!(payload.input_to_servo_acceleration < 1e-12);
    assert_eq!(predicted(&payload, Method::OneStepMlm), Letter::C);
    assert_eq!(predicted(&payload, Method::TwoStepMlm), Letter::B);
    assert_eq!(predicted(&payload, Method::BackwardEuler), Letter::A);
    let mut cart = base.clone();
    cart.set("task.kind", "\"cart-position\"")
        .expect("valid task");
    let cart_report = check(cart.scenario());
    for method in Method::ALL {
        assert_eq!(predicted(&cart_report, method), Letter::A, "{method:?}");
    }
    // And the runs agree.
    for (doc, report) in [(&base, &payload), (&cart, &cart_report)] {
        for method in Method::ALL {
            let mut s = doc.scenario().clone();
            s.controller.method = method;
            let ran = ctc::run(&s).letter;
            assert_eq!(
                predicted(report, method),
                ran,
                "{} {method:?}",
                s.task.key()
            );
        }
    }
}

/// The sweep's default grid (`ctc sweep --set controller.method=two-step-mlm`,
/// 17 x 15 cells): the prediction agrees with the run on every cell except
/// where the run ends right at the classification threshold (tail max
/// |sigma| within a factor 3 of 1e-3 m), where the linear prediction of
/// the tail and the run's can fall on different sides.
#[test]
fn predictions_agree_with_the_runs_on_the_default_sweep_grid() {
    use ctc::sweep::{sweep, Axis};
    use rayon::prelude::*;
    let mut base = ScenarioDocument::load(format!("{SCENARIOS}/canonical.toml")).expect("loads");
    base.set("controller.method", "\"two-step-mlm\"")
        .expect("valid method");
    let x: Axis = "controller.kp=1:256:17:log".parse().expect("axis");
    let y: Axis = "controller.kd=0.5:64:15:log".parse().expect("axis");
    let grid = sweep(&base, &x, &y, &|_, _| {}).expect("sweep runs");
    let scenarios = ctc::sweep::cell_scenarios(&base, &x, &y).expect("cells");
    let predictions: Vec<Letter> = scenarios
        .par_iter()
        .map(|(_, _, s)| predicted(&check(s), Method::TwoStepMlm))
        .collect();
    let mut borderline = Vec::new();
    let mut wrong = Vec::new();
    for (cell, letter) in grid.cells.iter().zip(&predictions) {
        if cell.letter == *letter {
            continue;
        }
        let line = format!(
            "kp {:.3} kd {:.3}: predicted {letter}, run {} (tail max |sigma| {:.2e})",
            cell.x, cell.y, cell.letter, cell.tail_max_sigma
        );
        let ratio = cell.tail_max_sigma / 1e-3;
        if (1.0 / 3.0..3.0).contains(&ratio) {
            borderline.push(line);
        } else {
            wrong.push(line);
        }
    }
    println!(
        "{} cells, {} borderline disagreements: {borderline:#?}",
        grid.cells.len(),
        borderline.len()
    );
    assert!(wrong.is_empty(), "{wrong:#?}");
    assert!(borderline.len() <= grid.cells.len() / 10, "{borderline:#?}");
}
