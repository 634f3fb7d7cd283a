//! `ModelData`: the workspace of one model, allocated once, and the
//! algorithms that fill it. f64 evaluations of the equations, and every
//! derivative by forward-mode automatic differentiation:
//!
//! - first derivatives (phi_q, dC/dq, dC/dq', dQ/dq, d(M v)/dq, d(H u)/dq):
//!   one [`Grad`] evaluation per [`LANES`] coordinates, seeded with their
//!   e_j (each lane is bit for bit the `Dual64` pass seeded with its e_j);
//! - gamma = (d/dt phi_q) q' = d^2/ds^2 phi(q + s q'): along q' in the same
//!   pass as phi_q ([`Jet`], whose s parts are bit for bit the `Dual2_64`
//!   pass along q'), or by that `Dual2_64` pass alone when phi_q at q is
//!   already known;
//! - d(phi_q^T lambda)/dq, the Hessian of lambda . phi: one `HyperDual64`
//!   evaluation per pair i <= j.
//!
//! Terms that `Structure` declares constant are evaluated once here and
//! their derivatives are exactly zero; for quadratic constraints phi_q(0)
//! and the (constant) Hessians are taken once, and phi_q(q) = phi_q(0) + H q,
//! gamma = q'^T H q' and d(phi_q^T lambda)/dq = sum lambda_c H_c are exact
//! without a pass; linear forces whose (constant)
//! derivatives are all exactly zero are constant, and C and Q are then
//! evaluated once as well. phi and phi_q are kept for the q they were last
//! evaluated at (compared bit for bit): asking again at the same q costs n
//! comparisons. The public fields are written by these methods only.
//! Nothing below allocates after `new`.

use nalgebra::{DMatrix, DVector};
use num_dual::{Dual2_64, HyperDual64};

use crate::by_size;

use super::jet::{Grad, Jet, Lanes, LANES};
use super::{Equations, Sizes, Structure};

type G = Grad<f64, LANES>;
type J = Jet<f64, LANES>;

const G0: G = Grad {
    re: 0.0,
    eps: Lanes([0.0; LANES]),
};
const J0: J = Jet {
    re: 0.0,
    eps: Lanes([0.0; LANES]),
    v1: 0.0,
    v2: 0.0,
};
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

/// The constant second derivatives of quadratic constraints.
struct Quadratic {
    /// phi_q(0), m x n, column-major.
    j0: Vec<f64>,
    /// The Hessians' non-zero rows: (c, i, the range of row i of H_c in `columns`).
    rows: Vec<(usize, usize, std::ops::Range<usize>)>,
    /// (j, d^2 phi_c / dq_i dq_j) of the rows.
    columns: Vec<(usize, f64)>,
    /// The Hessians dense, m of n x n (column-major), for small n (up to
    /// 8, and m n^2 up to `DENSE_HESSIANS`): loops compiled per n.
    dense: Option<Vec<f64>>,
}

/// Up to this many entries in all the Hessians they are kept dense.
const DENSE_HESSIANS: usize = 512;

/// The q (as bits) a cached term was evaluated at.
struct Key {
    bits: Vec<u64>,
    valid: bool,
}

impl Key {
    fn new(n: usize) -> Self {
        Key {
            bits: vec![0; n],
            valid: false,
        }
    }

    #[inline]
    fn matches(&self, q: &[f64]) -> bool {
        self.valid
            && self.bits.len() == q.len()
            && self.bits.iter().zip(q).all(|(b, x)| *b == x.to_bits())
    }

