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
            boxed(Small::<Crane, 3, 1, true>::new(*crane, data))
                .or_else(|| boxed(Small::<Crane, 3, 1, false>::new(*crane, data)))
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
        1 => boxed(Small::<AnyModel, N, 1, false>::new(model, data)),
        2 => boxed(Small::<AnyModel, N, 2, false>::new(model, data)),
        3 => boxed(Small::<AnyModel, N, 3, false>::new(model, data)),
        4 => boxed(Small::<AnyModel, N, 4, false>::new(model, data)),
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

/// `FIXED`: M is diagonal and C and Q are constant (known at construction:
/// the crane and the natural-coordinate machines under gravity alone).
struct Small<E, const N: usize, const M: usize, const FIXED: bool> {
    model: E,
    /// phi_q(0), row c in `j0[c]`.
    j0: [[f64; N]; M],
    /// The Hessians: d^2 phi_c / dq_i dq_j in `h[c][j][i]`.
    h: [[[f64; N]; N]; M],
    mass: MassInverse<N>,
    /// M's diagonal, when M is diagonal.
    diagonal: [f64; N],
    l: usize,
    /// H, column k in `input[k]`.
    input: [[f64; N]; MAX_L],
    /// Q and C, when they are constant (else evaluated at each stage).
    constant_forces: Option<([f64; N], [f64; N])>,
    /// The factors of S (m > 1): those of the last `Schur` formed.
    s_lu: Lu,
    /// phi_q (with B and S) and phi at the q (as bits) the last period ended at.
    end: Option<([u64; N], Schur<N, M>, [f64; M])>,
    /// M^-1 (Q + H u - C) for this period's u (constant forces).
    free: [f64; N],
}

/// phi_q, B = M^-1 phi_q^T and S = phi_q B at one q (row c of phi_q in
/// `jacobian[c]`, column c of B in `b[c]`, S column-major; for m > 1 the
/// factors of S are `Small::s_lu`'s while this is the last one formed).
#[derive(Clone, Copy)]
struct Schur<const N: usize, const M: usize> {
    jacobian: [[f64; N]; M],
    b: [[f64; N]; M],
    s: [[f64; M]; M],
}

fn diagonal(data: &ModelData) -> bool {
    let (mass, n) = (&data.mass, data.sizes.n);
    (0..n).all(|j| (0..n).all(|i| i == j || mass[(i, j)] == 0.0))
}

fn bits<const N: usize>(q: &[f64; N]) -> [u64; N] {
    let mut b = [0; N];
    for i in 0..N {
        b[i] = q[i].to_bits();
    }
    b
}

/// Every entry finite: their sum is (t - t is NaN for an infinite or NaN
/// t; a sum that overflows only sends the sub-step to the general path).
#[inline(always)]
fn finite<const N: usize>(x: &[f64; N], y: &[f64; N]) -> bool {
    let mut t = -0.0;
    for i in 0..N {
        t += x[i] + y[i];
    }
    t - t == 0.0
}

#[inline(always)]
fn axpy<const N: usize>(x: &[f64; N], w: f64, y: &[f64; N]) -> [f64; N] {
    let mut out = [0.0; N];
    for i in 0..N {
        out[i] = x[i] + w * y[i];
    }
    out
}

impl<E: Equations, const N: usize, const M: usize, const FIXED: bool> Small<E, N, M, FIXED> {
    fn new(model: E, data: &ModelData) -> Option<Self> {
        let (j0_flat, h_flat) = data.dense_quadratic()?;
        let (n, m, l) = (data.sizes.n, data.sizes.m, data.sizes.l);
        if n != N || m != M || l > MAX_L || (FIXED && !(diagonal(data) && data.constant_forces())) {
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
        let mut d = [0.0; N];
        let mass = if diagonal(data) {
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
            diagonal: d,
            l,
            input,
            constant_forces,
            s_lu: Lu::new(M),
            end: None,
            free: [0.0; N],
        })
    }

    /// x := M^-1 x.
    #[inline(always)]
    fn apply_mass(&self, x: &mut [f64; N]) {
        if FIXED {
            for i in 0..N {
                x[i] /= self.diagonal[i];
            }
        } else {
            self.mass.apply(x);
        }
    }

    /// phi_q(q) = phi_q(0) + H q (the sums of `ModelData`'s dense kernel).
    #[inline(always)]
    fn jacobian(&self, q: &[f64; N]) -> [[f64; N]; M] {
        let mut jacobian = [[0.0; N]; M];
        for c in 0..M {
            // Row i: (H_c q)_i summed over j in order, all rows at once.
            let hc = &self.h[c];
            let mut row = [-0.0; N];
            for j in 0..N {
                for i in 0..N {
                    row[i] += hc[j][i] * q[j];
                }
            }
            for i in 0..N {
                jacobian[c][i] = self.j0[c][i] + row[i];
            }
        }
        jacobian
    }

