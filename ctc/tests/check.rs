//! `check` predicts the letters the runs produce: on the 24 cells of the
//! paper's tables and on a gain grid of the linear benchmark.

use ctc::check::check;
use ctc::ScenarioDocument;
use ctc_shared::scenario::{Letter, Method, TableSpec};

const SCENARIOS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");

fn predicted(report: &ctc::check::CheckReport, method: Method) -> Letter {
    let m = report
        .methods
        .iter()
        .find(|m| m.method == method)
        .expect("every method is checked");
    m.predicted
        .unwrap_or_else(|| panic!("{}: cannot predict: {}", report.scenario, m.reason))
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
/// 17 x 15 cells). For a linear model `check` propagates the initial error
/// through the closed loop's one-period map from the rest state at z_d(0):
/// it leaves out the error the move itself (the quintic from 0 to 0.2 m)
/// leaves, and so predicts the run with z_d held at its start (its tail to
/// the two digits the reason prints, measured on the K_D = 1.414 row).
/// This test asserts the letters agree with that run on every cell, and that the prediction
/// agrees with the actual run on every cell but the five measured where
/// the move's share (1e-3 m to 1.7e-3 m by itself at K_D = 1.414) carries
/// a tail that check puts at 3.4e-4 to 5.9e-4 m just past the 1e-3 m of
/// an A (1.04e-3 to 1.17e-3 m).
#[test]
fn predictions_agree_with_the_runs_on_the_default_sweep_grid() {
    use ctc::sweep::{sweep, Axis};
    use ctc_shared::trajectory::Trajectory;
    use rayon::prelude::*;
    let mut base = ScenarioDocument::load(format!("{SCENARIOS}/canonical.toml")).expect("loads");
    base.set("controller.method", "\"two-step-mlm\"")
        .expect("valid method");
    let x: Axis = "controller.kp=1:256:17:log".parse().expect("axis");
    let y: Axis = "controller.kd=0.5:64:15:log".parse().expect("axis");
    let grid = sweep(&base, &x, &y, &|_, _| {}).expect("sweep runs");
    let scenarios = ctc::sweep::cell_scenarios(&base, &x, &y).expect("cells");
    // Each cell's prediction, and the letter of its run with z_d held at z_d(0).
    let checked: Vec<(Letter, Letter)> = scenarios
        .par_iter()
        .map(|(_, _, s)| {
            let mut still = s.clone();
            still.trajectory = Trajectory::Constant {
                value: s.trajectory.position(0.0),
            };
            (
                predicted(&check(s), Method::TwoStepMlm),
                ctc::run(&still).letter,
            )
        })
        .collect();
    let mut without_the_move = Vec::new();
    let mut disagreements = Vec::new();
    for (cell, (letter, still)) in grid.cells.iter().zip(&checked) {
        if letter != still {
            without_the_move.push(format!(
                "kp {:.3} kd {:.3}: predicted {letter}, run without the move {still}",
                cell.x, cell.y
            ));
        }
        if cell.letter != *letter {
            disagreements.push((
                format!("kp {:.3} kd {:.3}", cell.x, cell.y),
                format!("predicted {letter}, run {}", cell.letter),
                cell.tail_max_sigma,
            ));
        }
    }
    println!(
        "{} cells, {} disagreements: {disagreements:#?}",
        grid.cells.len(),
        disagreements.len()
    );
    assert_eq!(grid.cells.len(), 255);
    assert!(without_the_move.is_empty(), "{without_the_move:#?}");
    // Both outcomes are on the grid, so the agreement means something.
    let still: Vec<Letter> = checked.iter().map(|(_, still)| *still).collect();
    assert!(
        still.contains(&Letter::A) && still.contains(&Letter::B),
        "{still:?}"
    );
    let cells: Vec<&str> = disagreements.iter().map(|(c, _, _)| c.as_str()).collect();
    assert_eq!(
        cells,
        [
            "kp 1.414 kd 1.414",
            "kp 2.828 kd 1.414",
            "kp 4.000 kd 1.414",
            "kp 5.657 kd 1.414",
            "kp 8.000 kd 1.414"
        ],
        "{disagreements:#?}"
    );
    for (cell, letters, tail) in &disagreements {
        assert_eq!(letters, "predicted A, run B", "{cell}");
        assert!((1.0e-3..1.2e-3).contains(tail), "{cell}: tail {tail:e}");
    }
}

fn peak_run_input(s: &ctc_shared::scenario::Scenario) -> (Letter, f64) {
    let ran = ctc::run(s);
    let peak = ran
        .trace
        .rows()
        .flat_map(|r| r.u.iter().map(|u| u.abs()).collect::<Vec<_>>())
        .fold(0.0, f64::max);
    (ran.letter, peak)
}

/// Item 4 of issue 10: the relative degree comes from the model's
/// linearisation (4 for the crane's payload, 2 for its cart, 6 for the
/// double pendulum's payload), and `check` warns when z_d has fewer
/// continuous derivatives than that, with the peak input it predicts.
#[test]
fn check_warns_when_the_trajectory_is_less_smooth_than_the_task() {
    use ctc_shared::scenario::Scenario;
    use ctc_shared::trajectory::Trajectory;
    let smooth = |s: &Scenario, order: u32| {
        let mut s = s.clone();
        s.trajectory = Trajectory::Smooth {
            from: 0.0,
            to: 1.0,
            start: 0.0,
            duration: 4.0,
            order,
        };
        s
    };
    let degree = |r: &ctc::check::CheckReport| r.smoothness[0].relative_degree;

    // Started on the servo constraint (sigma(0) = 0), so that the run's
    // input is the trajectory's and not the initial error's.
    let mut payload = ScenarioDocument::load(format!("{SCENARIOS}/crane.toml"))
        .expect("loads")
        .scenario()
        .clone();
    payload.initial.sigma = 0.0;
    let quintic = check(&payload);
    println!("{quintic}");
    assert_eq!(degree(&quintic), Some(4));
    assert_eq!(quintic.smoothness[0].continuous_derivatives, Some(2));
    let warnings = quintic.warnings();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("relative degree 4"), "{}", warnings[0]);
    assert!(warnings[0].contains("peak input"), "{}", warnings[0]);
    // The quintic's jerk jumps by 60/4^3 m/s^3 at t = 0: z_d'''' is an
    // impulse the controller sees as 0.9375 / h in one period; the payload's
    // x'''' = g / (L m_c) u = 0.981 u, so about 956 N.
    let peak = quintic.smoothness[0].peak_input;
    assert!((peak - 0.9375 / 1e-3 / 0.981).abs() < 5.0, "{peak}");
    // The run the warning is about: backward Euler asks for hundreds of newtons at the start.
    let (letter, run_peak) = peak_run_input(&payload);
    println!(
        "crane payload, quintic, BE: run {letter}, peak |u| {run_peak:.1} N, predicted {peak:.1} N"
    );
    assert!(
        (run_peak / peak - 1.0).abs() < 0.05,
        "run {run_peak} vs predicted {peak}"
    );

    for order in [4, 6] {
        let r = check(&smooth(&payload, order));
        assert!(r.warnings().is_empty(), "order {order}: {:?}", r.warnings());
        // Smooth enough: the peak is the leading term along the move, finite and small.
        assert!(
            r.smoothness[0].peak_input < 10.0,
            "{}",
            r.smoothness[0].peak_input
        );
    }
    assert_eq!(check(&smooth(&payload, 3)).warnings().len(), 1);
    let (_, smooth_peak) = peak_run_input(&smooth(&payload, 4));
    println!("crane payload, smooth order 4, BE: peak |u| {smooth_peak:.2} N");
    assert!(smooth_peak < 10.0, "{smooth_peak} vs {run_peak}");

    let mut cart = payload.clone();
    cart.task =
        ctc_shared::scenario::Task::Crane(ctc_shared::model::crane::CraneTask::CartPosition);
    let cart = check(&cart);
    assert_eq!(degree(&cart), Some(2));
    assert!(cart.warnings().is_empty(), "{:?}", cart.warnings());

    let double = ctc_shared::scenario::Scenario::load(format!(
        "{SCENARIOS}/machines/double-pendulum-crane.toml"
    ))
    .expect("loads");
    let r = check(&double);
    assert_eq!(degree(&r), Some(6));
    assert_eq!(r.warnings().len(), 1);
    assert!(r.warnings()[0].contains("relative degree 6"));
    assert_eq!(check(&smooth(&double, 5)).warnings().len(), 1);
    assert!(check(&smooth(&double, 6)).warnings().is_empty());
    for task in ctc::machines::tasks(&double) {
        if task.task_key() == "cart-position" {
            let r = check(&task);
            assert_eq!(degree(&r), Some(2));
            assert!(r.warnings().is_empty());
        }
    }
}

