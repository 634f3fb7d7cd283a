//! The desired motion of a task: the consistent states (q, q', u, lambda)
//! the machine passes through when its servo constraint holds exactly,
//! found by solving the servo-constrained inverse dynamics along z_d. Plain
//! math on the model's equations (no I/O); every derivative is the model's
//! automatic one (`ModelData::newton_derivatives`, as backward Euler's
//! controller takes them).
//!
//! The servo-constrained DAE
//!
//! ```text
//! M(q) q'' + C(q, q') + phi_q(q)^T lambda = Q(q) + H(q) u
//! phi(q) = 0
//! S q = w z_d(t)
//! ```
//!
//! (n + m + l equations in q, u, lambda) is integrated by backward Euler at
//! the control period h from the rest state that holds the servo
//! constraint at t = 0 ([`crate::check::rest_on_servo`]): with
//! q_{i+1} = q_i + h y, each period solves, by Newton on z = [y, u, lambda],
//!
//! ```text
//! M(q_{i+1}) (y - q'_i) - h [Q - C(q_{i+1}, y) + H u - phi_q^T lambda] = 0
//! phi(q_{i+1}) = 0
//! S q_{i+1} - w z_d(t_{i+1}) = 0
//! ```
//!
//! (backward Euler's controller with the servo row at the position level,
//! no K_P, K_D). The constraints hold at every state to Newton's tolerance
//! (1e-12); the dynamics hold as backward Euler's difference equations.
//! Where Newton does not converge, or the internal (zero) dynamics take
//! the state beyond the run's bound, the motion ends there with the reason
//! ([`MotionFailure`]): a finding, not an error.

use ctc_shared::classify::{within_bounds, STATE_BOUND};
use ctc_shared::scenario::Scenario;
use ctc_shared::{AnyModel, ModelData, Servo, Sizes};
use nalgebra::{DMatrix, DVector};

use crate::check::{regulated_at, rest_on_servo};

/// Newton iterations per period before the motion is given up.
pub const MAX_ITERATIONS: usize = 50;
/// |phi| and |S q - w z_d| at a converged period, relative to 1 + max |q|:
/// rounding. The inverse dynamics of a task of relative degree r amplifies
/// an error e in the servo row to about e / h^r in the input (1e18 e for
/// r = 6 at h = 1 ms), so the servo row is solved to rounding, not to a
/// tolerance the motion's first 1e-12 m would be lost in.
pub const CONSTRAINT_TOLERANCE: f64 = 4.0 * f64::EPSILON;
/// The dynamics residual divided by h, relative to the size of the forces.
pub const FORCE_TOLERANCE: f64 = 1e-11;
/// Where Newton stalls at rounding short of the tolerances, the period is
/// accepted when its residual (relative, as `MotionFailure::NotConverged`
/// measures it) is below this.
pub const STALL_TOLERANCE: f64 = 1e-10;

/// One state of the desired motion at t = i h.
#[derive(Clone, Debug, PartialEq)]
pub struct MotionState {
    pub t: f64,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    /// The input and multipliers over the period that ends at t (at t = 0:
    /// those that hold the rest state): what a controller stepping from
    /// this state carries from its previous step.
    pub u: Vec<f64>,
    pub lambda: Vec<f64>,
}

/// Why the desired motion ends before the horizon.
#[derive(Clone, Debug, PartialEq)]
pub enum MotionFailure {
    /// No rest state holds the servo constraint at t = 0.
    NoRestState,
    /// Newton on the period ending at t did not converge.
    NotConverged {
        t: f64,
        iterations: usize,
        /// max(|phi|, |S q - w z_d|, |force residual| / scale) at the last iterate.
        residual: f64,
    },
    /// The state left the run's bound at t: the internal dynamics diverge.
    Diverged { t: f64, size: f64 },
}