    /// gamma_c = sum_i q'_i (H_c q')_i.
    #[inline(always)]
    fn bias(&self, qd: &[f64; N]) -> [f64; M] {
        let mut gamma = [0.0; M];
        for c in 0..M {
            let hc = &self.h[c];
            let mut row = [-0.0; N];
            for j in 0..N {
                for i in 0..N {
                    row[i] += hc[j][i] * qd[j];
                }
            }
            let mut sum = -0.0;
            for i in 0..N {
                sum += qd[i] * row[i];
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

    /// B and S for phi_q (`MassSchur::prepare`); None when S is singular.
    #[inline(always)]
    fn schur(&mut self, jacobian: [[f64; N]; M]) -> Option<Schur<N, M>> {
        let mut b = jacobian;
        let mut s = [[0.0; M]; M];
        if M == 1 {
            self.apply_mass(&mut b[0]);
            let s0: f64 = jacobian[0].iter().zip(&b[0]).map(|(j, b)| j * b).sum();
            // Not zero, and finite (s - s is NaN otherwise).
            if !(s0 != 0.0 && s0 - s0 == 0.0) {
                return None;
            }
            s[0][0] = s0;
        } else {
            for column in b.iter_mut() {
                self.apply_mass(column);
            }
            for c2 in 0..M {
                for c1 in 0..M {
                    s[c2][c1] = (0..N).map(|i| jacobian[c1][i] * b[c2][i]).sum();
                }
            }
            if !self.s_lu.factor(s.as_flattened(), M) {
                return None;
            }
        }
        Some(Schur { jacobian, b, s })
    }

    /// x -= B S^-1 r (S the last one formed).
    #[inline(always)]
    fn subtract_b_s_inverse(&self, schur: &Schur<N, M>, x: &mut [f64; N], mut r: [f64; M]) {
        self.s_lu.solve(&mut r);
        for c in 0..M {
            for i in 0..N {
                x[i] -= schur.b[c][i] * r[c];
            }
        }
    }

    /// The KKT solution's first block for [M a; -gamma] (a = M^-1 f).
    #[inline(always)]
    fn solve_from_free(&self, schur: &Schur<N, M>, a: &[f64; N], gamma: &[f64; M]) -> [f64; N] {
        if M == 1 {
            let j = &schur.jacobian[0];
            let r: f64 = j.iter().zip(a).map(|(j, a)| j * a).sum::<f64>() + gamma[0];
            let mu = r / schur.s[0][0];
            let mut x = [0.0; N];
            for i in 0..N {
                x[i] = a[i] - schur.b[0][i] * mu;
            }
            return x;
        }
        let mut r = [0.0; M];
        for c in 0..M {
            r[c] = (0..N).map(|i| schur.jacobian[c][i] * a[i]).sum::<f64>() + gamma[c];
        }
        let mut x = *a;
        self.subtract_b_s_inverse(schur, &mut x, r);
        x
    }

    /// The mass-weighted least correction x with phi_q x = -r.
    #[inline(always)]
    fn correction(&self, schur: &Schur<N, M>, r: &[f64; M]) -> [f64; N] {
        let mut x = [0.0; N];
        if M == 1 {
            let mu = r[0] / schur.s[0][0];
            for i in 0..N {
                x[i] = 0.0 - schur.b[0][i] * mu;
            }
            return x;
        }
        self.subtract_b_s_inverse(schur, &mut x, *r);
        x
    }

    /// r = phi_q v.
    #[inline(always)]
    fn rate(schur: &Schur<N, M>, v: &[f64; N]) -> [f64; M] {
        let mut r = [0.0; M];
        if M == 1 {
            r[0] = schur.jacobian[0].iter().zip(v).map(|(j, v)| j * v).sum();
            return r;
        }
        for c in 0..M {
            r[c] = (0..N).map(|i| schur.jacobian[c][i] * v[i]).sum();
        }
        r
    }

    /// M^-1 (Q + H u - C) (`force_balance` and the mass inverse).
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
        self.apply_mass(&mut f);
        f
    }

    /// The constrained acceleration at a stage, phi_q's Schur complement given.
    #[inline(always)]
    fn accelerate(&self, schur: &Schur<N, M>, q: &[f64; N], qd: &[f64; N], u: &[f64]) -> [f64; N] {
        let gamma = self.bias(qd);
        let a = match &self.constant_forces {
            _ if FIXED => self.free,
            Some(_) => self.free,
            None => {
                let mut applied = [0.0; N];
                let mut coupling = [0.0; N];
                self.model.coupling(&q[..], &qd[..], &mut coupling[..]);
                self.model.applied(&q[..], &mut applied[..]);
                self.free_acceleration(&applied, &coupling, u)
            }
        };
        self.solve_from_free(schur, &a, &gamma)
    }

    /// The constrained acceleration at a stage at which phi_q is evaluated.
    #[inline(always)]
    fn accelerate_at(&mut self, q: &[f64; N], qd: &[f64; N], u: &[f64]) -> Option<[f64; N]> {
        let schur = self.schur(self.jacobian(q))?;
        Some(self.accelerate(&schur, q, qd, u))
    }

    /// One RK4 sub-step and projection (the general path's `rk4_step` and
    /// `project`, the same operations): the new (q, q'), with phi_q's Schur
    /// complement and phi there. None where the general path takes another
    /// solution: S singular, or anything not finite (which then reaches
    /// (q, q'): NaN and infinity propagate through every stage, and a
    /// non-finite correction of q leaves S non-finite).
    #[inline(always)]
    #[allow(clippy::type_complexity)]
    fn rk4_step(
        &mut self,
        start: Option<Schur<N, M>>,
        q0: &[f64; N],
        v0: &[f64; N],
        u: &[f64],
        dt: f64,
    ) -> Option<([f64; N], [f64; N], Schur<N, M>, [f64; M])> {
        let start = match start {
            Some(schur) => schur,
            None => self.schur(self.jacobian(q0))?,
        };
        // Stage states x0 + w dt k_{stage-1}, w = 0, 1/2, 1/2, 1.
        let a0 = self.accelerate(&start, q0, v0, u);
        let w = 0.5 * dt;
        let (q1, v1) = (axpy(q0, w, v0), axpy(v0, w, &a0));
        let a1 = self.accelerate_at(&q1, &v1, u)?;
        let (q2, v2) = (axpy(q0, w, &v1), axpy(v0, w, &a1));
        let a2 = self.accelerate_at(&q2, &v2, u)?;
        let w = 1.0 * dt;
        let (q3, v3) = (axpy(q0, w, &v2), axpy(v0, w, &a2));
        let a3 = self.accelerate_at(&q3, &v3, u)?;
        let (mut q, mut v) = (*q0, *v0);
        combine(&mut q, [v0, &v1, &v2, &v3], dt);
        combine(&mut v, [&a0, &a1, &a2, &a3], dt);
        // Projection onto phi = 0, then phi_q q' = 0.
        let mut at_q = None;
        for _ in 0..PROJECTION_ITERATIONS {
            let jacobian = self.jacobian(&q);
            let phi = self.constraint(&q);
            if amax(&phi) <= POSITION_TOLERANCE {
                at_q = Some((jacobian, phi));
                break;
            }
            let schur = self.schur(jacobian)?;
            let dq = self.correction(&schur, &phi);
            for i in 0..N {
                q[i] += dq[i];
            }
        }
        let (jacobian, phi) = at_q.unwrap_or_else(|| (self.jacobian(&q), self.constraint(&q)));
        let schur = self.schur(jacobian)?;
        let dv = self.correction(&schur, &Self::rate(&schur, &v));
        for i in 0..N {
            v[i] += dv[i];
        }
        finite(&q, &v).then_some((q, v, schur, phi))
    }
}

/// x += dt/6 (k0 + 2 k1 + 2 k2 + k3).
#[inline(always)]
fn combine<const N: usize>(x: &mut [f64; N], k: [&[f64; N]; 4], dt: f64) {
    for i in 0..N {
        x[i] += dt / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
    }
}

impl<E: Equations + Send, const N: usize, const M: usize, const FIXED: bool> SmallPeriod
    for Small<E, N, M, FIXED>
{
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
        // phi_q at the period's start, if the last period ended there.
        let mut end = match self.end.take() {
            Some((at, schur, phi)) if at == bits(q) => Some((schur, phi)),
            _ => None,
        };
        for _ in 0..substeps {
            match self.rk4_step(end.map(|(schur, _)| schur), q, qd, u, dt) {
                Some((q1, v1, schur, phi)) => {
                    (*q, *qd) = (q1, v1);
                    end = Some((schur, phi));
                }
                None => {
                    general.rk4_step(q, qd, u, dt);
                    end = None;
                }
            }
        }
        // max(|phi(q)|, |phi_q q'|), NaN-propagating (the general path's `drift`).
        let (jacobian, phi) = match &end {
            Some((schur, phi)) => (schur.jacobian, *phi),
            None => (self.jacobian(q), self.constraint(q)),
        };
        let mut worst = amax(&phi);
        let mut rate = [0.0; M];
        for c in 0..M {
            rate[c] = (0..N).map(|i| jacobian[c][i] * qd[i]).sum();
        }
        for row in rate {
            if row.is_nan() || row.abs() > worst {
                worst = row.abs();
            }
        }
        if let Some((schur, phi)) = end {
            self.end = Some((bits(q), schur, phi));
        }
        worst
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
