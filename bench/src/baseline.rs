//! Straightforward heap-allocating baselines of the controller steps (SPEC §2)
//! and of one plant period (SPEC §4), for comparison with the optimized,
//! fixed-size code.
//!
//! Each baseline computes the same math as its optimized counterpart, from
//! the same `ctc_shared::Model` / `ServoConstraint` (or plant `Physics`)
//! evaluations, but the way a first implementation would: every term is
//! converted to a `DMatrix`/`DVector`, every block matrix is a fresh heap
//! allocation, and every solve is a fresh decomposition (`DMatrix::lu()`,
//! `DMatrix::svd()`). The null space V of the 2-step method is recomputed
//! by an SVD at every call. The unit tests check that each baseline gives the
//! same u as the optimized code, so that the comparison is fair.

use ctc_controller::StepError;
use ctc_plant::physics::{Chain, CraneRig, Physics};
use ctc_shared::scenario::{ModelSpec, NewtonSettings, Scenario};
use ctc_shared::system::{AnyModel, Servo, L, M, N};
use ctc_shared::{Matrix, Model, ServoConstraint, Vector};
use nalgebra::{DMatrix, DVector};

/// A fixed-size matrix as a fresh heap matrix.
pub fn dm<const R: usize, const C: usize>(a: &Matrix<R, C>) -> DMatrix<f64> {
    DMatrix::from_column_slice(R, C, a.as_slice())
}

/// A fixed-size vector as a fresh heap vector.
pub fn dv<const R: usize>(a: &Vector<R>) -> DVector<f64> {
    DVector::from_column_slice(a.as_slice())
}

