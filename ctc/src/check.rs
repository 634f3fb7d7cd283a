//! `ctc check`: before any run, predict each method's letter (SPEC §3) from
//! the structure of its equations: the rank and conditioning of the 1-step
//! hyper-matrix and of the 2-step system at the initial state and along the
//! desired trajectory, whether the 2-step null-space projection loses the
//! servo constraint, the inertial coupling between the controlled and the
//! actuated coordinates, and the eigenvalues of the closed loop over one
//! period: exact for linear models, the linearisation at the rest states
//! the task starts and ends in for nonlinear ones. Where no criterion
//! decides, the prediction is "cannot predict" with the reason.

use std::fmt::Write;

use ctc_controller::any::Carried;
use ctc_controller::{AnyController, Controller, StepError};
use ctc_plant::Simulator;
use ctc_shared::classify::{SIGMA_TOLERANCE, STATE_BOUND, TAIL_FRACTION};
use ctc_shared::scenario::{Letter, Method, ModelSpec, Scenario};
use ctc_shared::trajectory::Trajectory;
use ctc_shared::{AnyModel, LinearServo, ModelData};
use nalgebra::{Complex, DMatrix, DVector};

use crate::linearise::{holding_input, linearise, relative_degree, RelativeDegree};

/// Points of the desired trajectory at which the matrices are checked.
pub const TRAJECTORY_SAMPLES: usize = 20;
/// Singular values at or below this fraction of the largest count as zero.
pub const RANK_TOLERANCE: f64 = 1e-9;
/// Eigenvalues of the one-period map below this are the projection onto
/// the constraints (directions off the manifold), not dynamics.
const PROJECTION_EIGENVALUE: f64 = 1e-6;

/// Rank and condition of one matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conditioning {
    pub size: usize,
    pub rank: usize,
    pub condition: f64,
}

fn conditioning(a: &DMatrix<f64>) -> Conditioning {
    let (r, c) = a.shape();
    let s = a.clone().singular_values();
    let max = s.max();
    let rank = s.iter().filter(|v| **v > RANK_TOLERANCE * max).count();
    let min = s.min();
    Conditioning {
        size: r.min(c),
        rank,
        condition: if min > 0.0 { max / min } else { f64::INFINITY },
    }
}

/// The worst conditioning seen over the sampled states.
fn worst(a: Conditioning, b: Conditioning) -> Conditioning {
    if (b.rank, -b.condition) < (a.rank, -a.condition) {
        b
    } else {
        a
    }
}

/// The prediction for one method, with its reasons.
#[derive(Clone, Debug)]
pub struct MethodCheck {
    pub method: Method,
    /// None: check cannot predict (the reason says why).
    pub predicted: Option<Letter>,
    pub reason: String,
    /// Worst rank/condition of the method's matrix over the sampled states.
    pub matrix: Option<Conditioning>,
    /// Linear models: eigenvalues of the closed loop over one period.
    pub eigenvalues: Vec<Complex<f64>>,
}

/// Everything `check` found for one scenario.
#[derive(Clone, Debug)]
pub struct CheckReport {
    pub scenario: String,
    /// Largest |M_ij| between a coordinate the servo constraint reads and an actuated one.
    pub mass_coupling: f64,
    /// |d sigma'' / d u| at the initial state with the constraints enforced:
    /// zero means the input reaches the servo constraint only through
    /// springs and dampers (relative degree above two).
    pub input_to_servo_acceleration: f64,
    /// Each servo row's relative degree against its trajectory's smoothness.
    pub smoothness: Vec<Smoothness>,
    pub methods: Vec<MethodCheck>,
}

/// One servo row: its relative degree (from the model's linearisation at
/// the sampled states, [`crate::linearise::relative_degree`]) against the
/// continuous derivatives of its z_d, and the peak input the exact inverse
/// dynamics needs along z_d by the leading-term estimate of [`smoothness`].
#[derive(Clone, Debug, PartialEq)]
pub struct Smoothness {
    pub row: usize,
    /// The largest relative degree over the sampled states (None: the input
    /// reaches no derivative of this output).
    pub relative_degree: Option<usize>,
    /// |d y^(k)/du| at the sampled state of that degree where it is smallest.
    pub gain: f64,
    /// Continuous derivatives of z_d (None: all).
    pub continuous_derivatives: Option<u32>,
    /// Predicted peak |u| of the exact inverse dynamics along z_d.
    pub peak_input: f64,
    /// Set when z_d is less smooth than the relative degree needs.
    pub warning: Option<String>,
}