impl std::fmt::Display for MotionFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MotionFailure::NoRestState => write!(
                f,
                "no rest state holds the servo constraint at t = 0 (Newton on the statics does \
                 not converge)"
            ),
            MotionFailure::NotConverged {
                t,
                iterations,
                residual,
            } => write!(
                f,
                "the servo-constrained inverse dynamics has no solution Newton finds at t = {t:.3} s \
                 (residual {residual:.1e} after {iterations} iterations)"
            ),
            MotionFailure::Diverged { t, size } => write!(
                f,
                "the internal dynamics diverge: the state reaches {size:.1e} (beyond \
                 {STATE_BOUND:.0e}) at t = {t:.3} s"
            ),
        }
    }
}

/// The desired motion at every control period from t = 0, up to the
/// horizon or to the period where it fails.
#[derive(Clone, Debug, PartialEq)]
pub struct DesiredMotion {
    pub h: f64,
    pub states: Vec<MotionState>,
    /// Why it ends before the horizon (None: it reaches it).
    pub failure: Option<MotionFailure>,
    /// The most Newton iterations one period took.
    pub max_iterations: usize,
}

impl DesiredMotion {
    /// The last time the motion reaches.
    pub fn end(&self) -> f64 {
        self.states.last().map_or(0.0, |s| s.t)
    }
}

/// The desired motion of `scenario`'s task (its controller is ignored).
pub fn desired_motion(scenario: &Scenario) -> DesiredMotion {
    let model = scenario.model();
    let servo = scenario.servo();
    let h = scenario.h;
    let steps = scenario.steps();
    let mut motion = DesiredMotion {
        h,
        states: Vec::with_capacity(steps + 1),
        failure: None,
        max_iterations: 0,
    };
    let regulated = regulated_at(scenario, scenario.trajectory.position(0.0));
    let (guess, _) = regulated.initial_state();
    let Some((q, carried)) = rest_on_servo(&regulated, &guess) else {
        motion.failure = Some(MotionFailure::NoRestState);
        return motion;
    };
    let n = q.len();
    motion.states.push(MotionState {
        t: 0.0,
        q,
        qd: vec![0.0; n],
        u: carried.u,
        lambda: carried.lambda,
    });
    let mut period = Period::new(&model, &servo, h);
    for i in 1..=steps {
        let t = i as f64 * h;
        let last = motion.states.last().expect("the rest state");
        match period.solve(last, t) {
            Ok((state, iterations)) => {
                motion.max_iterations = motion.max_iterations.max(iterations);
                if !within_bounds(&state.q, &state.qd) {
                    let size = state.q.iter().chain(&state.qd).fold(0.0, |a: f64, v| {
                        if v.is_finite() {
                            a.max(v.abs())
                        } else {
                            f64::INFINITY
                        }
                    });
                    motion.failure = Some(MotionFailure::Diverged { t, size });
                    break;
                }
                motion.states.push(state);
            }
            Err(failure) => {
                motion.failure = Some(failure);
                break;
            }
        }
    }
    motion
}

/// The residuals of one backward-Euler period of the servo-constrained
/// DAE from `from` to `to` (the dynamics divided by h, as forces).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeriodResidual {
    /// max |M (q'_{i+1} - q'_i)/h + C - Q - H u + phi_q^T lambda|.
    pub force: f64,
    /// The size of the forces: 1 + max |Q|, |C|, |H u|, |phi_q^T lambda|.
    pub force_scale: f64,
    /// max |phi(q_{i+1})|.
    pub constraint: f64,
    /// max |S q_{i+1} - w z_d(t_{i+1})|.
    pub servo: f64,
    /// 1 + max |q_{i+1}|.
    pub position_scale: f64,
}

/// Newton's workspace for one period.
struct Period<'a> {
    model: &'a AnyModel,
    servo: &'a Servo,
    data: ModelData,
    h: f64,
}

impl<'a> Period<'a> {
    fn new(model: &'a AnyModel, servo: &'a Servo, h: f64) -> Self {
        Period {
            model,
            servo,
            data: ModelData::new(model),
            h,
        }
    }

