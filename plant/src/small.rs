//! The plant period of a small model, compiled for its sizes: n <= 8
//! coordinates and m <= 4 quadratic constraints with a constant mass and
//! input matrix (the crane, and natural-coordinate machines whose forces
//! are gravity, springs and dampers). The same RK4 sub-steps with u held
//! and the same projection as the general path ([`crate::integrator`]),
//! operation for operation, with the stage state in stack arrays of the
//! model's sizes (const generics over n and m, selected once at
//! construction), so that the loops unroll and no bounds are checked:
//!
//! - phi_q(q) = phi_q(0) + H q and gamma = q'^T H q' from the constant
//!   Hessians (exact for quadratic constraints, as in `ModelData`);
//! - phi(q) through the model's own equations, as the general path;
//! - the Schur complement of the constant M: B = M^-1 phi_q^T and
//!   S = phi_q B once per phi_q, a = M^-1 (Q + H u - C) once per period
//!   when C and Q are constant.
//!
//! A sub-step that meets anything the general path treats specially (a
//! singular S, a non-finite acceleration or correction) is left untouched
//! and done by the general path instead, so the results are the general
//! path's in every case.

use ctc_shared::capacity::MAX_L;
use ctc_shared::dense::{amax, Lu};
use ctc_shared::model::crane::Crane;
use ctc_shared::{AnyModel, Equations, ModelData};

use crate::integrator::Integrator;

/// Position projection stops below this |phi(q)| (as the general path).
const POSITION_TOLERANCE: f64 = 1e-14;
const PROJECTION_ITERATIONS: usize = 8;

/// A plant period compiled for one model's sizes.
pub(crate) trait SmallPeriod: Send {
    /// `substeps` RK4 sub-steps of length dt from (q, q') under u (a
    /// sub-step it cannot take is taken by `general`); the drift
    /// max(|phi|, |phi_q q'|) after them.
    fn period(
        &mut self,
        general: &mut Integrator,
        q: &mut [f64],
        qd: &mut [f64],
        u: &[f64],
        dt: f64,
        substeps: u32,
    ) -> f64;
}

/// The fast path for `model`, when its structure allows one.
pub(crate) fn for_model(model: &AnyModel, data: &ModelData) -> Option<Box<dyn SmallPeriod>> {
    let s = data.structure;
    let eligible = s.constant_mass
        && s.constant_input
        && s.quadratic_constraints
        && !s.affine_constraints
        && data.dense_quadratic().is_some();
    if !eligible {
        return None;
    }
    match model {
        AnyModel::Crane(crane) if (data.sizes.n, data.sizes.m) == (3, 1) => {
            boxed(Small::<Crane, 3, 1>::new(*crane, data))
        }
        model => {
            let model = model.clone();
            match data.sizes.n {
                1 => for_m::<1>(model, data),
                2 => for_m::<2>(model, data),
                3 => for_m::<3>(model, data),
                4 => for_m::<4>(model, data),
                5 => for_m::<5>(model, data),
                6 => for_m::<6>(model, data),
                7 => for_m::<7>(model, data),
                8 => for_m::<8>(model, data),
                _ => None,
            }
        }
    }
}

fn for_m<const N: usize>(model: AnyModel, data: &ModelData) -> Option<Box<dyn SmallPeriod>> {
    match data.sizes.m {
        1 => boxed(Small::<AnyModel, N, 1>::new(model, data)),
        2 => boxed(Small::<AnyModel, N, 2>::new(model, data)),
        3 => boxed(Small::<AnyModel, N, 3>::new(model, data)),
        4 => boxed(Small::<AnyModel, N, 4>::new(model, data)),
        _ => None,
    }
}

fn boxed<T: SmallPeriod + 'static>(small: Option<T>) -> Option<Box<dyn SmallPeriod>> {
    small.map(|s| Box::new(s) as Box<dyn SmallPeriod>)
}

/// How M^-1 is applied (as `MassSchur`: a diagonal M by its divisions).
enum MassInverse<const N: usize> {
    Diagonal([f64; N]),
    Factored(Lu),
}