impl CheckReport {
    /// The warnings (a trajectory less smooth than its task needs).
    pub fn warnings(&self) -> Vec<&str> {
        self.smoothness
            .iter()
            .filter_map(|s| s.warning.as_deref())
            .collect()
    }
}

/// Analyses `scenario` for all three methods (its own method is ignored).
pub fn check(scenario: &Scenario) -> CheckReport {
    let model = scenario.model();
    let servo = scenario.servo();
    let (q0, qd0) = scenario.initial_state();
    let samples = states_along_trajectory(scenario);
    CheckReport {
        scenario: scenario.name.clone(),
        mass_coupling: mass_coupling(&model, &servo, &q0),
        input_to_servo_acceleration: input_to_servo_acceleration(&model, &servo, &q0),
        smoothness: smoothness(&model, &servo, &samples, scenario.h),
        methods: Method::ALL
            .into_iter()
            .map(|method| {
                let mut s = scenario.clone();
                s.controller.method = method;
                check_method(&s, &q0, &qd0, &samples)
            })
            .collect(),
    }
}

type State = (Vec<f64>, Vec<f64>, f64);

/// The initial state, then states at rest on the servo constraint at
/// `TRAJECTORY_SAMPLES` times of the desired trajectory.
fn states_along_trajectory(scenario: &Scenario) -> Vec<State> {
    let (q0, qd0) = scenario.initial_state();
    let mut states = vec![(q0, qd0, 0.0)];
    for k in 1..=TRAJECTORY_SAMPLES {
        let t = scenario.horizon * k as f64 / TRAJECTORY_SAMPLES as f64;
        let on_servo = regulated_at(scenario, scenario.trajectory.position(t));
        // The rest state that holds the servo constraint (the translated
        // rest state where the statics do not converge).
        let (guess, qd) = on_servo.initial_state();
        let q = rest_on_servo(&on_servo, &guess).map_or(guess, |(q, _)| q);
        states.push((q, qd, t));
    }
    states
}

/// Samples of the move at which the smooth part of z_d^(k) is evaluated.
const MOVE_SAMPLES: usize = 2000;

/// Each servo row's relative degree k (the largest over `samples`, each
/// linearised at its holding input) against its z_d's r continuous
/// derivatives, and the peak input the exact inverse dynamics needs.
///
/// The estimate is the leading term of the inverse dynamics,
/// u = z_d^(k) / (c A^(k-1) B) + (terms in the state): with r >= k,
/// z_d^(k) is bounded and its peak over the move counts; with r < k,
/// z_d^(r+1) jumps by J at the ends, so z_d^(k) is an impulse of order
/// k - r - 1, which a controller sampling every h sees as J / h^(k-r-1)
/// in one period (the force it asks for at the start of the move). The
/// state terms are of the size of the holding force and are left out.
fn smoothness(model: &AnyModel, servo: &LinearServo, samples: &[State], h: f64) -> Vec<Smoothness> {
    let rows = servo.rows();
    let mut degrees: Vec<Option<RelativeDegree>> = vec![None; rows];
    let mut reached = vec![true; rows];
    for (q, qd, _) in samples {
        let u = holding_input(model, q, qd);
        let Some(lin) = linearise(model, q, qd, &u) else {
            continue;
        };
        for (i, best) in degrees.iter_mut().enumerate() {
            let s: Vec<f64> = servo.selection.row(i).iter().copied().collect();
            match relative_degree(&lin, &s) {
                None => reached[i] = false,
                Some(d) => {
                    let worse = best.as_ref().is_none_or(|b| {
                        d.degree > b.degree || (d.degree == b.degree && d.gain < b.gain)
                    });
                    if worse {
                        *best = Some(d);
                    }
                }
            }
        }
    }
    (0..rows)
        .map(|i| {
            let z = servo.desired[i];
            let w = servo.weights[i].abs();
            let continuous = z.continuous_derivatives();
            let Some(d) = degrees[i].clone().filter(|_| reached[i]) else {
                return Smoothness {
                    row: i,
                    relative_degree: None,
                    gain: 0.0,
                    continuous_derivatives: continuous,
                    peak_input: f64::INFINITY,
                    warning: Some(format!(
                        "servo row {i}: no derivative of the output is moved by the input \
                         (S A^(k-1) B = 0 for every k <= 2n at some sampled state)"
                    )),
                };
            };
            let k = d.degree as u32;
            let smooth_peak = (0..=MOVE_SAMPLES)
                .filter_map(|j| {
                    let (start, duration) = move_window(&z)?;
                    let t = start + duration * j as f64 / MOVE_SAMPLES as f64;
                    Some(z.derivative(k, t).abs())
                })
                .fold(0.0, f64::max);
            let (impulse, warning) = match (continuous, z.first_jump()) {
                (Some(r), Some((first, jump))) if r < k => {
                    let order = (k - r - 1) as i32;
                    let impulse = jump / h.powi(order);
                    let peak = w * smooth_peak.max(impulse) / d.gain;
                    (
                        impulse,
                        Some(format!(
                            "servo row {i}: the trajectory is less smooth than the task needs: \
                             relative degree {k} (the smallest k with S A^(k-1) B != 0 along the \
                             sampled states, |d y^({k})/du| = {:.3e}) but z_d has {r} continuous \
                             derivatives (its derivative {first} jumps by {jump:.3e} at the ends); \
                             the exact inverse dynamics needs z_d^({k}), about {jump:.3e} / h^{order} \
                             = {impulse:.3e} in one period, so a peak input of about {peak:.3e}; \
                             use kind = \"smooth\" with order >= {k}",
                            d.gain
                        )),
                    )
                }
                _ => (0.0, None),
            };
            Smoothness {
                row: i,
                relative_degree: Some(d.degree),
                gain: d.gain,
                continuous_derivatives: continuous,
                peak_input: w * smooth_peak.max(impulse) / d.gain,
                warning,
            }
        })
        .collect()
}