    /// The residual vector at z = [y, u, lambda] from `from` to t, and its summary.
    fn residual(
        &mut self,
        from: &MotionState,
        z: &DVector<f64>,
        t: f64,
    ) -> (DVector<f64>, PeriodResidual) {
        let Sizes { n, m, l } = self.data.sizes;
        let h = self.h;
        let y = z.rows(0, n);
        let u = z.rows(n, l);
        let lambda = z.rows(n + l, m);
        let q: Vec<f64> = (0..n).map(|i| from.q[i] + h * y[i]).collect();
        let y_slice: Vec<f64> = y.iter().copied().collect();
        let d = &mut self.data;
        d.mass(self.model, &q);
        d.forces(self.model, &q, &y_slice);
        d.input(self.model, &q);
        d.constraint(self.model, &q);
        d.constraint_jacobian(self.model, &q);
        let dy = y - DVector::from_column_slice(&from.qd);
        let input = &d.input * u;
        let reaction = d.constraint_jacobian.transpose() * lambda;
        let force = &d.mass * &dy / h + &d.coupling - &d.applied - &input + &reaction;
        let mut sigma = vec![0.0; l];
        self.servo.sigma(&q, t, &mut sigma);
        let mut r = DVector::<f64>::zeros(n + m + l);
        r.rows_mut(0, n).copy_from(&(&force * h));
        r.rows_mut(n, m).copy_from(&d.constraint);
        r.rows_mut(n + m, l).copy_from_slice(&sigma);
        let summary = PeriodResidual {
            force: force.amax(),
            force_scale: 1.0
                + d.applied
                    .amax()
                    .max(d.coupling.amax())
                    .max(input.amax())
                    .max(reaction.amax()),
            constraint: d.constraint.amax(),
            servo: sigma.iter().fold(0.0, |a: f64, s| a.max(s.abs())),
            position_scale: 1.0 + q.iter().fold(0.0, |a: f64, v| a.max(v.abs())),
        };
        (r, summary)
    }

    /// The Newton Jacobian d r / d [y, u, lambda] at z (after `residual` at z).
    fn jacobian(&mut self, from: &MotionState, z: &DVector<f64>) -> DMatrix<f64> {
        let Sizes { n, m, l } = self.data.sizes;
        let h = self.h;
        let y: Vec<f64> = z.rows(0, n).iter().copied().collect();
        let u: Vec<f64> = z.rows(n, l).iter().copied().collect();
        let lambda: Vec<f64> = z.rows(n + l, m).iter().copied().collect();
        let q: Vec<f64> = (0..n).map(|i| from.q[i] + h * y[i]).collect();
        let dy: Vec<f64> = (0..n).map(|i| y[i] - from.qd[i]).collect();
        let d = &mut self.data;
        d.newton_derivatives(self.model, &q, &y, &dy, &u, &lambda);
        let st = d.structure;
        let s = n + m + l;
        let mut j = DMatrix::<f64>::zeros(s, s);
        // d/dy through q = q_i + h y (dq/dy = h) and directly.
        let mut block = &d.mass + &d.coupling_qd * h - (&d.applied_q - &d.coupling_q) * (h * h);
        if !st.constant_mass {
            block += &d.mass_action_q * h;
        }
        if !st.constant_input {
            block -= &d.input_action_q * (h * h);
        }
        if !st.affine_constraints {
            block += &d.constraint_force_q * (h * h);
        }
        j.view_mut((0, 0), (n, n)).copy_from(&block);
        j.view_mut((0, n), (n, l)).copy_from(&(&d.input * (-h)));
        j.view_mut((0, n + l), (n, m))
            .copy_from(&(d.constraint_jacobian.transpose() * h));
        j.view_mut((n, 0), (m, n))
            .copy_from(&(&d.constraint_jacobian * h));
        j.view_mut((n + m, 0), (l, n))
            .copy_from(&(self.servo.jacobian(&q) * h));
        j
    }

