//! `ModelData`: the workspace of one model, allocated once, and the
//! algorithms that fill it. f64 evaluations of the equations, and every
//! derivative by forward-mode automatic differentiation:
//!
//! - first derivatives (phi_q, dC/dq, dC/dq', dQ/dq, d(M v)/dq, d(H u)/dq):
//!   one `Dual64` evaluation per coordinate, seeded with e_j;
//! - gamma = (d/dt phi_q) q' = d^2/ds^2 phi(q + s q'): one `Dual2_64`
//!   evaluation along q';
//! - d(phi_q^T lambda)/dq, the Hessian of lambda . phi: one `HyperDual64`
//!   evaluation per pair i <= j.
//!
//! Terms that `Structure` declares constant are evaluated once here and
//! their derivatives are exactly zero. Nothing below allocates after `new`.

use nalgebra::{DMatrix, DVector};
use num_dual::{Dual2_64, Dual64, HyperDual64};

use super::{Equations, Sizes, Structure};

const D0: Dual64 = Dual64 { re: 0.0, eps: 0.0 };
const H0: HyperDual64 = HyperDual64 {
    re: 0.0,
    eps1: 0.0,
    eps2: 0.0,
    eps1eps2: 0.0,
};
const S0: Dual2_64 = Dual2_64 {
    re: 0.0,
    v1: 0.0,
    v2: 0.0,
};

pub struct ModelData {
    pub sizes: Sizes,
    pub structure: Structure,
    /// M(q), n x n.
    pub mass: DMatrix<f64>,
    /// C(q, q'), n.
    pub coupling: DVector<f64>,
    /// Q(q), n.
    pub applied: DVector<f64>,
    /// H(q), n x l.
    pub input: DMatrix<f64>,
    /// phi(q), m.
    pub constraint: DVector<f64>,
    /// phi_q(q), m x n.
    pub constraint_jacobian: DMatrix<f64>,
    /// gamma = (d/dt phi_q) q', m.
    pub constraint_bias: DVector<f64>,
    /// d(M(q) v)/dq for the v of the last `newton_derivatives`.
    pub mass_action_q: DMatrix<f64>,
    /// dC/dq and dC/dq'.
    pub coupling_q: DMatrix<f64>,
    pub coupling_qd: DMatrix<f64>,
    /// dQ/dq.
    pub applied_q: DMatrix<f64>,
    /// d(H(q) u)/dq for the u of the last `newton_derivatives`.
    pub input_action_q: DMatrix<f64>,
    /// d(phi_q(q)^T lambda)/dq for the lambda of the last `newton_derivatives`.
    pub constraint_force_q: DMatrix<f64>,
    // Dual-number scratch, sized once.
    d_q: Vec<Dual64>,
    d_qd: Vec<Dual64>,
    d_out: Vec<Dual64>,
    h_q: Vec<HyperDual64>,
    h_out: Vec<HyperDual64>,
    s_q: Vec<Dual2_64>,
    s_out: Vec<Dual2_64>,
}

impl ModelData {
    /// The workspace for `model`, with its constant terms evaluated.
    pub fn new(model: &impl Equations) -> Self {
        let sizes = model.sizes();
        let Sizes { n, m, l } = sizes;
        let mut data = ModelData {
            sizes,
            structure: model.structure(),
            mass: DMatrix::zeros(n, n),
            coupling: DVector::zeros(n),
            applied: DVector::zeros(n),
            input: DMatrix::zeros(n, l),
            constraint: DVector::zeros(m),
            constraint_jacobian: DMatrix::zeros(m, n),
            constraint_bias: DVector::zeros(m),
            mass_action_q: DMatrix::zeros(n, n),
            coupling_q: DMatrix::zeros(n, n),
            coupling_qd: DMatrix::zeros(n, n),
            applied_q: DMatrix::zeros(n, n),
            input_action_q: DMatrix::zeros(n, n),
            constraint_force_q: DMatrix::zeros(n, n),
            d_q: vec![D0; n],
            d_qd: vec![D0; n],
            d_out: vec![D0; n * n.max(l).max(1)],
            h_q: vec![H0; n],
            h_out: vec![H0; m],
            s_q: vec![S0; n],
            s_out: vec![S0; m],
        };
        let origin = vec![0.0; n];
        let s = data.structure;
        if s.constant_mass {
            data.evaluate_mass(model, &origin);
        }
        if s.constant_input {
            data.evaluate_input(model, &origin);
        }
        if s.affine_constraints {
            data.evaluate_constraint_jacobian(model, &origin);
        }
        if s.linear_forces {
            data.force_derivatives(model, &origin, &origin);
        }
        data
    }