/// (start, duration) of a rest-to-rest move; a sine's first period; None for a constant.
fn move_window(z: &Trajectory) -> Option<(f64, f64)> {
    match *z {
        Trajectory::Quintic {
            start, duration, ..
        }
        | Trajectory::Smooth {
            start, duration, ..
        } => Some((start, duration)),
        Trajectory::Sine { frequency, .. } if frequency > 0.0 => Some((0.0, 1.0 / frequency)),
        _ => None,
    }
}

fn mass_coupling(model: &AnyModel, servo: &LinearServo, q: &[f64]) -> f64 {
    let mut data = ModelData::new(model);
    data.dynamics(model, q, &vec![0.0; q.len()]);
    let (m, h, s) = (&data.mass, &data.input, &servo.selection);
    let n = q.len();
    let mut coupling = 0.0_f64;
    for i in (0..n).filter(|i| s.column(*i).amax() != 0.0) {
        for j in (0..n).filter(|j| h.row(*j).amax() != 0.0) {
            coupling = coupling.max(m[(i, j)].abs());
        }
    }
    coupling
}

fn input_to_servo_acceleration(model: &AnyModel, servo: &LinearServo, q: &[f64]) -> f64 {
    let mut data = ModelData::new(model);
    data.dynamics(model, q, &vec![0.0; q.len()]);
    let Some(m_inv) = data.mass.clone().try_inverse() else {
        return f64::NAN;
    };
    let g = &data.constraint_jacobian;
    let schur = g * &m_inv * g.transpose();
    let Some(schur_inv) = schur.try_inverse() else {
        return f64::NAN;
    };
    // Accelerations that respect the constraints, per unit input.
    let projected = &m_inv - &m_inv * g.transpose() * schur_inv * g * &m_inv;
    (&servo.selection * projected * &data.input).amax()
}

fn check_method(scenario: &Scenario, q0: &[f64], qd0: &[f64], samples: &[State]) -> MethodCheck {
    let method = scenario.controller.method;
    let mut matrix: Option<Conditioning> = None;
    // (sample, t, condition); sample 0 is the actual initial state.
    let mut singular_at: Option<(usize, f64, f64)> = None;
    let mut servo_lost: Option<(f64, String)> = None;
    for (k, (q, qd, t)) in samples.iter().enumerate() {
        let mut controller = AnyController::new(scenario);
        let result = controller.step(q, qd, *t);
        if let Err(StepError::Singular { condition }) = result {
            singular_at.get_or_insert((k, *t, condition));
        }
        let c = match &controller {
            AnyController::OneStep(c) => conditioning(&c.matrix()),
            AnyController::TwoStep(c) => {
                if let Some(lost) = lost_servo(c.matrix(), scenario.sizes().l) {
                    servo_lost.get_or_insert((*t, lost));
                }
                conditioning(c.matrix())
            }
            AnyController::BackwardEuler(c) => conditioning(c.jacobian()),
        };
        matrix = Some(matrix.map_or(c, |m| worst(m, c)));
    }
    let mut eigenvalues = Vec::new();
    let why_singular = if method == Method::OneStepMlm {
        "the servo constraint does not reach the input within one derivative"
    } else {
        "no unique command"
    };
    let (predicted, reason) = if let Some((0, t, condition)) = singular_at {
        // The run's first step is this one: it stops at once.
        (
            Some(Letter::C),
            format!(
                "the {} matrix is singular at t = {t} s (condition {condition:.1e}): {why_singular}",
                matrix_name(method),
            ),
        )
    } else if let Some((t, lost)) = servo_lost {
        (
            Some(Letter::B),
            format!("the null-space projection loses the servo constraint at t = {t} s: {lost}"),
        )
    } else if let Some((_, t, condition)) = singular_at {
        // Regular where the run starts: it runs toward the singular
        // configuration, whose input is unbounded, and fails before it.
        (
            Some(Letter::B),
            format!(
                "the {} matrix is regular at the initial state but singular at the rest state \
                 of the desired motion at t = {t} s (condition {condition:.1e}: {why_singular}): \
                 the input grows without bound as the run approaches it",
                matrix_name(method),
            ),
        )
    } else {
        let linear = match &scenario.model {
            ModelSpec::Chain { .. } | ModelSpec::NChain { .. } => true,
            ModelSpec::File { model } => model.equations.is_linear(),
            ModelSpec::Crane { .. } => false,
        };
        let (letter, reason, values) = if linear {
            let (letter, reason, values) = closed_loop(scenario, q0, qd0);
            (Some(letter), reason, values)
        } else {
            linearised_loop(scenario, q0, qd0)
        };
        eigenvalues = values;
        (letter, reason)
    };
    MethodCheck {
        method,
        predicted,
        reason,
        matrix,
        eigenvalues,
    }
}