/// 1-norm of a heap matrix: the largest absolute column sum.
pub fn norm1(a: &DMatrix<f64>) -> f64 {
    a.column_iter()
        .map(|c| c.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// What a baseline step returns: the command and the solver figures the
/// optimized controllers report in their diagnostics.
#[derive(Clone, Debug, PartialEq)]
pub struct BaselineCommand {
    pub u: DVector<f64>,
    /// Newton iterations (backward Euler), 0 for the direct methods.
    pub iterations: u32,
    /// Condition estimate of the last solved matrix.
    pub condition: f64,
    /// Final residual (BE: Newton residual; 2-step: least-squares residual).
    pub residual: f64,
    /// An SVD solved the step (always for the 2-step method; for backward
    /// Euler when at least one iteration took the SVD fallback).
    pub used_svd: bool,
}

/// LU solve with a fresh decomposition and the 1-norm condition estimate
/// ||a||_1 ||a^-1||_1, as the optimized `SquareSolve::lu_solve` does.
fn lu_solve(a: &DMatrix<f64>, b: &DVector<f64>) -> (Option<DVector<f64>>, f64) {
    let lu = a.clone().lu();
    let Some(inverse) = lu.try_inverse() else {
        return (None, f64::INFINITY);
    };
    let condition = norm1(a) * norm1(&inverse);
    if !condition.is_finite() {
        return (None, f64::INFINITY);
    }
    (Some(inverse * b), condition)
}

/// Minimum-norm least squares by a fresh SVD: singular values at or below
/// `rank_tolerance * sigma_max` count as zero. Returns (x, condition).
fn svd_solve(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    rank_tolerance: f64,
) -> Option<(DVector<f64>, f64)> {
    let svd = a.clone().svd(true, true);
    let s_max = svd.singular_values.max();
    let s_min = svd.singular_values.min();
    let x = svd.solve(b, rank_tolerance * s_max).ok()?;
    let condition = if s_min > 0.0 {
        s_max / s_min
    } else {
        f64::INFINITY
    };
    Some((x, condition))
}

/// Row then column scaling by powers of two, as the optimized backward
/// Euler does (`ctc_controller::backward_euler`): returns (D_r J D_c, D_r, D_c)
/// as fresh heap values.
fn equilibrate(j: &DMatrix<f64>) -> (DMatrix<f64>, DVector<f64>, DVector<f64>) {
    let power_of_two = |max: f64| {
        if max > 0.0 && max.is_finite() {
            (-max.log2().ceil()).exp2()
        } else {
            1.0
        }
    };
    let rows = DVector::from_iterator(j.nrows(), j.row_iter().map(|r| power_of_two(r.amax())));
    let mut scaled = j.clone();
    for (i, mut row) in scaled.row_iter_mut().enumerate() {
        row.scale_mut(rows[i]);
    }
    let columns = DVector::from_iterator(
        j.ncols(),
        scaled.column_iter().map(|c| power_of_two(c.amax())),
    );
    for (c, mut column) in scaled.column_iter_mut().enumerate() {
        column.scale_mut(columns[c]);
    }
    (scaled, rows, columns)
}

fn finite(q: &Vector<N>, qd: &Vector<N>, t: f64) -> bool {
    q.iter().chain(qd.iter()).all(|x| x.is_finite()) && t.is_finite()
}

/// The stabilized servo right-hand side
/// -(sigma_q)' q' - c' - K_D sigma' - K_P sigma, as a heap vector.
fn servo_rhs(
    servo: &Servo,
    kp: f64,
    kd: f64,
    q: &Vector<N>,
    qd: &Vector<N>,
    t: f64,
) -> DVector<f64> {
    let bias = dv(&servo.acceleration_bias(q, qd, t));
    let rate = dv(&servo.rate(q, qd, t));
    let sigma = dv(&servo.sigma(q, t));
    -bias - rate * kd - sigma * kp
}

/// 1-step MLM (paper 57): the (n+m+l) square system in (q'', lambda, u) by LU.
#[derive(Clone, Debug)]
pub struct BaselineOneStep {
    pub model: AnyModel,
    pub servo: Servo,
    pub kp: f64,
    pub kd: f64,
    pub singular_condition: f64,
}

impl BaselineOneStep {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            model: scenario.model(),
            servo: scenario.servo(),
            kp: scenario.controller.kp,
            kd: scenario.controller.kd,
            singular_condition: scenario.controller.singular_condition,
        }
    }

    pub fn step(
        &mut self,
        q: &Vector<N>,
        qd: &Vector<N>,
        t: f64,
    ) -> Result<BaselineCommand, StepError> {
        if !finite(q, qd, t) {
            return Err(StepError::NonFiniteInput);
        }
        let s = N + M + L;
        let m = &self.model;
        let mass = dm(&m.mass(q));
        let phi_q = dm(&m.constraint_jacobian(q));
        let h = dm(&m.input_matrix(q));
        let sigma_q = dm(&self.servo.jacobian(q, t));

        let mut a = DMatrix::<f64>::zeros(s, s);
        a.view_mut((0, 0), (N, N)).copy_from(&mass);
        a.view_mut((0, N), (N, M)).copy_from(&phi_q.transpose());
        a.view_mut((0, N + M), (N, L)).copy_from(&(-h));
        a.view_mut((N, 0), (M, N)).copy_from(&phi_q);
        a.view_mut((N + M, 0), (L, N)).copy_from(&sigma_q);

        let mut b = DVector::<f64>::zeros(s);
        let forces = dv(&m.applied_forces(q)) - dv(&m.coupling_forces(q, qd));
        b.rows_mut(0, N).copy_from(&forces);
        b.rows_mut(N, M)
            .copy_from(&(-dv(&m.constraint_bias(q, qd))));
        b.rows_mut(N + M, L)
            .copy_from(&servo_rhs(&self.servo, self.kp, self.kd, q, qd, t));

        let (x, condition) = lu_solve(&a, &b);
        let x = match x {
            Some(x) if condition <= self.singular_condition => x,
            _ => return Err(StepError::Singular { condition }),
        };
        let u = x.rows(N + M, L).into_owned();
        if !u.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFiniteOutput);
        }
        Ok(BaselineCommand {
            u,
            iterations: 0,
            condition,
            residual: 0.0,
            used_svd: false,
        })
    }
}

/// 2-step MLM (paper 55, 56): V = null(H^T)^T from a fresh SVD, the
/// (n-l+m+l) x (n+m) system by the SVD pseudo-inverse, then
/// u = (H^T H)^-1 H^T (M q'' + C + phi_q^T lambda - Q).
#[derive(Clone, Debug)]
pub struct BaselineTwoStep {
    pub model: AnyModel,
    pub servo: Servo,
    pub kp: f64,
    pub kd: f64,
    pub rank_tolerance: f64,
}

