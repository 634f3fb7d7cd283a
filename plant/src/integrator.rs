//! The plant's own path through a model's equations: index-1 constrained
//! dynamics, RK4 sub-steps with u held, and projection onto phi = 0 and
//! phi_q q' = 0. It uses the equations (M, C, Q, H, phi and their AD
//! derivatives), never the controllers' residuals:
//!
//! ```text
//! [ M      phi_q^T ] [ q''] = [ Q + H u - C ]
//! [ phi_q  0       ] [ mu ]   [ -gamma      ]
//! ```

use ctc_shared::by_size;
use ctc_shared::dense::{Lu, Svd};
use ctc_shared::{AnyModel, Equations, ModelData, Sizes};
use nalgebra::DMatrix;

use crate::schur::{ConstantKkt, MassSchur};
use crate::small::SmallPeriod;

/// Position projection stops below this |phi(q)|.
const POSITION_TOLERANCE: f64 = 1e-14;
const PROJECTION_ITERATIONS: usize = 8;

/// What the KKT workspace holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum KktState {
    Unfactored,
    /// LU factors of the assembled matrix.
    Factored,
    /// The assembled matrix is singular (redundant constraints): least squares.
    Singular,
}

/// How the KKT system is solved: by constant maps (constant M, affine phi),
/// by the Schur complement of a constant M, or assembled and factored
/// (a q-dependent M; and whenever the Schur complement is singular).
// Built once and matched at every stage: kept inline (no Box, no pointer chase).
#[allow(clippy::large_enum_variant)]
enum Solver {
    Constant(ConstantKkt),
    Schur(MassSchur),
    Assembled,
}

impl Solver {
    fn for_model(data: &ModelData, structure: ctc_shared::model::Structure) -> Self {
        if !structure.constant_mass {
            return Solver::Assembled;
        }
        let m = data.sizes.m;
        let Some(mut schur) = MassSchur::new(&data.mass, m) else {
            return Solver::Assembled;
        };
        if !structure.affine_constraints {
            return Solver::Schur(schur);
        }
        let n = data.sizes.n;
        if schur.prepare(&data.constraint_jacobian, data.jacobian_generation(), n) {
            Solver::Constant(ConstantKkt::new(&mut schur, &data.constraint_jacobian))
        } else {
            Solver::Assembled
        }
    }
}

/// Workspace of the integrator, allocated once.
pub struct Integrator {
    pub model: AnyModel,
    data: ModelData,
    kkt: DMatrix<f64>,
    rhs: Vec<f64>,
    rhs_copy: Vec<f64>,
    /// The constraint residual a projection removes (m).
    residual: Vec<f64>,
    lu: Lu,
    svd: Svd,
    /// M and phi_q do not depend on q: the KKT matrix is factored once.
    kkt_constant: bool,
    kkt_state: KktState,
    /// How the KKT system is solved.
    solver: Solver,
    /// M^-1 (Q + H u - C) for the u in `free_for`, when it depends on u
    /// alone (constant M, H, C and Q: the Schur path keeps it for the period).
    free: Vec<f64>,
    free_for: Vec<u64>,
    free_valid: bool,
    free_constant: bool,
    /// RK4 stages, n entries each: the position and velocity at the
    /// stage, then the four rates of q and the four rates of q'.
    stages: Vec<f64>,
}

impl Integrator {
    pub fn new(model: AnyModel) -> Self {
        let structure = model.structure();
        let Sizes { n, m, l } = model.sizes();
        let k = n + m;
        let data = ModelData::new(&model);
        let solver = Solver::for_model(&data, structure);
        let free_constant = matches!(solver, Solver::Schur(_))
            && data.constant_forces()
            && structure.constant_input;
        Integrator {
            data,
            model,
            kkt: DMatrix::zeros(k, k),
            rhs: vec![0.0; k],
            rhs_copy: vec![0.0; k],
            residual: vec![0.0; m],
            lu: Lu::new(k),
            svd: Svd::new(k, k),
            kkt_constant: structure.constant_mass && structure.affine_constraints,
            kkt_state: KktState::Unfactored,
            solver,
            free: vec![0.0; n],
            free_for: vec![0; l],
            free_valid: false,
            free_constant,
            stages: vec![0.0; 10 * n],
        }
    }

    pub fn sizes(&self) -> Sizes {
        self.data.sizes
    }