impl<const N: usize> MassInverse<N> {
    #[inline(always)]
    fn apply(&self, x: &mut [f64; N]) {
        match self {
            MassInverse::Diagonal(d) => {
                for i in 0..N {
                    x[i] /= d[i];
                }
            }
            MassInverse::Factored(lu) => lu.solve(x),
        }
    }
}

struct Small<E, const N: usize, const M: usize> {
    model: E,
    /// phi_q(0), row c in `j0[c]`.
    j0: [[f64; N]; M],
    /// The Hessians: d^2 phi_c / dq_i dq_j in `h[c][j][i]`.
    h: [[[f64; N]; N]; M],
    mass: MassInverse<N>,
    l: usize,
    /// H, column k in `input[k]`.
    input: [[f64; N]; MAX_L],
    /// Q and C, when they are constant (else evaluated at each stage).
    constant_forces: Option<([f64; N], [f64; N])>,
    /// phi_q at the last q it was evaluated at.
    jacobian: [[f64; N]; M],
    /// B = M^-1 phi_q^T (column c in `b[c]`) and S = phi_q B (m x m,
    /// column-major) for `jacobian`, when `prepared`; whether S is regular.
    b: [[f64; N]; M],
    s: [[f64; M]; M],
    s_lu: Lu,
    prepared: bool,
    regular: bool,
    /// phi at the q of `at`.
    phi: [f64; M],
    /// The q (as bits) that `jacobian` and `phi` belong to, if any.
    at: Option<[u64; N]>,
    /// M^-1 (Q + H u - C) for this period's u (constant forces).
    free: [f64; N],
}

fn bits<const N: usize>(q: &[f64; N]) -> [u64; N] {
    let mut b = [0; N];
    for i in 0..N {
        b[i] = q[i].to_bits();
    }
    b
}

fn finite<const N: usize>(x: &[f64; N]) -> bool {
    x.iter().all(|v| v.is_finite())
}

impl<E: Equations, const N: usize, const M: usize> Small<E, N, M> {
    fn new(model: E, data: &ModelData) -> Option<Self> {
        let (j0_flat, h_flat) = data.dense_quadratic()?;
        let (n, m, l) = (data.sizes.n, data.sizes.m, data.sizes.l);
        if n != N || m != M || l > MAX_L {
            return None;
        }
        let mut j0 = [[0.0; N]; M];
        let mut h = [[[0.0; N]; N]; M];
        for c in 0..M {
            for i in 0..N {
                j0[c][i] = j0_flat[i * M + c];
                for j in 0..N {
                    h[c][j][i] = h_flat[c * N * N + j * N + i];
                }
            }
        }
        let mass = &data.mass;
        let diagonal = (0..N).all(|j| (0..N).all(|i| i == j || mass[(i, j)] == 0.0));
        let mass = if diagonal {
            let mut d = [0.0; N];
            for i in 0..N {
                d[i] = mass[(i, i)];
            }
            if !d.iter().all(|v| *v != 0.0 && v.is_finite()) {
                return None;
            }
            MassInverse::Diagonal(d)
        } else {
            let mut lu = Lu::new(N);
            if !lu.factor(mass.as_slice(), N) {
                return None;
            }
            MassInverse::Factored(lu)
        };
        let mut input = [[0.0; N]; MAX_L];
        for (k, column) in data.input.as_slice().chunks_exact(N).enumerate() {
            input[k].copy_from_slice(column);
        }
        let constant_forces = data.constant_forces().then(|| {
            let mut applied = [0.0; N];
            let mut coupling = [0.0; N];
            applied.copy_from_slice(data.applied.as_slice());
            coupling.copy_from_slice(data.coupling.as_slice());
            (applied, coupling)
        });
        Some(Small {
            model,
            j0,
            h,
            mass,
            l,
            input,
            constant_forces,
            jacobian: [[0.0; N]; M],
            b: [[0.0; N]; M],
            s: [[0.0; M]; M],
            s_lu: Lu::new(M),
            prepared: false,
            regular: false,
            phi: [0.0; M],
            at: None,
            free: [0.0; N],
        })
    }

