//! The plant period of a small model, compiled for its sizes: n <= 8
//! coordinates and m <= 4 quadratic constraints with a constant mass and
//! input matrix (the crane, and the natural-coordinate machines whose
//! actuators are forces on coordinates). The same RK4 sub-steps with u
//! held and the same projection as the general path
//! ([`crate::integrator`]), with the stage state in stack arrays of the
//! model's sizes (const generics over n and m, selected once at
//! construction), so that the loops unroll and no bounds are checked. The
//! vectors are padded to an even length P (zeros; M's diagonal with ones)
//! so that they go two entries per instruction.
//!
//! - phi_q(q) = phi_q(0) + H q from the constant Hessians, and gamma =
//!   q'^T H q' (exact for quadratic constraints, as in `ModelData`); at
//!   the stages q0 + w dt k, phi_q(q0) + w dt H k, with the H k of the
//!   previous stage's gamma (exact as well: phi_q is affine in q);
//! - phi(q) through the model's own equations, as the general path;
//! - the Schur complement of the constant M: B = M^-1 phi_q^T and
//!   S = phi_q B once per phi_q, a = M^-1 (Q + H u - C) once per period
//!   when C and Q are constant.
//!
//! The operations are the general path's, in its order, but for the
//! stages' phi_q: the results agree to rounding (a unit test: 1e-12
//! relative over 400 periods, the crane and machine files). A sub-step
//! that meets anything the general path treats specially (a singular S,
//! anything not finite) is left untouched and done by the general path
//! instead.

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
            boxed(Small::<Crane, 3, 1, 4, true>::new(*crane, data))
                .or_else(|| boxed(Small::<Crane, 3, 1, 4, false>::new(*crane, data)))
        }
        model => {
            let model = model.clone();
            match data.sizes.n {
                1 => for_m::<1, 2>(model, data),
                2 => for_m::<2, 2>(model, data),
                3 => for_m::<3, 4>(model, data),
                4 => for_m::<4, 4>(model, data),
                5 => for_m::<5, 6>(model, data),
                6 => for_m::<6, 6>(model, data),
                7 => for_m::<7, 8>(model, data),
                8 => for_m::<8, 8>(model, data),
                _ => None,
            }
        }
    }
}

/// N coordinates padded to P.
fn for_m<const N: usize, const P: usize>(
    model: AnyModel,
    data: &ModelData,
) -> Option<Box<dyn SmallPeriod>> {
    match data.sizes.m {
        1 => boxed(Small::<AnyModel, N, 1, P, false>::new(model, data)),
        2 => boxed(Small::<AnyModel, N, 2, P, false>::new(model, data)),
        3 => boxed(Small::<AnyModel, N, 3, P, false>::new(model, data)),
        4 => boxed(Small::<AnyModel, N, 4, P, false>::new(model, data)),
        _ => None,
    }
}

fn boxed<T: SmallPeriod + 'static>(small: Option<T>) -> Option<Box<dyn SmallPeriod>> {
    small.map(|s| Box::new(s) as Box<dyn SmallPeriod>)
}

/// A vector of N entries padded with zeros to P.
type Vector<const P: usize> = [f64; P];

/// `FIXED`: M is diagonal and C and Q are constant (known at construction:
/// the crane and the natural-coordinate machines under gravity alone).
struct Small<E, const N: usize, const M: usize, const P: usize, const FIXED: bool> {
    model: E,
    /// phi_q(0), row c in `j0[c]`.
    j0: [Vector<P>; M],
    /// The Hessians: d^2 phi_c / dq_i dq_j in `h[c][j][i]`.
    h: [[Vector<P>; N]; M],
    /// M's diagonal (padded with ones) when M is diagonal, else its factors.
    diagonal: Option<Vector<P>>,
    /// The diagonal again, for `FIXED` (M is diagonal).
    divisors: Vector<P>,
    mass_lu: Lu,
    l: usize,
    /// H, column k in `input[k]`.
    input: [Vector<P>; MAX_L],
    /// Q and C, when they are constant (else evaluated at each stage).
    constant_forces: Option<(Vector<P>, Vector<P>)>,
    /// The factors of S (m > 1): those of the last `Schur` formed.
    s_lu: Lu,
    /// phi_q (with B and S) and phi at the q (as bits) the last period ended at.
    end: Option<([u64; N], Schur<M, P>, [f64; M])>,
    /// M^-1 (Q + H u - C) for this period's u (constant forces).
    free: Vector<P>,
}

