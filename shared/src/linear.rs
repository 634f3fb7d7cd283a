//! Linear models: constant M, K, D, Q, H and affine constraints phi = A q + b
//! (paper 23-24 with K q, as SPEC §2 corrects).

use crate::linalg::{Matrix, Vector};
use crate::model::Model;

#[derive(Clone, Debug, PartialEq)]
pub struct LinearModel<const N: usize, const M: usize, const L: usize> {
    pub mass: Matrix<N, N>,
    pub stiffness: Matrix<N, N>,
    pub damping: Matrix<N, N>,
    pub applied: Vector<N>,
    pub input: Matrix<N, L>,
    pub constraint_matrix: Matrix<M, N>,
    pub constraint_offset: Vector<M>,
}

impl<const N: usize, const M: usize, const L: usize> Model<N, M, L> for LinearModel<N, M, L> {
    fn mass(&self, _q: &Vector<N>) -> Matrix<N, N> {
        self.mass
    }
    fn mass_times_derivative(&self, _q: &Vector<N>, _v: &Vector<N>) -> Matrix<N, N> {
        Matrix::zeros()
    }
    fn coupling_forces(&self, q: &Vector<N>, qd: &Vector<N>) -> Vector<N> {
        self.stiffness * q + self.damping * qd
    }
    fn coupling_forces_derivatives(
        &self,
        _q: &Vector<N>,
        _qd: &Vector<N>,
    ) -> (Matrix<N, N>, Matrix<N, N>) {
        (self.stiffness, self.damping)
    }
    fn applied_forces(&self, _q: &Vector<N>) -> Vector<N> {
        self.applied
    }
    fn applied_forces_derivative(&self, _q: &Vector<N>) -> Matrix<N, N> {
        Matrix::zeros()
    }
    fn input_matrix(&self, _q: &Vector<N>) -> Matrix<N, L> {
        self.input
    }
    fn input_times_derivative(&self, _q: &Vector<N>, _u: &Vector<L>) -> Matrix<N, N> {
        Matrix::zeros()
    }
    fn input_matrix_is_constant(&self) -> bool {
        true
    }
    fn constraint(&self, q: &Vector<N>) -> Vector<M> {
        self.constraint_matrix * q + self.constraint_offset
    }
    fn constraint_jacobian(&self, _q: &Vector<N>) -> Matrix<M, N> {
        self.constraint_matrix
    }
    fn constraint_bias(&self, _q: &Vector<N>, _qd: &Vector<N>) -> Vector<M> {
        Vector::zeros()
    }
    fn constraint_force_derivative(&self, _q: &Vector<N>, _lambda: &Vector<M>) -> Matrix<N, N> {
        Matrix::zeros()
    }
}
