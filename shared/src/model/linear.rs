//! Linear models: constant M, K, D, Q, H and affine constraints phi = A q + b
//! (paper 23-24 with K q, as SPEC §2 corrects). The matrices are kept dense
//! for analysis and as lists of their non-zero entries for evaluation, so
//! that a long chain costs what its springs cost, not n^2.

use nalgebra::{DMatrix, DVector};

use super::{Equations, Real, Sizes, Structure};

#[derive(Clone, Debug, PartialEq)]
pub struct LinearModel {
    pub mass: DMatrix<f64>,
    pub stiffness: DMatrix<f64>,
    pub damping: DMatrix<f64>,
    pub applied: DVector<f64>,
    pub input: DMatrix<f64>,
    pub constraint_matrix: DMatrix<f64>,
    pub constraint_offset: DVector<f64>,
    sparse: SparseTerms,
}

/// (row, column, value) of the non-zero entries.
type Entries = Vec<(usize, usize, f64)>;

#[derive(Clone, Debug, PartialEq)]
struct SparseTerms {
    mass: Entries,
    stiffness: Entries,
    damping: Entries,
    input: Entries,
    constraint: Entries,
}

fn entries(a: &DMatrix<f64>) -> Entries {
    let mut e = Vec::new();
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            if a[(i, j)] != 0.0 {
                e.push((i, j, a[(i, j)]));
            }
        }
    }
    e
}

impl LinearModel {
    /// Panics on inconsistent shapes (a programming error in a built-in model).
    pub fn new(
        mass: DMatrix<f64>,
        stiffness: DMatrix<f64>,
        damping: DMatrix<f64>,
        applied: DVector<f64>,
        input: DMatrix<f64>,
        constraint_matrix: DMatrix<f64>,
        constraint_offset: DVector<f64>,
    ) -> Self {
        let n = mass.nrows();
        assert!(mass.shape() == (n, n) && stiffness.shape() == (n, n));
        assert!(damping.shape() == (n, n) && applied.len() == n && input.nrows() == n);
        assert!(constraint_matrix.ncols() == n);
        assert!(constraint_offset.len() == constraint_matrix.nrows());
        let sparse = SparseTerms {
            mass: entries(&mass),
            stiffness: entries(&stiffness),
            damping: entries(&damping),
            input: entries(&input),
            constraint: entries(&constraint_matrix),
        };
        LinearModel {
            mass,
            stiffness,
            damping,
            applied,
            input,
            constraint_matrix,
            constraint_offset,
            sparse,
        }
    }
}

impl LinearModel {
    /// The linear model with `model`'s equations, when they are all linear
    /// (constant M and H, affine constraints, linear forces; None
    /// otherwise): M, H and phi_q as `model` gives them, K = dC/dq - dQ/dq
    /// and D = dC/dq' by automatic differentiation (exact for linear
    /// equations), Q = Q(0) - C(0, 0) and b = phi(0). Evaluating a linear
    /// machine this way costs what its non-zero entries cost, and two
    /// descriptions of one machine that give the same matrices give the
    /// same numbers bit for bit (a model file and a built-in model).
    pub fn of(model: &impl Equations) -> Option<LinearModel> {
        let s = model.structure();
        if !(s.constant_mass && s.constant_input && s.affine_constraints && s.linear_forces) {
            return None;
        }
        let n = model.sizes().n;
        // Constant terms and the force derivatives, taken at the origin.
        let mut data = super::ModelData::new(model);
        let origin = vec![0.0; n];
        data.forces(model, &origin, &origin);
        data.constraint(model, &origin);
        Some(LinearModel::new(
            data.mass.clone(),
            &data.coupling_q - &data.applied_q,
            data.coupling_qd.clone(),
            &data.applied - &data.coupling,
            data.input.clone(),
            data.constraint_jacobian.clone(),
            data.constraint.clone(),
        ))
    }
}

impl Equations for LinearModel {
    fn sizes(&self) -> Sizes {
        Sizes {
            n: self.mass.nrows(),
            m: self.constraint_matrix.nrows(),
            l: self.input.ncols(),
        }
    }
    fn structure(&self) -> Structure {
        Structure {
            constant_mass: true,
            constant_input: true,
            affine_constraints: true,
            quadratic_constraints: true,
            linear_forces: true,
            recursive_inverse_dynamics: false,
        }
    }
    fn mass<T: Real>(&self, _q: &[T], out: &mut [T]) {
        let n = self.mass.nrows();
        for &(i, j, v) in &self.sparse.mass {
            out[j * n + i] = T::from(v);
        }
    }
    fn coupling<T: Real>(&self, q: &[T], qd: &[T], out: &mut [T]) {
        for &(i, j, v) in &self.sparse.stiffness {
            out[i] += q[j] * v;
        }
        for &(i, j, v) in &self.sparse.damping {
            out[i] += qd[j] * v;
        }
    }
    fn applied<T: Real>(&self, _q: &[T], out: &mut [T]) {
        for (o, v) in out.iter_mut().zip(self.applied.as_slice()) {
            *o = T::from(*v);
        }
    }
    fn input<T: Real>(&self, _q: &[T], out: &mut [T]) {
        let n = self.input.nrows();
        for &(i, j, v) in &self.sparse.input {
            out[j * n + i] = T::from(v);
        }
    }
    fn constraint<T: Real>(&self, q: &[T], out: &mut [T]) {
        for (o, b) in out.iter_mut().zip(self.constraint_offset.as_slice()) {
            *o = T::from(*b);
        }
        for &(i, j, v) in &self.sparse.constraint {
            out[i] += q[j] * v;
        }
    }
}
