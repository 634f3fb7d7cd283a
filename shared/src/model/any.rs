//! The model a scenario selects, behind one type: a linear model (the
//! paper's chain in either coordinate set, the N-mass chain, a model file
//! whose equations are all linear), the crane, a model file's
//! natural-coordinate machine, or a URDF robot (the last two shared:
//! cloning them for each controller and plant allocates nothing).
//! An enum, not a trait object: the equations are generic over the scalar.

use std::sync::Arc;

use super::crane::Crane;
use super::linear::LinearModel;
use super::natural::NaturalModel;
use super::urdf::UrdfModel;
use super::{Equations, Real, Sizes, Structure};

// Built once per controller and evaluated every step: kept inline (no Box,
// no pointer chase), whatever the size difference of the variants.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum AnyModel {
    Linear(LinearModel),
    Crane(Crane),
    Natural(Arc<NaturalModel>),
    Urdf(Arc<UrdfModel>),
}

macro_rules! delegate {
    ($self:ident, $m:ident => $e:expr) => {
        match $self {
            AnyModel::Linear($m) => $e,
            AnyModel::Crane($m) => $e,
            AnyModel::Natural($m) => $e,
            AnyModel::Urdf($m) => $e,
        }
    };
}

impl Equations for AnyModel {
    fn sizes(&self) -> Sizes {
        delegate!(self, m => m.sizes())
    }
    fn structure(&self) -> Structure {
        delegate!(self, m => m.structure())
    }
    fn mass<T: Real>(&self, q: &[T], out: &mut [T]) {
        delegate!(self, m => m.mass(q, out))
    }
    fn coupling<T: Real>(&self, q: &[T], qd: &[T], out: &mut [T]) {
        delegate!(self, m => m.coupling(q, qd, out))
    }
    fn applied<T: Real>(&self, q: &[T], out: &mut [T]) {
        delegate!(self, m => m.applied(q, out))
    }
    fn input<T: Real>(&self, q: &[T], out: &mut [T]) {
        delegate!(self, m => m.input(q, out))
    }
    fn constraint<T: Real>(&self, q: &[T], out: &mut [T]) {
        delegate!(self, m => m.constraint(q, out))
    }
    fn inverse_dynamics<T: Real>(&self, q: &[T], qd: &[T], a: &[T], out: &mut [T]) {
        delegate!(self, m => m.inverse_dynamics(q, qd, a, out))
    }
}
