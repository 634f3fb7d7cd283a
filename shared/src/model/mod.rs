//! Models of the system class of the paper (SPEC §1):
//!
//! ```text
//! M(q) q'' + C(q, q') + phi_q(q)^T lambda = Q(q) + H(q) u
//! phi(q) = 0
//! ```
//!
//! with n descriptor coordinates, m geometric constraints and l inputs,
//! known at run time (up to `crate::capacity`). Pinocchio's split: a model
//! (`Equations`, immutable) gives its equations once, generic over the
//! scalar type, and never their derivatives; `ModelData` is the workspace,
//! allocated once, whose algorithms evaluate the equations in f64 and take
//! every derivative the controllers and the plant need by forward-mode
//! automatic differentiation (num-dual's stack-allocated dual numbers).

pub mod any;
pub mod chain;
pub mod crane;
mod data;
pub mod file;
pub mod jet;
pub mod linear;
pub mod natural;
pub mod nchain;
pub mod urdf;

pub use any::AnyModel;

use crate::capacity::MAX_N;
pub use data::ModelData;

/// The scalars a model is evaluated with: f64, and num-dual's dual numbers.
pub trait Real: num_dual::DualNum<Primitive = f64> + Copy {}
impl<T: num_dual::DualNum<Primitive = f64> + Copy> Real for T {}

/// The dimensions of a model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sizes {
    /// Descriptor coordinates.
    pub n: usize,
    /// Geometric constraints.
    pub m: usize,
    /// Inputs (and servo constraints).
    pub l: usize,
}

/// What a model's equations are independent of, so that the derivative is
/// exactly zero by construction and need not be taken. A wrong claim shows
/// in the finite-difference tests of every model.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Structure {
    /// M does not depend on q (natural and absolute coordinates).
    pub constant_mass: bool,
    /// H does not depend on q.
    pub constant_input: bool,
    /// phi is affine in q: phi_q is constant, gamma and the Hessian vanish.
    pub affine_constraints: bool,
    /// phi is a polynomial of degree at most 2 in q (bars, distances and
    /// sliders in natural coordinates): its Hessians are constant (taken
    /// once, at q = 0), so phi_q(q) = phi_q(0) + H q and gamma = q'^T H q'
    /// exactly, without evaluating the equations.
    pub quadratic_constraints: bool,
    /// C is affine in (q, q') and Q in q: dC/dq, dC/dq' and dQ/dq are
    /// constant (taken once).
    pub linear_forces: bool,
    /// `Equations::inverse_dynamics` is one recursive pass (Newton-Euler),
    /// cheaper than M, C and Q apart: backward Euler takes its Jacobian
    /// from it (`ModelData::inverse_dynamics_derivatives`). A speed claim
    /// only: the composed default is as correct.
    pub recursive_inverse_dynamics: bool,
}

/// A model's equations. Every output slice arrives zeroed; a model writes
/// (or adds) its entries. Matrices are column-major.
pub trait Equations {
    fn sizes(&self) -> Sizes;
    fn structure(&self) -> Structure;
    /// M(q), n x n.
    fn mass<T: Real>(&self, q: &[T], out: &mut [T]);
    /// C(q, q'): velocity-dependent and elastic/dissipative forces (left-hand side), n.
    fn coupling<T: Real>(&self, q: &[T], qd: &[T], out: &mut [T]);
    /// Q(q): applied forces (right-hand side), n.
    fn applied<T: Real>(&self, q: &[T], out: &mut [T]);
    /// H(q): the input matrix, n x l.
    fn input<T: Real>(&self, q: &[T], out: &mut [T]);
    /// phi(q): the geometric constraints, m.
    fn constraint<T: Real>(&self, q: &[T], out: &mut [T]);

    /// M(q) a + C(q, q') - Q(q), n: the inverse dynamics. By default
    /// composed from the three equations (M in a buffer on the stack); a
    /// model with a recursive algorithm for it (Newton-Euler) gives that.
    fn inverse_dynamics<T: Real>(&self, q: &[T], qd: &[T], a: &[T], out: &mut [T]) {
        let n = self.sizes().n;
        let mut mass = [T::from(0.0); MAX_N * MAX_N];
        let mass = &mut mass[..n * n];
        self.mass(q, mass);
        let mut applied = [T::from(0.0); MAX_N];
        let applied = &mut applied[..n];
        self.applied(q, applied);
        self.coupling(q, qd, out);
        for (i, (o, p)) in out.iter_mut().zip(applied.iter()).enumerate() {
            let mut force = *o - *p;
            for (j, aj) in a.iter().enumerate() {
                force += mass[j * n + i] * *aj;
            }
            *o = force;
        }
    }
}
