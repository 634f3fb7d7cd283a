//! The numerical core (issue 2): the paper's tables, the servo-error
//! dynamics of each controller, the gain-dependent divergence of SPEC §3,
//! backward Euler against the 1-step MLM, Newton-Raphson on the crane, what
//! the MLM methods do on the crane, and the plant's integrator.
//!
//! Every tolerance is derived from h (or from the plant's sub-step) in the
//! comment beside it; the figures measured when the test was written are
//! quoted so that a drift is easy to recognise.

use std::convert::Infallible;

use ctc::table::{evaluate, format};
use ctc_controller::backward_euler::BackwardEuler;
use ctc_controller::{AnyController, Controller, StepError};
use ctc_plant::Simulator;
use ctc_shared::classify::{Ending, SIGMA_TOLERANCE, STATE_BOUND, TAIL_FRACTION};
use ctc_shared::model::chain::{ChainCoordinates, ChainTask};
use ctc_shared::model::crane::{Crane, CraneTask};
use ctc_shared::model::{Equations, Real, Sizes, Structure};
use ctc_shared::scenario::{Letter, Method, ModelSpec, Scenario, TableSpec, Task};
use ctc_shared::trajectory::Trajectory;
use ctc_shared::Vector;
use ctc_tests::scenario;

/// SPEC §4: the plant's constraint drift over a run.
const DRIFT_LIMIT: f64 = 1e-9;

const COORDINATES: [ChainCoordinates; 2] = [ChainCoordinates::Absolute, ChainCoordinates::Relative];

fn canonical() -> Scenario {
    Scenario::load(scenario("canonical.toml")).expect("canonical scenario loads")
}

fn crane(task: CraneTask, method: Method) -> Scenario {
    let mut s = Scenario::load(scenario("crane.toml")).expect("crane scenario loads");
    s.task = Task::Crane(task);
    s.controller.method = method;
    s
}

/// sigma'' + K_D sigma' + K_P sigma = 0 with K_P = 4, K_D = 4 (double root
/// -2) from sigma(0) = s0, sigma'(0) = 0: s0 (1 + 2t) e^{-2t}.
fn analytic_sigma(s0: f64, t: f64) -> f64 {
    s0 * (1.0 + 2.0 * t) * (-2.0 * t).exp()
}

/// Integral over [0, inf) of |g|, g(t) = t e^{-2t} the impulse response of
/// the servo-error dynamics: the gain from a bounded forcing to sigma.
const SERVO_IMPULSE_GAIN: f64 = 0.25;

/// Global error of the implicit-Euler discretization of the servo ODE
/// (exactly backward Euler's servo row, SPEC §2, for a linear task) from
/// sigma(0) = s0 over `horizon`: the part of backward Euler's sigma error
/// that is there even when the plant matches the model.
fn implicit_euler_error(h: f64, kp: f64, kd: f64, s0: f64, horizon: f64) -> f64 {
    let (mut s, mut v, mut worst) = (s0, 0.0_f64, 0.0_f64);
    for i in 1..=(horizon / h).round() as usize {
        // (v1 - v)/h + kd v1 + kp (s + h v1) = 0, s1 = s + h v1.
        v = (v / h - kp * s) / (1.0 / h + kd + kp * h);
        s += h * v;
        worst = worst.max((s - analytic_sigma(s0, i as f64 * h)).abs());
    }
    worst
}

/// max |x_{i+1} - x_i| / h: the largest rate of a sampled signal.
fn max_rate(values: impl IntoIterator<Item = f64>, h: f64) -> f64 {
    let values: Vec<f64> = values.into_iter().collect();
    values
        .windows(2)
        .map(|w| ((w[1] - w[0]) / h).abs())
        .fold(0.0, f64::max)
}

fn chain_masses(s: &Scenario) -> (f64, f64, f64) {
    match s.model {
        ModelSpec::Chain { params, .. } => (params.m1, params.m2, params.m3),
        _ => panic!("not the chain"),
    }
}

/// max |x_i| of a slice.
fn amax(x: &[f64]) -> f64 {
    x.iter().fold(0.0, |a, v| a.max(v.abs()))
}