    #[inline]
    fn set(&mut self, q: &[f64]) {
        for (b, x) in self.bits.iter_mut().zip(q) {
            *b = x.to_bits();
        }
        self.valid = self.bits.len() == q.len();
    }
}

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
    /// d(M(q) a + C(q, q') - Q(q))/dq for the a of the last
    /// `inverse_dynamics_derivatives`.
    pub dynamics_q: DMatrix<f64>,
    /// C and Q do not depend on (q, q'): `coupling` and `applied` hold them.
    constant_forces: bool,
    /// The q of `constraint` and `constraint_jacobian` after
    /// `constraint_and_jacobian`, and of `constraint_jacobian`.
    constraint_at: Key,
    jacobian_at: Key,
    /// Counts the evaluations of `constraint_jacobian`.
    jacobian_generation: u64,
    /// phi_q(0) and the Hessians of quadratic (not affine) constraints.
    quadratic: Option<Quadratic>,
    // Dual-number scratch, sized once.
    g_q: Vec<G>,
    g_qd: Vec<G>,
    g_a: Vec<G>,
    g_out: Vec<G>,
    j_q: Vec<J>,
    j_out: Vec<J>,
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
            dynamics_q: DMatrix::zeros(n, n),
            constant_forces: false,
            constraint_at: Key::new(n),
            jacobian_at: Key::new(n),
            jacobian_generation: 0,
            quadratic: None,
            g_q: vec![G0; n],
            g_qd: vec![G0; n],
            g_a: vec![G0; n],
            g_out: vec![G0; n * n.max(l).max(m).max(1)],
            j_q: vec![J0; n],
            j_out: vec![J0; m],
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
        } else if s.quadratic_constraints {
            data.quadratic = Some(data.take_quadratic(model, &origin));
        }
        if s.linear_forces {
            data.force_derivatives(model, &origin, &origin);
            let zero = |a: &DMatrix<f64>| a.iter().all(|v| *v == 0.0);
            if zero(&data.coupling_q) && zero(&data.coupling_qd) && zero(&data.applied_q) {
                // Affine with zero slopes: C(q, q') = C(0, 0) and Q(q) = Q(0).
                data.evaluate_forces(model, &origin, &origin);
                data.constant_forces = true;
            }
        }
        data
    }

    /// C and Q do not depend on (q, q') (linear forces whose derivatives
    /// are all exactly zero): `forces` keeps the values of `new`.
    pub fn constant_forces(&self) -> bool {
        self.constant_forces
    }

    /// phi_q(0) (m x n, column-major) and the constant Hessians, m of
    /// n x n (column-major, H_c from entry c n^2), of quadratic constraints
    /// whose Hessians are kept dense: what a caller compiled per size
    /// evaluates phi_q(q) = phi_q(0) + H q and gamma = q'^T H q' from.
    pub fn dense_quadratic(&self) -> Option<(&[f64], &[f64])> {
        let quadratic = self.quadratic.as_ref()?;
        Some((&quadratic.j0, quadratic.dense.as_deref()?))
    }

    /// The version of `constraint_jacobian`: it changes whenever phi_q is
    /// evaluated anew, and not when it is asked for again at the same q or
    /// is constant, so that what is derived from phi_q can be kept with it.
    pub fn jacobian_generation(&self) -> u64 {
        self.jacobian_generation
    }

    /// M(q) into `mass` (once, for a constant mass matrix).
    pub fn mass(&mut self, model: &impl Equations, q: &[f64]) {
        if !self.structure.constant_mass {
            self.evaluate_mass(model, q);
        }
    }

    /// C(q, q') and Q(q) into `coupling` and `applied` (once, for constant forces).
    pub fn forces(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        if !self.constant_forces {
            self.evaluate_forces(model, q, qd);
        }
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
        self.constraint_at.valid = false;
    }

    /// phi_q(q) into `constraint_jacobian` (once, for affine constraints).
    pub fn constraint_jacobian(&mut self, model: &impl Equations, q: &[f64]) {
        if !self.structure.affine_constraints && !self.jacobian_at.matches(q) {
            self.evaluate_constraint_jacobian(model, q);
            self.jacobian_at.set(q);
        }
    }

    /// phi(q) and phi_q(q), kept for q: nothing is evaluated when both are
    /// asked for at the q of the last call. Where phi_q is evaluated, phi
    /// is the value part of the same pass (equal to the f64 evaluation up
    /// to the rounding of the dual arithmetic).
    pub fn constraint_and_jacobian(&mut self, model: &impl Equations, q: &[f64]) {
        if self.constraint_at.matches(q) {
            return;
        }
        if self.structure.affine_constraints || self.jacobian_at.matches(q) {
            self.constraint(model, q);
        } else if self.quadratic.is_some() {
            self.constraint(model, q);
            self.evaluate_constraint_jacobian(model, q);
            self.jacobian_at.set(q);
        } else {
            self.grad_constraint_passes(model, q, true);
            self.jacobian_at.set(q);
        }
        self.constraint_at.set(q);
    }

    /// gamma = (d/dt phi_q) q' into `constraint_bias` (zero for affine constraints).
    pub fn constraint_bias(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        if self.structure.affine_constraints {
            return;
        }
        if let Some(quadratic) = &self.quadratic {
            quadratic.bias(qd, self.constraint_bias.as_mut_slice());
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

    /// phi_q and gamma at (q, q'): one [`Jet`] pass for the first [`LANES`]
    /// coordinates (and gamma), [`Grad`] passes for the others; gamma alone
    /// when phi_q at q is known.
    fn constraint_jacobian_and_bias(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        if self.structure.affine_constraints {
            return;
        }
        if self.jacobian_at.matches(q) {
            self.constraint_bias(model, q, qd);
            return;
        }
        if self.quadratic.is_some() {
            self.evaluate_constraint_jacobian(model, q);
            self.jacobian_at.set(q);
            self.constraint_bias(model, q, qd);
            return;
        }
        let Sizes { n, m, .. } = self.sizes;
        for (i, ((j, q), qd)) in self.j_q.iter_mut().zip(q).zip(qd).enumerate() {
            *j = J::new(*q, Lanes([0.0; LANES]), *qd, 0.0);
            if i < LANES {
                j.eps.0[i] = 1.0;
            }
        }
        let out = &mut self.j_out[..m];
        out.fill(J0);
        model.constraint(&self.j_q, out);
        let jacobian = self.constraint_jacobian.as_mut_slice();
        for (c, o) in out.iter().enumerate() {
            for k in 0..LANES.min(n) {
                jacobian[k * m + c] = o.eps.0[k];
            }
            self.constraint_bias[c] = o.v2;
        }
        for start in (LANES..n).step_by(LANES) {
            self.grad_constraint_chunk(model, q, start, false);
        }
        self.jacobian_generation += 1;
        // phi_q no longer belongs to the q of `constraint_and_jacobian`.
        self.constraint_at.valid = false;
        self.jacobian_at.set(q);
    }

    /// What the acceleration-level methods and the plant need at (q, q'):
    /// M, C, Q, H, phi_q and gamma.
    pub fn acceleration_terms(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        self.mass(model, q);
        self.forces(model, q, qd);
        self.input(model, q);
        self.constraint_jacobian_and_bias(model, q, qd);
    }

    /// `acceleration_terms` for a caller compiled per n (`by_size!`): with
    /// constant M, C, Q and H and quadratic constraints with dense Hessians
    /// (the crane) all of it inline, loops unrolled; otherwise the same call.
    #[inline(always)]
    pub fn acceleration_terms_sized(
        &mut self,
        model: &impl Equations,
        q: &[f64],
        qd: &[f64],
        n: usize,
    ) {
        let st = self.structure;
        let constant = st.constant_mass && st.constant_input && self.constant_forces;
        let dense = self.quadratic.as_ref().and_then(|h| h.dense.as_ref());
        let (Some(h), true) = (dense, constant) else {
            return self.acceleration_terms(model, q, qd);
        };
        let (q, qd, m) = (&q[..n], &qd[..n], self.sizes.m);
        if !self.jacobian_at.matches(q) {
            let j0 = &self.quadratic.as_ref().map_or(&[][..], |h| &h.j0[..]);
            dense_jacobian(j0, h, q, m, self.constraint_jacobian.as_mut_slice(), n);
            self.jacobian_generation += 1;
            self.constraint_at.valid = false;
            self.jacobian_at.set(q);
        }
        dense_bias(h, qd, self.constraint_bias.as_mut_slice(), n);
    }

    /// `constraint_and_jacobian` for a caller compiled per n: for quadratic
    /// constraints with dense Hessians phi_q inline, loops unrolled.
    #[inline(always)]
    pub fn constraint_and_jacobian_sized(&mut self, model: &impl Equations, q: &[f64], n: usize) {
        let q = &q[..n];
        if self.structure.affine_constraints {
            // phi_q is constant and phi is affine: evaluated, not kept.
            return self.constraint(model, q);
        }
        if self.constraint_at.matches(q) {
            return;
        }
        let Some(h) = self.quadratic.as_ref().and_then(|h| h.dense.as_ref()) else {
            return self.constraint_and_jacobian(model, q);
        };
        if !self.jacobian_at.matches(q) {
            let j0 = &self.quadratic.as_ref().map_or(&[][..], |h| &h.j0[..]);
            let m = self.sizes.m;
            dense_jacobian(j0, h, q, m, self.constraint_jacobian.as_mut_slice(), n);
            self.jacobian_generation += 1;
            self.jacobian_at.set(q);
        }
        self.constraint.fill(0.0);
        model.constraint(q, self.constraint.as_mut_slice());
        self.constraint_at.set(q);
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
        let n = self.sizes.n;
        let st = self.structure;
        if !st.linear_forces {
            self.force_derivatives(model, q, qd);
        }
        if !(st.constant_mass && st.constant_input) {
            // d(M v)/dq and d(H u)/dq: one pass per LANES coordinates.
            for start in (0..n).step_by(LANES) {
                let lanes = LANES.min(n - start);
                seed_chunk(&mut self.g_q, q, Some(start));
                if !st.constant_mass {
                    let out = &mut self.g_out[..n * n];
                    out.fill(G0);
                    model.mass(&self.g_q, out);
                    for k in 0..lanes {
                        for i in 0..n {
                            self.mass_action_q[(i, start + k)] =
                                (0..n).map(|c| out[c * n + i].eps.0[k] * v[c]).sum();
                        }
                    }
                }
                if !st.constant_input {
                    self.input_action_chunk(model, start, u);
                }
            }
        }
        if !self.structure.affine_constraints {
            self.constraint_hessian(model, q, lambda);
        }
    }

    /// Backward Euler's derivatives from the inverse dynamics
    /// F = M(q) a + C(q, q') - Q(q) (`Equations::inverse_dynamics`), for a
    /// model that evaluates it in one recursive pass
    /// (`Structure::recursive_inverse_dynamics`): `dynamics_q` = dF/dq,
    /// `coupling_qd` = dF/dq' = dC/dq', and `input_action_q` and
    /// `constraint_force_q` as `newton_derivatives` gives them. One pass of
    /// the inverse dynamics per [`LANES`] coordinates of q and one of C per
    /// LANES of q', where `newton_derivatives` takes M, C and Q apart, each
    /// with its own passes over q.
    pub fn inverse_dynamics_derivatives(
        &mut self,
        model: &impl Equations,
        q: &[f64],
        qd: &[f64],
        a: &[f64],
        u: &[f64],
        lambda: &[f64],
    ) {
        let n = self.sizes.n;
        seed_chunk(&mut self.g_a, a, None);
        for start in (0..n).step_by(LANES) {
            seed_chunk(&mut self.g_q, q, Some(start));
            seed_chunk(&mut self.g_qd, qd, None);
            let out = &mut self.g_out[..n];
            out.fill(G0);
            model.inverse_dynamics(&self.g_q, &self.g_qd, &self.g_a, out);
            columns_from_lanes(&mut self.dynamics_q, start, out);
            if !self.structure.constant_input {
                self.input_action_chunk(model, start, u);
            }
        }
        // dF/dq' = dC/dq': M a and Q do not depend on q'.
        self.coupling_velocity_derivative(model, q, qd);
        if !self.structure.affine_constraints {
            self.constraint_hessian(model, q, lambda);
        }
    }

    /// The columns start.. start + LANES of d(H u)/dq, with `g_q` seeded
    /// for them.
    fn input_action_chunk(&mut self, model: &impl Equations, start: usize, u: &[f64]) {
        let Sizes { n, l, .. } = self.sizes;
        let out = &mut self.g_out[..n * l];
        out.fill(G0);
        model.input(&self.g_q, out);
        for k in 0..LANES.min(n - start) {
            for i in 0..n {
                self.input_action_q[(i, start + k)] =
                    (0..l).map(|c| out[c * n + i].eps.0[k] * u[c]).sum();
            }
        }
    }

    /// dC/dq, dQ/dq and dC/dq' at (q, q') (once, for linear forces).
    fn force_derivatives(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        let n = self.sizes.n;
        for start in (0..n).step_by(LANES) {
            seed_chunk(&mut self.g_q, q, Some(start));
            seed_chunk(&mut self.g_qd, qd, None);
            let out = &mut self.g_out[..n];
            out.fill(G0);
            model.coupling(&self.g_q, &self.g_qd, out);
            columns_from_lanes(&mut self.coupling_q, start, out);
            out.fill(G0);
            model.applied(&self.g_q, out);
            columns_from_lanes(&mut self.applied_q, start, out);
        }
        self.coupling_velocity_derivative(model, q, qd);
    }

    /// dC/dq' at (q, q') into `coupling_qd`: one pass per [`LANES`]
    /// coordinates of q'.
    fn coupling_velocity_derivative(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        let n = self.sizes.n;
        for start in (0..n).step_by(LANES) {
            seed_chunk(&mut self.g_q, q, None);
            seed_chunk(&mut self.g_qd, qd, Some(start));
            let out = &mut self.g_out[..n];
            out.fill(G0);
            model.coupling(&self.g_q, &self.g_qd, out);
            columns_from_lanes(&mut self.coupling_qd, start, out);
        }
    }

    /// The Hessian of lambda . phi at q into `constraint_force_q`.
    fn constraint_hessian(&mut self, model: &impl Equations, q: &[f64], lambda: &[f64]) {
        if let Some(quadratic) = &self.quadratic {
            let n = self.sizes.n;
            quadratic.weighted(lambda, n, self.constraint_force_q.as_mut_slice());
            return;
        }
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

    fn evaluate_forces(&mut self, model: &impl Equations, q: &[f64], qd: &[f64]) {
        self.coupling.fill(0.0);
        model.coupling(q, qd, self.coupling.as_mut_slice());
        self.applied.fill(0.0);
        model.applied(q, self.applied.as_mut_slice());
    }

    fn evaluate_input(&mut self, model: &impl Equations, q: &[f64]) {
        self.input.fill(0.0);
        model.input(q, self.input.as_mut_slice());
    }

    fn evaluate_constraint_jacobian(&mut self, model: &impl Equations, q: &[f64]) {
        if let Some(quadratic) = &self.quadratic {
            quadratic.jacobian(q, self.sizes.m, self.constraint_jacobian.as_mut_slice());
            self.jacobian_generation += 1;
            // phi_q no longer belongs to the q of `constraint_and_jacobian`.
            self.constraint_at.valid = false;
            return;
        }
        self.grad_constraint_passes(model, q, false);
    }

    /// phi_q(0) by `Grad` passes and every Hessian entry by one
    /// `HyperDual64` pass per pair i <= j, at q = 0.
    fn take_quadratic(&mut self, model: &impl Equations, origin: &[f64]) -> Quadratic {
        let Sizes { n, m, .. } = self.sizes;
        self.grad_constraint_passes(model, origin, false);
        let j0 = self.constraint_jacobian.as_slice().to_vec();
        let mut entries = Vec::new();
        let mut h_q: Vec<HyperDual64> = origin
            .iter()
            .map(|q| HyperDual64::new(*q, 0.0, 0.0, 0.0))
            .collect();
        let mut out = vec![H0; m];
        for i in 0..n {
            h_q[i].eps1 = 1.0;
            for j in i..n {
                h_q[j].eps2 = 1.0;
                out.fill(H0);
                model.constraint(&h_q, &mut out);
                for (c, o) in out.iter().enumerate() {
                    if o.eps1eps2 != 0.0 {
                        entries.push((c, i, j, o.eps1eps2));
                        if i != j {
                            entries.push((c, j, i, o.eps1eps2));
                        }
                    }
                }
                h_q[j].eps2 = 0.0;
            }
            h_q[i].eps1 = 0.0;
        }
        entries.sort_by_key(|&(c, i, j, _)| (c, i, j));
        let (mut rows, mut columns) = (Vec::new(), Vec::new());
        for (k, &(c, i, j, v)) in entries.iter().enumerate() {
            if k == 0 || (entries[k - 1].0, entries[k - 1].1) != (c, i) {
                rows.push((c, i, columns.len()..columns.len()));
            }
            columns.push((j, v));
            if let Some(last) = rows.last_mut() {
                last.2.end = columns.len();
            }
        }
        let dense = (n <= 8 && m * n * n <= DENSE_HESSIANS).then(|| {
            let mut h = vec![0.0; m * n * n];
            for &(c, i, j, v) in &entries {
                h[c * n * n + j * n + i] = v;
            }
            h
        });
        Quadratic {
            j0,
            rows,
            columns,
            dense,
        }
    }

    /// phi_q by [`Grad`] passes (and phi from the value parts when `values`).
    fn grad_constraint_passes(&mut self, model: &impl Equations, q: &[f64], values: bool) {
        for start in (0..self.sizes.n).step_by(LANES) {
            self.grad_constraint_chunk(model, q, start, values && start == 0);
        }
        self.jacobian_generation += 1;
        // phi_q no longer belongs to the q of `constraint_and_jacobian`.
        self.constraint_at.valid = false;
    }

    /// The columns start.. start + LANES of phi_q by one [`Grad`] pass.
    fn grad_constraint_chunk(
        &mut self,
        model: &impl Equations,
        q: &[f64],
        start: usize,
        values: bool,
    ) {
        let Sizes { n, m, .. } = self.sizes;
        seed_chunk(&mut self.g_q, q, Some(start));
        let out = &mut self.g_out[..m];
        out.fill(G0);
        model.constraint(&self.g_q, out);
        let jacobian = self.constraint_jacobian.as_mut_slice();
        for (c, o) in out.iter().enumerate() {
            for k in 0..LANES.min(n - start) {
                jacobian[(start + k) * m + c] = o.eps.0[k];
            }
        }
        if values {
            for (phi, o) in self.constraint.as_mut_slice().iter_mut().zip(out.iter()) {
                *phi = o.re;
            }
        }
    }
}

impl Quadratic {
    /// phi_q(q) = phi_q(0) + H q into `jacobian` (m x n, column-major).
    fn jacobian(&self, q: &[f64], m: usize, jacobian: &mut [f64]) {
        if let Some(h) = &self.dense {
            let n = q.len();
            return by_size!(n, dense_jacobian(&self.j0, h, q, m, jacobian));
        }
        jacobian.copy_from_slice(&self.j0);
        for (c, i, range) in &self.rows {
            let row: f64 = self.columns[range.clone()]
                .iter()
                .map(|(j, v)| v * q[*j])
                .sum();
            jacobian[i * m + c] += row;
        }
    }

    /// gamma_c = sum_i q'_i (H_c q')_i into `gamma`.
    fn bias(&self, qd: &[f64], gamma: &mut [f64]) {
        if let Some(h) = &self.dense {
            let n = qd.len();
            return by_size!(n, dense_bias(h, qd, gamma));
        }
        gamma.fill(0.0);
        for (c, i, range) in &self.rows {
            let row: f64 = self.columns[range.clone()]
                .iter()
                .map(|(j, v)| v * qd[*j])
                .sum();
            gamma[*c] += qd[*i] * row;
        }
    }

    /// sum_c lambda_c H_c into `hessian` (n x n, column-major).
    fn weighted(&self, lambda: &[f64], n: usize, hessian: &mut [f64]) {
        hessian.fill(0.0);
        for (c, i, range) in &self.rows {
            for (j, v) in &self.columns[range.clone()] {
                hessian[j * n + i] += lambda[*c] * v;
            }
        }
    }
}

/// `by_m!(m, kernel(args.., n))`: the kernel with m a constant up to 4.
macro_rules! by_m {
    ($m:expr, $kernel:ident($($arg:expr),*)) => {
        match $m {
            1 => $kernel($($arg,)* 1),
            2 => $kernel($($arg,)* 2),
            3 => $kernel($($arg,)* 3),
            4 => $kernel($($arg,)* 4),
            m => $kernel($($arg,)* m),
        }
    };
}

/// `Quadratic::jacobian` on the dense Hessians, compiled per n (and m).
#[inline(always)]
fn dense_jacobian(j0: &[f64], h: &[f64], q: &[f64], m: usize, jacobian: &mut [f64], n: usize) {
    by_m!(m, dense_jacobian_mn(j0, h, q, jacobian, n))
}

#[inline(always)]
fn dense_jacobian_mn(j0: &[f64], h: &[f64], q: &[f64], jacobian: &mut [f64], n: usize, m: usize) {
    let (j0, h, q, jacobian) = (
        &j0[..m * n],
        &h[..m * n * n],
        &q[..n],
        &mut jacobian[..m * n],
    );
    for c in 0..m {
        let hc = &h[c * n * n..(c + 1) * n * n];
        for i in 0..n {
            let mut row = 0.0;
            for (j, qj) in q.iter().enumerate() {
                row += hc[j * n + i] * qj;
            }
            jacobian[i * m + c] = j0[i * m + c] + row;
        }
    }
}

/// `Quadratic::bias` on the dense Hessians, compiled per n (and m).
#[inline(always)]
fn dense_bias(h: &[f64], qd: &[f64], gamma: &mut [f64], n: usize) {
    let m = gamma.len();
    by_m!(m, dense_bias_mn(h, qd, gamma, n))
}

#[inline(always)]
fn dense_bias_mn(h: &[f64], qd: &[f64], gamma: &mut [f64], n: usize, m: usize) {
    let (h, qd, gamma) = (&h[..m * n * n], &qd[..n], &mut gamma[..m]);
    for (c, g) in gamma.iter_mut().enumerate() {
        let hc = &h[c * n * n..(c + 1) * n * n];
        let mut sum = 0.0;
        for (i, qi) in qd.iter().enumerate() {
            let mut row = 0.0;
            for (j, qj) in qd.iter().enumerate() {
                row += hc[j * n + i] * qj;
            }
            sum += qi * row;
        }
        *g = sum;
    }
}

/// Dual numbers with real parts x, the coordinates start.. start + LANES
/// seeded with their unit directions (none for None).
fn seed_chunk(duals: &mut [G], x: &[f64], start: Option<usize>) {
    for (d, x) in duals.iter_mut().zip(x) {
        *d = Grad::new(*x, Lanes([0.0; LANES]));
    }
    if let Some(start) = start {
        for (k, d) in duals.iter_mut().skip(start).take(LANES).enumerate() {
            d.eps.0[k] = 1.0;
        }
    }
}

/// The columns start.. of `matrix` from the lanes of `out` (one entry per row).
fn columns_from_lanes(matrix: &mut DMatrix<f64>, start: usize, out: &[G]) {
    let (rows, columns) = matrix.shape();
    let data = matrix.as_mut_slice();
    for k in 0..LANES.min(columns - start) {
        for (r, o) in out.iter().enumerate().take(rows) {
            data[(start + k) * rows + r] = o.eps.0[k];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::crane::{Crane, CraneParameters};
    use crate::model::Real;

    /// The crane without its quadratic claim: every derivative by passes.
    struct ByPasses(Crane);

    impl Equations for ByPasses {
        fn sizes(&self) -> Sizes {
            self.0.sizes()
        }
        fn structure(&self) -> Structure {
            Structure {
                quadratic_constraints: false,
                ..self.0.structure()
            }
        }
        fn mass<T: Real>(&self, q: &[T], out: &mut [T]) {
            self.0.mass(q, out)
        }
        fn coupling<T: Real>(&self, q: &[T], qd: &[T], out: &mut [T]) {
            self.0.coupling(q, qd, out)
        }
        fn applied<T: Real>(&self, q: &[T], out: &mut [T]) {
            self.0.applied(q, out)
        }
        fn input<T: Real>(&self, q: &[T], out: &mut [T]) {
            self.0.input(q, out)
        }
        fn constraint<T: Real>(&self, q: &[T], out: &mut [T]) {
            self.0.constraint(q, out)
        }
    }

    #[test]
    fn quadratic_constraints_give_the_passes_derivatives() {
        let crane = Crane {
            p: CraneParameters {
                mc: 10.0,
                mp: 1.0,
                length: 1.0,
                g: 9.81,
            },
        };
        let mut quadratic = ModelData::new(&crane);
        let mut passes = ModelData::new(&ByPasses(crane));
        assert!(quadratic.quadratic.is_some() && passes.quadratic.is_none());
        for (q, qd) in [
            ([0.3, 0.9, -0.7], [1.5, -0.2, 0.4]),
            ([120.0, 120.4, -0.9], [10.0, 10.01, 0.3]),
        ] {
            let lambda = [0.7];
            for d in [&mut quadratic, &mut passes] {
                d.dynamics(&crane, &q, &qd);
                d.newton_derivatives(&crane, &q, &qd, &qd, &[0.0], &lambda);
            }
            let close = |a: &[f64], b: &[f64]| {
                a.iter()
                    .zip(b)
                    .all(|(x, y)| (x - y).abs() <= 1e-14 * (1.0 + y.abs()))
            };
            assert!(close(
                quadratic.constraint_jacobian.as_slice(),
                passes.constraint_jacobian.as_slice()
            ));
            assert!(
                close(
                    quadratic.constraint_bias.as_slice(),
                    passes.constraint_bias.as_slice()
                ),
                "{} {}",
                quadratic.constraint_bias,
                passes.constraint_bias
            );
            assert!(close(
                quadratic.constraint_force_q.as_slice(),
                passes.constraint_force_q.as_slice()
            ));
        }
    }
}