    /// The period compiled for this model's sizes, where it applies (a
    /// constant M solved by its Schur complement, quadratic constraints
    /// with dense Hessians, a constant input matrix: see `crate::small`).
    pub(crate) fn small_period(&self) -> Option<Box<dyn SmallPeriod>> {
        if !matches!(self.solver, Solver::Schur(_)) {
            return None;
        }
        crate::small::for_model(&self.model, &self.data)
    }

    /// Every equation is affine in (q, q', u): constant M and H, affine
    /// phi, C and Q. The RK4 sub-steps and projections are then affine maps.
    pub fn is_affine(&self) -> bool {
        let s = self.data.structure;
        s.constant_mass && s.constant_input && s.affine_constraints && s.linear_forces
    }

    /// Assembles and factors [M phi_q^T; phi_q 0] at the data's current M
    /// and phi_q, once for a model where both are constant.
    fn prepare_kkt(&mut self) {
        if self.kkt_constant && self.kkt_state != KktState::Unfactored {
            return;
        }
        let Sizes { n, m, .. } = self.data.sizes;
        self.kkt.fill(0.0);
        self.kkt.view_mut((0, 0), (n, n)).copy_from(&self.data.mass);
        for c in 0..m {
            for i in 0..n {
                let v = self.data.constraint_jacobian[(c, i)];
                self.kkt[(i, n + c)] = v;
                self.kkt[(n + c, i)] = v;
            }
        }
        self.kkt_state = if self.lu.factor(self.kkt.as_slice(), n + m) {
            KktState::Factored
        } else {
            KktState::Singular
        };
    }

    /// Solves the prepared KKT system for `rhs` in place (least squares when
    /// the constraints are redundant). False when nothing finite came out.
    fn solve_kkt(&mut self) -> bool {
        let k = self.rhs.len();
        match self.kkt_state {
            KktState::Factored => self.lu.solve(&mut self.rhs),
            KktState::Singular | KktState::Unfactored => {
                self.rhs_copy.copy_from_slice(&self.rhs);
                if self
                    .svd
                    .solve(
                        self.kkt.as_slice(),
                        k,
                        k,
                        &self.rhs_copy,
                        1e-12,
                        &mut self.rhs,
                    )
                    .is_none()
                {
                    return false;
                }
            }
        }
        self.rhs.iter().all(|v| v.is_finite())
    }

    /// The constrained acceleration at (q, q') under u into `out`.
    pub fn acceleration(&mut self, q: &[f64], qd: &[f64], u: &[f64], out: &mut [f64]) {
        by_size!(self.data.sizes.n, accelerate(self, q, qd, u, out))
    }

    /// The constrained acceleration by the assembled KKT system (after
    /// `acceleration_terms`), for a q-dependent M or a singular S.
    fn assembled_acceleration(&mut self, u: &[f64], out: &mut [f64]) {
        let Sizes { n, m, .. } = self.data.sizes;
        let d = &self.data;
        let (f, g) = self.rhs.split_at_mut(n);
        force_balance(d, u, f, n);
        for (gc, bias) in g[..m].iter_mut().zip(d.constraint_bias.as_slice()) {
            *gc = -bias;
        }
        self.prepare_kkt();
        if self.solve_kkt() {
            out.copy_from_slice(&self.rhs[..n]);
        } else {
            out.fill(f64::NAN);
        }
    }

    /// Mass-weighted projection of (q, q') onto phi = 0 and phi_q q' = 0.
    pub fn project(&mut self, q: &mut [f64], qd: &mut [f64]) {
        by_size!(self.data.sizes.n, project(self, q, qd))
    }

    /// The mass-weighted least correction x with phi_q x = -r into
    /// `rhs[..n]`, for r in `residual` (phi, or phi_q q' at velocity
    /// level), by the assembled KKT system. False when nothing finite came out.
    fn assembled_correction(&mut self) -> bool {
        let Sizes { n, m, .. } = self.data.sizes;
        self.prepare_kkt();
        self.rhs[..n].fill(0.0);
        for c in 0..m {
            self.rhs[n + c] = -self.residual[c];
        }
        self.solve_kkt()
    }

    /// max(|phi(q)|, |phi_q q'|).
    pub fn drift(&mut self, q: &[f64], qd: &[f64]) -> f64 {
        by_size!(self.data.sizes.n, drift(self, q, qd))
    }