fn matrix_name(method: Method) -> &'static str {
    match method {
        Method::BackwardEuler => "Newton Jacobian",
        Method::TwoStepMlm => "2-step",
        Method::OneStepMlm => "1-step hyper-",
    }
}

/// The 2-step system `[V M, V phi_q^T; phi_q, 0; sigma_q, 0]`: if it is rank
/// deficient such that one of its `servo_rows` servo rows (the last ones)
/// is not in its range, the least-squares solution does not enforce that
/// row of the servo constraint. Names the row and the unknowns whose columns
/// are zero (the paper's explanation of its B cells).
fn lost_servo(a: &DMatrix<f64>, servo_rows: usize) -> Option<String> {
    let k = a.nrows();
    let svd = a.clone().svd(true, false);
    let u = svd.u?;
    let max = svd.singular_values.max();
    // The part of each servo row's unit vector outside the range of the matrix.
    let outside = |row: usize| {
        let mut e = DVector::<f64>::zeros(k);
        e[row] = 1.0;
        let mut rest = e.clone();
        for (i, s) in svd.singular_values.iter().enumerate() {
            if *s > RANK_TOLERANCE * max {
                let ui = u.column(i);
                rest -= ui * ui.dot(&e);
            }
        }
        rest.norm()
    };
    let lost: Vec<usize> = (k.saturating_sub(servo_rows)..k)
        .filter(|row| outside(*row) >= 1e-6)
        .collect();
    let zero: Vec<String> = (0..k)
        .filter(|j| a.column(*j).amax() <= RANK_TOLERANCE * a.amax())
        .map(|j| format!("unknown {j}"))
        .collect();
    // Rank deficiency alone is the non-collocated 2-step system by
    // construction: its least-squares answer may still converge (the linear
    // analysis decides). A zero column means an acceleration the servo
    // constraint needs is absent from the projected equations altogether.
    if lost.is_empty() || zero.is_empty() {
        return None;
    }
    let rows: Vec<String> = lost
        .iter()
        .map(|r| (r + servo_rows - k).to_string())
        .collect();
    Some(format!(
        "rank {} of {k}, servo row {} outside its range, zero column of {}: that acceleration is left to the minimum-norm answer",
        conditioning(a).rank,
        rows.join(", "),
        zero.join(", ")
    ))
}

/// The scenario regulated at `value`: z_d held there, started on it.
fn regulated_at(scenario: &Scenario, value: f64) -> Scenario {
    let mut regulated = scenario.clone();
    regulated.trajectory = Trajectory::Constant { value };
    regulated.initial.sigma = 0.0;
    regulated.initial.q = None;
    regulated.initial.qd = None;
    regulated
}

/// The letter a run gives a failed controller step (as `classify` does).
fn step_failure(error: &StepError) -> Letter {
    match error {
        StepError::Singular { .. } => Letter::C,
        _ => Letter::B,
    }
}

/// Perturbation of the state for the one-period map's central differences.
const MAP_STEP: f64 = 1e-6;
/// The coarser step the nonlinear analysis compares with.
const COARSE_MAP_STEP: f64 = 1e-5;

