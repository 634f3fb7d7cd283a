//! The concrete systems a scenario can select, behind one `Model` type.
//!
//! Every shipped model has n = 3 descriptor coordinates, m = 1 geometric
//! constraint and l = 1 input; the controllers are generic over the
//! dimensions and are monomorphized for these.

use crate::crane::Crane;
use crate::linalg::{Matrix, Vector};
use crate::linear::LinearModel;
use crate::model::Model;
use crate::servo::LinearServo;

/// Descriptor coordinates of the shipped models.
pub const N: usize = 3;
/// Geometric constraints of the shipped models.
pub const M: usize = 1;
/// Inputs (and servo constraints) of the shipped models.
pub const L: usize = 1;

/// The model of a scenario: the paper's chain (in either coordinate set) or the crane.
// Built once per controller and evaluated every step: kept inline (no Box,
// no pointer chase), whatever the size difference of the variants.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum AnyModel {
    Linear(LinearModel<N, M, L>),
    Crane(Crane),
}

/// The servo constraint of a scenario.
pub type Servo = LinearServo<N, L>;

macro_rules! delegate {
    ($self:ident, $m:ident => $e:expr) => {
        match $self {
            AnyModel::Linear($m) => $e,
            AnyModel::Crane($m) => $e,
        }
    };
}

impl Model<N, M, L> for AnyModel {
    fn mass(&self, q: &Vector<N>) -> Matrix<N, N> {
        delegate!(self, m => m.mass(q))
    }
    fn mass_times_derivative(&self, q: &Vector<N>, v: &Vector<N>) -> Matrix<N, N> {
        delegate!(self, m => m.mass_times_derivative(q, v))
    }
    fn coupling_forces(&self, q: &Vector<N>, qd: &Vector<N>) -> Vector<N> {
        delegate!(self, m => m.coupling_forces(q, qd))
    }
    fn coupling_forces_derivatives(
        &self,
        q: &Vector<N>,
        qd: &Vector<N>,
    ) -> (Matrix<N, N>, Matrix<N, N>) {
        delegate!(self, m => m.coupling_forces_derivatives(q, qd))
    }
    fn applied_forces(&self, q: &Vector<N>) -> Vector<N> {
        delegate!(self, m => m.applied_forces(q))
    }
    fn applied_forces_derivative(&self, q: &Vector<N>) -> Matrix<N, N> {
        delegate!(self, m => m.applied_forces_derivative(q))
    }
    fn input_matrix(&self, q: &Vector<N>) -> Matrix<N, L> {
        delegate!(self, m => m.input_matrix(q))
    }
    fn input_times_derivative(&self, q: &Vector<N>, u: &Vector<L>) -> Matrix<N, N> {
        delegate!(self, m => m.input_times_derivative(q, u))
    }
    fn input_matrix_is_constant(&self) -> bool {
        delegate!(self, m => m.input_matrix_is_constant())
    }
    fn constraint(&self, q: &Vector<N>) -> Vector<M> {
        delegate!(self, m => m.constraint(q))
    }
    fn constraint_jacobian(&self, q: &Vector<N>) -> Matrix<M, N> {
        delegate!(self, m => m.constraint_jacobian(q))
    }
    fn constraint_bias(&self, q: &Vector<N>, qd: &Vector<N>) -> Vector<M> {
        delegate!(self, m => m.constraint_bias(q, qd))
    }
    fn constraint_force_derivative(&self, q: &Vector<N>, lambda: &Vector<M>) -> Matrix<N, N> {
        delegate!(self, m => m.constraint_force_derivative(q, lambda))
    }
}