/// max |a_i - b_i|.
fn max_difference(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

// --------------------------------------------------------- the paper's tables

#[test]
fn all_24_cells_of_tables_1_and_2_match_the_paper() {
    let spec = TableSpec::load(scenario("paper_tables.toml")).expect("table spec loads");
    assert_eq!(spec.cells.len(), 24);
    let mut reports = Vec::new();
    let results = evaluate(&spec, |s| {
        let r = ctc::run(s);
        let detail = format!(
            "{}: {:?}, tail max |sigma| {:.3e}, drift {:.1e}",
            s.name, r.ending, r.tail_max_sigma, r.max_drift
        );
        let letter = r.letter;
        reports.push(r);
        Ok::<_, Infallible>((letter, detail))
    })
    .unwrap_or_else(|e: Infallible| match e {});
    let table = format(&results);
    let details: Vec<&str> = results.iter().map(|r| r.detail.as_str()).collect();
    assert!(
        results.iter().all(|r| r.matches()),
        "{table}\n{}",
        details.join("\n")
    );
    assert!(table.contains("24 of 24 cells match the paper"), "{table}");

    for (result, report) in results.iter().zip(&reports) {
        let d = &result.detail;
        // SPEC §4, every cell: the plant stays on its constraint manifold.
        assert!(report.max_drift < DRIFT_LIMIT, "{d}");
        match result.got {
            // A: completed, |sigma| < 1e-3 over the last 20 %.
            Letter::A => {
                assert_eq!(report.ending, Ending::Completed, "{d}");
                assert!(report.tail_max_sigma < SIGMA_TOLERANCE, "{d}");
                assert_eq!(report.steps, spec.base.steps(), "{d}");
            }
            // B (absolute 2-step, non-collocated): the least-squares answer
            // completes the run but leaves sigma stuck (0.15 m measured).
            Letter::B => {
                assert_eq!(report.ending, Ending::Completed, "{d}");
                assert!(report.tail_max_sigma > 0.1, "{d}");
            }
            // C (1-step, non-collocated): the hyper-matrix is structurally
            // singular (sigma_q has no component the input reaches at
            // acceleration level), so the very first step reports it and
            // no command is ever applied.
            Letter::C => {
                assert!(
                    matches!(report.ending, Ending::Singular { t, condition } if t == 0.0 && condition > spec.base.controller.singular_condition),
                    "{d}"
                );
                assert_eq!(report.steps, 0, "{d}");
                assert!(
                    report.trace.rows().all(|r| r.u.iter().all(|u| u.is_nan())),
                    "{d}"
                );
            }
        }
    }
}

// ---------------------------------------------- sigma follows the servo ODE

/// The cases where the servo constraint is realized exactly (up to the
/// discretization), so that sigma obeys sigma'' + K_D sigma' + K_P sigma = 0:
/// every method on the collocated and the general task (the input reaches
/// sigma'' directly), backward Euler also on the non-collocated tasks.
fn exact_servo_cases() -> Vec<(ChainCoordinates, ChainTask, Method)> {
    let mut cases = Vec::new();
    for c in COORDINATES {
        for task in ChainTask::ALL {
            for m in Method::ALL {
                let direct = matches!(task, ChainTask::Collocated | ChainTask::General);
                if direct || m == Method::BackwardEuler {
                    cases.push((c, task, m));
                }
            }
        }
    }
    cases
}

struct SigmaError {
    /// max |sigma(t_i) - analytic(t_i)| over the run.
    error: f64,
    /// The tolerance derived from h for this run.
    bound: f64,
}

fn sigma_error(base: &Scenario, case: (ChainCoordinates, ChainTask, Method), h: f64) -> SigmaError {
    let (c, task, method) = case;
    let mut s = base.with_cell(c, task, method);
    s.h = h;
    let ctl = s.controller;
    assert_eq!(
        (ctl.kp, ctl.kd),
        (4.0, 4.0),
        "analytic_sigma assumes K_P = K_D = 4"
    );
    let s0 = s.initial.sigma;
    let r = ctc::run(&s);
    assert_eq!(r.letter, Letter::A, "{}: {:?}", s.name, r.ending);
    let error = r
        .trace
        .rows()
        .map(|row| (row.sigma - analytic_sigma(s0, row.t)).abs())
        .fold(0.0, f64::max);

    let (m1, _, _) = chain_masses(&s);
    let commands = r.trace.rows().map(|row| row.u[0]).filter(|u| u.is_finite());
    let u_rate = max_rate(commands, h);
    let weight = s.servo().weights[0];
    let zd_acceleration = |i: usize| s.trajectory.acceleration(i as f64 * h);
    let max_zdd = (0..=s.steps())
        .map(|i| zd_acceleration(i).abs())
        .fold(0.0, f64::max);
    let max_zddd = max_rate((0..=s.steps()).map(zd_acceleration), h);
    let ie = implicit_euler_error(h, ctl.kp, ctl.kd, s0, s.horizon);
    // Backward Euler's rows F1 and F4 difference zd(t) backwards over one
    // period: F4's difference of c = -w zd' leaves (h/2) w zd''' in the
    // sigma'' equation, F1's leaves (h/2) w zd'' in the sigma' equation,
    // i.e. (h/2) w (zd''' + K_D zd'') in sigma''. Zero for a constant zd.
    let be_trajectory = 0.5 * h * weight * (max_zddd + ctl.kd * max_zdd) * SERVO_IMPULSE_GAIN;
    let bound = match (task, method) {
        // Zero-order hold: over [t_i, t_i + h] the input is u(t_i) (MLM) or
        // u(t_i + h) + O(h^2) (BE, whose servo row is imposed at t_i + h)
        // instead of the continuous law's u(t), a force error of at most
        // h max|u'|. u enters sigma'' with gain 1/m1 (collocated and general
        // tasks alike), so the error e obeys e'' + K_D e' + K_P e = f with
        // |f| <= h max|u'| / m1, and |e| <= max|f| * SERVO_IMPULSE_GAIN.
        (ChainTask::Collocated | ChainTask::General, Method::TwoStepMlm | Method::OneStepMlm) => {
            h * u_rate / m1 * SERVO_IMPULSE_GAIN
        }
        // Backward Euler adds its own discretization of the servo ODE: the
        // implicit-Euler error (0.0154 h here) and the zd differences.
        (ChainTask::Collocated | ChainTask::General, Method::BackwardEuler) => {
            h * u_rate / m1 * SERVO_IMPULSE_GAIN + ie + be_trajectory
        }
        // Non-collocated: u does not reach sigma'' directly, the hold acts
        // through the spring at higher order, and what is left is backward
        // Euler's model-level error (implicit Euler and the zd differences)
        // plus the mismatch between its one-step prediction and the plant's
        // exact flow, of the same order and size: twice the model-level error.
        _ => 2.0 * (ie + be_trajectory),
    };
    SigmaError { error, bound }
}

fn check_sigma_follows_the_analytic_solution(base: &Scenario) {
    let h = base.h;
    let mut lines = Vec::new();
    let mut failures = Vec::new();
    for case in exact_servo_cases() {
        let e1 = sigma_error(base, case, h);
        let e2 = sigma_error(base, case, h / 2.0);
        // First order: e(h) = C h + O(h^2), so e(h)/e(h/2) = 2 + O(h).
        let ratio = e1.error / e2.error;
        let line = format!(
            "{case:?}: max error {:.3e} (= {:.4} h, bound {:.3e}), at h/2 {:.3e} (bound {:.3e}), ratio {ratio:.3}",
            e1.error,
            e1.error / h,
            e1.bound,
            e2.error,
            e2.bound
        );
        if !(e1.error <= e1.bound && e2.error <= e2.bound && (1.8..=2.2).contains(&ratio)) {
            failures.push(line.clone());
        }
        lines.push(line);
    }
    println!("{}", lines.join("\n"));
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn sigma_follows_the_analytic_solution_for_a_constant_desired_trajectory() {
    let mut base = canonical();
    base.trajectory = Trajectory::Constant { value: 0.0 };
    check_sigma_follows_the_analytic_solution(&base);
}

#[test]
fn sigma_follows_the_analytic_solution_along_the_canonical_quintic() {
    // The servo error dynamics do not depend on zd(t): the same curve.
    check_sigma_follows_the_analytic_solution(&canonical());
}

// ------------------------------------- SPEC §3: gains decide the relative 2-step

/// The map from the state at t_i to the state at t_i + h of plant + 2-step
/// MLM for the relative chain, as a 4x4 matrix on the free coordinates
/// (z1, z2 - z1, and their rates; the rod fixes the third). With zd
/// constant the closed loop is linear time invariant and this map is exact
/// (finite differences of an affine map).
fn relative_two_step_period_map(s: &Scenario) -> nalgebra::Matrix4<f64> {
    let (q0, qd0) = s.initial_state();
    let one_period = |dx: &[f64; 4]| -> [f64; 4] {
        let mut plant = Simulator::new(s);
        let mut controller = AnyController::new(s);
        let mut q = q0.clone();
        let mut qd = qd0.clone();
        q[0] += dx[0];
        q[1] += dx[1];
        qd[0] += dx[2];
        qd[1] += dx[3];
        plant.set_descriptor_state(&q, &qd);
        let m = plant.measure();
        let u = controller
            .step(&m.q, &m.qd, m.t)
            .expect("2-step never fails here")
            .u;
        plant.advance(&u);
        let m = plant.measure();
        [m.q[0], m.q[1], m.qd[0], m.qd[1]]
    };
    let f0 = one_period(&[0.0; 4]);
    let eps = 1e-3;
    nalgebra::Matrix4::from_fn(|i, j| {
        let mut dx = [0.0; 4];
        dx[j] = eps;
        (one_period(&dx)[i] - f0[i]) / eps
    })
}

fn growth_rate_per_second(phi: &nalgebra::Matrix4<f64>, h: f64) -> f64 {
    let rho = phi
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    rho.ln() / h
}

#[test]
fn relative_two_step_non_collocated_diverges_with_kp_100_kd_20() {
    let base = canonical();
    for task in [ChainTask::NonCollocated1, ChainTask::NonCollocated2] {
        let mut s = base.with_cell(ChainCoordinates::Relative, task, Method::TwoStepMlm);
        s.controller.kp = 100.0;
        s.controller.kd = 20.0;
        let r = ctc::run(&s);
        // The runner stops a run whose state leaves |q|, |q'| <= 1e6: B.
        assert_eq!(r.letter, Letter::B, "{task:?}: {:?}", r.ending);
        let Ending::Failed { t } = r.ending else {
            panic!("{task:?}: expected a diverged run, got {:?}", r.ending)
        };
        assert!(t < s.horizon, "{task:?}: stopped at {t}");
        let last = r.trace.last().expect("rows");
        assert!(
            amax(&last.q).max(amax(&last.qd)) > STATE_BOUND,
            "{task:?}: stopped without diverging: {last:?}"
        );

        // It is the fourth-order loop of SPEC §3 going unstable, not a
        // numerical blow-up: the closed-loop period map has eigenvalues
        // outside the unit circle (rate 1.597 /s and 1.610 /s measured),
        // and the run's envelope grows at that rate. Each window maximum of
        // |e^{at} sin(wt)| lies within the window's last half period pi/w
        // (w ~ 9.9 rad/s: 0.32 s), so over the 5 s baseline the measured
        // rate is within 0.32/5 = 6.4 % of a; allow 10 %.
        let mut linear = s.clone();
        linear.trajectory = Trajectory::Constant { value: 0.0 };
        let predicted = growth_rate_per_second(&relative_two_step_period_map(&linear), s.h);
        let window = |a: f64| {
            r.trace
                .rows()
                .filter(|row| row.t >= a && row.t < a + 1.0)
                .map(|row| row.sigma.abs())
                .fold(0.0, f64::max)
        };
        let measured = (window(8.0) / window(3.0)).ln() / 5.0;
        assert!(predicted > 1.0, "{task:?}: predicted rate {predicted}");
        assert!(
            (measured - predicted).abs() <= 0.1 * predicted,
            "{task:?}: envelope rate {measured:.4} /s, eigenvalue rate {predicted:.4} /s"
        );

        // With the canonical gains the same loop is stable (the A of
        // Table 2): rates -1.002 /s and -0.814 /s measured.
        let mut stable = linear.clone();
        stable.controller.kp = 4.0;
        stable.controller.kd = 4.0;
        let rate = growth_rate_per_second(&relative_two_step_period_map(&stable), s.h);
        assert!(rate < -0.5, "{task:?}: canonical gains give rate {rate}");

        // Backward Euler at the same gains drives sigma to zero.
        let mut be = s.clone();
        be.controller.method = Method::BackwardEuler;
        assert_eq!(ctc::run(&be).letter, Letter::A, "{task:?}");
        // The absolute 2-step keeps its B but stays bounded: the divergence
        // belongs to the relative coordinates' least-squares answer.
        let mut abs = base.with_cell(ChainCoordinates::Absolute, task, Method::TwoStepMlm);
        abs.controller.kp = 100.0;
        abs.controller.kd = 20.0;
        let ra = ctc::run(&abs);
        assert_eq!(
            (ra.letter, ra.ending),
            (Letter::B, Ending::Completed),
            "{task:?}"
        );
    }
}

// ------------------------------------------- backward Euler against 1-step MLM

#[test]
fn backward_euler_and_one_step_mlm_give_the_same_command_on_the_collocated_task() {
    let base = canonical();
    for c in COORDINATES {
        let mut shifted_errors = Vec::new();
        for h in [base.h, base.h / 2.0] {
            let mut be = base.with_cell(c, ChainTask::Collocated, Method::BackwardEuler);
            be.h = h;
            let mut one = be.clone();
            one.controller.method = Method::OneStepMlm;
            let run = ctc::run(&be);
            assert_eq!(run.letter, Letter::A);
            let rows: Vec<_> = run.trace.rows().take(run.trace.len() - 1).collect();
            // The 1-step command at each state the plant went through.
            let mut mlm = AnyController::new(&one);
            let u_one: Vec<f64> = rows
                .iter()
                .map(|r| {
                    mlm.step(&r.q, &r.qd, r.t)
                        .expect("collocated 1-step is regular")
                        .u[0]
                })
                .collect();
            let u_be: Vec<f64> = rows.iter().map(|r| r.u[0]).collect();

            // Backward Euler imposes the servo row at t_i + h on its own
            // prediction of the state there, with the accelerations at that
            // end state: u_BE,i = u_MLM(predicted state at t_{i+1}). The
            // prediction differs from the plant's state at t_{i+1} by the
            // implicit-Euler local error, (h^2/2)|q''| in q and (h^2/2)|q'''|
            // in q', so |u_BE,i - u_1,i+1| <= (h^2/2)(|du/dq|_1 max|q''| +
            // |du/dq'|_1 max|q'''|) to leading order; a factor 1.5 covers
            // the O(h^3) rest.
            let (du_dq, du_dqd) = command_sensitivity(&one, &rows[0].q, &rows[0].qd);
            let qdd: Vec<Vec<f64>> = rows
                .windows(2)
                .map(|w| {
                    w[1].qd
                        .iter()
                        .zip(w[0].qd.iter())
                        .map(|(b, a)| (b - a) / h)
                        .collect()
                })
                .collect();
            let max_qdd = qdd.iter().map(|a| amax(a)).fold(0.0, f64::max);
            let max_jerk = qdd
                .windows(2)
                .map(|w| max_difference(&w[1], &w[0]) / h)
                .fold(0.0, f64::max);
            let shifted_bound = 1.5 * 0.5 * h * h * (du_dq * max_qdd + du_dqd * max_jerk);
            let shifted = u_be
                .iter()
                .zip(&u_one[1..])
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                shifted <= shifted_bound,
                "{c:?} h={h}: |u_BE,i - u_1,i+1| = {shifted:.3e} > {shifted_bound:.3e}"
            );
            // And at the same instant they differ by the one-period look-ahead:
            // |u_BE,i - u_1,i| <= h max|u'| + the above (4.23 h measured,
            // max|u'| = 4.24 N/s).
            let same_time = u_be
                .iter()
                .zip(&u_one)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let rate = max_rate(u_one.iter().copied(), h);
            assert!(
                same_time <= h * rate + shifted_bound,
                "{c:?} h={h}: |u_BE,i - u_1,i| = {same_time:.3e}, h max|u'| = {:.3e}",
                h * rate
            );
            println!(
                "{c:?} h={h}: same instant {same_time:.3e} (h max|u'| {:.3e}), shifted {shifted:.3e} (bound {shifted_bound:.3e})",
                h * rate
            );
            shifted_errors.push(shifted);
        }
        // Second order: halving h divides the shifted difference by 4 + O(h).
        let ratio = shifted_errors[0] / shifted_errors[1];
        assert!((3.5..=4.5).contains(&ratio), "{c:?}: ratio {ratio}");
    }
}

/// |du/dq|_1 and |du/dq'|_1 of the 1-step MLM command (affine in the state
/// for the chain), by finite differences.
fn command_sensitivity(s: &Scenario, q: &[f64], qd: &[f64]) -> (f64, f64) {
    let mut c = AnyController::new(s);
    let mut u = |q: &[f64], qd: &[f64]| c.step(q, qd, 0.0).expect("regular").u[0];
    let u0 = u(q, qd);
    let eps = 1e-4;
    let (mut dq, mut dqd) = (0.0, 0.0);
    for j in 0..q.len() {
        let mut shifted = q.to_vec();
        shifted[j] += eps;
        dq += ((u(&shifted, qd) - u0) / eps).abs();
        let mut shifted = qd.to_vec();
        shifted[j] += eps;
        dqd += ((u(q, &shifted) - u0) / eps).abs();
    }
    (dq, dqd)
}

// --------------------------------------------------- the crane, backward Euler

/// Newton residuals at or below this are round-off: backward Euler's servo
/// row divides velocity differences of up to ~10 m/s by h = 1e-3, so its
/// rounding is ~10 eps / h ~ 2e-12.
const RESIDUAL_FLOOR: f64 = 1e-11;

/// Newton near a solution: r_{k+1} <= C r_k^2. C = 1e5 is 4x the largest
/// ratio measured with the analytic Jacobian (2.4e4, crane payload task) and
/// 750x below what a 10 % error in one Jacobian term gives (7.6e7, see
/// `newton_quadratic_check_rejects_an_inexact_jacobian`).
const QUADRATIC_CONSTANT: f64 = 1e5;

struct NewtonRecord {
    /// Residual histories of every step.
    histories: Vec<Vec<f64>>,
    /// Steps that fell back to the SVD.
    svd_steps: usize,
    sigma: Vec<(f64, f64)>,
    max_drift: f64,
    failure: Option<(usize, StepError)>,
}

/// Plant + a backward-Euler controller, stepped as the runner does, keeping
/// every step's residual history.
fn newton_run<Mo: Equations>(s: &Scenario, mut controller: BackwardEuler<Mo>) -> NewtonRecord {
    let mut plant = Simulator::new(s);
    let servo = s.servo();
    let mut record = NewtonRecord {
        histories: Vec::with_capacity(s.steps()),
        svd_steps: 0,
        sigma: Vec::with_capacity(s.steps() + 1),
        max_drift: 0.0,
        failure: None,
    };
    for i in 0..=s.steps() {
        let m = plant.measure();
        record.sigma.push((m.t, servo.error(&m.q, m.t)));
        record.max_drift = record.max_drift.max(plant.constraint_drift());
        if i == s.steps() {
            break;
        }
        match controller.step(&m.q, &m.qd, m.t) {
            Ok(command) => {
                record
                    .histories
                    .push(controller.residual_history().to_vec());
                record.svd_steps += usize::from(command.diagnostics.used_svd);
                plant.advance(&command.u);
            }
            Err(e) => {
                record.failure = Some((i, e));
                break;
            }
        }
    }
    record
}

fn backward_euler_for<Mo: Equations>(s: &Scenario, model: Mo) -> BackwardEuler<Mo> {
    let c = &s.controller;
    BackwardEuler::new(model, s.servo(), c.kp, c.kd, s.h, c.newton)
}

/// (step, k, r_{k+1} / r_k^2) of the worst pair above the round-off floor.
fn worst_quadratic_ratio(histories: &[Vec<f64>]) -> (usize, usize, f64) {
    let mut worst = (0, 0, 0.0);
    for (i, h) in histories.iter().enumerate() {
        for k in 0..h.len().saturating_sub(1) {
            if h[k + 1] > RESIDUAL_FLOOR {
                let ratio = h[k + 1] / (h[k] * h[k]);
                if ratio > worst.2 {
                    worst = (i, k, ratio);
                }
            }
        }
    }
    worst
}

fn crane_model(s: &Scenario) -> Crane {
    match s.model {
        ModelSpec::Crane { params } => Crane { p: params },
        _ => panic!("not the crane"),
    }
}

#[test]
fn crane_backward_euler_drives_sigma_to_zero_with_quadratic_newton_on_both_tasks() {
    for task in [CraneTask::CartPosition, CraneTask::PayloadPosition] {
        let s = crane(task, Method::BackwardEuler);
        let r = ctc::run(&s);
        // sigma driven to zero: letter A (|sigma| < 1e-3 over the last
        // 20 %); measured tails 2.9e-6 (cart) and 7.8e-8 m (payload).
        assert_eq!(
            (r.letter, r.ending),
            (Letter::A, Ending::Completed),
            "{task:?}"
        );
        assert!(
            r.tail_max_sigma < SIGMA_TOLERANCE,
            "{task:?}: {}",
            r.tail_max_sigma
        );
        // SPEC §4 / issue: cable drift below 1e-9 (measured ~1e-14).
        assert!(
            r.max_drift < DRIFT_LIMIT,
            "{task:?}: drift {:e}",
            r.max_drift
        );

        let record = newton_run(&s, backward_euler_for(&s, crane_model(&s)));
        assert!(record.failure.is_none(), "{task:?}: {:?}", record.failure);
        // The manual loop is the runner's loop: same sigma, bit for bit.
        let runner_sigma: Vec<f64> = r.trace.sigmas().to_vec();
        let manual_sigma: Vec<f64> = record.sigma.iter().map(|(_, s)| *s).collect();
        assert_eq!(runner_sigma, manual_sigma, "{task:?}");
        let tail_start = s.horizon * (1.0 - TAIL_FRACTION);
        let tail = record
            .sigma
            .iter()
            .filter(|(t, _)| *t >= tail_start - 1e-12);
        assert!(tail.map(|(_, s)| s.abs()).fold(0.0, f64::max) < SIGMA_TOLERANCE);

        // A few iterations per step: the warm start (previous u and lambda,
        // explicit-Euler state prediction) is within O(h) of the solution,
        // so one or two quadratic iterations reach the 1e-9 tolerance from
        // a residual of ~0.1-10. Only the cold first step and the steps with
        // an almost vertical cable under a large force need more (measured
        // at most 2 for the cart task and 6 for the payload task, 9881 of
        // 10000 payload steps in one iteration).
        let iterations: Vec<usize> = record.histories.iter().map(|h| h.len() - 1).collect();
        let max = iterations.iter().copied().max().unwrap_or(0);
        let mean = iterations.iter().sum::<usize>() as f64 / iterations.len() as f64;
        assert!(max <= 8, "{task:?}: {max} iterations");
        assert!(mean <= 1.1, "{task:?}: mean {mean} iterations");
        assert!(
            record.histories.iter().all(|h| h
                .last()
                .is_some_and(|r| *r <= s.controller.newton.tolerance)),
            "{task:?}: a step ended above the Newton tolerance"
        );

        // Quadratic: every residual above the round-off floor is at most C
        // times the square of the one before (23 payload steps take 3 or
        // more iterations and carry the check; on the cart task the first
        // iteration almost always lands on the floor).
        let (step, k, ratio) = worst_quadratic_ratio(&record.histories);
        assert!(
            ratio <= QUADRATIC_CONSTANT,
            "{task:?}: step {step} iteration {k}: r_k+1/r_k^2 = {ratio:.3e}, history {:?}",
            record.histories[step]
        );
        let long: Vec<&Vec<f64>> = record.histories.iter().filter(|h| h.len() > 3).collect();
        if task == CraneTask::PayloadPosition {
            assert!(
                long.len() >= 10,
                "the payload task exercises Newton: {}",
                long.len()
            );
        } else {
            // The cart task is almost linear for Newton: one iteration
            // takes the residual from ~0.2 to the floor.
            assert!(max <= 2, "cart task: {max} iterations");
        }
        let single = iterations.iter().filter(|&&k| k == 1).count();
        println!(
            "{task:?}: tail |sigma| {:.2e}, drift {:.1e}, {single} of {} steps in one iteration, {} histories longer than 3",
            r.tail_max_sigma,
            r.max_drift,
            iterations.len(),
            long.len()
        );
        println!(
            "{task:?}: iterations max {max}, mean {mean:.4}, SVD fallback in {} steps, worst r_k+1/r_k^2 {ratio:.3e} (step {step}, k {k}), e.g. {:?}",
            record.svd_steps,
            &long[..long.len().min(4)]
        );
    }
}

/// The crane with the curvature of its cable constraint scaled by `factor`
/// (1 is the crane). There are no hand-written derivatives to get wrong any
/// more, so the error is put into the equations: phi_f(q) = phi(q) +
/// (factor - 1) [(dx - dx*)^2 + (yp - yp*)^2], dx = xp - xc, with dx*, yp*
/// the real parts of the argument. The added term and its gradient vanish
/// at every point it is evaluated at, so phi, phi_q and hence backward
/// Euler's residual and its solution are exactly the crane's; only the
/// second derivatives scale: the lambda-Hessian term d(phi_q^T lambda)/dq
/// of the Newton Jacobian (and gamma, which backward Euler does not use).
/// The old test's 10 % error in the hand-written Hessian term, by AD.
struct ScaledHessianCrane(Crane, f64);

impl Equations for ScaledHessianCrane {
    fn sizes(&self) -> Sizes {
        self.0.sizes()
    }
    fn structure(&self) -> Structure {
        // Not a polynomial any more (the added term is zero with its
        // gradient wherever evaluated, only the curvature scales): the
        // Hessian is taken at every q, as the test needs.
        Structure {
            quadratic_constraints: false,
            ..self.0.structure()
        }
    }
    fn mass<T: Real>(&self, q: &[T], out: &mut [T]) {
        self.0.mass(q, out)
    }
    fn coupling<T: Real>(&self, q: &[T], qd: &[T], out: &mut [T]) {
        self.0.coupling(q, qd, out)
    }
    fn applied<T: Real>(&self, q: &[T], out: &mut [T]) {
        self.0.applied(q, out)
    }
    fn input<T: Real>(&self, q: &[T], out: &mut [T]) {
        self.0.input(q, out)
    }
    fn constraint<T: Real>(&self, q: &[T], out: &mut [T]) {
        self.0.constraint(q, out);
        let dx = q[1] - q[0];
        let ddx = dx - dx.re();
        let dyp = q[2] - q[2].re();
        out[0] += (ddx * ddx + dyp * dyp) * (self.1 - 1.0);
    }
}

#[test]
fn newton_quadratic_check_rejects_an_inexact_jacobian() {
    // The check above can fail: with the AD Jacobian it passes (worst
    // r_k+1/r_k^2 2.4e4), with a 10 % error in the lambda-Hessian term
    // (`ScaledHessianCrane`) Newton converges only linearly (up to 7.6e7
    // measured), and without the term it does not converge at all on the
    // first payload step (20 iterations, residual 6.4e3 measured).
    let s = crane(CraneTask::PayloadPosition, Method::BackwardEuler);
    let exact = newton_run(
        &s,
        backward_euler_for(&s, ScaledHessianCrane(crane_model(&s), 1.0)),
    );
    assert!(exact.failure.is_none());
    assert!(worst_quadratic_ratio(&exact.histories).2 <= QUADRATIC_CONSTANT);

    let off = newton_run(
        &s,
        backward_euler_for(&s, ScaledHessianCrane(crane_model(&s), 1.1)),
    );
    let worst = worst_quadratic_ratio(&off.histories);
    println!(
        "exact: worst {:?}; 10 % off: worst {worst:?}",
        worst_quadratic_ratio(&exact.histories)
    );
    assert!(
        worst.2 > QUADRATIC_CONSTANT,
        "10 % Hessian error not detected: {worst:?}"
    );

    let none = newton_run(
        &s,
        backward_euler_for(&s, ScaledHessianCrane(crane_model(&s), 0.0)),
    );
    println!("no Hessian term: {:?}", none.failure);
    assert!(
        matches!(none.failure, Some((0, StepError::NotConverged { .. }))),
        "{:?}",
        none.failure
    );
}

// ------------------------------------------------ the crane, the MLM methods

#[test]
fn crane_cart_task_mlm_methods_drive_sigma_to_zero() {
    for method in [Method::TwoStepMlm, Method::OneStepMlm] {
        let s = crane(CraneTask::CartPosition, method);
        // At rest with a vertical cable the cable pulls straight up, so the
        // cart sees only u: mc xc'' = u with xc'' = -K_P sigma(0).
        let (q, qd) = s.initial_state();
        let u0 = AnyController::new(&s)
            .step(&q, &qd, 0.0)
            .expect("regular")
            .u[0];
        let ModelSpec::Crane { params } = s.model else {
            unreachable!()
        };
        let expected = -params.mc * s.controller.kp * s.initial.sigma;
        assert!(
            (u0 - expected).abs() <= 1e-12 * expected.abs(),
            "{method:?}: {u0} vs {expected}"
        );
        let r = ctc::run(&s);
        assert_eq!(
            (r.letter, r.ending),
            (Letter::A, Ending::Completed),
            "{method:?}"
        );
        assert!(r.max_drift < DRIFT_LIMIT, "{method:?}");
    }
}

#[test]
fn crane_payload_task_one_step_mlm_reports_singular_at_rest_never_nan() {
    // Vertical cable: phi_q = [0, 0, 2 yp] has no cart component and
    // sigma_q = [0, 1, 0] none either, so the cart-acceleration column of
    // the 1-step hyper-matrix is a multiple of the input column: exactly
    // singular.
    let s = crane(CraneTask::PayloadPosition, Method::OneStepMlm);
    let (q, qd) = s.initial_state();
    assert_eq!(q[0], q[1], "the cable hangs vertically");
    let step = AnyController::new(&s).step(&q, &qd, 0.0);
    assert!(
        matches!(step, Err(StepError::Singular { condition }) if condition == f64::INFINITY),
        "{step:?}"
    );
    let r = ctc::run(&s);
    assert_eq!(r.letter, Letter::C);
    assert!(
        matches!(r.ending, Ending::Singular { t, .. } if t == 0.0),
        "{:?}",
        r.ending
    );
    assert_eq!(r.steps, 0);
    // No command was produced, so none was applied.
    assert!(r.trace.rows().all(|row| row.u[0].is_nan()));
    // A tilted cable makes the matrix regular again (condition ~1.4e3).
    let tilt = 0.3_f64;
    let tilted = [0.0, tilt.sin(), -tilt.cos()];
    let command = AnyController::new(&s)
        .step(&tilted, &[0.0; 3], 0.0)
        .expect("regular");
    println!(
        "tilted cable: condition {:.3e}",
        command.diagnostics.condition
    );
    assert!(command.u[0].is_finite() && command.diagnostics.condition < 1e4);
}

#[test]
fn crane_payload_task_two_step_mlm_commands_nothing_at_rest() {
    // The same rank deficiency, solved in the least-squares sense: the
    // matrix has rank 3 of 4, the minimum-norm answer has xc'' = 0, so
    // u = 0 at every step, the crane never moves and sigma stays at
    // 0.05 m while zd moves to 1 m: B, without any singular report.
    let s = crane(CraneTask::PayloadPosition, Method::TwoStepMlm);
    let (q, qd) = s.initial_state();
    let command = AnyController::new(&s)
        .step(&q, &qd, 0.0)
        .expect("least squares");
    assert_eq!(command.u[0], 0.0);
    assert_eq!(command.diagnostics.rank, 3);
    let r = ctc::run(&s);
    assert_eq!((r.letter, r.ending), (Letter::B, Ending::Completed));
    assert!(r
        .trace
        .rows()
        .take(r.trace.len() - 1)
        .all(|row| row.u[0] == 0.0));
    // (Exactly at rest in the run measured; 1e-12 m leaves room for a
    // reordering of the plant's arithmetic.)
    let moved = r
        .trace
        .rows()
        .map(|row| max_difference(&row.q, &q).max(max_difference(&row.qd, &qd)));
    assert!(moved.fold(0.0, f64::max) < 1e-12);
    let zd_end = s.trajectory.position(s.horizon);
    assert!(
        (r.final_sigma - (q[1] - zd_end)).abs() < 1e-12,
        "{}",
        r.final_sigma
    );
}

#[test]
fn crane_payload_task_mlm_from_a_tilted_cable_escapes_in_finite_time() {
    // From a tilted cable at rest both MLM matrices are regular and sigma
    // follows the servo law, but the internal dynamics are not: holding
    // the payload's horizontal motion, the tension needed, lambda =
    // -mp xp'' / (2 (xp - xc)), lets the payload swing down, the cart runs
    // under it, the cable turns vertical and the force needed grows
    // without bound at t ~ 0.12 s. The escape time does not depend on h
    // (0.133 s at h = 1e-3, 0.134 s at 1e-4, 0.121 s at 1e-5): it is the
    // method's continuous-time behaviour, not the discretization, and no
    // step is reported singular on the way. Backward Euler from the same
    // start drives sigma to zero.
    let tilt = 0.3_f64;
    let q0 = vec![0.0, tilt.sin(), -tilt.cos()];
    for method in [Method::TwoStepMlm, Method::OneStepMlm] {
        let mut escape = Vec::new();
        for h in [1e-3, 1e-4] {
            let mut s = crane(CraneTask::PayloadPosition, method);
            s.h = h;
            s.horizon = 1.0;
            s.initial.q = Some(q0.clone());
            let r = ctc::run(&s);
            assert_eq!(r.letter, Letter::B, "{method:?} h={h}: {:?}", r.ending);
            let Ending::Failed { t } = r.ending else {
                panic!("{method:?} h={h}: expected divergence, got {:?}", r.ending)
            };
            // The payload cannot reach the bottom of its circle (0.045 m
            // lower) much before free fall would take it there, 0.095 s.
            assert!((0.08..=0.2).contains(&t), "{method:?} h={h}: escape at {t}");
            assert!(
                r.trace
                    .rows()
                    .take(r.trace.len() - 1)
                    .all(|row| row.u[0].is_finite()),
                "{method:?}: a NaN command"
            );
            // Until then sigma follows the servo law (first order in h).
            let s0 = q0[1] - s.trajectory.position(0.0);
            for row in r.trace.rows().filter(|row| row.t <= 0.08) {
                let e = (row.sigma - analytic_sigma(s0, row.t)).abs();
                assert!(
                    e <= 0.1 * h,
                    "{method:?} h={h} t={}: sigma error {e:e}",
                    row.t
                );
            }
            escape.push(t);
        }
        assert!(
            (escape[0] - escape[1]).abs() < 0.02,
            "{method:?}: escape times {escape:?}"
        );
    }
    let mut be = crane(CraneTask::PayloadPosition, Method::BackwardEuler);
    be.initial.q = Some(q0.clone());
    let r = ctc::run(&be);
    assert_eq!((r.letter, r.ending), (Letter::A, Ending::Completed));
}

// ------------------------------------------------------------------ the plant

/// d = 0 in the chains (u = 0 is applied by the tests), for the controller's
/// model and the plant's alike.
fn undamped(s: &Scenario) -> Scenario {
    let mut s = s.clone();
    let undamp = |spec: ModelSpec| match spec {
        ModelSpec::Chain {
            mut params,
            coordinates,
        } => {
            params.d = 0.0;
            ModelSpec::Chain {
                params,
                coordinates,
            }
        }
        ModelSpec::NChain { mut params } => {
            params.d = 0.0;
            ModelSpec::NChain { params }
        }
        crane => crane,
    };
    s.model = undamp(s.model.clone());
    s.plant_model = undamp(s.plant_model.clone());
    s
}

/// The potential energy of the plant's model at the descriptor position q.
/// The springs have zero rest length in the models (force k (z_i -
/// z_(i+1)), the static deflection is part of the rest configuration), so
/// a spring stores 1/2 k (z_i - z_(i+1))^2; gravity m g z per mass. The
/// chain's heights come from its coordinates (relative ones are summed).
fn potential(s: &Scenario, q: &[f64]) -> f64 {
    match &s.plant_model {
        &ModelSpec::Chain {
            params: p,
            coordinates,
        } => {
            let z = coordinates.to_absolute(&Vector::<3>::from_column_slice(q));
            0.5 * p.k * (z[0] - z[1]).powi(2) + p.g * (p.m1 * z[0] + p.m2 * z[1] + p.m3 * z[2])
        }
        ModelSpec::Crane { params: p } => p.mp * p.g * q[2],
        ModelSpec::File { .. } | ModelSpec::Robot { .. } => {
            unreachable!("the free-run tests use the built-in models")
        }
        ModelSpec::NChain { params: p } => {
            let n = p.masses;
            let springs: f64 = (0..n - 2)
                .map(|i| 0.5 * p.k * (q[i] - q[i + 1]).powi(2))
                .sum();
            springs + p.mass * p.g * q.iter().sum::<f64>()
        }
    }
}

/// A descriptor state (q, q').
type State = (Vec<f64>, Vec<f64>);

/// A free run with u = 0: (final descriptor position, velocity), max
/// |E - E0|, max constraint drift, max kinetic + |potential| seen (the
/// energy scale). E is the simulator's kinetic energy 1/2 q'^T M(q) q' plus
/// the model's potential computed here.
fn free_run(
    s: &Scenario,
    h: f64,
    substeps: u32,
    horizon: f64,
    start: &State,
) -> (Vec<f64>, Vec<f64>, f64, f64, f64) {
    let mut s = s.clone();
    s.h = h;
    s.plant_substeps = substeps;
    let mut plant = Simulator::new(&s);
    plant.set_descriptor_state(&start.0, &start.1);
    let zero = vec![0.0; s.sizes().l];
    let energy = |plant: &mut Simulator| {
        let kinetic = plant.kinetic_energy();
        let potential = potential(&s, plant.state().0);
        (kinetic + potential, kinetic.abs() + potential.abs())
    };
    let (e0, scale0) = energy(&mut plant);
    let (mut de, mut drift, mut scale) = (0.0_f64, plant.constraint_drift(), scale0);
    for _ in 0..(horizon / h).round() as usize {
        plant.advance(&zero);
        let (e, parts) = energy(&mut plant);
        de = de.max((e - e0).abs());
        drift = drift.max(plant.constraint_drift());
        // Kinetic and potential parts separately: their sum can cancel.
        scale = scale.max(parts);
    }
    let (x, v) = plant.state();
    (x.to_vec(), v.to_vec(), de, drift, scale)
}

/// The chain in both coordinate sets from the canonical start, the N-mass
/// chain (N = 6) from its start, and the crane swinging from 0.5 rad with
/// the cart moving: linear models with constant and with coupled mass
/// matrices, and the nonlinear constrained case.
fn plant_cases() -> Vec<(&'static str, Scenario, State)> {
    let relative = undamped(&canonical());
    let absolute = relative.with_cell(
        ChainCoordinates::Absolute,
        ChainTask::NonCollocated1,
        Method::BackwardEuler,
    );
    let nchain = undamped(&Scenario::load(scenario("nchain.toml")).expect("nchain scenario loads"));
    let crane = crane(CraneTask::CartPosition, Method::BackwardEuler);
    let angle = 0.5_f64;
    let crane_start = (vec![0.0, angle.sin(), -angle.cos()], vec![0.2, 0.2, 0.0]);
    vec![
        ("chain relative", relative.clone(), relative.initial_state()),
        ("chain absolute", absolute.clone(), absolute.initial_state()),
        ("nchain N=6", nchain.clone(), nchain.initial_state()),
        ("crane", crane, crane_start),
    ]
}

#[test]
fn plant_conserves_energy_without_damping_and_force() {
    for (name, s, start) in plant_cases() {
        let (_, _, de, drift, scale) = free_run(&s, s.h, s.plant_substeps, s.horizon, &start);
        // RK4's energy error at the canonical sub-step h/4 = 2.5e-4 s is
        // ~C dt^5 ~ 1e-14 J (extrapolated from the convergence test below),
        // so what remains is rounding: a few ulps of the energy scale per
        // sub-step, a random walk over 6e4 sub-steps ~ 250 * 4 eps * scale
        // ~ 2e-13 scale. Allow 1e-12 of the scale (the chains fall freely,
        // their scales reach 6.5e4 J (3 masses) and 1.3e5 J (6); the crane's
        // is ~10 J). Measured: 7e-15 to 1.5e-14 of the scale for the chains,
        // 7e-15 for the crane.
        assert!(
            de <= 1e-12 * scale,
            "{name}: |dE| = {de:e}, scale {scale:e}"
        );
        assert!(drift < DRIFT_LIMIT, "{name}: drift {drift:e}");
        println!("{name}: max |E - E0| = {de:.3e} J (scale {scale:.3e}), drift {drift:.1e}");
    }
}

#[test]
fn halving_the_plant_sub_step_shows_fourth_order_convergence() {
    // Coarse periods (h = 20 ms, 1/2/4 sub-steps) put the error well above
    // rounding; the reference is 64 sub-steps (error 4^-... ~ 1e-10 of the
    // 1-sub-step error). RK4: the state error falls 2^4 = 16x per halving
    // (allow 10..24: the O(dt^5) term at dt = 20 ms is a few per cent;
    // measured 15.65-16.02). The energy error falls at least as fast: at
    // the integrator's order or better (measured ~32x: on oscillations
    // RK4's amplitude error is O(dt^5) per unit time), allow 16..40.
    let h = 0.02;
    let horizon = 10.0;
    for (name, s, start) in plant_cases() {
        let (xr, vr, _, _, _) = free_run(&s, h, 64, horizon, &start);
        let mut state_errors = Vec::new();
        let mut energy_errors = Vec::new();
        for substeps in [1, 2, 4] {
            let (x, v, de, drift, _) = free_run(&s, h, substeps, horizon, &start);
            state_errors.push(max_difference(&x, &xr).max(max_difference(&v, &vr)));
            energy_errors.push(de);
            assert!(
                drift < DRIFT_LIMIT,
                "{name}: drift {drift:e} with {substeps} sub-steps"
            );
        }
        println!("{name}: state errors {state_errors:?}, energy errors {energy_errors:?}");
        for k in 0..2 {
            let state_ratio = state_errors[k] / state_errors[k + 1];
            let energy_ratio = energy_errors[k] / energy_errors[k + 1];
            assert!(
                (10.0..=24.0).contains(&state_ratio),
                "{name}: state ratio {state_ratio}"
            );
            assert!(
                (16.0..=40.0).contains(&energy_ratio),
                "{name}: energy ratio {energy_ratio}"
            );
        }
    }
}

/// The Newton Jacobian mixes units (positions, momenta per h, the servo row
/// per h^2); equilibrated, its condition is moderate, so regular steps take
/// the LU path and only a genuinely ill-conditioned one may fall back to the SVD.
#[test]
fn crane_backward_euler_steps_take_the_lu_path() {
    for task in [CraneTask::CartPosition, CraneTask::PayloadPosition] {
        let s = crane(task, Method::BackwardEuler);
        let mut controller = AnyController::new(&s);
        let mut plant = Simulator::new(&s);
        let (mut svd_steps, mut worst) = (0, 0.0_f64);
        for _ in 0..s.steps() {
            let m = plant.measure();
            let command = controller.step(&m.q, &m.qd, m.t).expect("crane BE steps");
            svd_steps += command.diagnostics.used_svd as usize;
            worst = worst.max(command.diagnostics.condition);
            plant.advance(&command.u);
        }
        // Measured on the reduced (y, u, lambda) system with the O(n^2)
        // condition estimate: no SVD step on the cart task (condition up to
        // 6.6), one on the payload task (the cold first step; up to 6.7e5).
        println!("{task:?}: {svd_steps} SVD steps, worst condition {worst:.3e}");
        assert!(svd_steps <= 1, "{task:?}: {svd_steps} SVD steps");
        assert!(worst < 1e8, "{task:?}: condition {worst:.2e}");
    }
}

/// A linear model's plant period is one affine map (plant/src/period_map.rs),
/// taken from the RK4 sub-steps and projections: under a varying input it
/// gives what those sub-steps give, to rounding, in both coordinate sets.
#[test]
fn the_affine_period_map_equals_the_rk4_substeps_it_was_taken_from() {
    let absolute = canonical().with_cell(
        ChainCoordinates::Absolute,
        ChainTask::Collocated,
        Method::OneStepMlm,
    );
    for s in [canonical(), absolute] {
        let mut plant = Simulator::new(&s);
        let mut integrator = ctc_plant::integrator::Integrator::new(s.plant_equations());
        let (q, qd) = plant.state();
        let (mut q, mut qd) = (q.to_vec(), qd.to_vec());
        let dt = s.h / s.plant_substeps as f64;
        let mut worst = 0.0_f64;
        for i in 0..2000 {
            let u = [20.0 * (i as f64 * 0.01).sin() - 30.0];
            plant.advance(&u);
            for _ in 0..s.plant_substeps {
                integrator.rk4_step(&mut q, &mut qd, &u, dt);
            }
            let (pq, pqd) = plant.state();
            let scale = 1.0 + amax(&q).max(amax(&qd));
            worst = worst.max(max_difference(pq, &q).max(max_difference(pqd, &qd)) / scale);
        }
        assert!(
            worst < 1e-12,
            "{}: the period map departs from its sub-steps by {worst:e}",
            s.name
        );
        assert!(
            plant.constraint_drift() < 1e-12,
            "{}",
            plant.constraint_drift()
        );
    }
}