    /// M(q) into `mass` (once, for a constant mass matrix).
    pub fn mass(&mut self, model: &impl Equations, q: &[f64]) {
        if !self.structure.constant_mass {
            self.evaluate_mass(model, q);
        }
    }

    /// C(q, q') and Q(q) into `coupling` and `applied`.
    pub fn forces(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        self.coupling.fill(0.0);
        model.coupling(q, qd, self.coupling.as_mut_slice());
        self.applied.fill(0.0);
        model.applied(q, self.applied.as_mut_slice());
    }

    /// H(q) into `input` (once, for a constant input matrix).
    pub fn input(&mut self, model: &impl Equations, q: &[f64]) {
        if !self.structure.constant_input {
            self.evaluate_input(model, q);
        }
    }

    /// phi(q) into `constraint`.
    pub fn constraint(&mut self, model: &impl Equations, q: &[f64]) {
        self.constraint.fill(0.0);
        model.constraint(q, self.constraint.as_mut_slice());
    }

    /// phi_q(q) into `constraint_jacobian` (once, for affine constraints).
    pub fn constraint_jacobian(&mut self, model: &impl Equations, q: &[f64]) {
        if !self.structure.affine_constraints {
            self.evaluate_constraint_jacobian(model, q);
        }
    }

    /// gamma = (d/dt phi_q) q' into `constraint_bias` (zero for affine constraints).
    pub fn constraint_bias(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        if self.structure.affine_constraints {
            return;
        }
        for ((s, q), qd) in self.s_q.iter_mut().zip(q).zip(qd) {
            *s = Dual2_64::new(*q, *qd, 0.0);
        }
        let out = &mut self.s_out;
        out.fill(S0);
        model.constraint(&self.s_q, out);
        for (g, o) in self
            .constraint_bias
            .as_mut_slice()
            .iter_mut()
            .zip(out.iter())
        {
            *g = o.v2;
        }
    }

    /// What the acceleration-level methods and the plant need at (q, q'):
    /// M, C, Q, H, phi_q and gamma.
    pub fn acceleration_terms(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        self.mass(model, q);
        self.forces(model, q, qd);
        self.input(model, q);
        self.constraint_jacobian(model, q);
        self.constraint_bias(model, q, qd);
    }

    /// Every term at (q, q'): the acceleration terms and phi itself.
    pub fn dynamics(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        self.acceleration_terms(model, q, qd);
        self.constraint(model, q);
    }

    /// The derivatives of backward Euler's Newton residual at (q, q') for
    /// the fixed v (in M v), u and lambda: `mass_action_q`, `coupling_q`,
    /// `coupling_qd`, `applied_q`, `input_action_q`, `constraint_force_q`.
    pub fn newton_derivatives(
        &mut self,
        model: &impl Equations,
        q: &[f64],
        qd: &[f64],
        v: &[f64],
        u: &[f64],
        lambda: &[f64],
    ) {
        let Sizes { n, l, .. } = self.sizes;
        let st = self.structure;
        if !st.linear_forces {
            self.force_derivatives(model, q, qd);
        }
        if !(st.constant_mass && st.constant_input) {
            // d(M v)/dq and d(H u)/dq: one pass per coordinate.
            seed(&mut self.d_q, q);
            for j in 0..n {
                self.d_q[j].eps = 1.0;
                if !st.constant_mass {
                    let out = &mut self.d_out[..n * n];
                    out.fill(D0);
                    model.mass(&self.d_q, out);
                    for i in 0..n {
                        self.mass_action_q[(i, j)] =
                            (0..n).map(|k| out[k * n + i].eps * v[k]).sum();
                    }
                }
                if !st.constant_input {
                    let out = &mut self.d_out[..n * l];
                    out.fill(D0);
                    model.input(&self.d_q, out);
                    for i in 0..n {
                        self.input_action_q[(i, j)] =
                            (0..l).map(|k| out[k * n + i].eps * u[k]).sum();
                    }
                }
                self.d_q[j].eps = 0.0;
            }
        }
        if !self.structure.affine_constraints {
            self.constraint_hessian(model, q, lambda);
        }
    }