/// Orthonormal rows spanning null(H^T), from the SVD of H^T padded to n x n:
/// the right singular vectors whose singular values are (numerically) zero.
pub fn null_space_rows(h: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let (n, l) = h.shape();
    let mut padded = DMatrix::<f64>::zeros(n, n);
    padded.view_mut((0, 0), (l, n)).copy_from(&h.transpose());
    let svd = padded.svd(false, true);
    let v_t = svd.v_t?;
    let threshold = 1e-8 * svd.singular_values.max().max(f64::MIN_POSITIVE);
    let rows: Vec<usize> = (0..n)
        .filter(|&i| svd.singular_values[i] <= threshold)
        .collect();
    (rows.len() == n - l).then(|| v_t.select_rows(rows.iter()))
}

impl BaselineTwoStep {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            model: scenario.model(),
            servo: scenario.servo(),
            kp: scenario.controller.kp,
            kd: scenario.controller.kd,
            rank_tolerance: scenario.controller.rank_tolerance,
        }
    }

    pub fn step(
        &mut self,
        q: &Vector<N>,
        qd: &Vector<N>,
        t: f64,
    ) -> Result<BaselineCommand, StepError> {
        if !finite(q, qd, t) {
            return Err(StepError::NonFiniteInput);
        }
        let p = N - L;
        let m = &self.model;
        let h = dm(&m.input_matrix(q));
        let v = null_space_rows(&h).ok_or(StepError::Singular {
            condition: f64::INFINITY,
        })?;
        let mass = dm(&m.mass(q));
        let phi_q = dm(&m.constraint_jacobian(q));
        let sigma_q = dm(&self.servo.jacobian(q, t));
        let c = dv(&m.coupling_forces(q, qd));
        let applied = dv(&m.applied_forces(q));

        let mut a = DMatrix::<f64>::zeros(p + M + L, N + M);
        a.view_mut((0, 0), (p, N)).copy_from(&(&v * &mass));
        a.view_mut((0, N), (p, M))
            .copy_from(&(&v * phi_q.transpose()));
        a.view_mut((p, 0), (M, N)).copy_from(&phi_q);
        a.view_mut((p + M, 0), (L, N)).copy_from(&sigma_q);
        let mut b = DVector::<f64>::zeros(p + M + L);
        b.rows_mut(0, p).copy_from(&(&v * (&applied - &c)));
        b.rows_mut(p, M)
            .copy_from(&(-dv(&m.constraint_bias(q, qd))));
        b.rows_mut(p + M, L)
            .copy_from(&servo_rhs(&self.servo, self.kp, self.kd, q, qd, t));

        let (x, condition) =
            svd_solve(&a, &b, self.rank_tolerance).ok_or(StepError::NonFiniteOutput)?;
        let qdd = x.rows(0, N).into_owned();
        let lambda = x.rows(N, M).into_owned();
        let hth_inv = h.tr_mul(&h).try_inverse().ok_or(StepError::Singular {
            condition: f64::INFINITY,
        })?;
        let u =
            hth_inv * h.transpose() * (&mass * qdd + &c + phi_q.transpose() * lambda - &applied);
        if !u.iter().all(|x| x.is_finite()) {
            return Err(StepError::NonFiniteOutput);
        }
        let residual = (&a * &x - &b).amax();
        Ok(BaselineCommand {
            u,
            iterations: 0,
            condition,
            residual,
            // As the optimized 2-step reports: its solve is an SVD.
            used_svd: true,
        })
    }
}

/// Backward Euler direct discretization (paper 49-54) by Newton-Raphson
/// with the analytic Jacobian, equilibrated by power-of-two row and column
/// scaling as in the optimized code; every residual, Jacobian, scaling and
/// LU is fresh.
/// Warm start: q = q0 + h y0, y = y0, u and lambda of the previous step.
#[derive(Clone, Debug)]
pub struct BaselineBackwardEuler {
    pub model: AnyModel,
    pub servo: Servo,
    pub kp: f64,
    pub kd: f64,
    pub h: f64,
    pub settings: NewtonSettings,
    pub last_u: DVector<f64>,
    pub last_lambda: DVector<f64>,
}