/// The one-period map of the closed loop (controller step, zero-order hold,
/// plant period) of `regulated` around `x_eq`, by central differences
/// (exact up to rounding for a linear loop, the linearisation otherwise).
/// A controller step that fails there is the letter the run's failure
/// would be, with the error.
fn period_map(
    regulated: &Scenario,
    x_eq: &DVector<f64>,
    warm: Option<&Carried>,
    step: f64,
) -> Result<DMatrix<f64>, (Letter, String)> {
    let n = x_eq.len() / 2;
    let period = |x: &DVector<f64>| -> Result<DVector<f64>, StepError> {
        let mut plant = Simulator::new(regulated);
        plant.set_descriptor_state(&x.as_slice()[..n], &x.as_slice()[n..]);
        let m = plant.measure();
        let mut controller = AnyController::new(regulated);
        if let Some(w) = warm {
            controller.restore(w);
        }
        let u = controller.step(&m.q, &m.qd, m.t)?.u;
        plant.advance(&u);
        let m = plant.measure();
        Ok(join(&m.q, &m.qd))
    };
    let mut map = DMatrix::<f64>::zeros(2 * n, 2 * n);
    for j in 0..2 * n {
        let mut plus = x_eq.clone();
        let mut minus = x_eq.clone();
        plus[j] += step;
        minus[j] -= step;
        match (period(&plus), period(&minus)) {
            (Ok(p), Ok(m)) => map.set_column(j, &((p - m) / (2.0 * step))),
            (Err(e), _) | (_, Err(e)) => {
                return Err((
                    step_failure(&e),
                    format!(
                        "the controller fails {step:e} from the rest state (state entry {j}): {e}"
                    ),
                ))
            }
        }
    }
    Ok(map)
}

/// The largest eigenvalue modulus of a one-period map, leaving out the
/// projection onto the constraints (moduli below `PROJECTION_EIGENVALUE`).
fn spectral_radius(eigenvalues: &[Complex<f64>]) -> f64 {
    eigenvalues
        .iter()
        .map(|e| e.norm())
        .filter(|r| *r > PROJECTION_EIGENVALUE)
        .fold(0.0, f64::max)
}

/// What the map does to the initial perturbation over the horizon: B when
/// the state leaves `STATE_BOUND`, else the tail's largest servo error.
fn propagate(
    scenario: &Scenario,
    map: &DMatrix<f64>,
    selection: &DMatrix<f64>,
    mut dx: DVector<f64>,
) -> Result<f64, ()> {
    let n = dx.len() / 2;
    let steps = scenario.steps();
    let tail_start = ((1.0 - TAIL_FRACTION) * steps as f64) as usize;
    let mut tail_max = 0.0_f64;
    for k in 0..=steps {
        if dx.amax() > STATE_BOUND {
            return Err(());
        }
        if k >= tail_start {
            let q = dx.rows(0, n);
            tail_max = tail_max.max((selection * q).amax());
        }
        dx = map * dx;
    }
    Ok(tail_max)
}

/// Linear models: the one-period map of the closed loop around the
/// servo-satisfying rest state; its eigenvalues, and the servo error it
/// predicts from the initial state.
fn closed_loop(
    scenario: &Scenario,
    q0: &[f64],
    qd0: &[f64],
) -> (Letter, String, Vec<Complex<f64>>) {
    let regulated = regulated_at(scenario, scenario.trajectory.position(0.0));
    let (q_eq, qd_eq) = regulated.initial_state();
    let x_eq = join(&q_eq, &qd_eq);
    let map = match period_map(&regulated, &x_eq, None, MAP_STEP) {
        Ok(map) => map,
        Err((letter, reason)) => return (letter, reason, Vec::new()),
    };
    let eigenvalues: Vec<Complex<f64>> = map.complex_eigenvalues().iter().copied().collect();
    let radius = spectral_radius(&eigenvalues);
    let rate = radius.ln() / scenario.h;
    let selection = regulated.servo().selection;
    let dx = join(q0, qd0) - &x_eq;
    let Ok(tail_max) = propagate(scenario, &map, &selection, dx) else {
        return (
            Letter::B,
            format!(
                "unstable closed loop: spectral radius {radius:.6} per period ({rate:+.3} /s); diverges"
            ),
            eigenvalues,
        );
    };
    let summary = format!(
        "spectral radius {radius:.6} per period ({rate:+.3} /s), predicted tail max |sigma| {tail_max:.1e} m"
    );
    if tail_max < SIGMA_TOLERANCE {
        (
            Letter::A,
            format!("stable closed loop: {summary}"),
            eigenvalues,
        )
    } else {
        (
            Letter::B,
            format!("the servo error is not driven to zero: {summary}"),
            eigenvalues,
        )
    }
}