    /// 1/2 q'^T M(q) q'.
    pub fn kinetic_energy(&mut self, q: &[f64], qd: &[f64]) -> f64 {
        let n = self.data.sizes.n;
        self.data.mass(&self.model, q);
        let mut e = 0.0;
        for i in 0..n {
            for j in 0..n {
                e += qd[i] * self.data.mass[(i, j)] * qd[j];
            }
        }
        0.5 * e
    }

    /// One RK4 step of length dt with u held, then projection.
    pub fn rk4_step(&mut self, q: &mut [f64], qd: &mut [f64], u: &[f64], dt: f64) {
        by_size!(self.data.sizes.n, rk4_step(self, q, qd, u, dt))
    }
}

// The kernels below take n as their last argument and are compiled for
// each n up to 8 (`by_size!`): the loops over coordinates unroll.

/// The constrained acceleration at (q, q') under u into `out`.
#[inline(always)]
fn accelerate(this: &mut Integrator, q: &[f64], qd: &[f64], u: &[f64], out: &mut [f64], n: usize) {
    let (q, qd, out) = (&q[..n], &qd[..n], &mut out[..n]);
    this.data.acceleration_terms_sized(&this.model, q, qd, n);
    let d = &this.data;
    match &mut this.solver {
        Solver::Constant(kkt) => {
            force_balance(d, u, &mut this.rhs[..n], n);
            kkt.acceleration(&this.rhs[..n], out);
        }
        Solver::Schur(schur) => {
            if !schur.prepare(&d.constraint_jacobian, d.jacobian_generation(), n) {
                this.assembled_acceleration(u, out);
                return;
            }
            // a = M^-1 f, kept for the period when f depends on u alone.
            let free = &mut this.free[..n];
            let same_u =
                this.free_valid && this.free_for.iter().zip(u).all(|(b, x)| *b == x.to_bits());
            if !same_u {
                force_balance(d, u, free, n);
                schur.apply_mass_inverse(free, n);
                if this.free_constant {
                    for (b, x) in this.free_for.iter_mut().zip(u) {
                        *b = x.to_bits();
                    }
                    this.free_valid = true;
                }
            }
            schur.solve_from_free(
                &d.constraint_jacobian,
                free,
                d.constraint_bias.as_slice(),
                out,
                n,
            );
        }
        Solver::Assembled => {
            this.assembled_acceleration(u, out);
            return;
        }
    }
    if !out.iter().all(|v| v.is_finite()) {
        out.fill(f64::NAN);
    }
}

/// The mass-weighted least correction x with phi_q x = -r into
/// `rhs[..n]`, for r in `residual`. False when nothing finite came out.
#[inline(always)]
fn correct(this: &mut Integrator, n: usize) -> bool {
    let x = &mut this.rhs[..n];
    match &mut this.solver {
        Solver::Constant(kkt) => {
            kkt.correction(&this.residual, x);
            x.iter().all(|v| v.is_finite())
        }
        Solver::Schur(schur) => {
            let d = &this.data;
            if schur.prepare(&d.constraint_jacobian, d.jacobian_generation(), n) {
                schur.correction(&this.residual, x, n);
                x.iter().all(|v| v.is_finite())
            } else {
                this.assembled_correction()
            }
        }
        Solver::Assembled => this.assembled_correction(),
    }
}

/// r = phi_q v into `residual`.
#[inline(always)]
fn constraint_rate(this: &mut Integrator, v: &[f64], n: usize) {
    let m = this.data.sizes.m;
    let jacobian = &this.data.constraint_jacobian.as_slice()[..m * n];
    if m == 1 {
        this.residual[0] = jacobian.iter().zip(&v[..n]).map(|(j, v)| j * v).sum();
        return;
    }
    for c in 0..m {
        this.residual[c] = (0..n).map(|i| jacobian[i * m + c] * v[i]).sum();
    }
}

/// Mass-weighted projection of (q, q') onto phi = 0 and phi_q q' = 0.
#[inline(always)]
fn project(this: &mut Integrator, q: &mut [f64], qd: &mut [f64], n: usize) {
    let (q, qd) = (&mut q[..n], &mut qd[..n]);
    if this.data.sizes.m == 0 {
        return;
    }
    for _ in 0..PROJECTION_ITERATIONS {
        // phi_q comes with phi: the correction needs it, and at the last q
        // the velocity projection, the drift and the next sub-step's first
        // stage do.
        this.data.constraint_and_jacobian_sized(&this.model, q, n);
        if ctc_shared::dense::amax(this.data.constraint.as_slice()) <= POSITION_TOLERANCE {
            break;
        }
        this.data.mass(&this.model, q);
        this.residual
            .copy_from_slice(this.data.constraint.as_slice());
        if !correct(this, n) {
            break;
        }
        for (qi, dq) in q.iter_mut().zip(&this.rhs[..n]) {
            *qi += dq;
        }
    }
    this.data.mass(&this.model, q);
    this.data.constraint_and_jacobian_sized(&this.model, q, n);
    constraint_rate(this, qd, n);
    if correct(this, n) {
        for (v, dv) in qd.iter_mut().zip(&this.rhs[..n]) {
            *v += dv;
        }
    }
}