/// Fixed-size copies of the parts of z = [q, y, u, lambda].
fn split(z: &DVector<f64>) -> (Vector<N>, Vector<N>, Vector<L>, Vector<M>) {
    (
        Vector::<N>::from_column_slice(&z.as_slice()[0..N]),
        Vector::<N>::from_column_slice(&z.as_slice()[N..2 * N]),
        Vector::<L>::from_column_slice(&z.as_slice()[2 * N..2 * N + L]),
        Vector::<M>::from_column_slice(&z.as_slice()[2 * N + L..2 * N + L + M]),
    )
}

impl BaselineBackwardEuler {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            model: scenario.model(),
            servo: scenario.servo(),
            kp: scenario.controller.kp,
            kd: scenario.controller.kd,
            h: scenario.h,
            settings: scenario.controller.newton,
            last_u: DVector::zeros(L),
            last_lambda: DVector::zeros(M),
        }
    }

    fn residual(&self, z: &DVector<f64>, q0: &Vector<N>, y0: &Vector<N>, t: f64) -> DVector<f64> {
        let (q, y, u, lambda) = split(z);
        let (h, m) = (self.h, &self.model);
        let (qh, yh, uh, lh) = (dv(&q), dv(&y), dv(&u), dv(&lambda));
        let (q0h, y0h) = (dv(q0), dv(y0));
        let sigma_q = dm(&self.servo.jacobian(&q, t));
        let dy = &yh - &y0h;
        let f1 = &qh - &q0h - &yh * h;
        let f2 = dm(&m.mass(&q)) * &dy
            - (dv(&m.applied_forces(&q)) + dm(&m.input_matrix(&q)) * uh
                - dv(&m.coupling_forces(&q, &y))
                - dm(&m.constraint_jacobian(&q)).transpose() * lh)
                * h;
        let f3 = dv(&m.constraint(&q));
        let f4 = &sigma_q * &dy / h
            + dv(&self.servo.acceleration_bias(&q, &y, t))
            + (&sigma_q * &yh + dv(&self.servo.time_rate(&q, t))) * self.kd
            + dv(&self.servo.sigma(&q, t)) * self.kp;
        let mut r = DVector::<f64>::zeros(2 * N + L + M);
        r.rows_mut(0, N).copy_from(&f1);
        r.rows_mut(N, N).copy_from(&f2);
        r.rows_mut(2 * N, M).copy_from(&f3);
        r.rows_mut(2 * N + M, L).copy_from(&f4);
        r
    }

    fn jacobian(&self, z: &DVector<f64>, y0: &Vector<N>, t: f64) -> DMatrix<f64> {
        let (q, y, u, lambda) = split(z);
        let (h, m) = (self.h, &self.model);
        let (c_q, c_y) = m.coupling_forces_derivatives(&q, &y);
        let (c_q, c_y) = (dm(&c_q), dm(&c_y));
        let phi_q = dm(&m.constraint_jacobian(&q));
        let sigma_q = dm(&self.servo.jacobian(&q, t));
        let w = (y - y0) / h + y * self.kd;
        let (servo_q, servo_y) = self.servo.level_derivatives(&q, &y, &w, self.kd, t);
        let identity = DMatrix::<f64>::identity(N, N);

        let mut j = DMatrix::<f64>::zeros(2 * N + L + M, 2 * N + L + M);
        j.view_mut((0, 0), (N, N)).copy_from(&identity);
        j.view_mut((0, N), (N, N)).copy_from(&(&identity * -h));
        let f2_q = dm(&m.mass_times_derivative(&q, &(y - y0)))
            - (dm(&m.applied_forces_derivative(&q)) + dm(&m.input_times_derivative(&q, &u))
                - c_q
                - dm(&m.constraint_force_derivative(&q, &lambda)))
                * h;
        j.view_mut((N, 0), (N, N)).copy_from(&f2_q);
        j.view_mut((N, N), (N, N))
            .copy_from(&(dm(&m.mass(&q)) + c_y * h));
        j.view_mut((N, 2 * N), (N, L))
            .copy_from(&(dm(&m.input_matrix(&q)) * -h));
        j.view_mut((N, 2 * N + L), (N, M))
            .copy_from(&(phi_q.transpose() * h));
        j.view_mut((2 * N, 0), (M, N)).copy_from(&phi_q);
        j.view_mut((2 * N + M, 0), (L, N))
            .copy_from(&(dm(&servo_q) + &sigma_q * self.kp));
        j.view_mut((2 * N + M, N), (L, N))
            .copy_from(&(&sigma_q / h + dm(&servo_y) + &sigma_q * self.kd));
        j
    }

    pub fn step(
        &mut self,
        q0: &Vector<N>,
        y0: &Vector<N>,
        t0: f64,
    ) -> Result<BaselineCommand, StepError> {
        if !finite(q0, y0, t0) {
            return Err(StepError::NonFiniteInput);
        }
        let t = t0 + self.h;
        let z_len = 2 * N + L + M;
        let mut z = DVector::<f64>::zeros(z_len);
        z.rows_mut(0, N).copy_from(&dv(&(q0 + y0 * self.h)));
        z.rows_mut(N, N).copy_from(&dv(y0));
        z.rows_mut(2 * N, L).copy_from(&self.last_u);
        z.rows_mut(2 * N + L, M).copy_from(&self.last_lambda);

        let mut residual = self.residual(&z, q0, y0, t);
        let mut norm = residual.amax();
        let mut iterations = 0;
        let mut condition = 0.0;
        let mut used_svd = false;
        // NaN keeps iterating into the non-finite check, as in the optimized code.
        while norm.is_nan() || norm > self.settings.tolerance {
            if iterations == self.settings.max_iterations || !norm.is_finite() {
                return Err(StepError::NotConverged {
                    iterations,
                    residual: norm,
                });
            }
            let j = self.jacobian(&z, y0, t);
            // The same equilibration as the optimized controller, so that
            // both take the LU or the SVD path on the same condition estimate.
            let (scaled, row_scale, column_scale) = equilibrate(&j);
            let rhs = -residual.component_mul(&row_scale);
            let (lu_step, lu_condition) = lu_solve(&scaled, &rhs);
            let step = match lu_step {
                Some(w) if lu_condition <= self.settings.svd_fallback_condition => {
                    condition = lu_condition;
                    w.component_mul(&column_scale)
                }
                _ => {
                    let (w, svd_condition) = svd_solve(&scaled, &rhs, f64::EPSILON * z_len as f64)
                        .ok_or(StepError::NonFiniteOutput)?;
                    condition = svd_condition;
                    used_svd = true;
                    w.component_mul(&column_scale)
                }
            };
            z += step;
            iterations += 1;
            residual = self.residual(&z, q0, y0, t);
            norm = residual.amax();
        }
        let u = z.rows(2 * N, L).into_owned();
        if !u.iter().all(|x| x.is_finite()) {
            return Err(StepError::NonFiniteOutput);
        }
        self.last_u = u.clone();
        self.last_lambda = z.rows(2 * N + L, M).into_owned();
        Ok(BaselineCommand {
            u,
            iterations,
            condition,
            residual: norm,
            used_svd,
        })
    }
}