/// Growth over the horizon beyond which an unstable mode of the linearised
/// loop decides B for a nonlinear model: an excitation of 1 um (the size
/// the motion's nonlinear terms and the Newton tolerance leave, far below
/// the move itself) then reaches the tail tolerance of 1e-3 m.
pub const GROWTH_LIMIT: f64 = 1e3;

/// How far the spectral radii of the one-period maps taken over
/// `MAP_STEP` and `COARSE_MAP_STEP` may differ for the loop to count as
/// differentiable at a rest state (smooth loops measured below 2e-6).
pub const SMOOTH_RADIUS: f64 = 1e-4;

/// One rest state's analysis: z_d there, its map over `MAP_STEP`, the
/// spectral radii over `MAP_STEP` and `COARSE_MAP_STEP`, the state.
struct RestLoop {
    value: f64,
    t: f64,
    map: DMatrix<f64>,
    radius: f64,
    coarse_radius: f64,
    x_eq: DVector<f64>,
    eigenvalues: Vec<Complex<f64>>,
}

/// Nonlinear models: the same one-period map for the linearisation of the
/// loop regulated at the rest states the task starts and ends in (z_d(0)
/// and z_d at the horizon, each found by `rest_on_servo`, the controller
/// warm-started with the input and multipliers that hold it, Newton to
/// 1e-13): the letter a failed step gives when a controller step fails
/// next to one; B when its spectral radius r grows a perturbation by more
/// than `GROWTH_LIMIT` over the horizon (r^steps); else the initial
/// perturbation propagated through the start's map as for a linear model.
/// The map is taken over two step sizes: where the radii differ (the loop
/// is not differentiable there, e.g. a Newton Jacobian singular at rest)
/// only growth at both sizes decides; otherwise check cannot predict. The
/// motion between the two rest states is not analysed.
fn linearised_loop(
    scenario: &Scenario,
    q0: &[f64],
    qd0: &[f64],
) -> (Option<Letter>, String, Vec<Complex<f64>>) {
    let mut analysed: Vec<RestLoop> = Vec::new();
    for t in [0.0, scenario.horizon] {
        let value = scenario.trajectory.position(t);
        if analysed.iter().any(|a| a.value == value) {
            continue;
        }
        let mut regulated = regulated_at(scenario, value);
        // Newton to rounding: the map's columns are differences of two
        // solutions 2e-6 apart, which a 1e-9 stopping rule would blur.
        regulated.controller.newton.tolerance = 1e-13;
        regulated.controller.newton.max_iterations = 50;
        let (guess, _) = regulated.initial_state();
        let Some((q_eq, warm)) = rest_on_servo(&regulated, &guess) else {
            return (
                None,
                format!(
                    "cannot predict: no rest state holds the servo constraint at z_d = {value} \
                     (Newton on the statics does not converge), so the loop is not linearised \
                     (nonlinear model)"
                ),
                Vec::new(),
            );
        };
        let x_eq = join(&q_eq, &vec![0.0; q_eq.len()]);
        let mut maps = Vec::new();
        for step in [MAP_STEP, COARSE_MAP_STEP] {
            match period_map(&regulated, &x_eq, Some(&warm), step) {
                Ok(map) => maps.push(map),
                Err((letter, reason)) => {
                    return (
                        Some(letter),
                        format!("at the rest state of z_d = {value} (t = {t} s): {reason}"),
                        Vec::new(),
                    )
                }
            }
        }
        let coarse: Vec<Complex<f64>> = maps[1].complex_eigenvalues().iter().copied().collect();
        let map = maps.swap_remove(0);
        let eigenvalues: Vec<Complex<f64>> = map.complex_eigenvalues().iter().copied().collect();
        analysed.push(RestLoop {
            value,
            t,
            radius: spectral_radius(&eigenvalues),
            coarse_radius: spectral_radius(&coarse),
            map,
            x_eq,
            eigenvalues,
        });
    }
    let steps = scenario.steps() as f64;
    let rate = |r: f64| r.ln() / scenario.h;
    let describe = |a: &RestLoop| {
        format!(
            "z_d = {}: spectral radius {:.6} per period ({:+.3} /s)",
            a.value,
            a.radius,
            rate(a.radius)
        )
    };
    let Some(worst) = analysed.iter().max_by(|a, b| a.radius.total_cmp(&b.radius)) else {
        return (
            None,
            "cannot predict: nothing to linearise".into(),
            Vec::new(),
        );
    };
    // Not differentiable at a rest state: the secant maps of both sizes must agree on growth.
    if let Some(rough) = analysed
        .iter()
        .find(|a| (a.radius - a.coarse_radius).abs() > SMOOTH_RADIUS)
    {
        let slowest = rough.radius.min(rough.coarse_radius);
        let secants = format!(
            "the loop is not differentiable at the rest state of z_d = {} (t = {} s): its \
             one-period maps over {MAP_STEP:e} and {COARSE_MAP_STEP:e} have spectral radii \
             {:.6} and {:.6}",
            rough.value, rough.t, rough.radius, rough.coarse_radius
        );
        let growth = slowest.powf(steps);
        let times = growth_text(slowest, steps);
        return if growth > GROWTH_LIMIT {
            (
                Some(Letter::B),
                format!(
                    "{secants}: perturbations of both sizes grow at least {slowest:.6} per period \
                     ({:+.3} /s), {times} times over the horizon (more than \
                     {GROWTH_LIMIT:.0e}): diverges",
                    rate(slowest)
                ),
                rough.eigenvalues.clone(),
            )
        } else {
            (
                None,
                format!("cannot predict: {secants}, so no linearisation decides"),
                rough.eigenvalues.clone(),
            )
        };
    }
    let growth = worst.radius.powf(steps);
    if growth > GROWTH_LIMIT {
        return (
            Some(Letter::B),
            format!(
                "unstable linearised closed loop at the rest state of {}: a perturbation grows \
                 {} times over the horizon (more than {GROWTH_LIMIT:.0e}): diverges",
                describe(worst),
                growth_text(worst.radius, steps)
            ),
            worst.eigenvalues.clone(),
        );
    }
    let start = &analysed[0];
    let selection = regulated_at(scenario, start.value).servo().selection;
    let dx = join(q0, qd0) - &start.x_eq;
    let summary: Vec<String> = analysed.iter().map(describe).collect();
    let basis = format!(
        "linearised closed loop at the rest states ({}; nonlinear model: the motion between \
         them is not analysed)",
        summary.join("; ")
    );
    let values = worst.eigenvalues.clone();
    match propagate(scenario, &start.map, &selection, dx) {
        Err(()) => (
            Some(Letter::B),
            format!("the initial perturbation diverges through the {basis}"),
            values,
        ),
        Ok(tail_max) if tail_max >= SIGMA_TOLERANCE => (
            Some(Letter::B),
            format!(
                "the servo error is not driven to zero: predicted tail max |sigma| {tail_max:.1e} m, {basis}"
            ),
            values,
        ),
        Ok(tail_max) => (
            Some(Letter::A),
            format!("stable {basis}, predicted tail max |sigma| {tail_max:.1e} m"),
            values,
        ),
    }
}

