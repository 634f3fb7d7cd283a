//! `ctc check`: before any run, predict each method's letter (SPEC §3) from
//! the structure of its equations: the rank and conditioning of the 1-step
//! hyper-matrix and of the 2-step system at the initial state and along the
//! desired trajectory, whether the 2-step null-space projection loses the
//! servo constraint, the inertial coupling between the controlled and the
//! actuated coordinates, and, for linear models, the eigenvalues of the
//! closed loop over one period.

use std::fmt::Write;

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
    pub predicted: Letter,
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
        let mut on_servo = scenario.clone();
        on_servo.trajectory = Trajectory::Constant {
            value: scenario.trajectory.position(t),
        };
        on_servo.initial.sigma = 0.0;
        on_servo.initial.q = None;
        on_servo.initial.qd = None;
        let (q, qd) = on_servo.initial_state();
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
    let mut singular_at: Option<(f64, f64)> = None;
    let mut servo_lost: Option<(f64, String)> = None;
    for (q, qd, t) in samples {
        let mut controller = AnyController::new(scenario);
        let result = controller.step(q, qd, *t);
        if let Err(StepError::Singular { condition }) = result {
            singular_at.get_or_insert((*t, condition));
        }
        let c = match &controller {
            AnyController::OneStep(c) => conditioning(&c.matrix()),
            AnyController::TwoStep(c) => {
                if let Some(lost) = lost_servo(c.matrix()) {
                    servo_lost.get_or_insert((*t, lost));
                }
                conditioning(c.matrix())
            }
            AnyController::BackwardEuler(c) => conditioning(c.jacobian()),
        };
        matrix = Some(matrix.map_or(c, |m| worst(m, c)));
    }
    let mut eigenvalues = Vec::new();
    let (predicted, reason) = if let Some((t, condition)) = singular_at {
        (
            Letter::C,
            format!(
                "the {} matrix is singular at t = {t} s (condition {condition:.1e}): {}",
                matrix_name(method),
                if method == Method::OneStepMlm {
                    "the servo constraint does not reach the input within one derivative"
                } else {
                    "no unique command"
                }
            ),
        )
    } else if let Some((t, lost)) = servo_lost {
        (
            Letter::B,
            format!("the null-space projection loses the servo constraint at t = {t} s: {lost}"),
        )
    } else if match &scenario.model {
        ModelSpec::Chain { .. } | ModelSpec::NChain { .. } => true,
        ModelSpec::File { model } => model.equations.is_linear(),
        ModelSpec::Crane { .. } => false,
    } {
        let (letter, reason, values) = closed_loop(scenario, q0, qd0);
        eigenvalues = values;
        (letter, reason)
    } else {
        (
            Letter::A,
            format!(
                "regular {} matrix along the trajectory (nonlinear model: no closed-loop eigenvalues)",
                matrix_name(method)
            ),
        )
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
/// deficient such that its servo row (the last) is not in its range, the
/// least-squares solution does not enforce the servo constraint. Names the
/// unknowns whose columns are zero (the paper's explanation of its B cells).
fn lost_servo(a: &DMatrix<f64>) -> Option<String> {
    let k = a.nrows();
    let svd = a.clone().svd(true, false);
    let u = svd.u?;
    let max = svd.singular_values.max();
    let mut servo_row = DVector::<f64>::zeros(k);
    servo_row[k - 1] = 1.0;
    let mut outside = servo_row.clone();
    for (i, s) in svd.singular_values.iter().enumerate() {
        if *s > RANK_TOLERANCE * max {
            let ui = u.column(i);
            outside -= ui * ui.dot(&servo_row);
        }
    }
    // Unknowns: q0''..q(n-1)'', then the multipliers.
    let n = k - (0..k).rev().take_while(|_| false).count();
    let _ = n;
    let zero: Vec<String> = (0..k)
        .filter(|j| a.column(*j).amax() <= RANK_TOLERANCE * a.amax())
        .map(|j| format!("unknown {j}"))
        .collect();
    // Rank deficiency alone is the non-collocated 2-step system by
    // construction: its least-squares answer may still converge (the linear
    // analysis decides). A zero column means an acceleration the servo
    // constraint needs is absent from the projected equations altogether.
    if outside.norm() < 1e-6 || zero.is_empty() {
        return None;
    }
    Some(format!(
        "rank {} of {k}, zero column of {}: that acceleration is left to the minimum-norm answer",
        conditioning(a).rank,
        zero.join(", ")
    ))
}

/// Linear models: the one-period map of the closed loop (controller step,
/// zero-order hold, plant period) around the servo-satisfying rest state,
/// by central differences (exact up to rounding for a linear loop); its
/// eigenvalues, and the servo error it predicts from the initial state.
fn closed_loop(
    scenario: &Scenario,
    q0: &[f64],
    qd0: &[f64],
) -> (Letter, String, Vec<Complex<f64>>) {
    let mut regulated = scenario.clone();
    regulated.trajectory = Trajectory::Constant {
        value: scenario.trajectory.position(0.0),
    };
    regulated.initial.sigma = 0.0;
    regulated.initial.q = None;
    regulated.initial.qd = None;
    let (q_eq, qd_eq) = regulated.initial_state();
    let n = q_eq.len();
    let x_eq = join(&q_eq, &qd_eq);
    let period = |x: &DVector<f64>| -> Option<DVector<f64>> {
        let mut plant = Simulator::new(&regulated);
        plant.set_descriptor_state(&x.as_slice()[..n], &x.as_slice()[n..]);
        let m = plant.measure();
        let u = AnyController::new(&regulated)
            .step(&m.q, &m.qd, m.t)
            .ok()?
            .u;
        plant.advance(&u);
        let m = plant.measure();
        Some(join(&m.q, &m.qd))
    };
    let eps = 1e-6;
    let mut map = DMatrix::<f64>::zeros(2 * n, 2 * n);
    for j in 0..2 * n {
        let mut plus = x_eq.clone();
        let mut minus = x_eq.clone();
        plus[j] += eps;
        minus[j] -= eps;
        let (Some(p), Some(m)) = (period(&plus), period(&minus)) else {
            return (
                Letter::C,
                "a controller step fails near the rest state".into(),
                Vec::new(),
            );
        };
        map.set_column(j, &((p - m) / (2.0 * eps)));
    }
    let eigenvalues: Vec<Complex<f64>> = map.complex_eigenvalues().iter().copied().collect();
    let selection_at_rest = regulated.servo().selection;
    let radius = eigenvalues
        .iter()
        .map(|e| e.norm())
        .filter(|r| *r > PROJECTION_EIGENVALUE)
        .fold(0.0, f64::max);
    let rate = radius.ln() / scenario.h;

    // The servo error the linear loop predicts from the initial perturbation.
    let steps = scenario.steps();
    let tail_start = ((1.0 - TAIL_FRACTION) * steps as f64) as usize;
    let mut dx = join(q0, qd0) - &x_eq;
    let mut tail_max = 0.0_f64;
    for k in 0..=steps {
        if dx.amax() > STATE_BOUND {
            return (
                Letter::B,
                format!(
                    "unstable closed loop: spectral radius {radius:.6} per period ({rate:+.3} /s); diverges"
                ),
                eigenvalues,
            );
        }
        if k >= tail_start {
            let q = dx.rows(0, n);
            let sigma = (&selection_at_rest * q).amax();
            tail_max = tail_max.max(sigma);
        }
        dx = &map * dx;
    }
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
                m.predicted,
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
