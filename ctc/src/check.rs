//! `ctc check`: before any run, predict each method's letter (SPEC §3) from
//! the structure of its equations: the rank and conditioning of the 1-step
//! hyper-matrix, of the 2-step system and of backward Euler's Newton
//! Jacobian at the actual initial state and along the desired motion (the
//! consistent states the servo-constrained inverse dynamics passes through
//! along z_d, [`crate::motion`]), whether the 2-step null-space projection
//! loses the servo constraint there, the inertial coupling between the
//! controlled and the actuated coordinates, the relative degree of the task
//! against the trajectory's smoothness, and the closed loop over one
//! period: exact for linear models, linearised along the desired motion
//! (the product of its one-period maps) for nonlinear ones. Where no
//! criterion decides, the prediction is "cannot predict" with the reason.

use std::fmt::Write;

use ctc_controller::any::Carried;
use ctc_controller::{AnyController, Controller, StepError};
use ctc_plant::Simulator;
use ctc_shared::classify::{SIGMA_TOLERANCE, STATE_BOUND, TAIL_FRACTION};
use ctc_shared::scenario::{Letter, Method, ModelSpec, Scenario};
use ctc_shared::trajectory::Trajectory;
use ctc_shared::{AnyModel, ModelData, Servo};
use nalgebra::{Complex, DMatrix, DVector};

use crate::linearise::{holding_input, linearise, relative_degree, RelativeDegree};
use crate::motion::{desired_motion, DesiredMotion, MotionFailure};

/// Rest states on the servo constraint at which the relative degree is read.
pub const TRAJECTORY_SAMPLES: usize = 20;
/// States of the desired motion (evenly spaced) at which the matrices'
/// singular values are taken; every state is stepped for a nonlinear model.
pub const MATRIX_SAMPLES: usize = 200;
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
    /// Worst rank/condition of the method's matrix at the initial state and along the desired motion.
    pub matrix: Option<Conditioning>,
    /// Eigenvalues of the closed loop over one period (linear models; for
    /// nonlinear ones, at the motion's state of largest spectral radius).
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
    /// The desired motion the matrices and the loop are examined along.
    pub motion: MotionSummary,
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
    let rest = states_along_trajectory(scenario);
    let motion = desired_motion(scenario);
    let linear = is_linear(scenario);
    CheckReport {
        scenario: scenario.name.clone(),
        mass_coupling: mass_coupling(&model, &servo, &q0),
        input_to_servo_acceleration: input_to_servo_acceleration(&model, &servo, &q0),
        smoothness: smoothness(&model, &servo, &rest, scenario.h),
        motion: MotionSummary::of(&motion),
        methods: Method::ALL
            .into_iter()
            .map(|method| {
                let mut s = scenario.clone();
                s.controller.method = method;
                check_method(&s, &q0, &qd0, &motion, linear)
            })
            .collect(),
    }
}

/// Linear models: M, H, phi_q constant and the forces affine, so that the
/// one-period map is exact and the same at every state.
fn is_linear(scenario: &Scenario) -> bool {
    match &scenario.model {
        ModelSpec::Chain { .. } | ModelSpec::NChain { .. } => true,
        ModelSpec::File { model } => model.equations.is_linear(),
        ModelSpec::Crane { .. } | ModelSpec::Robot { .. } => false,
    }
}

/// What `check` found of the desired motion.
#[derive(Clone, Debug, PartialEq)]
pub struct MotionSummary {
    /// States found (one per control period from t = 0).
    pub states: usize,
    /// The last time reached.
    pub end: f64,
    pub failure: Option<MotionFailure>,
    /// The largest Newton iteration count of a period.
    pub max_iterations: usize,
    /// max |u| along the motion.
    pub peak_input: f64,
}