/// The rest state on the servo constraint of `regulated` (its z_d held):
/// q with phi(q) = 0 and sigma(q) = 0 that an input u and multipliers
/// lambda hold at rest, Q(q) - C(q, 0) + H(q) u - phi_q(q)^T lambda = 0:
/// n + m + l equations in (q, u, lambda), by Newton from `guess` with the
/// model's automatic derivatives. What a rest-to-rest motion starts and
/// ends in, for any model (a translation reaches it only for the machines
/// that have one). None when Newton does not converge.
pub fn rest_on_servo(regulated: &Scenario, guess: &[f64]) -> Option<(Vec<f64>, Carried)> {
    use ctc_shared::Equations;
    let model = regulated.model();
    let servo = regulated.servo();
    let ctc_shared::Sizes { n, m, l } = model.sizes();
    let s = n + l + m;
    let zeros = vec![0.0; n];
    let mut data = ModelData::new(&model);
    let mut q = guess.to_vec();
    let mut u = holding_input(&model, &q, &zeros);
    let mut lambda = vec![0.0; m];
    let mut sigma = vec![0.0; l];
    for _ in 0..50 {
        data.dynamics(&model, &q, &zeros);
        servo.sigma(&q, 0.0, &mut sigma);
        let force = &data.applied - &data.coupling + &data.input * DVector::from_column_slice(&u)
            - data.constraint_jacobian.transpose() * DVector::from_column_slice(&lambda);
        let mut r = DVector::<f64>::zeros(s);
        r.rows_mut(0, n).copy_from(&force);
        r.rows_mut(n, m).copy_from(&data.constraint);
        r.rows_mut(n + m, l).copy_from_slice(&sigma);
        let scale = 1.0 + data.applied.amax() + data.coupling.amax();
        if force.amax() <= 1e-12 * scale && r.rows(n, m + l).amax() <= 1e-13 {
            return Some((q, Carried { u, lambda }));
        }
        data.newton_derivatives(&model, &q, &zeros, &zeros, &u, &lambda);
        let mut j = DMatrix::<f64>::zeros(s, s);
        let dq =
            &data.applied_q - &data.coupling_q + &data.input_action_q - &data.constraint_force_q;
        j.view_mut((0, 0), (n, n)).copy_from(&dq);
        j.view_mut((0, n), (n, l)).copy_from(&data.input);
        j.view_mut((0, n + l), (n, m))
            .copy_from(&(-data.constraint_jacobian.transpose()));
        j.view_mut((n, 0), (m, n))
            .copy_from(&data.constraint_jacobian);
        j.view_mut((n + m, 0), (l, n)).copy_from(&servo.selection);
        let step = j
            .clone()
            .lu()
            .solve(&(-&r))
            .or_else(|| j.svd(true, true).solve(&(-&r), 1e-14).ok())?;
        if !step.iter().all(|v| v.is_finite()) {
            return None;
        }
        for i in 0..n {
            q[i] += step[i];
        }
        for k in 0..l {
            u[k] += step[n + k];
        }
        for c in 0..m {
            lambda[c] += step[n + l + c];
        }
    }
    None
}