/// phi_q, B = M^-1 phi_q^T and S = phi_q B at one q (row c of phi_q in
/// `jacobian[c]`, column c of B in `b[c]`, S column-major; for m > 1 the
/// factors of S are `Small::s_lu`'s while this is the last one formed).
#[derive(Clone, Copy)]
struct Schur<const M: usize, const P: usize> {
    jacobian: [Vector<P>; M],
    b: [Vector<P>; M],
    s: [[f64; M]; M],
}

fn diagonal(data: &ModelData) -> bool {
    let (mass, n) = (&data.mass, data.sizes.n);
    (0..n).all(|j| (0..n).all(|i| i == j || mass[(i, j)] == 0.0))
}

fn bits<const N: usize, const P: usize>(q: &Vector<P>) -> [u64; N] {
    let mut b = [0; N];
    for i in 0..N {
        b[i] = q[i].to_bits();
    }
    b
}

fn padded<const P: usize>(x: &[f64]) -> Vector<P> {
    let mut v = [0.0; P];
    v[..x.len()].copy_from_slice(x);
    v
}

/// Every entry finite: their sum is (a sum that overflows only sends the
/// sub-step to the general path).
#[inline(always)]
fn finite<const P: usize>(x: &Vector<P>, y: &Vector<P>) -> bool {
    let mut t = -0.0;
    for i in 0..P {
        t += x[i] + y[i];
    }
    t.is_finite()
}

/// x + w y.
#[inline(always)]
fn axpy<const P: usize>(x: &Vector<P>, w: f64, y: &Vector<P>) -> Vector<P> {
    let mut out = [0.0; P];
    for i in 0..P {
        out[i] = x[i] + w * y[i];
    }
    out
}

/// sum_i x_i y_i in order (the padding adds zeros).
#[inline(always)]
fn dot<const P: usize>(x: &Vector<P>, y: &Vector<P>) -> f64 {
    let mut sum = -0.0;
    for i in 0..P {
        sum += x[i] * y[i];
    }
    sum
}

/// x += dt/6 (k0 + 2 k1 + 2 k2 + k3).
#[inline(always)]
fn combine<const P: usize>(x: &mut Vector<P>, k: [&Vector<P>; 4], dt: f64) {
    for i in 0..P {
        x[i] += dt / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
    }
}