    /// phi_q(q) = phi_q(0) + H q (the sums of `ModelData`'s dense kernel).
    #[inline(always)]
    fn evaluate_jacobian(&mut self, q: &[f64; N]) {
        for c in 0..M {
            let hc = &self.h[c];
            for i in 0..N {
                let mut row = 0.0;
                for j in 0..N {
                    row += hc[j][i] * q[j];
                }
                self.jacobian[c][i] = self.j0[c][i] + row;
            }
        }
        self.prepared = false;
    }

    /// gamma_c = sum_i q'_i (H_c q')_i.
    #[inline(always)]
    fn bias(&self, qd: &[f64; N]) -> [f64; M] {
        let mut gamma = [0.0; M];
        for c in 0..M {
            let hc = &self.h[c];
            let mut sum = 0.0;
            for i in 0..N {
                let mut row = 0.0;
                for j in 0..N {
                    row += hc[j][i] * qd[j];
                }
                sum += qd[i] * row;
            }
            gamma[c] = sum;
        }
        gamma
    }

    /// phi(q) by the model's equations.
    #[inline(always)]
    fn constraint(&self, q: &[f64; N]) -> [f64; M] {
        let mut phi = [0.0; M];
        self.model.constraint(&q[..], &mut phi[..]);
        phi
    }

    /// B and S for `jacobian` (once per phi_q); false when S is singular.
    #[inline(always)]
    fn prepare(&mut self) -> bool {
        if self.prepared {
            return self.regular;
        }
        let regular = if M == 1 {
            let j = &self.jacobian[0];
            let mut b = *j;
            self.mass.apply(&mut b);
            let s: f64 = j.iter().zip(&b).map(|(j, b)| j * b).sum();
            self.b[0] = b;
            self.s[0][0] = s;
            s != 0.0 && s.is_finite()
        } else {
            for c in 0..M {
                let mut column = self.jacobian[c];
                self.mass.apply(&mut column);
                self.b[c] = column;
            }
            for c2 in 0..M {
                for c1 in 0..M {
                    self.s[c2][c1] = (0..N).map(|i| self.jacobian[c1][i] * self.b[c2][i]).sum();
                }
            }
            self.s_lu.factor(self.s.as_flattened(), M)
        };
        self.prepared = true;
        self.regular = regular;
        regular
    }

    /// x -= B S^-1 r (after a successful `prepare`).
    #[inline(always)]
    fn subtract_b_s_inverse(&self, x: &mut [f64; N], mut r: [f64; M]) {
        self.s_lu.solve(&mut r);
        for c in 0..M {
            for i in 0..N {
                x[i] -= self.b[c][i] * r[c];
            }
        }
    }

    /// The KKT solution's first block for [M a; -gamma] (a = M^-1 f).
    #[inline(always)]
    fn solve_from_free(&self, a: &[f64; N], gamma: &[f64; M]) -> [f64; N] {
        let mut x = [0.0; N];
        if M == 1 {
            let j = &self.jacobian[0];
            let r: f64 = j.iter().zip(a).map(|(j, a)| j * a).sum::<f64>() + gamma[0];
            let mu = r / self.s[0][0];
            for i in 0..N {
                x[i] = a[i] - self.b[0][i] * mu;
            }
            return x;
        }
        let mut r = [0.0; M];
        for c in 0..M {
            r[c] = (0..N).map(|i| self.jacobian[c][i] * a[i]).sum::<f64>() + gamma[c];
        }
        x = *a;
        self.subtract_b_s_inverse(&mut x, r);
        x
    }

    /// The mass-weighted least correction x with phi_q x = -r.
    #[inline(always)]
    fn correction(&self, r: &[f64; M]) -> [f64; N] {
        let mut x = [0.0; N];
        if M == 1 {
            let mu = r[0] / self.s[0][0];
            for i in 0..N {
                x[i] = 0.0 - self.b[0][i] * mu;
            }
            return x;
        }
        self.subtract_b_s_inverse(&mut x, *r);
        x
    }