/// The tilted crane: started with the cable at 0.3 rad (q0 = [0,
/// sin 0.3, -cos 0.3]), backward Euler converges, and both MLM methods fail
/// on the way toward the vertical cable, where their matrices lose the
/// payload (the 1-step one is regular at the tilted start, so the run does
/// not stop at once: B, not C).
#[test]
fn tilted_crane_predictions_agree_with_the_runs() {
    let mut tilted = ScenarioDocument::load(format!("{SCENARIOS}/crane.toml"))
        .expect("loads")
        .scenario()
        .clone();
    tilted.initial.q = Some(vec![0.0, 0.3_f64.sin(), -(0.3_f64.cos())]);
    tilted.initial.qd = Some(vec![0.0; 3]);
    let report = check(&tilted);
    println!("{report}");
    let mut letters = Vec::new();
    for method in Method::ALL {
        let mut s = tilted.clone();
        s.controller.method = method;
        let ran = ctc::run(&s).letter;
        letters.push(ran);
        assert_eq!(predicted(&report, method), ran, "{method:?}");
    }
    assert_eq!(letters, [Letter::A, Letter::B, Letter::B]);
    let one_step = report
        .methods
        .iter()
        .find(|m| m.method == Method::OneStepMlm)
        .expect("checked");
    assert!(
        one_step.reason.contains("regular at the initial state"),
        "{}",
        one_step.reason
    );
}