/// The plant's physics (as in `ctc_plant::Simulator`), for the baseline plant.
#[derive(Clone, Copy, Debug)]
pub enum BaselineRig {
    Chain(Chain),
    Crane(CraneRig),
}

/// One plant period with heap-allocating linear algebra: the index-1
/// constrained acceleration from a fresh (n+m) saddle-point LU at each RK4
/// stage, RK4 sub-steps, and the mass-weighted projection onto G = 0 and
/// G_x v = 0 by fresh LU solves of the Schur complement.
///
/// Works on the physical state (x, v) (the simulator's `physical_state()`).
#[derive(Clone, Debug)]
pub struct BaselinePlant {
    pub rig: BaselineRig,
    pub x: DVector<f64>,
    pub v: DVector<f64>,
    pub h: f64,
    pub substeps: u32,
}

/// Same stopping rule as the plant's projection.
const POSITION_TOLERANCE: f64 = 1e-14;
const PROJECTION_ITERATIONS: usize = 8;

fn to3(x: &DVector<f64>) -> Vector<3> {
    Vector::<3>::from_column_slice(x.as_slice())
}

fn plant_acceleration<Ph: Physics<3, 1, 1>>(
    p: &Ph,
    x: &DVector<f64>,
    v: &DVector<f64>,
    u: &Vector<1>,
) -> DVector<f64> {
    let (xs, vs) = (to3(x), to3(v));
    let inv_m = dv(&p.masses()).map(|m| 1.0 / m);
    let g = dm(&p.constraint_jacobian(&xs));
    let f = dv(&p.forces(&xs, &vs, u));
    let g_minv = DMatrix::from_fn(1, 3, |i, j| g[(i, j)] * inv_m[j]);
    let schur = &g_minv * g.transpose();
    let rhs = &g_minv * &f + dv(&p.constraint_bias(&xs, &vs));
    let mu = schur.lu().solve(&rhs).unwrap_or_else(|| DVector::zeros(1));
    (f - g.transpose() * mu).component_mul(&inv_m)
}