    /// r = phi_q v.
    #[inline(always)]
    fn rate(&self, v: &[f64; N]) -> [f64; M] {
        let mut r = [0.0; M];
        if M == 1 {
            r[0] = self.jacobian[0].iter().zip(v).map(|(j, v)| j * v).sum();
            return r;
        }
        for c in 0..M {
            r[c] = (0..N).map(|i| self.jacobian[c][i] * v[i]).sum();
        }
        r
    }

    /// M^-1 (Q + H u - C) at (q, q') (`force_balance` and the mass inverse).
    #[inline(always)]
    fn free_acceleration(&self, applied: &[f64; N], coupling: &[f64; N], u: &[f64]) -> [f64; N] {
        let mut f = [0.0; N];
        for i in 0..N {
            f[i] = applied[i] - coupling[i];
        }
        for (column, uk) in self.input[..self.l].iter().zip(u) {
            for i in 0..N {
                f[i] += column[i] * uk;
            }
        }
        self.mass.apply(&mut f);
        f
    }

    /// The constrained acceleration at a stage; None where the general
    /// path would not take the Schur solution (S singular) or would give
    /// NaN (a non-finite acceleration).
    #[inline(always)]
    fn accelerate(
        &mut self,
        q: &[f64; N],
        qd: &[f64; N],
        u: &[f64],
        known: bool,
    ) -> Option<[f64; N]> {
        if !known {
            self.evaluate_jacobian(q);
        }
        let gamma = self.bias(qd);
        if !self.prepare() {
            return None;
        }
        let a = match &self.constant_forces {
            Some(_) => self.free,
            None => {
                let mut applied = [0.0; N];
                let mut coupling = [0.0; N];
                self.model.coupling(&q[..], &qd[..], &mut coupling[..]);
                self.model.applied(&q[..], &mut applied[..]);
                self.free_acceleration(&applied, &coupling, u)
            }
        };
        let out = self.solve_from_free(&a, &gamma);
        finite(&out).then_some(out)
    }

    /// One RK4 sub-step and projection (the general path's `rk4_step`
    /// and `project`); false, with (q, q') untouched, where the general
    /// path must take it.
    #[inline(always)]
    fn rk4_step(&mut self, q: &mut [f64; N], qd: &mut [f64; N], u: &[f64], dt: f64) -> bool {
        let weights = [0.0, 0.5, 0.5, 1.0];
        let mut k_q = [[0.0; N]; 4];
        let mut k_qd = [[0.0; N]; 4];
        let known = self.at == Some(bits(q));
        for stage in 0..4 {
            // Stage state: x0 + w dt k_{stage-1}.
            let (mut stage_q, mut stage_qd) = (*q, *qd);
            if stage > 0 {
                let w = weights[stage] * dt;
                for i in 0..N {
                    stage_q[i] = q[i] + w * k_q[stage - 1][i];
                    stage_qd[i] = qd[i] + w * k_qd[stage - 1][i];
                }
            }
            k_q[stage] = stage_qd;
            match self.accelerate(&stage_q, &stage_qd, u, stage == 0 && known) {
                Some(a) => k_qd[stage] = a,
                None => {
                    self.at = None;
                    return false;
                }
            }
        }
        self.at = None;
        let (mut x, mut v) = (*q, *qd);
        combine(&mut x, &k_q, dt);
        combine(&mut v, &k_qd, dt);
        if !self.project(&mut x, &mut v) {
            return false;
        }
        (*q, *qd) = (x, v);
        true
    }

    /// Mass-weighted projection onto phi = 0 and phi_q q' = 0; false where
    /// the general path takes another solution (S singular, a non-finite
    /// position correction).
    #[inline(always)]
    fn project(&mut self, q: &mut [f64; N], qd: &mut [f64; N]) -> bool {
        let mut current = false;
        for _ in 0..PROJECTION_ITERATIONS {
            self.evaluate_jacobian(q);
            self.phi = self.constraint(q);
            current = true;
            if amax(&self.phi) <= POSITION_TOLERANCE {
                break;
            }
            if !self.prepare() {
                return false;
            }
            let x = self.correction(&self.phi);
            if !finite(&x) {
                return false;
            }
            for i in 0..N {
                q[i] += x[i];
            }
            current = false;
        }
        if !current {
            self.evaluate_jacobian(q);
            self.phi = self.constraint(q);
        }
        let r = self.rate(qd);
        if !self.prepare() {
            return false;
        }
        let x = self.correction(&r);
        if finite(&x) {
            for i in 0..N {
                qd[i] += x[i];
            }
        }
        self.at = Some(bits(q));
        true
    }

