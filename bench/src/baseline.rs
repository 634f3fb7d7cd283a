//! Straightforward heap-allocating baselines of the controller steps (SPEC §2)
//! and of one plant period, for comparison with the optimized,
//! workspace-based code.
//!
//! Each baseline computes the same algorithm as its optimized counterpart
//! from the same model terms (`ModelData`: the f64 equations and their
//! automatic derivatives), but with the linear algebra written the way a
//! first implementation would: every term is copied into a fresh
//! `DMatrix`/`DVector`, every block matrix and right-hand side is a fresh
//! heap allocation, every solve is a fresh nalgebra decomposition
//! (`DMatrix::lu()`, `DMatrix::svd()`), the LU condition number is the
//! exact one from the explicit inverse, and the 2-step method's null space
//! V comes from a fresh SVD at each call. The unit tests check that each
//! baseline gives the same u as the optimized code, so that the comparison
//! is fair.

use ctc_controller::StepError;
use ctc_shared::scenario::{NewtonSettings, Scenario};
use ctc_shared::{AnyModel, Equations, ModelData, Servo, Sizes};
use nalgebra::{DMatrix, DVector};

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
    /// Condition number of the last solved matrix (exact for LU).
    pub condition: f64,
    /// Final residual (BE: Newton residual; 2-step: least-squares residual).
    pub residual: f64,
    /// An SVD solved the step (always for the 2-step method; for backward
    /// Euler when at least one iteration took the SVD fallback).
    pub used_svd: bool,
}

/// LU solve with a fresh decomposition and the exact 1-norm condition
/// number ||a||_1 ||a^-1||_1 from the explicit inverse.
fn lu_solve(a: &DMatrix<f64>, b: &DVector<f64>) -> (Option<DVector<f64>>, f64) {
    let lu = a.clone().lu();
    let Some(inverse) = lu.try_inverse() else {
        return (None, f64::INFINITY);
    };
    let condition = norm1(a) * norm1(&inverse);
    if !condition.is_finite() {
        return (None, f64::INFINITY);
    }
    let Some(x) = a.clone().lu().solve(b) else {
        return (None, f64::INFINITY);
    };
    (Some(x), condition)
}

/// Minimum-norm least squares by a fresh SVD: singular values at or below
/// `rank_tolerance * sigma_max` count as zero. Returns (x, condition).
fn svd_solve(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    rank_tolerance: f64,
) -> Option<(DVector<f64>, f64)> {
    if !a.iter().chain(b.iter()).all(|v| v.is_finite()) {
        return None;
    }
    let svd = a.clone().svd(true, true);
    let s_max = svd.singular_values.max();
    let s_min = svd.singular_values.min();
    let mut x = svd.solve(b, rank_tolerance * s_max).ok()?;
    // Iterative refinement: nalgebra's SVD can come back with a residual
    // of 1e-6 on a well-conditioned matrix (the four-bar's 2-step system,
    // condition 4.8), and one correction left 8e-10 on the 3D crane's
    // (condition 4.9e3, u off by 2.7e-6): correct while the residual
    // shrinks, at most four times. A no-op where the first solve is accurate.
    let mut residual = (b - a * &x).amax();
    for _ in 0..4 {
        let r = b - a * &x;
        let corrected = &x + svd.solve(&r, rank_tolerance * s_max).ok()?;
        let after = (b - a * &corrected).amax();
        if after >= residual || after.is_nan() {
            break;
        }
        (x, residual) = (corrected, after);
    }
    if !x.iter().all(|v| v.is_finite()) {
        return None;
    }
    let condition = if s_min > 0.0 {
        s_max / s_min
    } else {
        f64::INFINITY
    };
    Some((x, condition))
}

/// 2^-ceil(log2 max) by libm, the power of two the optimized code reads off
/// the exponent bits (1 for zero, subnormal or non-finite).
fn power_of_two(max: f64) -> f64 {
    if max.is_normal() && max > 0.0 {
        let s = (-max.log2().ceil()).exp2();
        if s.is_normal() {
            return s;
        }
    }
    1.0
}