/// r^steps as text (10^k beyond what an f64 holds).
fn growth_text(radius: f64, steps: f64) -> String {
    let exponent = steps * radius.log10();
    if exponent < 300.0 {
        format!("{:.1e}", radius.powf(steps))
    } else {
        format!("10^{exponent:.0}")
    }
}

/// A prediction as printed: its letter, or "?" when check cannot predict.
pub fn verdict(predicted: Option<Letter>) -> String {
    predicted.map_or("?".to_string(), |l| l.to_string())
}

fn join(q: &[f64], qd: &[f64]) -> DVector<f64> {
    DVector::from_iterator(q.len() + qd.len(), q.iter().chain(qd).copied())
}

impl std::fmt::Display for CheckReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{}", self.scenario)?;
        writeln!(
            f,
            "  inertial coupling controlled/actuated coordinates: max |M_ij| = {:.3e}",
            self.mass_coupling
        )?;
        writeln!(
            f,
            "  input to servo acceleration (constraints enforced): |d sigma''/du| = {:.3e}{}",
            self.input_to_servo_acceleration,
            if self.input_to_servo_acceleration < 1e-12 {
                "  (zero: u reaches sigma only through springs and dampers)"
            } else {
                ""
            }
        )?;
        for s in &self.smoothness {
            let degree = s
                .relative_degree
                .map_or("none".to_string(), |d| d.to_string());
            let smooth = s
                .continuous_derivatives
                .map_or("all".to_string(), |r| r.to_string());
            writeln!(
                f,
                "  servo row {}: relative degree {degree} (smallest k with S A^(k-1) B != 0), \
                 z_d continuous derivatives {smooth}, predicted peak input {:.3e}",
                s.row, s.peak_input
            )?;
            if let Some(w) = &s.warning {
                writeln!(f, "  WARNING: {w}")?;
            }
        }
        for m in &self.methods {
            let mut line = format!(
                "  {:<11} predicted {}: {}",
                m.method.label(),
                verdict(m.predicted),
                m.reason
            );
            if let Some(c) = m.matrix {
                let _ = write!(
                    line,
                    "\n              worst matrix along the trajectory: rank {} of {}, condition {:.2e}",
                    c.rank, c.size, c.condition
                );
            }
            if !m.eigenvalues.is_empty() {
                let values: Vec<String> = m
                    .eigenvalues
                    .iter()
                    .filter(|e| e.norm() > PROJECTION_EIGENVALUE)
                    .map(|e| format!("{:.6}{:+.6}i", e.re, e.im))
                    .collect();
                let _ = write!(
                    line,
                    "\n              one-period eigenvalues: {}",
                    values.join(", ")
                );
            }
            writeln!(f, "{line}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hoisting crane's 2-step system at rest (cable vertical), q =
    /// [cart.x, payload.x, payload.y], l = 2, m = 0: the projected dynamics
    /// fix payload.x'' = 0, the first servo row asks for it, and nothing
    /// involves the cart's acceleration.
    #[test]
    fn a_lost_servo_row_is_found_whichever_row_it_is() {
        let a = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        let lost = lost_servo(&a, 2).expect("the payload.x row is lost");
        assert!(lost.contains("servo row 0"), "{lost}");
        assert!(lost.contains("zero column of unknown 0"), "{lost}");
        // Reading only the last row (the payload height, in the range) misses it.
        assert_eq!(lost_servo(&a, 1), None);
        // With the cart in the projected dynamics every row is in the range.
        let full = DMatrix::from_row_slice(3, 3, &[1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(lost_servo(&full, 2), None);
    }
}