fn plant_correction(
    g: &DMatrix<f64>,
    inv_m: &DVector<f64>,
    residual: &DVector<f64>,
) -> Option<DVector<f64>> {
    let g_minv = DMatrix::from_fn(g.nrows(), g.ncols(), |i, j| g[(i, j)] * inv_m[j]);
    let schur = &g_minv * g.transpose();
    let inverse = schur.lu().try_inverse()?;
    Some(g_minv.transpose() * (inverse * residual))
}

fn plant_project<Ph: Physics<3, 1, 1>>(p: &Ph, x: &mut DVector<f64>, v: &mut DVector<f64>) {
    let inv_m = dv(&p.masses()).map(|m| 1.0 / m);
    for _ in 0..PROJECTION_ITERATIONS {
        let phi = dv(&p.constraint(&to3(x)));
        if phi.amax() <= POSITION_TOLERANCE {
            break;
        }
        match plant_correction(&dm(&p.constraint_jacobian(&to3(x))), &inv_m, &phi) {
            Some(dx) => *x -= dx,
            None => break,
        }
    }
    let g = dm(&p.constraint_jacobian(&to3(x)));
    let gv = &g * &*v;
    if let Some(dv) = plant_correction(&g, &inv_m, &gv) {
        *v -= dv;
    }
}

fn plant_rk4<Ph: Physics<3, 1, 1>>(
    p: &Ph,
    x: &mut DVector<f64>,
    v: &mut DVector<f64>,
    u: &Vector<1>,
    dt: f64,
) {
    let a = |x: &DVector<f64>, v: &DVector<f64>| plant_acceleration(p, x, v, u);
    let (x0, v0) = (x.clone(), v.clone());
    let k1v = a(&x0, &v0);
    let k1x = v0.clone();
    let k2x = &v0 + &k1v * (0.5 * dt);
    let k2v = a(&(&x0 + &k1x * (0.5 * dt)), &k2x);
    let k3x = &v0 + &k2v * (0.5 * dt);
    let k3v = a(&(&x0 + &k2x * (0.5 * dt)), &k3x);
    let k4x = &v0 + &k3v * dt;
    let k4v = a(&(&x0 + &k3x * dt), &k4x);
    *x = &x0 + (k1x + k2x * 2.0 + k3x * 2.0 + k4x) * (dt / 6.0);
    *v = &v0 + (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (dt / 6.0);
    plant_project(p, x, v);
}

impl BaselinePlant {
    /// The plant of a scenario at the physical state (x, v).
    pub fn new(scenario: &Scenario, x: &Vector<3>, v: &Vector<3>) -> Self {
        let rig = match scenario.model {
            ModelSpec::Chain { params, .. } => BaselineRig::Chain(Chain(params)),
            ModelSpec::Crane { params } => BaselineRig::Crane(CraneRig(params)),
        };
        Self {
            rig,
            x: dv(x),
            v: dv(v),
            h: scenario.h,
            substeps: scenario.plant_substeps,
        }
    }

    /// One control period with u held.
    pub fn advance(&mut self, u: &Vector<L>) {
        let dt = self.h / self.substeps as f64;
        for _ in 0..self.substeps {
            match &self.rig {
                BaselineRig::Chain(p) => plant_rk4(p, &mut self.x, &mut self.v, u, dt),
                BaselineRig::Crane(p) => plant_rk4(p, &mut self.x, &mut self.v, u, dt),
            }
        }
    }
}