/// max(|phi(q)|, |phi_q q'|).
#[inline(always)]
fn drift(this: &mut Integrator, q: &[f64], qd: &[f64], n: usize) -> f64 {
    this.data.constraint_and_jacobian_sized(&this.model, q, n);
    let mut worst = ctc_shared::dense::amax(this.data.constraint.as_slice());
    constraint_rate(this, qd, n);
    for row in &this.residual {
        // NaN-propagating (f64::max would hide a NaN residual).
        if row.is_nan() || row.abs() > worst {
            worst = row.abs();
        }
    }
    worst
}

/// One RK4 step of length dt with u held, then projection.
#[inline(always)]
fn rk4_step(this: &mut Integrator, q: &mut [f64], qd: &mut [f64], u: &[f64], dt: f64, n: usize) {
    let (q, qd) = (&mut q[..n], &mut qd[..n]);
    let weights = [0.0, 0.5, 0.5, 1.0];
    // Moved out for the stages and put back: no allocation.
    let mut buffer = std::mem::take(&mut this.stages);
    {
        let (state, rates) = buffer[..10 * n].split_at_mut(2 * n);
        let (stage_q, stage_qd) = state.split_at_mut(n);
        let (k_q, k_qd) = rates.split_at_mut(4 * n);
        for stage in 0..4 {
            // Stage state: x0 + w dt k_{stage-1} (k_{-1} = 0).
            let w = weights[stage] * dt;
            if stage == 0 {
                for (s, x) in stage_q.iter_mut().zip(q.iter()) {
                    *s = x + w * 0.0;
                }
                for (s, x) in stage_qd.iter_mut().zip(qd.iter()) {
                    *s = x + w * 0.0;
                }
            } else {
                let previous = (stage - 1) * n..stage * n;
                let (dq, dqd) = (&k_q[previous.clone()], &k_qd[previous]);
                for (((s, x), r), ((sd, xd), rd)) in stage_q
                    .iter_mut()
                    .zip(q.iter())
                    .zip(dq)
                    .zip(stage_qd.iter_mut().zip(qd.iter()).zip(dqd))
                {
                    *s = x + w * r;
                    *sd = xd + w * rd;
                }
            }
            k_q[stage * n..(stage + 1) * n].copy_from_slice(stage_qd);
            accelerate(
                this,
                stage_q,
                stage_qd,
                u,
                &mut k_qd[stage * n..(stage + 1) * n],
                n,
            );
        }
        combine(q, k_q, dt, n);
        combine(qd, k_qd, dt, n);
    }
    this.stages = buffer;
    project(this, q, qd, n);
}

/// x += dt/6 (k0 + 2 k1 + 2 k2 + k3) for the four rates k in a row.
#[inline(always)]
fn combine(x: &mut [f64], k: &[f64], dt: f64, n: usize) {
    let (k0, rest) = k[..4 * n].split_at(n);
    let (k1, rest) = rest.split_at(n);
    let (k2, k3) = rest.split_at(n);
    for ((((x, k0), k1), k2), k3) in x[..n].iter_mut().zip(k0).zip(k1).zip(k2).zip(k3) {
        *x += dt / 6.0 * (k0 + 2.0 * k1 + 2.0 * k2 + k3);
    }
}

/// f = Q + H u - C at the data's current terms.
#[inline(always)]
fn force_balance(d: &ModelData, u: &[f64], f: &mut [f64], n: usize) {
    let l = d.sizes.l;
    let f = &mut f[..n];
    for ((fi, a), c) in f
        .iter_mut()
        .zip(d.applied.as_slice())
        .zip(d.coupling.as_slice())
    {
        *fi = a - c;
    }
    for (column, uk) in d.input.as_slice().chunks_exact(n).zip(&u[..l]) {
        for (fi, h) in f.iter_mut().zip(column) {
            *fi += h * uk;
        }
    }
}
