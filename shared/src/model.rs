//! The system class of the paper (SPEC §1):
//!
//! ```text
//! M(q) q'' + C(q, q') + phi_q(q)^T lambda = Q(q) + H(q) u
//! phi(q) = 0
//! ```
//!
//! `N` descriptor coordinates, `M` geometric constraints, `L` inputs. Every
//! term is a fixed-size value, so evaluating a model never allocates.
//! The derivative terms feed the analytic Newton Jacobian of backward Euler.

use crate::linalg::{Matrix, Vector};

pub trait Model<const N: usize, const M: usize, const L: usize> {
    /// Mass matrix M(q).
    fn mass(&self, q: &Vector<N>) -> Matrix<N, N>;
    /// d(M(q) v)/dq for a fixed vector v.
    fn mass_times_derivative(&self, q: &Vector<N>, v: &Vector<N>) -> Matrix<N, N>;

    /// C(q, q'): velocity-dependent and elastic/dissipative forces (left-hand side).
    fn coupling_forces(&self, q: &Vector<N>, qd: &Vector<N>) -> Vector<N>;
    /// (dC/dq, dC/dq').
    fn coupling_forces_derivatives(
        &self,
        q: &Vector<N>,
        qd: &Vector<N>,
    ) -> (Matrix<N, N>, Matrix<N, N>);

    /// Q(q): applied (gravity) forces (right-hand side).
    fn applied_forces(&self, q: &Vector<N>) -> Vector<N>;
    /// dQ/dq.
    fn applied_forces_derivative(&self, q: &Vector<N>) -> Matrix<N, N>;

    /// H(q): input matrix.
    fn input_matrix(&self, q: &Vector<N>) -> Matrix<N, L>;
    /// d(H(q) u)/dq for a fixed input u.
    fn input_times_derivative(&self, q: &Vector<N>, u: &Vector<L>) -> Matrix<N, N>;
    /// True when H does not depend on q, so its null space can be computed once.
    fn input_matrix_is_constant(&self) -> bool;

    /// phi(q): geometric constraints.
    fn constraint(&self, q: &Vector<N>) -> Vector<M>;
    /// phi_q(q) = dphi/dq.
    fn constraint_jacobian(&self, q: &Vector<N>) -> Matrix<M, N>;
    /// gamma_phi = (d/dt phi_q) q': the velocity term of the acceleration-level constraint.
    fn constraint_bias(&self, q: &Vector<N>, qd: &Vector<N>) -> Vector<M>;
    /// d(phi_q(q)^T lambda)/dq for a fixed multiplier lambda.
    fn constraint_force_derivative(&self, q: &Vector<N>, lambda: &Vector<M>) -> Matrix<N, N>;
}