    /// The state at t from `from` (one period), with Newton's iteration count.
    fn solve(&mut self, from: &MotionState, t: f64) -> Result<(MotionState, usize), MotionFailure> {
        let Sizes { n, m, l } = self.data.sizes;
        let mut z = DVector::<f64>::zeros(n + l + m);
        z.rows_mut(0, n).copy_from_slice(&from.qd);
        z.rows_mut(n, l).copy_from_slice(&from.u);
        z.rows_mut(n + l, m).copy_from_slice(&from.lambda);
        let mut residual = f64::NAN;
        let mut best = f64::INFINITY;
        let mut stalled = 0;
        for iterations in 0..=MAX_ITERATIONS {
            let (r, summary) = self.residual(from, &z, t);
            residual = measure(&summary);
            if residual < 0.5 * best {
                stalled = 0;
            } else {
                stalled += 1;
            }
            best = best.min(residual);
            let stalled_at_rounding = stalled >= 3 && residual <= STALL_TOLERANCE;
            if converged(&summary) || stalled_at_rounding {
                let q = (0..n).map(|i| from.q[i] + self.h * z[i]).collect();
                return Ok((
                    MotionState {
                        t,
                        q,
                        qd: z.rows(0, n).iter().copied().collect(),
                        u: z.rows(n, l).iter().copied().collect(),
                        lambda: z.rows(n + l, m).iter().copied().collect(),
                    },
                    iterations,
                ));
            }
            if iterations == MAX_ITERATIONS || !residual.is_finite() {
                break;
            }
            let j = self.jacobian(from, &z);
            let Some(step) = newton_step(j, -r) else {
                break;
            };
            z += step;
        }
        Err(MotionFailure::NotConverged {
            t,
            iterations: MAX_ITERATIONS,
            residual,
        })
    }
}

fn converged(r: &PeriodResidual) -> bool {
    let position = CONSTRAINT_TOLERANCE * r.position_scale;
    r.force <= FORCE_TOLERANCE * r.force_scale && r.constraint <= position && r.servo <= position
}

fn measure(r: &PeriodResidual) -> f64 {
    (r.force / r.force_scale).max(r.constraint).max(r.servo)
}

/// The Newton step J dz = rhs: the equilibrated LU, else the SVD
/// least-squares step; None if neither gives a finite step.
fn newton_step(mut j: DMatrix<f64>, mut rhs: DVector<f64>) -> Option<DVector<f64>> {
    let s = j.nrows();
    // Rows and columns mix units (momenta, lengths): scale each to 1.
    for i in 0..s {
        let max = j.row(i).amax();
        if max > 0.0 {
            j.row_mut(i).scale_mut(1.0 / max);
            rhs[i] /= max;
        }
    }
    let mut column_scale = vec![1.0; s];
    for (c, scale) in column_scale.iter_mut().enumerate() {
        let max = j.column(c).amax();
        if max > 0.0 {
            *scale = 1.0 / max;
            j.column_mut(c).scale_mut(*scale);
        }
    }
    let step = j
        .clone()
        .lu()
        .solve(&rhs)
        .filter(|x| x.iter().all(|v| v.is_finite()))
        .or_else(|| j.svd(true, true).solve(&rhs, 1e-14).ok())?;
    if !step.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(DVector::from_iterator(
        s,
        step.iter().zip(&column_scale).map(|(x, c)| x * c),
    ))
}

/// The residuals of the period from `from` to `to` of a motion of
/// `scenario` (for tests and reports: what `desired_motion` solved).
pub fn period_residual(
    scenario: &Scenario,
    from: &MotionState,
    to: &MotionState,
) -> PeriodResidual {
    let model = scenario.model();
    let servo = scenario.servo();
    let mut period = Period::new(&model, &servo, scenario.h);
    let z = DVector::from_iterator(
        to.qd.len() + to.u.len() + to.lambda.len(),
        to.qd.iter().chain(&to.u).chain(&to.lambda).copied(),
    );
    period.residual(from, &z, to.t).1
}

#[cfg(test)]
mod tests {
    use super::*;
    use ctc_shared::scenario::Scenario;

    const SCENARIOS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");