    /// max(|phi(q)|, |phi_q q'|), NaN-propagating (the general path's `drift`).
    #[inline(always)]
    fn drift(&mut self, q: &[f64; N], qd: &[f64; N]) -> f64 {
        if self.at != Some(bits(q)) {
            self.evaluate_jacobian(q);
            self.phi = self.constraint(q);
            self.at = Some(bits(q));
        }
        let mut worst = amax(&self.phi);
        for row in self.rate(qd) {
            if row.is_nan() || row.abs() > worst {
                worst = row.abs();
            }
        }
        worst
    }
}

/// x += dt/6 (k0 + 2 k1 + 2 k2 + k3).
#[inline(always)]
fn combine<const N: usize>(x: &mut [f64; N], k: &[[f64; N]; 4], dt: f64) {
    for i in 0..N {
        x[i] += dt / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
    }
}

impl<E: Equations + Send, const N: usize, const M: usize> SmallPeriod for Small<E, N, M> {
    fn period(
        &mut self,
        general: &mut Integrator,
        q: &mut [f64],
        qd: &mut [f64],
        u: &[f64],
        dt: f64,
        substeps: u32,
    ) -> f64 {
        let (Ok(q), Ok(qd)) = (
            <&mut [f64; N]>::try_from(&mut q[..N]),
            <&mut [f64; N]>::try_from(&mut qd[..N]),
        ) else {
            unreachable!("the plant's state has n entries");
        };
        if let Some((applied, coupling)) = &self.constant_forces {
            self.free = self.free_acceleration(applied, coupling, u);
        }
        for _ in 0..substeps {
            if !self.rk4_step(q, qd, u, dt) {
                general.rk4_step(q, qd, u, dt);
            }
        }
        self.drift(q, qd)
    }
}

#[cfg(test)]
mod tests {
    use ctc_shared::scenario::Scenario;

    use crate::Simulator;

    fn scenario(name: &str) -> Scenario {
        let path = format!("{}/../scenarios/{name}", env!("CARGO_MANIFEST_DIR"));
        Scenario::load(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    /// The compiled period and the general path from the same state under
    /// the same varying input: the same states to rounding, period by period.
    fn agree(name: &str, periods: usize) -> f64 {
        let s = scenario(name);
        let mut fast = Simulator::new(&s);
        let mut general = Simulator::general(&s);
        assert!(fast.has_small_path(), "{name}: no compiled period");
        assert!(!general.has_small_path());
        let l = s.sizes().l;
        let mut worst: f64 = 0.0;
        for k in 0..periods {
            let t = k as f64 * s.h;
            let u: Vec<f64> = (0..l)
                .map(|i| 3.0 * (2.0 * t + i as f64).sin() + 0.5 * (9.0 * t).cos())
                .collect();
            fast.advance(&u);
            general.advance(&u);
            let ((q, qd), (gq, gqd)) = (fast.state(), general.state());
            for (a, b) in q.iter().chain(qd).zip(gq.iter().chain(gqd)) {
                let error = (a - b).abs() / b.abs().max(1.0);
                assert!(error <= 1e-12, "{name}, period {k}: {a} against {b}");
                worst = worst.max(error);
            }
            let (d, gd) = (fast.constraint_drift(), general.constraint_drift());
            assert!(
                (d - gd).abs() <= 1e-12 * gd.max(1e-12),
                "{name}: drift {d} against {gd}"
            );
        }
        worst
    }

    #[test]
    fn compiled_period_agrees_with_the_general_path() {
        for name in [
            "crane.toml",
            "crane-file.toml",
            "machines/double-pendulum-crane.toml",
        ] {
            let worst = agree(name, 400);
            eprintln!("{name}: largest relative difference {worst:e}");
        }
    }
}