/// The rest state a nonlinear task ends in, found from the statics: the
/// flexible-joint arm's rotor task held at z_d = 0.3 (rotor marker at
/// R.x = 0.15, the link hanging off the vertical by the spring's pull).
#[test]
fn the_rest_state_on_the_servo_constraint_holds_still() {
    use ctc_shared::scenario::{Scenario, Task};
    use ctc_shared::trajectory::Trajectory;
    use ctc_shared::{Equations, ModelData};
    let arm =
        Scenario::load(format!("{SCENARIOS}/machines/flexible-joint-arm.toml")).expect("loads");
    let mut rotor = ctc::machines::tasks(&arm)
        .into_iter()
        .find(|s| s.task_key() == "rotor")
        .expect("the rotor task");
    rotor.trajectory = Trajectory::Constant { value: 0.3 };
    assert!(matches!(rotor.task, Task::File(_)));
    let (guess, _) = rotor.initial_state();
    let (q, warm) = ctc::check::rest_on_servo(&rotor, &guess).expect("a rest state");
    let model = rotor.model();
    let n = q.len();
    // On the servo constraint: R.x = 0.5 z_d.
    assert!((rotor.servo().error(&q, 0.0)).abs() < 1e-12, "{q:?}");
    assert!((q[0] - 0.15).abs() < 1e-12, "{q:?}");
    // On the bars' constraints, and held still by the input it returns.
    let mut data = ModelData::new(&model);
    data.dynamics(&model, &q, &vec![0.0; n]);
    assert!(data.constraint.amax() < 1e-12, "{:?}", data.constraint);
    let qdd = ctc::linearise::accelerations(&model, &mut data, &q, &vec![0.0; n], &warm.u)
        .expect("regular");
    assert!(qdd.amax() < 1e-9, "{qdd:?}");
    // The link is pulled off the vertical toward the rotor (P.x > 0), less than the rotor turned.
    let rotor_angle = (q[0] / 0.5).asin();
    let link_angle = q[2].atan2(-q[3]);
    assert!(
        link_angle > 0.0 && link_angle < rotor_angle,
        "{rotor_angle} {link_angle}"
    );
    assert_eq!(model.sizes().l, warm.u.len());
}

/// Nonlinear models: the loop is linearised along the desired motion, and
/// the reason names that criterion with its numbers: the flexible-joint
/// arm's rotor task with backward Euler grows a perturbation more than 1e3
/// times (B, as its run), the crane's payload with backward Euler decays
/// (A, as its run).
#[test]
fn nonlinear_predictions_come_from_the_loop_along_the_desired_motion() {
    use ctc_shared::scenario::Scenario;
    let arm = Scenario::load_with(
        format!("{SCENARIOS}/machines/flexible-joint-arm.toml"),
        &ctc::shipped::Files,
    )
    .expect("loads");
    let rotor = ctc::machines::tasks(&arm)
        .into_iter()
        .find(|s| s.task_key() == "rotor")
        .expect("the rotor task");
    let report = check(&rotor);
    assert_eq!(report.motion.failure, None, "{report}");
    assert_eq!(report.motion.end, rotor.horizon);
    let be = report
        .methods
        .iter()
        .find(|m| m.method == Method::BackwardEuler)
        .expect("checked");
    assert_eq!(be.predicted, Some(Letter::B), "{}", be.reason);
    assert!(
        be.reason.contains("along the desired motion") && be.reason.contains("grows"),
        "{}",
        be.reason
    );
    let mut s = rotor.clone();
    s.controller.method = Method::BackwardEuler;
    assert_eq!(ctc::run(&s).letter, Letter::B);

    let crane = ScenarioDocument::load(format!("{SCENARIOS}/crane.toml")).expect("loads");
    let report = check(crane.scenario());
    let be = report
        .methods
        .iter()
        .find(|m| m.method == Method::BackwardEuler)
        .expect("checked");
    assert_eq!(be.predicted, Some(Letter::A), "{}", be.reason);
    assert!(
        be.reason.contains("along the desired motion") && be.reason.contains("tail max"),
        "{}",
        be.reason
    );
}
