//! The 1-step method of Lagrange multipliers (paper 57, SPEC §2): one square
//! system of size n+m+l in (q'', lambda, u), solved by LU.

use ctc_shared::{Matrix, Model, ServoConstraint, Vector};

use crate::command::{Command, Controller, Diagnostics, StepError};
use crate::solve::SquareSolve;

pub struct OneStepMlm<Mo, Se, const N: usize, const M: usize, const L: usize, const S: usize> {
    model: Mo,
    servo: Se,
    kp: f64,
    kd: f64,
    singular_condition: f64,
    /// The hyper-matrix and right-hand side, assembled in place each step.
    a: Matrix<S, S>,
    b: Vector<S>,
}

impl<Mo, Se, const N: usize, const M: usize, const L: usize, const S: usize>
    OneStepMlm<Mo, Se, N, M, L, S>
where
    Mo: Model<N, M, L>,
    Se: ServoConstraint<N, L>,
    Matrix<S, S>: SquareSolve<S>,
{
    /// `singular_condition`: above this condition estimate the step reports `Singular`.
    pub fn new(model: Mo, servo: Se, kp: f64, kd: f64, singular_condition: f64) -> Self {
        const { assert!(S == N + M + L, "S must be n + m + l") };
        Self {
            model,
            servo,
            kp,
            kd,
            singular_condition,
            a: Matrix::zeros(),
            b: Vector::zeros(),
        }
    }

    /// The hyper-matrix of the last step (for analysis).
    pub fn matrix(&self) -> &Matrix<S, S> {
        &self.a
    }

    fn assemble(&mut self, q: &Vector<N>, qd: &Vector<N>, t: f64) {
        let phi_q = self.model.constraint_jacobian(q);
        let sigma_q = self.servo.jacobian(q, t);
        self.a.fill(0.0);
        self.a
            .fixed_view_mut::<N, N>(0, 0)
            .copy_from(&self.model.mass(q));
        self.a
            .fixed_view_mut::<N, M>(0, N)
            .copy_from(&phi_q.transpose());
        self.a
            .fixed_view_mut::<N, L>(0, N + M)
            .copy_from(&-self.model.input_matrix(q));
        self.a.fixed_view_mut::<M, N>(N, 0).copy_from(&phi_q);
        self.a.fixed_view_mut::<L, N>(N + M, 0).copy_from(&sigma_q);

        let stabilization = self.servo.rate(q, qd, t) * self.kd + self.servo.sigma(q, t) * self.kp;
        self.b
            .fixed_rows_mut::<N>(0)
            .copy_from(&(self.model.applied_forces(q) - self.model.coupling_forces(q, qd)));
        self.b
            .fixed_rows_mut::<M>(N)
            .copy_from(&-self.model.constraint_bias(q, qd));
        self.b
            .fixed_rows_mut::<L>(N + M)
            .copy_from(&(-self.servo.acceleration_bias(q, qd, t) - stabilization));
    }
}

impl<Mo, Se, const N: usize, const M: usize, const L: usize, const S: usize> Controller<N, L>
    for OneStepMlm<Mo, Se, N, M, L, S>
where
    Mo: Model<N, M, L>,
    Se: ServoConstraint<N, L>,
    Matrix<S, S>: SquareSolve<S>,
{
    fn step(&mut self, q: &Vector<N>, qd: &Vector<N>, t: f64) -> Result<Command<L>, StepError> {
        if !q.iter().chain(qd.iter()).all(|x| x.is_finite()) || !t.is_finite() {
            return Err(StepError::NonFiniteInput);
        }
        self.assemble(q, qd, t);
        let (x, condition) = self.a.lu_solve(&self.b);
        let x = match x {
            Some(x) if condition <= self.singular_condition => x,
            _ => return Err(StepError::Singular { condition }),
        };
        let u: Vector<L> = x.fixed_rows::<L>(N + M).into();
        if !u.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFiniteOutput);
        }
        Ok(Command {
            u,
            diagnostics: Diagnostics {
                condition,
                rank: S as u32,
                ..Diagnostics::default()
            },
        })
    }

    fn reset(&mut self) {}
}