impl<E: Equations, const N: usize, const M: usize, const P: usize, const FIXED: bool>
    Small<E, N, M, P, FIXED>
{
    fn new(model: E, data: &ModelData) -> Option<Self> {
        let (j0_flat, h_flat) = data.dense_quadratic()?;
        let (n, m, l) = (data.sizes.n, data.sizes.m, data.sizes.l);
        let fixed = diagonal(data) && data.constant_forces();
        if n != N || m != M || P < N || l > MAX_L || (FIXED && !fixed) {
            return None;
        }
        let mut j0 = [[0.0; P]; M];
        let mut h = [[[0.0; P]; N]; M];
        for c in 0..M {
            for i in 0..N {
                j0[c][i] = j0_flat[i * M + c];
                for j in 0..N {
                    h[c][j][i] = h_flat[c * N * N + j * N + i];
                }
            }
        }
        let mass = &data.mass;
        let mut mass_lu = Lu::new(N);
        let diagonal = if diagonal(data) {
            let mut d = [1.0; P];
            for i in 0..N {
                d[i] = mass[(i, i)];
            }
            if !d.iter().all(|v| *v != 0.0 && v.is_finite()) {
                return None;
            }
            Some(d)
        } else {
            if !mass_lu.factor(mass.as_slice(), N) {
                return None;
            }
            None
        };
        let mut input = [[0.0; P]; MAX_L];
        for (k, column) in data.input.as_slice().chunks_exact(N).enumerate() {
            input[k] = padded(column);
        }
        let constant_forces = data.constant_forces().then(|| {
            (
                padded(data.applied.as_slice()),
                padded(data.coupling.as_slice()),
            )
        });
        Some(Small {
            model,
            j0,
            h,
            divisors: diagonal.unwrap_or([1.0; P]),
            diagonal,
            mass_lu,
            l,
            input,
            constant_forces,
            s_lu: Lu::new(M),
            end: None,
            free: [0.0; P],
        })
    }

    /// x := M^-1 x (`MassSchur`: a diagonal M by its divisions).
    #[inline(always)]
    fn apply_mass(&self, x: &mut Vector<P>) {
        match &self.diagonal {
            Some(_) | None if FIXED => {
                for i in 0..P {
                    x[i] /= self.divisors[i];
                }
            }
            Some(d) => {
                for i in 0..P {
                    x[i] /= d[i];
                }
            }
            None => self.mass_lu.solve(&mut x[..N]),
        }
    }

    /// H_c x for each constraint (row i summed over j in order).
    #[inline(always)]
    fn hessian_times(&self, x: &Vector<P>) -> [Vector<P>; M] {
        let mut out = [[-0.0; P]; M];
        for c in 0..M {
            for j in 0..N {
                for i in 0..P {
                    out[c][i] += self.h[c][j][i] * x[j];
                }
            }
        }
        out
    }

    /// phi_q(q) = phi_q(0) + H q.
    #[inline(always)]
    fn jacobian(&self, q: &Vector<P>) -> [Vector<P>; M] {
        let hq = self.hessian_times(q);
        let mut jacobian = [[0.0; P]; M];
        for c in 0..M {
            for i in 0..P {
                jacobian[c][i] = self.j0[c][i] + hq[c][i];
            }
        }
        jacobian
    }

    /// phi(q) by the model's equations.
    #[inline(always)]
    fn constraint(&self, q: &Vector<P>) -> [f64; M] {
        let mut phi = [0.0; M];
        self.model.constraint(&q[..N], &mut phi[..]);
        phi
    }

    /// B and S for phi_q (`MassSchur::prepare`); None when S is singular.
    #[inline(always)]
    fn schur(&mut self, jacobian: [Vector<P>; M]) -> Option<Schur<M, P>> {
        let mut b = jacobian;
        let mut s = [[0.0; M]; M];
        for column in b.iter_mut() {
            self.apply_mass(column);
        }
        if M == 1 {
            let s0 = dot(&jacobian[0], &b[0]);
            // Not zero, and finite (the 1 x 1 LU's test).
            if !(s0 != 0.0 && s0.is_finite()) {
                return None;
            }
            s[0][0] = s0;
        } else {
            for c2 in 0..M {
                for c1 in 0..M {
                    s[c2][c1] = dot(&jacobian[c1], &b[c2]);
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
    fn subtract_b_s_inverse(&self, schur: &Schur<M, P>, x: &mut Vector<P>, mut r: [f64; M]) {
        if M == 1 {
            let mu = r[0] / schur.s[0][0];
            for i in 0..P {
                x[i] -= schur.b[0][i] * mu;
            }
            return;
        }
        self.s_lu.solve(&mut r);
        for c in 0..M {
            for i in 0..P {
                x[i] -= schur.b[c][i] * r[c];
            }
        }
    }

    /// r = phi_q v.
    #[inline(always)]
    fn rate(schur: &Schur<M, P>, v: &Vector<P>) -> [f64; M] {
        let mut r = [0.0; M];
        for c in 0..M {
            r[c] = dot(&schur.jacobian[c], v);
        }
        r
    }

    /// M^-1 (Q + H u - C) (`force_balance` and the mass inverse).
    #[inline(always)]
    fn free_acceleration(&self, applied: &Vector<P>, coupling: &Vector<P>, u: &[f64]) -> Vector<P> {
        let mut f = [0.0; P];
        for i in 0..P {
            f[i] = applied[i] - coupling[i];
        }
        for (column, uk) in self.input[..self.l].iter().zip(u) {
            for i in 0..P {
                f[i] += column[i] * uk;
            }
        }
        self.apply_mass(&mut f);
        f
    }

    /// The constrained acceleration at a stage (q', and q by `q` when the
    /// forces depend on it), phi_q's Schur complement given; and H q',
    /// from which the next stage's phi_q follows.
    #[inline(always)]
    fn accelerate(
        &self,
        schur: &Schur<M, P>,
        q: impl Fn() -> Vector<P>,
        qd: &Vector<P>,
        u: &[f64],
    ) -> (Vector<P>, [Vector<P>; M]) {
        let hqd = self.hessian_times(qd);
        let mut gamma = [0.0; M];
        for c in 0..M {
            gamma[c] = dot(qd, &hqd[c]);
        }
        let a = match &self.constant_forces {
            _ if FIXED => self.free,
            Some(_) => self.free,
            None => {
                let q = q();
                let mut applied = [0.0; P];
                let mut coupling = [0.0; P];
                self.model.coupling(&q[..N], &qd[..N], &mut coupling[..N]);
                self.model.applied(&q[..N], &mut applied[..N]);
                self.free_acceleration(&applied, &coupling, u)
            }
        };
        // The KKT solution's first block for [M a; -gamma]: a - B S^-1 (phi_q a + gamma).
        let mut r = [0.0; M];
        for c in 0..M {
            r[c] = dot(&schur.jacobian[c], &a) + gamma[c];
        }
        let mut x = a;
        self.subtract_b_s_inverse(schur, &mut x, r);
        (x, hqd)
    }

    /// The Schur complement at the stage q0 + w k of phi_q(q0) + w H k.
    #[inline(always)]
    fn stage_schur(
        &mut self,
        start: &Schur<M, P>,
        w: f64,
        hk: &[Vector<P>; M],
    ) -> Option<Schur<M, P>> {
        let mut jacobian = start.jacobian;
        for c in 0..M {
            for i in 0..P {
                jacobian[c][i] += w * hk[c][i];
            }
        }
        self.schur(jacobian)
    }

    /// One RK4 sub-step and projection (the general path's `rk4_step` and
    /// `project`): the new (q, q'), with phi_q's Schur complement and phi
    /// there. None where the general path takes another solution: S
    /// singular, or anything not finite (which then reaches (q, q'): NaN
    /// and infinity propagate through every stage, and a non-finite
    /// correction of q leaves S non-finite).
    #[inline(always)]
    #[allow(clippy::type_complexity)]
    fn rk4_step(
        &mut self,
        start: Option<Schur<M, P>>,
        q0: &Vector<P>,
        v0: &Vector<P>,
        u: &[f64],
        dt: f64,
    ) -> Option<(Vector<P>, Vector<P>, Schur<M, P>, [f64; M])> {
        let s0 = match start {
            Some(schur) => schur,
            None => self.schur(self.jacobian(q0))?,
        };
        // Stage states x0 + w dt k_{stage-1}, w = 0, 1/2, 1/2, 1.
        let (a0, h0) = self.accelerate(&s0, || *q0, v0, u);
        let w = 0.5 * dt;
        let v1 = axpy(v0, w, &a0);
        let s1 = self.stage_schur(&s0, w, &h0)?;
        let (a1, h1) = self.accelerate(&s1, || axpy(q0, w, v0), &v1, u);
        let v2 = axpy(v0, w, &a1);
        let s2 = self.stage_schur(&s0, w, &h1)?;
        let (a2, h2) = self.accelerate(&s2, || axpy(q0, w, &v1), &v2, u);
        let w = 1.0 * dt;
        let v3 = axpy(v0, w, &a2);
        let s3 = self.stage_schur(&s0, w, &h2)?;
        let (a3, _) = self.accelerate(&s3, || axpy(q0, w, &v2), &v3, u);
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
            // The mass-weighted least correction dq with phi_q dq = -phi.
            let mut dq = [0.0; P];
            self.subtract_b_s_inverse(&schur, &mut dq, phi);
            for i in 0..P {
                q[i] += dq[i];
            }
        }
        let (jacobian, phi) = at_q.unwrap_or_else(|| (self.jacobian(&q), self.constraint(&q)));
        let schur = self.schur(jacobian)?;
        let mut dv = [0.0; P];
        self.subtract_b_s_inverse(&schur, &mut dv, Self::rate(&schur, &v));
        for i in 0..P {
            v[i] += dv[i];
        }
        finite(&q, &v).then_some((q, v, schur, phi))
    }
}

impl<E: Equations + Send, const N: usize, const M: usize, const P: usize, const FIXED: bool>
    SmallPeriod for Small<E, N, M, P, FIXED>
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
        let (q, qd) = (&mut q[..N], &mut qd[..N]);
        let (mut x, mut v): (Vector<P>, Vector<P>) = (padded(q), padded(qd));
        if let Some((applied, coupling)) = &self.constant_forces {
            self.free = self.free_acceleration(applied, coupling, u);
        }
        // phi_q at the period's start, if the last period ended there.
        let mut end = match self.end.take() {
            Some((at, schur, phi)) if at == bits(&x) => Some((schur, phi)),
            _ => None,
        };
        for _ in 0..substeps {
            match self.rk4_step(end.map(|(schur, _)| schur), &x, &v, u, dt) {
                Some((x1, v1, schur, phi)) => {
                    (x, v) = (x1, v1);
                    end = Some((schur, phi));
                }
                None => {
                    q.copy_from_slice(&x[..N]);
                    qd.copy_from_slice(&v[..N]);
                    general.rk4_step(q, qd, u, dt);
                    (x, v) = (padded(q), padded(qd));
                    end = None;
                }
            }
        }
        q.copy_from_slice(&x[..N]);
        qd.copy_from_slice(&v[..N]);
        // max(|phi(q)|, |phi_q q'|), NaN-propagating (the general path's `drift`).
        let (jacobian, phi) = match &end {
            Some((schur, phi)) => (schur.jacobian, *phi),
            None => (self.jacobian(&x), self.constraint(&x)),
        };
        let mut worst = amax(&phi);
        for c in 0..M {
            let row = dot(&jacobian[c], &v);
            if row.is_nan() || row.abs() > worst {
                worst = row.abs();
            }
        }
        if let Some((schur, phi)) = end {
            self.end = Some((bits(&x), schur, phi));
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

    /// A period the compiled path cannot take (an input that is not
    /// finite) is handed to the general path: the two plants end in the
    /// same state, bit for bit where it is finite, and both report the
    /// drift as not finite rather than hiding it.
    #[test]
    fn a_period_it_cannot_take_goes_to_the_general_path() {
        let s = scenario("crane.toml");
        let mut fast = Simulator::new(&s);
        let mut general = Simulator::general(&s);
        for _ in 0..50 {
            fast.advance(&[1.5]);
            general.advance(&[1.5]);
        }
        fast.advance(&[f64::NAN]);
        general.advance(&[f64::NAN]);
        let ((q, qd), (gq, gqd)) = (fast.state(), general.state());
        for (a, b) in q.iter().chain(qd).zip(gq.iter().chain(gqd)) {
            assert_eq!(a.is_nan(), b.is_nan(), "{a} against {b}");
            if !a.is_nan() {
                assert_eq!(a.to_bits(), b.to_bits(), "{a} against {b}");
            }
        }
        assert!(
            q.iter().chain(qd).any(|x| x.is_nan()),
            "NaN input left no trace: {q:?}"
        );
        assert!(!fast.constraint_drift().is_finite());
        assert!(!general.constraint_drift().is_finite());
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