/// Row then column scaling by powers of two, as the optimized backward
/// Euler does: returns (D_r J D_c, D_r, D_c) as fresh heap values.
fn equilibrate(j: &DMatrix<f64>) -> (DMatrix<f64>, DVector<f64>, DVector<f64>) {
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

fn finite(q: &[f64], qd: &[f64], t: f64, n: usize) -> bool {
    q.len() == n
        && qd.len() == n
        && q.iter().chain(qd.iter()).all(|x| x.is_finite())
        && t.is_finite()
}

/// sigma, sigma' and w zd'' of the servo, as fresh heap vectors.
fn servo_terms(
    servo: &Servo,
    q: &[f64],
    qd: &[f64],
    t: f64,
) -> (DVector<f64>, DVector<f64>, DVector<f64>) {
    let l = servo.rows();
    let (jacobian, bias) = servo_rows(servo, q, qd);
    let mut sigma = vec![0.0; l];
    let mut time_rate = vec![0.0; l];
    let mut acceleration = vec![0.0; l];
    servo.sigma(q, t, &mut sigma);
    servo.time_rate(t, &mut time_rate);
    servo.desired_acceleration(t, &mut acceleration);
    // sigma' = sigma_q q' + c; the acceleration term (d/dt sigma_q) q' goes
    // with w zd'' (zero for a linear servo).
    let rate = jacobian * DVector::from_column_slice(qd) + DVector::from_vec(time_rate);
    (
        DVector::from_vec(sigma),
        rate,
        DVector::from_vec(acceleration) - bias,
    )
}

/// sigma_q (l x n) and (d/dt sigma_q) q' (l) at (q, q'), fresh.
fn servo_rows(servo: &Servo, q: &[f64], qd: &[f64]) -> (DMatrix<f64>, DVector<f64>) {
    let l = servo.rows();
    let mut jacobian = DMatrix::zeros(l, q.len());
    let mut bias = DVector::zeros(l);
    servo.jacobian_and_bias(q, qd, jacobian.as_mut_slice(), bias.as_mut_slice());
    (jacobian, bias)
}

/// The stabilized servo right-hand side w zd'' - (d/dt sigma_q) q' - K_D sigma' - K_P sigma.
fn servo_rhs(servo: &Servo, kp: f64, kd: f64, q: &[f64], qd: &[f64], t: f64) -> DVector<f64> {
    let (sigma, rate, acceleration) = servo_terms(servo, q, qd, t);
    acceleration - rate * kd - sigma * kp
}

/// The model terms of `dynamics` at (q, q'), each copied to a fresh heap value.
struct Terms {
    mass: DMatrix<f64>,
    coupling: DVector<f64>,
    applied: DVector<f64>,
    input: DMatrix<f64>,
    phi_q: DMatrix<f64>,
    gamma: DVector<f64>,
}

fn terms(model: &AnyModel, data: &mut ModelData, q: &[f64], qd: &[f64]) -> Terms {
    data.dynamics(model, q, qd);
    Terms {
        mass: data.mass.clone(),
        coupling: data.coupling.clone(),
        applied: data.applied.clone(),
        input: data.input.clone(),
        phi_q: data.constraint_jacobian.clone(),
        gamma: data.constraint_bias.clone(),
    }
}

/// 1-step MLM (paper 57): the (n+m+l) square system in (q'', lambda, u) by
/// a fresh LU, with the exact condition number.
pub struct BaselineOneStep {
    pub model: AnyModel,
    data: ModelData,
    pub servo: Servo,
    pub kp: f64,
    pub kd: f64,
    pub singular_condition: f64,
}

impl BaselineOneStep {
    pub fn new(scenario: &Scenario, servo: Servo) -> Self {
        let model = scenario.model();
        Self {
            data: ModelData::new(&model),
            model,
            servo,
            kp: scenario.controller.kp,
            kd: scenario.controller.kd,
            singular_condition: scenario.controller.singular_condition,
        }
    }

    pub fn step(&mut self, q: &[f64], qd: &[f64], t: f64) -> Result<BaselineCommand, StepError> {
        let Sizes { n, m, l } = self.model.sizes();
        if !finite(q, qd, t, n) {
            return Err(StepError::NonFiniteInput);
        }
        let s = n + m + l;
        let k = terms(&self.model, &mut self.data, q, qd);

        let mut a = DMatrix::<f64>::zeros(s, s);
        a.view_mut((0, 0), (n, n)).copy_from(&k.mass);
        a.view_mut((0, n), (n, m)).copy_from(&k.phi_q.transpose());
        a.view_mut((0, n + m), (n, l)).copy_from(&(-&k.input));
        a.view_mut((n, 0), (m, n)).copy_from(&k.phi_q);
        a.view_mut((n + m, 0), (l, n))
            .copy_from(&servo_rows(&self.servo, q, qd).0);

        let mut b = DVector::<f64>::zeros(s);
        b.rows_mut(0, n).copy_from(&(&k.applied - &k.coupling));
        b.rows_mut(n, m).copy_from(&(-&k.gamma));
        b.rows_mut(n + m, l)
            .copy_from(&servo_rhs(&self.servo, self.kp, self.kd, q, qd, t));

        let (x, condition) = lu_solve(&a, &b);
        let x = match x {
            Some(x) if condition <= self.singular_condition => x,
            _ => return Err(StepError::Singular { condition }),
        };
        let u = x.rows(n + m, l).into_owned();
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

/// 2-step MLM (paper 55, 56): V = null(H^T)^T from a fresh SVD, the
/// (n-l+m+l) x (n+m) system by a fresh SVD pseudo-inverse, then
/// u = (H^T H)^-1 H^T (M q'' + C + phi_q^T lambda - Q).
pub struct BaselineTwoStep {
    pub model: AnyModel,
    data: ModelData,
    pub servo: Servo,
    pub kp: f64,
    pub kd: f64,
    pub rank_tolerance: f64,
}

impl BaselineTwoStep {
    pub fn new(scenario: &Scenario, servo: Servo) -> Self {
        let model = scenario.model();
        Self {
            data: ModelData::new(&model),
            model,
            servo,
            kp: scenario.controller.kp,
            kd: scenario.controller.kd,
            rank_tolerance: scenario.controller.rank_tolerance,
        }
    }

    pub fn step(&mut self, q: &[f64], qd: &[f64], t: f64) -> Result<BaselineCommand, StepError> {
        let Sizes { n, m, l } = self.model.sizes();
        if !finite(q, qd, t, n) {
            return Err(StepError::NonFiniteInput);
        }
        let p = n - l;
        let k = terms(&self.model, &mut self.data, q, qd);
        let v = null_space_rows(&k.input).ok_or(StepError::Singular {
            condition: f64::INFINITY,
        })?;

        let mut a = DMatrix::<f64>::zeros(p + m + l, n + m);
        a.view_mut((0, 0), (p, n)).copy_from(&(&v * &k.mass));
        a.view_mut((0, n), (p, m))
            .copy_from(&(&v * k.phi_q.transpose()));
        a.view_mut((p, 0), (m, n)).copy_from(&k.phi_q);
        a.view_mut((p + m, 0), (l, n))
            .copy_from(&servo_rows(&self.servo, q, qd).0);
        let mut b = DVector::<f64>::zeros(p + m + l);
        b.rows_mut(0, p)
            .copy_from(&(&v * (&k.applied - &k.coupling)));
        b.rows_mut(p, m).copy_from(&(-&k.gamma));
        b.rows_mut(p + m, l)
            .copy_from(&servo_rhs(&self.servo, self.kp, self.kd, q, qd, t));

        let (x, condition) =
            svd_solve(&a, &b, self.rank_tolerance).ok_or(StepError::NonFiniteOutput)?;
        let qdd = x.rows(0, n).into_owned();
        let lambda = x.rows(n, m).into_owned();
        let hth_inv = k
            .input
            .tr_mul(&k.input)
            .try_inverse()
            .ok_or(StepError::Singular {
                condition: f64::INFINITY,
            })?;
        let u = hth_inv
            * k.input.transpose()
            * (&k.mass * qdd + &k.coupling + k.phi_q.transpose() * lambda - &k.applied);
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

/// Backward Euler direct discretization (paper 49-54) by Newton-Raphson on
/// the reduced unknowns z = [y, u, lambda] (q = q0 + h y substituted), with
/// the Jacobian from the model's automatic derivatives, equilibrated by
/// power-of-two row and column scaling as in the optimized code; every
/// residual, Jacobian, scaling and decomposition is fresh.
/// Warm start: y = y0, u and lambda of the previous step.
pub struct BaselineBackwardEuler {
    pub model: AnyModel,
    data: ModelData,
    pub servo: Servo,
    pub kp: f64,
    pub kd: f64,
    pub h: f64,
    pub settings: NewtonSettings,
    pub last_u: DVector<f64>,
    pub last_lambda: DVector<f64>,
}

impl BaselineBackwardEuler {
    pub fn new(scenario: &Scenario, servo: Servo) -> Self {
        let model = scenario.model();
        let Sizes { m, l, .. } = model.sizes();
        Self {
            data: ModelData::new(&model),
            model,
            servo,
            kp: scenario.controller.kp,
            kd: scenario.controller.kd,
            h: scenario.h,
            settings: scenario.controller.newton,
            last_u: DVector::zeros(l),
            last_lambda: DVector::zeros(m),
        }
    }

    /// Splits z into fresh (y, u, lambda) and forms q = q0 + h y.
    fn unknowns(
        &self,
        z: &DVector<f64>,
        q0: &DVector<f64>,
    ) -> (DVector<f64>, DVector<f64>, DVector<f64>, DVector<f64>) {
        let Sizes { n, m, l } = self.model.sizes();
        let y = z.rows(0, n).into_owned();
        let u = z.rows(n, l).into_owned();
        let lambda = z.rows(n + l, m).into_owned();
        let q = q0 + &y * self.h;
        (q, y, u, lambda)
    }

    fn residual(
        &mut self,
        z: &DVector<f64>,
        q0: &DVector<f64>,
        y0: &DVector<f64>,
        t: f64,
    ) -> DVector<f64> {
        let Sizes { n, m, l } = self.model.sizes();
        let h = self.h;
        let (q, y, u, lambda) = self.unknowns(z, q0);
        let k = terms(&self.model, &mut self.data, q.as_slice(), y.as_slice());
        self.data.constraint(&self.model, q.as_slice());
        let phi = self.data.constraint.clone();
        let dy = &y - y0;
        let f2 = &k.mass * &dy
            - (&k.applied + &k.input * &u - &k.coupling - k.phi_q.transpose() * &lambda) * h;
        let (sigma, rate, acceleration) = servo_terms(&self.servo, q.as_slice(), y.as_slice(), t);
        let (jacobian, _) = servo_rows(&self.servo, q.as_slice(), y.as_slice());
        let f4 = jacobian * &dy / h - acceleration + rate * self.kd + sigma * self.kp;
        let mut r = DVector::<f64>::zeros(n + m + l);
        r.rows_mut(0, n).copy_from(&f2);
        r.rows_mut(n, m).copy_from(&phi);
        r.rows_mut(n + m, l).copy_from(&f4);
        r
    }

    /// d(F2, F3, F4)/d(y, u, lambda) with dq/dy = h I.
    fn jacobian(
        &mut self,
        z: &DVector<f64>,
        q0: &DVector<f64>,
        y0: &DVector<f64>,
        t: f64,
    ) -> DMatrix<f64> {
        let Sizes { n, m, l } = self.model.sizes();
        let h = self.h;
        let (q, y, u, lambda) = self.unknowns(z, q0);
        let dy = &y - y0;
        let k = terms(&self.model, &mut self.data, q.as_slice(), y.as_slice());
        let d = &mut self.data;
        d.newton_derivatives(
            &self.model,
            q.as_slice(),
            y.as_slice(),
            dy.as_slice(),
            u.as_slice(),
            lambda.as_slice(),
        );
        let st = d.structure;
        // dF2/dq (times h for dq/dy) and dF2/dy.
        let mut f2_q = -(d.applied_q.clone() - d.coupling_q.clone()) * h;
        if !st.constant_mass {
            f2_q += d.mass_action_q.clone();
        }
        if !st.constant_input {
            f2_q -= d.input_action_q.clone() * h;
        }
        if !st.affine_constraints {
            f2_q += d.constraint_force_q.clone() * h;
        }
        let f2_y = &k.mass + d.coupling_qd.clone() * h + f2_q * h;
        let s = n + m + l;
        let mut j = DMatrix::<f64>::zeros(s, s);
        j.view_mut((0, 0), (n, n)).copy_from(&f2_y);
        j.view_mut((0, n), (n, l)).copy_from(&(&k.input * -h));
        j.view_mut((0, n + l), (n, m))
            .copy_from(&(k.phi_q.transpose() * h));
        j.view_mut((n, 0), (m, n)).copy_from(&(&k.phi_q * h));
        let servo_scale = 1.0 / h + self.kd + self.kp * h;
        j.view_mut((n + m, 0), (l, n))
            .copy_from(&(&self.servo.selection * servo_scale));
        if !self.servo.is_linear() {
            // A frame's coordinate: its rows by central differences of the
            // residual in y (the optimized code takes them by AD).
            for c in 0..n {
                let step = 1e-6 * (1.0 + z[c].abs());
                let (mut plus, mut minus) = (z.clone(), z.clone());
                plus[c] += step;
                minus[c] -= step;
                let d = (self.residual(&plus, q0, y0, t) - self.residual(&minus, q0, y0, t))
                    / (2.0 * step);
                for r in n + m..s {
                    j[(r, c)] = d[r];
                }
            }
        }
        j
    }

    pub fn step(&mut self, q0: &[f64], y0: &[f64], t0: f64) -> Result<BaselineCommand, StepError> {
        let Sizes { n, m, l } = self.model.sizes();
        if !finite(q0, y0, t0, n) {
            return Err(StepError::NonFiniteInput);
        }
        let t = t0 + self.h;
        let s = n + l + m;
        let q0 = DVector::from_column_slice(q0);
        let y0 = DVector::from_column_slice(y0);
        let mut z = DVector::<f64>::zeros(s);
        z.rows_mut(0, n).copy_from(&y0);
        z.rows_mut(n, l).copy_from(&self.last_u);
        z.rows_mut(n + l, m).copy_from(&self.last_lambda);

        let mut residual = self.residual(&z, &q0, &y0, t);
        let mut norm = amax_nan(&residual);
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
            let j = self.jacobian(&z, &q0, &y0, t);
            let (scaled, row_scale, column_scale) = equilibrate(&j);
            let rhs = -residual.component_mul(&row_scale);
            let (lu_step, lu_condition) = lu_solve(&scaled, &rhs);
            let step = match lu_step {
                Some(w) if lu_condition <= self.settings.svd_fallback_condition => {
                    condition = lu_condition;
                    w.component_mul(&column_scale)
                }
                _ => {
                    let (w, svd_condition) = svd_solve(&scaled, &rhs, f64::EPSILON * s as f64)
                        .ok_or(StepError::NonFiniteOutput)?;
                    condition = svd_condition;
                    used_svd = true;
                    w.component_mul(&column_scale)
                }
            };
            z += step;
            iterations += 1;
            residual = self.residual(&z, &q0, &y0, t);
            norm = amax_nan(&residual);
        }
        let u = z.rows(n, l).into_owned();
        if !u.iter().all(|x| x.is_finite()) {
            return Err(StepError::NonFiniteOutput);
        }
        self.last_u = u.clone();
        self.last_lambda = z.rows(n + l, m).into_owned();
        Ok(BaselineCommand {
            u,
            iterations,
            condition,
            residual: norm,
            used_svd,
        })
    }
}

/// Largest absolute entry, NaN if any entry is NaN (as the optimized `amax`).
fn amax_nan(x: &DVector<f64>) -> f64 {
    if x.iter().any(|v| v.is_nan()) {
        f64::NAN
    } else {
        x.amax()
    }
}

/// One plant period with heap-allocating linear algebra, the algorithm of
/// `ctc_plant::integrator`: the index-1 constrained acceleration from a
/// fresh (n+m) KKT LU at each RK4 stage, RK4 sub-steps, and the
/// mass-weighted projection onto phi = 0 and phi_q q' = 0 by fresh KKT
/// solves. The model terms come from `ModelData`, copied to fresh matrices.
pub struct BaselinePlant {
    pub model: AnyModel,
    data: ModelData,
    pub q: DVector<f64>,
    pub qd: DVector<f64>,
    pub h: f64,
    pub substeps: u32,
}

impl Clone for BaselinePlant {
    fn clone(&self) -> Self {
        Self {
            data: ModelData::new(&self.model),
            model: self.model.clone(),
            q: self.q.clone(),
            qd: self.qd.clone(),
            h: self.h,
            substeps: self.substeps,
        }
    }
}

/// Same stopping rule as the plant's projection.
const POSITION_TOLERANCE: f64 = 1e-14;
const PROJECTION_ITERATIONS: usize = 8;

/// [M phi_q^T; phi_q 0], fresh.
fn kkt(mass: &DMatrix<f64>, phi_q: &DMatrix<f64>) -> DMatrix<f64> {
    let (n, m) = (mass.nrows(), phi_q.nrows());
    let mut a = DMatrix::<f64>::zeros(n + m, n + m);
    a.view_mut((0, 0), (n, n)).copy_from(mass);
    a.view_mut((0, n), (n, m)).copy_from(&phi_q.transpose());
    a.view_mut((n, 0), (m, n)).copy_from(phi_q);
    a
}

/// Solves the KKT system by a fresh LU, by least squares when it is singular.
fn kkt_solve(a: &DMatrix<f64>, b: &DVector<f64>) -> Option<DVector<f64>> {
    let x = match a.clone().lu().solve(b) {
        Some(x) => x,
        None => svd_solve(a, b, 1e-12)?.0,
    };
    x.iter().all(|v| v.is_finite()).then_some(x)
}

impl BaselinePlant {
    /// The plant of a scenario at the descriptor state (q, q') (already on
    /// the constraint manifold: the simulator's `state()`).
    pub fn new(scenario: &Scenario, q: &[f64], qd: &[f64]) -> Self {
        let model = scenario.plant_equations();
        Self {
            data: ModelData::new(&model),
            model,
            q: DVector::from_column_slice(q),
            qd: DVector::from_column_slice(qd),
            h: scenario.h,
            substeps: scenario.plant_substeps,
        }
    }

    fn acceleration(
        &mut self,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        u: &DVector<f64>,
    ) -> DVector<f64> {
        let n = q.len();
        let k = terms(&self.model, &mut self.data, q.as_slice(), qd.as_slice());
        let m = k.phi_q.nrows();
        let a = kkt(&k.mass, &k.phi_q);
        let mut b = DVector::<f64>::zeros(n + m);
        b.rows_mut(0, n)
            .copy_from(&(&k.applied + &k.input * u - &k.coupling));
        b.rows_mut(n, m).copy_from(&(-&k.gamma));
        match kkt_solve(&a, &b) {
            Some(x) => x.rows(0, n).into_owned(),
            None => DVector::from_element(n, f64::NAN),
        }
    }

    fn project(&mut self) {
        let n = self.q.len();
        let m = self.model.sizes().m;
        if m == 0 {
            return;
        }
        for _ in 0..PROJECTION_ITERATIONS {
            self.data.constraint(&self.model, self.q.as_slice());
            let phi = self.data.constraint.clone();
            if phi.amax() <= POSITION_TOLERANCE {
                break;
            }
            self.data.mass(&self.model, self.q.as_slice());
            self.data
                .constraint_jacobian(&self.model, self.q.as_slice());
            let a = kkt(
                &self.data.mass.clone(),
                &self.data.constraint_jacobian.clone(),
            );
            let mut b = DVector::<f64>::zeros(n + m);
            b.rows_mut(n, m).copy_from(&(-phi));
            let Some(x) = kkt_solve(&a, &b) else {
                break;
            };
            self.q += x.rows(0, n);
        }
        self.data.mass(&self.model, self.q.as_slice());
        self.data
            .constraint_jacobian(&self.model, self.q.as_slice());
        let phi_q = self.data.constraint_jacobian.clone();
        let a = kkt(&self.data.mass.clone(), &phi_q);
        let mut b = DVector::<f64>::zeros(n + m);
        b.rows_mut(n, m).copy_from(&(-(&phi_q * &self.qd)));
        if let Some(x) = kkt_solve(&a, &b) {
            self.qd += x.rows(0, n);
        }
    }

    fn rk4(&mut self, u: &DVector<f64>, dt: f64) {
        let (q0, v0) = (self.q.clone(), self.qd.clone());
        let k1x = v0.clone();
        let k1v = self.acceleration(&q0, &v0, u);
        let k2x = &v0 + &k1v * (0.5 * dt);
        let k2v = self.acceleration(&(&q0 + &k1x * (0.5 * dt)), &k2x, u);
        let k3x = &v0 + &k2v * (0.5 * dt);
        let k3v = self.acceleration(&(&q0 + &k2x * (0.5 * dt)), &k3x, u);
        let k4x = &v0 + &k3v * dt;
        let k4v = self.acceleration(&(&q0 + &k3x * dt), &k4x, u);
        self.q = &q0 + (k1x + k2x * 2.0 + k3x * 2.0 + k4x) * (dt / 6.0);
        self.qd = &v0 + (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (dt / 6.0);
        self.project();
    }

    /// One control period with u held.
    pub fn advance(&mut self, u: &[f64]) {
        let u = DVector::from_column_slice(u);
        let dt = self.h / self.substeps as f64;
        for _ in 0..self.substeps {
            self.rk4(&u, dt);
        }
    }
}