impl MotionSummary {
    fn of(motion: &DesiredMotion) -> Self {
        MotionSummary {
            states: motion.states.len(),
            end: motion.end(),
            failure: motion.failure.clone(),
            max_iterations: motion.max_iterations,
            peak_input: motion
                .states
                .iter()
                .flat_map(|s| s.u.iter())
                .fold(0.0, |a: f64, u| a.max(u.abs())),
        }
    }
}

type State = (Vec<f64>, Vec<f64>, f64);

/// The initial state, then states at rest on the servo constraint at
/// `TRAJECTORY_SAMPLES` times of the desired trajectory: where the
/// relative degree of the task is read (the trajectory's jumps are at the
/// ends of the move, where the machine is at rest).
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
fn smoothness(model: &AnyModel, servo: &Servo, samples: &[State], h: f64) -> Vec<Smoothness> {
    let rows = servo.rows();
    let mut degrees: Vec<Option<RelativeDegree>> = vec![None; rows];
    let mut reached = vec![true; rows];
    for (q, qd, _) in samples {
        let u = holding_input(model, q, qd);
        let Some(lin) = linearise(model, q, qd, &u) else {
            continue;
        };
        let jacobian = servo.jacobian(q);
        for (i, best) in degrees.iter_mut().enumerate() {
            let s: Vec<f64> = jacobian.row(i).iter().copied().collect();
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

fn mass_coupling(model: &AnyModel, servo: &Servo, q: &[f64]) -> f64 {
    let mut data = ModelData::new(model);
    data.dynamics(model, q, &vec![0.0; q.len()]);
    let s = servo.jacobian(q);
    let (m, h) = (&data.mass, &data.input);
    let n = q.len();
    let mut coupling = 0.0_f64;
    for i in (0..n).filter(|i| s.column(*i).amax() != 0.0) {
        for j in (0..n).filter(|j| h.row(*j).amax() != 0.0) {
            coupling = coupling.max(m[(i, j)].abs());
        }
    }
    coupling
}

fn input_to_servo_acceleration(model: &AnyModel, servo: &Servo, q: &[f64]) -> f64 {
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
    (servo.jacobian(q) * projected * &data.input).amax()
}

fn check_method(
    scenario: &Scenario,
    q0: &[f64],
    qd0: &[f64],
    motion: &DesiredMotion,
    linear: bool,
) -> MethodCheck {
    let method = scenario.controller.method;
    let mut matrix: Option<Conditioning> = None;
    // (probe, t, condition); probe 0 is the actual initial state.
    let mut singular_at: Option<(usize, f64, f64)> = None;
    let mut servo_lost: Option<(f64, String)> = None;
    let states = &motion.states;
    let last = states.len().saturating_sub(1);
    let measure_every = (states.len() / MATRIX_SAMPLES).max(1);
    // A linear model's matrices are the same at every state.
    let step_every = if linear { measure_every } else { 1 };
    // The actual initial state, stepped cold as the run's first step; then
    // the desired motion's states, each warm-started with the input and
    // multipliers that brought the motion there.
    let initial = std::iter::once((q0, qd0, 0.0, None, true));
    let along = states
        .iter()
        .enumerate()
        .filter(|(i, _)| i % step_every == 0 || *i == last)
        .map(|(i, s)| {
            let warm = Carried {
                u: s.u.clone(),
                lambda: s.lambda.clone(),
            };
            let measure = i % measure_every == 0 || i == last;
            (&s.q[..], &s.qd[..], s.t, Some(warm), measure)
        });
    let mut controller = AnyController::new(scenario);
    for (k, (q, qd, t, warm, measure)) in initial.chain(along).enumerate() {
        match &warm {
            Some(w) => controller.restore(w),
            None => controller.reset(),
        }
        let result = controller.step(q, qd, t);
        let singular = if let Err(StepError::Singular { condition }) = result {
            singular_at.get_or_insert((k, t, condition));
            true
        } else {
            false
        };
        if !(measure || singular) {
            continue;
        }
        let c = match &controller {
            AnyController::OneStep(c) => conditioning(&c.matrix()),
            AnyController::TwoStep(c) => {
                if let Some(lost) = lost_servo(c.matrix(), scenario.sizes().l) {
                    servo_lost.get_or_insert((t, lost));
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
                "the {} matrix is singular at the initial state, t = {t} s (condition \
                 {condition:.1e}): {why_singular}",
                matrix_name(method),
            ),
        )
    } else if let Some((t, lost)) = servo_lost {
        (
            Some(Letter::B),
            format!(
                "the null-space projection loses the servo constraint at the desired motion's \
                 state at t = {t} s: {lost}"
            ),
        )
    } else if let Some((_, t, condition)) = singular_at {
        // Regular where the run starts: it runs toward the singular
        // configuration, whose input is unbounded, and fails before it.
        (
            Some(Letter::B),
            format!(
                "the {} matrix is regular at the initial state but singular at the desired \
                 motion's state at t = {t} s (condition {condition:.1e}: {why_singular}): the \
                 input grows without bound as the run approaches it",
                matrix_name(method),
            ),
        )
    } else {
        let (letter, reason, values) = if linear {
            let (letter, reason, values) = closed_loop(scenario, q0, qd0);
            (Some(letter), reason, values)
        } else {
            motion_loop(scenario, q0, qd0, motion)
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
pub(crate) fn regulated_at(scenario: &Scenario, value: f64) -> Scenario {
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

/// The closed loop over one period (controller step, zero-order hold,
/// plant period) of a scenario, built once and set to each state asked for.
struct Loop {
    plant: Simulator,
    controller: AnyController,
    /// The same controller with Newton stopping at `ROUNDING_FLOOR`: for a
    /// step whose residual stalls just above the 1e-13 rule at rounding
    /// (a 7-DoF arm's torques of 24 N m stall it at 1.001e-13).
    at_rounding: AnyController,
}

/// Where backward Euler's residual may stall at rounding: a step that ends
/// below it, not below the rule the analysis asks for, is taken as converged.
const ROUNDING_FLOOR: f64 = 1e-11;

impl Loop {
    fn new(scenario: &Scenario) -> Self {
        let mut rounding = scenario.clone();
        rounding.controller.newton.tolerance =
            rounding.controller.newton.tolerance.max(ROUNDING_FLOOR);
        Loop {
            plant: Simulator::new(scenario),
            controller: AnyController::new(scenario),
            at_rounding: AnyController::new(&rounding),
        }
    }

    /// One period from x at t, the controller carrying `warm` (None: a cold start).
    fn period(
        &mut self,
        x: &DVector<f64>,
        warm: Option<&Carried>,
        t: f64,
    ) -> Result<DVector<f64>, StepError> {
        let n = x.len() / 2;
        self.plant
            .set_descriptor_state(&x.as_slice()[..n], &x.as_slice()[n..]);
        let m = self.plant.measure();
        match warm {
            Some(w) => self.controller.restore(w),
            None => self.controller.reset(),
        }
        let u = match self.controller.step(&m.q, &m.qd, t) {
            Ok(command) => command.u,
            Err(StepError::NotConverged { residual, .. }) if residual < ROUNDING_FLOOR => {
                match warm {
                    Some(w) => self.at_rounding.restore(w),
                    None => self.at_rounding.reset(),
                }
                self.at_rounding.step(&m.q, &m.qd, t)?.u
            }
            Err(e) => return Err(e),
        };
        self.plant.advance(&u);
        let m = self.plant.measure();
        Ok(join(&m.q, &m.qd))
    }

    /// The one-period map around x at t by central differences of size
    /// `step` (exact up to rounding for a linear loop, the linearisation
    /// otherwise). A controller step that fails there is the letter the
    /// run's failure would be, with the error.
    fn map(
        &mut self,
        x: &DVector<f64>,
        warm: Option<&Carried>,
        t: f64,
        step: f64,
    ) -> Result<DMatrix<f64>, (Letter, String)> {
        let n2 = x.len();
        let mut map = DMatrix::<f64>::zeros(n2, n2);
        for j in 0..n2 {
            let mut plus = x.clone();
            let mut minus = x.clone();
            plus[j] += step;
            minus[j] -= step;
            match (self.period(&plus, warm, t), self.period(&minus, warm, t)) {
                (Ok(p), Ok(m)) => map.set_column(j, &((p - m) / (2.0 * step))),
                (Err(e), _) | (_, Err(e)) => {
                    return Err((
                        step_failure(&e),
                        format!(
                            "the controller fails {step:e} from the state (state entry {j}): {e}"
                        ),
                    ))
                }
            }
        }
        Ok(map)
    }
}

/// The one-period map of the closed loop of `regulated` around the rest
/// state `x_eq` (at t = 0).
fn period_map(
    regulated: &Scenario,
    x_eq: &DVector<f64>,
    warm: Option<&Carried>,
    step: f64,
) -> Result<DMatrix<f64>, (Letter, String)> {
    Loop::new(regulated).map(x_eq, warm, 0.0, step)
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
    let selection = regulated.servo().jacobian(&q_eq);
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
        "spectral radius {radius:.6} per period ({rate:+.3} /s), predicted tail max |sigma| {tail_max:.1e}{}",
        unit(scenario)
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
/// differentiable at a state (smooth loops measured below 2e-6 at rest).
pub const SMOOTH_RADIUS: f64 = 1e-4;

/// At most this many states of the desired motion at which a nonlinear
/// loop is linearised: every `steps / LOOP_SAMPLES` periods, each map
/// standing for the periods up to the next state (raised to their number).
pub const LOOP_SAMPLES: usize = 200;

/// One stretch of the desired motion: the loop's one-period maps (over
/// `MAP_STEP` and `COARSE_MAP_STEP`) at its first state, and each raised to
/// the stretch's number of periods.
struct Stretch {
    t: f64,
    periods: usize,
    map: DMatrix<f64>,
    /// sigma_q at the stretch's state: what a perturbation of q does to sigma.
    output: DMatrix<f64>,
    powers: [Scaled; 2],
    radius: f64,
    coarse_radius: f64,
    eigenvalues: Vec<Complex<f64>>,
}

/// A matrix as e^log times a matrix of Frobenius norm one (products over
/// thousands of periods leave the range of an f64).
#[derive(Clone)]
struct Scaled {
    matrix: DMatrix<f64>,
    log: f64,
}

impl Scaled {
    fn identity(size: usize) -> Self {
        Scaled {
            matrix: DMatrix::identity(size, size),
            log: 0.0,
        }
    }

    /// self = a self, renormalised.
    fn premultiply(&mut self, a: &DMatrix<f64>, a_log: f64) {
        self.matrix = a * &self.matrix;
        self.log += a_log;
        let norm = self.matrix.norm();
        if norm > 0.0 && norm.is_finite() {
            self.matrix /= norm;
            self.log += norm.ln();
        } else {
            self.log = f64::NEG_INFINITY;
        }
    }
}

fn power(map: &DMatrix<f64>, periods: usize) -> Scaled {
    let mut p = Scaled::identity(map.nrows());
    for _ in 0..periods {
        p.premultiply(map, 0.0);
    }
    p
}

/// The largest growth of a perturbation entering at the start of one
/// stretch and measured at the end of a later (or the same) one: max over
/// a <= b of ln |P_b ... P_a| (Frobenius norm, P_j = the j-th stretch's map
/// raised to its periods), with (a, b).
fn largest_growth(powers: &[&Scaled]) -> (f64, usize, usize) {
    let mut best = (f64::NEG_INFINITY, 0, 0);
    for a in 0..powers.len() {
        let mut p = Scaled::identity(powers[a].matrix.nrows());
        // I's norm is not 1: start from the first factor itself.
        p.matrix = powers[a].matrix.clone();
        p.log = powers[a].log;
        for b in a..powers.len() {
            if b > a {
                p.premultiply(&powers[b].matrix, powers[b].log);
            }
            if p.log > best.0 {
                best = (p.log, a, b);
            }
            if p.log == f64::NEG_INFINITY {
                break;
            }
        }
    }
    best
}

/// e^log as text (10^k beyond what an f64 holds).
/// " m", " rad" or nothing, after a value of sigma.
fn unit(scenario: &Scenario) -> String {
    match scenario.sigma_unit() {
        "" => String::new(),
        u => format!(" {u}"),
    }
}

fn exp_text(log: f64) -> String {
    let exponent = log / std::f64::consts::LN_10;
    if exponent < 300.0 {
        format!("{:.1e}", log.exp())
    } else {
        format!("10^{exponent:.0}")
    }
}

/// Nonlinear models: the closed loop linearised along the desired motion
/// ([`crate::motion`]): the one-period map (controller step, zero-order
/// hold, plant period; central differences, the controller warm-started
/// with the motion's input and multipliers, Newton to 1e-13) at the
/// motion's state every `steps / LOOP_SAMPLES` periods, standing for the
/// periods up to the next. B when a perturbation entering at any of those
/// states grows by more than `GROWTH_LIMIT` (the norm of the product of the
/// maps raised to their periods), or when a controller step fails next to
/// the motion (the letter that failure gives a run); else the initial
/// perturbation (the actual initial state against the motion's) propagated
/// period by period through the maps, as for a linear model: A when the
/// tail's predicted |sigma| stays below the tolerance. The maps are taken
/// over two step sizes: where their spectral radii differ by more than
/// `SMOOTH_RADIUS` the loop is not differentiable there (a Newton Jacobian
/// singular at rest), and only growth at both sizes decides; otherwise
/// check cannot predict. A desired motion that diverges is B; one that
/// cannot be found leaves the loop unanalysed (cannot predict).
fn motion_loop(
    scenario: &Scenario,
    q0: &[f64],
    qd0: &[f64],
    motion: &DesiredMotion,
) -> (Option<Letter>, String, Vec<Complex<f64>>) {
    // Where the motion ends early (Newton finds no solution), the loop is
    // analysed as far as it goes: growth there decides B, nothing else does.
    let ended = match &motion.failure {
        Some(f @ MotionFailure::Diverged { .. }) => {
            return (
                Some(Letter::B),
                format!(
                    "the desired motion is unbounded: {f}; a loop that holds the servo \
                     constraint diverges with it (nonlinear model)"
                ),
                Vec::new(),
            )
        }
        Some(f @ MotionFailure::NoRestState) => {
            return (
                None,
                format!(
                    "cannot predict: {f}, so the loop is not linearised along the desired motion \
                     (nonlinear model)"
                ),
                Vec::new(),
            )
        }
        Some(f) => Some(format!(
            "the desired motion ends at t = {:.3} s: {f}",
            motion.end()
        )),
        None => None,
    };
    if motion.states.len() < 2 {
        let why = ended.unwrap_or_else(|| "the desired motion has no period".into());
        return (
            None,
            format!("cannot predict: {why}, so the loop is not linearised along it"),
            Vec::new(),
        );
    }
    let mut s = scenario.clone();
    // Newton to rounding: the map's columns are differences of two
    // solutions 2e-6 apart, which a 1e-9 stopping rule would blur.
    s.controller.newton.tolerance = 1e-13;
    s.controller.newton.max_iterations = 50;
    let states = &motion.states;
    let last = states.len() - 1;
    let every = (last / LOOP_SAMPLES).max(1);
    let mut closed = Loop::new(&s);
    let mut stretches: Vec<Stretch> = Vec::new();
    for start in (0..last).step_by(every) {
        let state = &states[start];
        let x = join(&state.q, &state.qd);
        let warm = Carried {
            u: state.u.clone(),
            lambda: state.lambda.clone(),
        };
        let mut maps = Vec::new();
        for step in [MAP_STEP, COARSE_MAP_STEP] {
            match closed.map(&x, Some(&warm), state.t, step) {
                Ok(map) => maps.push(map),
                Err((letter, reason)) => {
                    return (
                        Some(letter),
                        format!(
                            "at the desired motion's state at t = {} s: {reason}",
                            state.t
                        ),
                        Vec::new(),
                    )
                }
            }
        }
        let periods = every.min(last - start);
        let eigenvalues: Vec<Complex<f64>> =
            maps[0].complex_eigenvalues().iter().copied().collect();
        let coarse: Vec<Complex<f64>> = maps[1].complex_eigenvalues().iter().copied().collect();
        stretches.push(Stretch {
            t: state.t,
            periods,
            output: scenario.servo().jacobian(&state.q),
            powers: [power(&maps[0], periods), power(&maps[1], periods)],
            radius: spectral_radius(&eigenvalues),
            coarse_radius: spectral_radius(&coarse),
            map: maps.swap_remove(0),
            eigenvalues,
        });
    }
    let Some(worst) = stretches
        .iter()
        .max_by(|a, b| a.radius.total_cmp(&b.radius))
    else {
        return (
            None,
            "cannot predict: nothing to linearise".into(),
            Vec::new(),
        );
    };
    let rate = |r: f64| r.ln() / scenario.h;
    let end = |b: usize| stretches[b].t + stretches[b].periods as f64 * scenario.h;
    let fine: Vec<&Scaled> = stretches.iter().map(|s| &s.powers[0]).collect();
    let coarse: Vec<&Scaled> = stretches.iter().map(|s| &s.powers[1]).collect();
    let (growth, a, b) = largest_growth(&fine);
    let (coarse_growth, ..) = largest_growth(&coarse);
    let limit = GROWTH_LIMIT.ln();
    let note = ended.as_ref().map_or(String::new(), |e| {
        format!(" ({e}; the loop is analysed up to there)")
    });
    let sampling = if every == 1 {
        "its one-period maps at every state of the motion, multiplied".to_string()
    } else {
        format!(
            "its one-period maps at the motion's states every {every} periods, each raised to \
             the {every}-th power and multiplied"
        )
    };
    let along = format!(
        "the loop linearised along the desired motion ({sampling}): largest spectral radius \
         {:.6} per period ({:+.3} /s) at t = {:.3} s",
        worst.radius,
        rate(worst.radius),
        worst.t
    );
    let grows = format!(
        "a perturbation entering at t = {:.3} s grows {} times by t = {:.3} s",
        stretches[a].t,
        exp_text(growth),
        end(b)
    );
    if let Some(rough) = stretches
        .iter()
        .find(|s| (s.radius - s.coarse_radius).abs() > SMOOTH_RADIUS)
    {
        let secants = format!(
            "the loop is not differentiable at the desired motion's state at t = {:.3} s: its \
             one-period maps over {MAP_STEP:e} and {COARSE_MAP_STEP:e} have spectral radii \
             {:.6} and {:.6}",
            rough.t, rough.radius, rough.coarse_radius
        );
        return if growth > limit && coarse_growth > limit {
            (
                Some(Letter::B),
                format!(
                    "{secants}, but perturbations of both sizes grow: {grows} ({} times with the \
                     coarser maps; more than {GROWTH_LIMIT:.0e}); {along}: diverges{note}",
                    exp_text(coarse_growth)
                ),
                worst.eigenvalues.clone(),
            )
        } else {
            (
                None,
                format!(
                    "cannot predict: {secants}, so no linearisation decides ({grows}; {} with the \
                     coarser maps)",
                    exp_text(coarse_growth)
                ),
                rough.eigenvalues.clone(),
            )
        };
    }
    if growth > limit {
        return (
            Some(Letter::B),
            format!("unstable: {along}: {grows} (more than {GROWTH_LIMIT:.0e}): diverges{note}"),
            worst.eigenvalues.clone(),
        );
    }
    if let Some(ended) = ended {
        return (
            None,
            format!(
                "cannot predict: {ended}; up to there, {along}, and a perturbation grows at most \
                 {} times",
                exp_text(growth)
            ),
            worst.eigenvalues.clone(),
        );
    }
    // The initial perturbation, period by period through the maps.
    let n = q0.len();
    let mut dx = join(q0, qd0) - join(&states[0].q, &states[0].qd);
    let tail_start = ((1.0 - TAIL_FRACTION) * scenario.steps() as f64) as usize;
    let mut tail_max = 0.0_f64;
    let mut k = 0;
    let mut diverged = None;
    'stretches: for stretch in &stretches {
        for _ in 0..stretch.periods {
            dx = &stretch.map * dx;
            k += 1;
            if dx.amax() > STATE_BOUND || !dx.amax().is_finite() {
                diverged = Some(k as f64 * scenario.h);
                break 'stretches;
            }
            if k >= tail_start {
                tail_max = tail_max.max((&stretch.output * dx.rows(0, n)).amax());
            }
        }
    }
    let summary = format!(
        "{along}; largest growth of a perturbation {} (from t = {:.3} s to {:.3} s)",
        exp_text(growth),
        stretches[a].t,
        end(b)
    );
    let values = worst.eigenvalues.clone();
    match diverged {
        Some(t) => (
            Some(Letter::B),
            format!("the initial perturbation diverges (t = {t:.3} s) through {summary}"),
            values,
        ),
        None if tail_max >= SIGMA_TOLERANCE => (
            Some(Letter::B),
            format!(
                "the servo error is not driven to zero: predicted tail max |sigma| {tail_max:.1e}{} \
                 through {summary}",
                unit(scenario)
            ),
            values,
        ),
        None => (
            Some(Letter::A),
            format!(
                "stable: predicted tail max |sigma| {tail_max:.1e}{} through {summary}",
                unit(scenario)
            ),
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
        j.view_mut((n + m, 0), (l, n))
            .copy_from(&servo.jacobian(&q));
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
        let m = &self.motion;
        match &m.failure {
            None => writeln!(
                f,
                "  desired motion (servo-constrained inverse dynamics along z_d, backward Euler \
                 at h): {} states to t = {} s, peak |u| {:.3e}, at most {} Newton iterations a period",
                m.states, m.end, m.peak_input, m.max_iterations
            )?,
            Some(failure) => writeln!(
                f,
                "  desired motion (servo-constrained inverse dynamics along z_d, backward Euler \
                 at h): ends at t = {} s after {} states: {failure}",
                m.end, m.states
            )?,
        }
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
                    "\n              worst matrix at the initial state and along the desired motion: rank {} of {}, condition {:.2e}",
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

    #[test]
    fn sigma_is_in_radians_for_angles_metres_for_lengths_and_unitless_when_mixed() {
        let machine = |name: &str, set: &[&str]| {
            let mut d = crate::shipped::document(Some(std::path::Path::new(name)))
                .unwrap_or_else(|e| panic!("{e}"));
            for a in set {
                d.assign(a).unwrap_or_else(|e| panic!("{e}"));
            }
            d.scenario().clone()
        };
        assert_eq!(
            machine("machines/panda-joint-space", &[]).sigma_unit(),
            "rad"
        );
        assert_eq!(machine("machines/gantry-crane-3d", &[]).sigma_unit(), "m");
        assert_eq!(
            machine("machines/panda-elastic-wrist-tcp", &[]).sigma_unit(),
            ""
        );
        assert_eq!(machine("canonical", &[]).sigma_unit(), "m");
        let report = check(&machine("machines/panda-joint-space", &[]));
        assert!(
            report.methods.iter().any(|m| m.reason.contains(" rad")),
            "{report}"
        );
    }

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