    /// dC/dq, dQ/dq and dC/dq' at (q, q') (once, for linear forces).
    fn force_derivatives(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        let n = self.sizes.n;
        seed(&mut self.d_q, q);
        seed(&mut self.d_qd, qd);
        for j in 0..n {
            self.d_q[j].eps = 1.0;
            let out = &mut self.d_out[..n];
            out.fill(D0);
            model.coupling(&self.d_q, &self.d_qd, out);
            column_from_eps(&mut self.coupling_q, j, out);
            out.fill(D0);
            model.applied(&self.d_q, out);
            column_from_eps(&mut self.applied_q, j, out);
            self.d_q[j].eps = 0.0;
        }
        for j in 0..n {
            self.d_qd[j].eps = 1.0;
            let out = &mut self.d_out[..n];
            out.fill(D0);
            model.coupling(&self.d_q, &self.d_qd, out);
            column_from_eps(&mut self.coupling_qd, j, out);
            self.d_qd[j].eps = 0.0;
        }
    }

    /// The Hessian of lambda . phi at q into `constraint_force_q`.
    fn constraint_hessian(&mut self, model: &impl Equations, q: &[f64], lambda: &[f64]) {
        let n = self.sizes.n;
        for (h, q) in self.h_q.iter_mut().zip(q) {
            *h = HyperDual64::new(*q, 0.0, 0.0, 0.0);
        }
        for i in 0..n {
            self.h_q[i].eps1 = 1.0;
            for j in i..n {
                self.h_q[j].eps2 = 1.0;
                self.h_out.fill(H0);
                model.constraint(&self.h_q, &mut self.h_out);
                let value: f64 = self
                    .h_out
                    .iter()
                    .zip(lambda)
                    .map(|(o, l)| o.eps1eps2 * l)
                    .sum();
                self.constraint_force_q[(i, j)] = value;
                self.constraint_force_q[(j, i)] = value;
                self.h_q[j].eps2 = 0.0;
            }
            self.h_q[i].eps1 = 0.0;
        }
    }

    fn evaluate_mass(&mut self, model: &impl Equations, q: &[f64]) {
        self.mass.fill(0.0);
        model.mass(q, self.mass.as_mut_slice());
    }

    fn evaluate_input(&mut self, model: &impl Equations, q: &[f64]) {
        self.input.fill(0.0);
        model.input(q, self.input.as_mut_slice());
    }

    fn evaluate_constraint_jacobian(&mut self, model: &impl Equations, q: &[f64]) {
        let Sizes { n, m, .. } = self.sizes;
        seed(&mut self.d_q, q);
        for j in 0..n {
            self.d_q[j].eps = 1.0;
            let out = &mut self.d_out[..m];
            out.fill(D0);
            model.constraint(&self.d_q, out);
            column_from_eps(&mut self.constraint_jacobian, j, out);
            self.d_q[j].eps = 0.0;
        }
    }
}

/// Dual numbers with real parts x and no derivative part.
fn seed(duals: &mut [Dual64], x: &[f64]) {
    for (d, x) in duals.iter_mut().zip(x) {
        *d = Dual64::new(*x, 0.0);
    }
}

fn column_from_eps(matrix: &mut DMatrix<f64>, j: usize, out: &[Dual64]) {
    let rows = matrix.nrows();
    let column = &mut matrix.as_mut_slice()[j * rows..(j + 1) * rows];
    for (c, o) in column.iter_mut().zip(out) {
        *c = o.eps;
    }
}