    fn load(file: &str) -> Scenario {
        Scenario::load_with(format!("{SCENARIOS}/{file}"), &crate::shipped::Files)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// Every state on phi = 0 and on the servo constraint to 1e-9, and each
    /// period the backward-Euler difference equations of the dynamics,
    /// evaluated here from the states alone with the model's own terms.
    fn assert_consistent(scenario: &Scenario) -> DesiredMotion {
        let motion = desired_motion(scenario);
        assert_eq!(motion.failure, None, "{}", scenario.name);
        assert_eq!(motion.states.len(), scenario.steps() + 1);
        let model = scenario.model();
        let servo = scenario.servo();
        let mut data = ModelData::new(&model);
        let h = scenario.h;
        let mut sigma = vec![0.0; servo.rows()];
        let mut worst_force = 0.0_f64;
        for (i, s) in motion.states.iter().enumerate() {
            assert!((s.t - i as f64 * h).abs() < 1e-12);
            data.dynamics(&model, &s.q, &s.qd);
            assert!(
                data.constraint.amax() < 1e-9,
                "t = {}: phi = {}",
                s.t,
                data.constraint
            );
            servo.sigma(&s.q, s.t, &mut sigma);
            assert!(
                sigma.iter().all(|v| v.abs() < 1e-9),
                "t = {}: sigma = {sigma:?}",
                s.t
            );
            if i == 0 {
                // At rest, held by its input.
                assert!(s.qd.iter().all(|v| *v == 0.0));
                continue;
            }
            let prev = &motion.states[i - 1];
            for j in 0..s.q.len() {
                assert!((s.q[j] - prev.q[j] - h * s.qd[j]).abs() < 1e-12);
            }
            let qdd =
                (DVector::from_column_slice(&s.qd) - DVector::from_column_slice(&prev.qd)) / h;
            let force = &data.mass * qdd + &data.coupling
                - &data.applied
                - &data.input * DVector::from_column_slice(&s.u)
                + data.constraint_jacobian.transpose() * DVector::from_column_slice(&s.lambda);
            let scale = 1.0
                + data.applied.amax()
                + data.coupling.amax()
                + (&data.input * DVector::from_column_slice(&s.u)).amax();
            worst_force = worst_force.max(force.amax() / scale);
        }
        assert!(
            worst_force < 1e-9,
            "{}: dynamics residual {worst_force:e}",
            scenario.name
        );
        // The motion moves: the servo output reaches the end of z_d.
        let end = motion.states.last().expect("states");
        let last = scenario.trajectory.position(end.t);
        assert!(last != scenario.trajectory.position(0.0));
        motion
    }

    #[test]
    fn the_desired_motion_holds_the_constraints_and_the_dynamics_on_the_crane() {
        let crane = load("crane.toml");
        let motion = assert_consistent(&crane);
        // The payload moves 1 m with the cable swinging: the cart leads it
        // during the move and the cable is vertical again at the end.
        let mid = &motion.states[2000];
        assert!(mid.q[1] > 0.3 && mid.q[1] < 0.7, "{:?}", mid.q);
        let end = motion.states.last().expect("states");
        assert!(
            (end.q[0] - 1.0).abs() < 1e-6 && (end.q[1] - 1.0).abs() < 1e-9,
            "{:?}",
            end.q
        );
        // The cart task as well.
        let mut cart = crane.clone();
        cart.task =
            ctc_shared::scenario::Task::Crane(ctc_shared::model::crane::CraneTask::CartPosition);
        assert_consistent(&cart);
    }

    #[test]
    fn the_desired_motion_holds_the_constraints_and_the_dynamics_on_machine_files() {
        let arm = load("machines/flexible-joint-arm.toml");
        for task in crate::machines::tasks(&arm) {
            assert_consistent(&task);
        }
        let four_bar = load("machines/four-bar.toml");
        for task in crate::machines::tasks(&four_bar) {
            assert_consistent(&task);
        }
    }

    /// A motion that needs more than double precision is reported, not
    /// panicked on: the double pendulum's payload along a quintic (relative
    /// degree 6, z_d with 2 continuous derivatives) ends where Newton finds
    /// no solution, with the time and the residual.
    #[test]
    fn a_motion_newton_cannot_follow_ends_with_the_reason() {
        let double = load("machines/double-pendulum-crane.toml");
        let motion = desired_motion(&double);
        let Some(MotionFailure::NotConverged { t, residual, .. }) = motion.failure else {
            panic!("{:?}", motion.failure);
        };
        assert!(t > 0.0 && t < double.horizon && residual > 0.0);
        assert!((motion.end() - (t - double.h)).abs() < 1e-12);
        let text = motion.failure.as_ref().expect("failed").to_string();
        assert!(text.contains(&format!("t = {t:.3} s")), "{text}");
    }
}
