//! The 2-step method of Lagrange multipliers (paper 55, 56, SPEC §2): the
//! internal dynamics projected by V = null(H^T)^T, joined to the constraint
//! and the servo constraint, solved for (q'', lambda) by the SVD
//! pseudo-inverse; then u = H^+ (M q'' + C + phi_q^T lambda - Q).
//!
//! Rank tolerance: singular values at or below `rank_tolerance * sigma_max`
//! count as zero (the minimum-norm least-squares answer ignores them). The
//! matrix is rank deficient in the non-collocated cases by construction;
//! the least-squares answer there is what the paper's A and B come from.

use ctc_shared::{Matrix, Model, ServoConstraint, Vector};

use crate::command::{Command, Controller, Diagnostics, StepError};
use crate::solve::{null_space_rows, SquareSolve};

/// `K` = n + m unknowns (q'', lambda) and rows (n - l) + m + l; `P` = n - l.
pub struct TwoStepMlm<
    Mo,
    Se,
    const N: usize,
    const M: usize,
    const L: usize,
    const K: usize,
    const P: usize,
> {
    model: Mo,
    servo: Se,
    kp: f64,
    kd: f64,
    rank_tolerance: f64,
    /// V, computed once when H is constant.
    null_space: Option<Matrix<P, N>>,
    a: Matrix<K, K>,
    b: Vector<K>,
}

impl<Mo, Se, const N: usize, const M: usize, const L: usize, const K: usize, const P: usize>
    TwoStepMlm<Mo, Se, N, M, L, K, P>
where
    Mo: Model<N, M, L>,
    Se: ServoConstraint<N, L>,
    Matrix<K, K>: SquareSolve<K>,
{
    pub fn new(model: Mo, servo: Se, kp: f64, kd: f64, rank_tolerance: f64) -> Self {
        const {
            assert!(
                K == N + M && P + L == N,
                "K must be n + m and P must be n - l"
            )
        };
        let null_space = if model.input_matrix_is_constant() {
            null_space_rows::<N, L, P>(&model.input_matrix(&Vector::zeros()))
        } else {
            None
        };
        Self {
            model,
            servo,
            kp,
            kd,
            rank_tolerance,
            null_space,
            a: Matrix::zeros(),
            b: Vector::zeros(),
        }
    }

    /// The system matrix of the last step (for analysis).
    pub fn matrix(&self) -> &Matrix<K, K> {
        &self.a
    }
}

impl<Mo, Se, const N: usize, const M: usize, const L: usize, const K: usize, const P: usize>
    Controller<N, L> for TwoStepMlm<Mo, Se, N, M, L, K, P>
where
    Mo: Model<N, M, L>,
    Se: ServoConstraint<N, L>,
    Matrix<K, K>: SquareSolve<K>,
{
    fn step(&mut self, q: &Vector<N>, qd: &Vector<N>, t: f64) -> Result<Command<L>, StepError> {
        if !q.iter().chain(qd.iter()).all(|x| x.is_finite()) || !t.is_finite() {
            return Err(StepError::NonFiniteInput);
        }
        let h = self.model.input_matrix(q);
        let v = match self.null_space {
            Some(v) => v,
            None => null_space_rows::<N, L, P>(&h).ok_or(StepError::Singular {
                condition: f64::INFINITY,
            })?,
        };
        let mass = self.model.mass(q);
        let phi_q = self.model.constraint_jacobian(q);
        let sigma_q = self.servo.jacobian(q, t);
        let c = self.model.coupling_forces(q, qd);
        let applied = self.model.applied_forces(q);

        self.a.fill(0.0);
        self.a.fixed_view_mut::<P, N>(0, 0).copy_from(&(v * mass));
        self.a
            .fixed_view_mut::<P, M>(0, N)
            .copy_from(&(v * phi_q.transpose()));
        self.a.fixed_view_mut::<M, N>(P, 0).copy_from(&phi_q);
        self.a.fixed_view_mut::<L, N>(P + M, 0).copy_from(&sigma_q);
        let stabilization = self.servo.rate(q, qd, t) * self.kd + self.servo.sigma(q, t) * self.kp;
        self.b
            .fixed_rows_mut::<P>(0)
            .copy_from(&(v * (applied - c)));
        self.b
            .fixed_rows_mut::<M>(P)
            .copy_from(&-self.model.constraint_bias(q, qd));
        self.b
            .fixed_rows_mut::<L>(P + M)
            .copy_from(&(-self.servo.acceleration_bias(q, qd, t) - stabilization));

        let solution = self
            .a
            .svd_solve(&self.b, self.rank_tolerance)
            .ok_or(StepError::NonFiniteOutput)?;
        let qdd: Vector<N> = solution.x.fixed_rows::<N>(0).into();
        let lambda: Vector<M> = solution.x.fixed_rows::<M>(N).into();
        let hth_inv = (h.transpose() * h)
            .try_inverse()
            .ok_or(StepError::Singular {
                condition: f64::INFINITY,
            })?;
        let u = hth_inv * h.transpose() * (mass * qdd + c + phi_q.transpose() * lambda - applied);
        if !u.iter().all(|x| x.is_finite()) {
            return Err(StepError::NonFiniteOutput);
        }
        let residual = (self.a * solution.x - self.b).amax();
        Ok(Command {
            u,
            diagnostics: Diagnostics {
                iterations: 0,
                residual,
                condition: solution.condition,
                rank: solution.rank,
                used_svd: true,
            },
        })
    }

    fn reset(&mut self) {}
}
