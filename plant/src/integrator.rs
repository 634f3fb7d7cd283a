//! The plant's own path through a model's equations: index-1 constrained
//! dynamics, RK4 sub-steps with u held, and projection onto phi = 0 and
//! phi_q q' = 0. It uses the equations (M, C, Q, H, phi and their AD
//! derivatives), never the controllers' residuals:
//!
//! ```text
//! [ M      phi_q^T ] [ q''] = [ Q + H u - C ]
//! [ phi_q  0       ] [ mu ]   [ -gamma      ]
//! ```

use ctc_shared::dense::{Lu, Svd};
use ctc_shared::{AnyModel, Equations, ModelData, Sizes};
use nalgebra::DMatrix;

use crate::schur::{ConstantKkt, MassSchur};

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
        let Some(mut schur) = MassSchur::new(&data.mass, m, structure.affine_constraints) else {
            return Solver::Assembled;
        };
        if !structure.affine_constraints {
            return Solver::Schur(schur);
        }
        if schur.prepare(&data.constraint_jacobian) {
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
    /// RK4 stages: positions and velocities at the stage, and their rates.
    stage_q: Vec<f64>,
    stage_qd: Vec<f64>,
    k_q: [Vec<f64>; 4],
    k_qd: [Vec<f64>; 4],
}

impl Integrator {
    pub fn new(model: AnyModel) -> Self {
        let structure = model.structure();
        let Sizes { n, m, .. } = model.sizes();
        let k = n + m;
        let data = ModelData::new(&model);
        let solver = Solver::for_model(&data, structure);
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
            stage_q: vec![0.0; n],
            stage_qd: vec![0.0; n],
            k_q: std::array::from_fn(|_| vec![0.0; n]),
            k_qd: std::array::from_fn(|_| vec![0.0; n]),
        }
    }

    pub fn sizes(&self) -> Sizes {
        self.data.sizes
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
        let Sizes { n, m, l } = self.data.sizes;
        self.data.acceleration_terms(&self.model, q, qd);
        let d = &self.data;
        let (f, g) = self.rhs.split_at_mut(n);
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
        for (gc, bias) in g[..m].iter_mut().zip(d.constraint_bias.as_slice()) {
            *gc = -bias;
        }
        let solved = match &mut self.solver {
            Solver::Constant(kkt) => {
                kkt.acceleration(&self.rhs[..n], out);
                true
            }
            Solver::Schur(schur) => {
                let regular = schur.prepare(&d.constraint_jacobian);
                if regular {
                    let (x, g) = self.rhs.split_at_mut(n);
                    schur.solve(&d.constraint_jacobian, x, g);
                    out.copy_from_slice(x);
                }
                regular
            }
            Solver::Assembled => false,
        };
        if solved {
            if !out.iter().all(|v| v.is_finite()) {
                out.fill(f64::NAN);
            }
            return;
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
        let Sizes { n, m, .. } = self.data.sizes;
        if m == 0 {
            return;
        }
        for _ in 0..PROJECTION_ITERATIONS {
            self.data.constraint(&self.model, q);
            if ctc_shared::dense::amax(self.data.constraint.as_slice()) <= POSITION_TOLERANCE {
                break;
            }
            self.data.mass(&self.model, q);
            self.data.constraint_jacobian(&self.model, q);
            self.residual
                .copy_from_slice(self.data.constraint.as_slice());
            if !self.solve_correction() {
                break;
            }
            for (qi, dq) in q.iter_mut().zip(&self.rhs[..n]) {
                *qi += dq;
            }
        }
        self.data.mass(&self.model, q);
        self.data.constraint_jacobian(&self.model, q);
        for c in 0..m {
            self.residual[c] = (0..n)
                .map(|i| self.data.constraint_jacobian[(c, i)] * qd[i])
                .sum();
        }
        if self.solve_correction() {
            for (v, dv) in qd.iter_mut().zip(&self.rhs[..n]) {
                *v += dv;
            }
        }
    }

    /// The mass-weighted least correction x with phi_q x = -r into
    /// `rhs[..n]`, for r in `residual` (phi, or phi_q q' at velocity
    /// level). False when nothing finite came out.
    fn solve_correction(&mut self) -> bool {
        let Sizes { n, m, .. } = self.data.sizes;
        let x = &mut self.rhs[..n];
        match &mut self.solver {
            Solver::Constant(kkt) => {
                kkt.correction(&self.residual, x);
                return x.iter().all(|v| v.is_finite());
            }
            Solver::Schur(schur) => {
                if schur.prepare(&self.data.constraint_jacobian) {
                    schur.correction(&self.residual, x);
                    return x.iter().all(|v| v.is_finite());
                }
            }
            Solver::Assembled => {}
        }
        self.prepare_kkt();
        self.rhs[..n].fill(0.0);
        for c in 0..m {
            self.rhs[n + c] = -self.residual[c];
        }
        self.solve_kkt()
    }

    /// max(|phi(q)|, |phi_q q'|).
    pub fn drift(&mut self, q: &[f64], qd: &[f64]) -> f64 {
        let Sizes { n, m, .. } = self.data.sizes;
        self.data.constraint(&self.model, q);
        self.data.constraint_jacobian(&self.model, q);
        let mut worst = ctc_shared::dense::amax(self.data.constraint.as_slice());
        for c in 0..m {
            let row: f64 = (0..n)
                .map(|i| self.data.constraint_jacobian[(c, i)] * qd[i])
                .sum();
            // NaN-propagating (f64::max would hide a NaN residual).
            if row.is_nan() || row.abs() > worst {
                worst = row.abs();
            }
        }
        worst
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
        let n = q.len();
        let weights = [0.0, 0.5, 0.5, 1.0];
        for stage in 0..4 {
            // Stage state: x0 + w dt k_{stage-1}.
            let w = weights[stage] * dt;
            for i in 0..n {
                let (dq, dqd) = if stage == 0 {
                    (0.0, 0.0)
                } else {
                    (self.k_q[stage - 1][i], self.k_qd[stage - 1][i])
                };
                self.stage_q[i] = q[i] + w * dq;
                self.stage_qd[i] = qd[i] + w * dqd;
            }
            self.k_q[stage].copy_from_slice(&self.stage_qd);
            let mut rate = std::mem::take(&mut self.k_qd[stage]);
            let (sq, sqd) = (
                std::mem::take(&mut self.stage_q),
                std::mem::take(&mut self.stage_qd),
            );
            self.acceleration(&sq, &sqd, u, &mut rate);
            self.stage_q = sq;
            self.stage_qd = sqd;
            self.k_qd[stage] = rate;
        }
        for i in 0..n {
            q[i] += dt / 6.0
                * (self.k_q[0][i] + 2.0 * self.k_q[1][i] + 2.0 * self.k_q[2][i] + self.k_q[3][i]);
            qd[i] += dt / 6.0
                * (self.k_qd[0][i]
                    + 2.0 * self.k_qd[1][i]
                    + 2.0 * self.k_qd[2][i]
                    + self.k_qd[3][i]);
        }
        self.project(q, qd);
    }
}
