//! Backward-Euler direct discretization of the control law (paper 49-54,
//! SPEC §2), solved by Newton-Raphson with the Jacobian from automatic
//! differentiation of the model's equations.
//!
//! Given the measured (q_{i-1}, y_{i-1}) at t_{i-1} and t_i = t_{i-1} + h,
//! the position update q = q_{i-1} + h y is linear and is substituted, so
//! Newton works on z = [y_i, u_i, lambda_i] (n + l + m unknowns):
//!
//! ```text
//! F2 = M(q)(y - y0) - h [Q(q) + H(q) u - C(q, y) - phi_q(q)^T lambda]
//! F3 = phi(q)
//! F4 = S (y - y0)/h - w zd'' + K_D (S y - w zd') + K_P (S q - w zd)
//! ```
//!
//! (the full system with q among the unknowns has the same Newton iterates:
//! its first row is linear and holds exactly from the warm start on).
//! Warm start: y = y0, u and lambda from the previous step. When the
//! equilibrated Jacobian's condition estimate exceeds
//! `svd_fallback_condition` the Newton step is the SVD least-squares step.

use ctc_shared::by_size;
use ctc_shared::capacity::{MAX_L, MAX_N};
use ctc_shared::dense::{amax, Lu, Svd};
use ctc_shared::model::jet::{Grad, Lanes, LANES};
use ctc_shared::model::Real;
use ctc_shared::scenario::NewtonSettings;
use ctc_shared::servo::FrameOutputs;
use ctc_shared::{AnyModel, Equations, Inputs, ModelData, Servo, Sizes};
use nalgebra::{DMatrix, DVector};
use num_dual::{Dual, Dual2};

/// The frame rows' Jacobian: LANES directions per pass.
type G = Grad<f64, LANES>;

use crate::command::{usable, Command, Controller, Diagnostics, StepError};

/// How many residuals of the last step are kept for inspection.
pub const RESIDUAL_HISTORY: usize = 16;

pub struct BackwardEuler<Mo: Equations = AnyModel> {
    model: Mo,
    data: ModelData,
    servo: Servo,
    kp: f64,
    kd: f64,
    h: f64,
    settings: NewtonSettings,
    /// Newton workspace, allocated once: unknowns, residual, Jacobian.
    z: DVector<f64>,
    residual: DVector<f64>,
    jacobian: DMatrix<f64>,
    scaled: DMatrix<f64>,
    row_scale: Vec<f64>,
    column_scale: Vec<f64>,
    newton_step: Vec<f64>,
    svd_rhs: Vec<f64>,
    lu: Lu,
    svd: Svd,
    /// q = q0 + h y and y - y0 at the current iterate.
    q: Vec<f64>,
    dy: Vec<f64>,
    /// (y - y0) / h: the acceleration the inverse dynamics is taken at.
    acceleration: Vec<f64>,
    servo_terms: Vec<f64>,
    /// w zd, w zd' and w zd'' at the step's t (one trajectory evaluation per step).
    desired: Vec<f64>,
    /// Warm start for u and lambda.
    last_u: Vec<f64>,
    last_lambda: Vec<f64>,
    history: [f64; RESIDUAL_HISTORY],
    history_len: usize,
    /// M, H, phi_q and the force derivatives are constant (a linear model):
    /// so is the Jacobian, evaluated and equilibrated once.
    jacobian_constant: bool,
    jacobian_ready: bool,
}

impl<Mo: Equations> BackwardEuler<Mo> {
    pub fn new(
        model: Mo,
        servo: Servo,
        kp: f64,
        kd: f64,
        h: f64,
        settings: NewtonSettings,
    ) -> Self {
        let Sizes { n, m, l } = model.sizes();
        let s = n + l + m;
        let st = model.structure();
        BackwardEuler {
            jacobian_constant: st.constant_mass
                && st.constant_input
                && st.affine_constraints
                && st.linear_forces,
            jacobian_ready: false,
            data: ModelData::new(&model),
            model,
            servo,
            kp,
            kd,
            h,
            settings,
            z: DVector::zeros(s),
            residual: DVector::zeros(s),
            jacobian: DMatrix::zeros(s, s),
            scaled: DMatrix::zeros(s, s),
            row_scale: vec![1.0; s],
            column_scale: vec![1.0; s],
            newton_step: vec![0.0; s],
            svd_rhs: vec![0.0; s],
            lu: Lu::new(s),
            svd: Svd::new(s, s),
            q: vec![0.0; n],
            dy: vec![0.0; n],
            acceleration: vec![0.0; n],
            servo_terms: vec![0.0; 2 * l],
            desired: vec![0.0; 3 * l],
            last_u: vec![0.0; l],
            last_lambda: vec![0.0; m],
            history: [0.0; RESIDUAL_HISTORY],
            history_len: 0,
        }
    }

    /// Infinity norms of the residual of the last step: before the first
    /// iteration, then after each.
    /// What the next step starts from beyond its state: u and lambda of
    /// the last successful step (the only thing a step carries over).
    pub fn warm_start(&self) -> (&[f64], &[f64]) {
        (&self.last_u, &self.last_lambda)
    }

    /// Sets the warm start (an offline replay resuming where a controller
    /// process was); slices of other lengths than l and m are ignored.
    pub fn set_warm_start(&mut self, u: &[f64], lambda: &[f64]) {
        if u.len() == self.last_u.len() && lambda.len() == self.last_lambda.len() {
            self.last_u.copy_from_slice(u);
            self.last_lambda.copy_from_slice(lambda);
        }
    }

    pub fn residual_history(&self) -> &[f64] {
        &self.history[..self.history_len]
    }

    /// The Newton Jacobian in (y, u, lambda) at the last iterate of the last step (for analysis).
    pub fn jacobian(&self) -> &DMatrix<f64> {
        &self.jacobian
    }

    /// The predicted state [q_i, y_i] of the last step's solution.
    pub fn predicted_state(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.data.sizes.n;
        (self.q.clone(), self.z.as_slice()[..n].to_vec())
    }

    fn evaluate_residual(&mut self, q0: &[f64], y0: &[f64]) {
        let Sizes { n, m, l } = self.data.sizes;
        let h = self.h;
        let (y, rest) = self.z.as_slice().split_at(n);
        let (u, lambda) = rest.split_at(l);
        for i in 0..n {
            self.q[i] = q0[i] + h * y[i];
            self.dy[i] = y[i] - y0[i];
        }
        let d = &mut self.data;
        let model = &self.model;
        d.mass(model, &self.q);
        d.forces(model, &self.q, y);
        d.input(model, &self.q);
        d.constraint(model, &self.q);
        d.constraint_jacobian(model, &self.q);
        let r = self.residual.as_mut_slice();
        let (mass, input) = (d.mass.as_slice(), d.input.as_slice());
        let jacobian = d.constraint_jacobian.as_slice();
        // M (y - y0) column by column into r (the sums in the same order
        // as row by row, but over contiguous columns).
        by_size!(n, mass_times(mass, &self.dy, r));
        for i in 0..n {
            let mut force = d.applied[i] - d.coupling[i];
            for (k, uk) in u.iter().enumerate() {
                force += input[k * n + i] * uk;
            }
            for (c, lc) in lambda.iter().enumerate() {
                force -= jacobian[i * m + c] * lc;
            }
            r[i] -= h * force;
        }
        r[n..n + m].copy_from_slice(d.constraint.as_slice());
        let (sigma, rate) = self.servo_terms.split_at_mut(l);
        let (position, rest) = self.desired.split_at(l);
        let (velocity, acceleration) = rest.split_at(l);
        self.servo.deviation(&self.q, position, sigma);
        self.servo.deviation(y, velocity, rate);
        let s = self.servo.selection.as_slice();
        for k in 0..l {
            let sdy = ctc_shared::servo::row_dot(s, l, k, &self.dy);
            r[n + m + k] = sdy / h - acceleration[k] + self.kd * rate[k] + self.kp * sigma[k];
        }
        if let Some(frames) = &self.servo.frames {
            // The frame rows' S is zero: their r above holds the trajectory's terms.
            let mut nonlinear = [0.0; MAX_L];
            frame_rows(frames, q0, y0, y, h, self.kd, self.kp, &mut nonlinear[..l]);
            for (row, _) in &frames.rows {
                r[n + m + row] += nonlinear[*row];
            }
        }
    }

    fn evaluate_jacobian(&mut self, q0: &[f64], y0: &[f64]) {
        let Sizes { n, m, l } = self.data.sizes;
        let h = self.h;
        let (y, rest) = self.z.as_slice().split_at(n);
        let (u, lambda) = rest.split_at(l);
        let d = &mut self.data;
        let st = d.structure;
        // Column-major s x s on slices: column c starts at c * s.
        let s = n + l + m;
        let j = self.jacobian.as_mut_slice();
        j.fill(0.0);
        let h2 = h * h;
        if st.recursive_inverse_dynamics {
            // d/dy of M (y - y0) + h (C - Q) with q = q0 + h y is
            // M + h dC/dq' + h^2 d(M a + C - Q)/dq at a = (y - y0) / h.
            for (a, dy) in self.acceleration.iter_mut().zip(&self.dy) {
                *a = dy / h;
            }
            d.inverse_dynamics_derivatives(&self.model, &self.q, y, &self.acceleration, u, lambda);
            let (mass, coupling_qd) = (d.mass.as_slice(), d.coupling_qd.as_slice());
            let dynamics_q = d.dynamics_q.as_slice();
            for c in 0..n {
                for r in 0..n {
                    let e = c * n + r;
                    j[c * s + r] = mass[e] + h * coupling_qd[e] + h2 * dynamics_q[e];
                }
            }
        } else {
            d.newton_derivatives(&self.model, &self.q, y, &self.dy, u, lambda);
            let (mass, coupling_qd) = (d.mass.as_slice(), d.coupling_qd.as_slice());
            let (applied_q, coupling_q) = (d.applied_q.as_slice(), d.coupling_q.as_slice());
            for c in 0..n {
                for r in 0..n {
                    let e = c * n + r;
                    let mut v = mass[e] + h * coupling_qd[e] - h2 * (applied_q[e] - coupling_q[e]);
                    if !st.constant_mass {
                        v += h * d.mass_action_q.as_slice()[e];
                    }
                    j[c * s + r] = v;
                }
            }
        }
        // The input's and the constraint forces' slopes, where they vary.
        if !(st.constant_input && st.affine_constraints) {
            for c in 0..n {
                for r in 0..n {
                    let e = c * n + r;
                    let mut v = j[c * s + r];
                    if !st.constant_input {
                        v -= h2 * d.input_action_q.as_slice()[e];
                    }
                    if !st.affine_constraints {
                        v += h2 * d.constraint_force_q.as_slice()[e];
                    }
                    j[c * s + r] = v;
                }
            }
        }
        for (k, input) in d.input.as_slice().chunks_exact(n).enumerate() {
            for (v, hik) in j[(n + k) * s..(n + k) * s + n].iter_mut().zip(input) {
                *v = -h * hik;
            }
        }
        let jacobian = d.constraint_jacobian.as_slice();
        for c in 0..m {
            for i in 0..n {
                let v = jacobian[i * m + c];
                j[(n + l + c) * s + i] = h * v;
                j[i * s + n + c] = h * v;
            }
        }
        let servo_scale = 1.0 / h + self.kd + self.kp * h;
        let selection = self.servo.selection.as_slice();
        for k in 0..l {
            for i in 0..n {
                j[i * s + n + m + k] = selection[i * l + k] * servo_scale;
            }
        }
        if let Some(frames) = &self.servo.frames {
            // d/dy of the frame rows by a dual y, LANES coordinates a pass
            // (each lane is bit for bit a Dual64 pass seeded with its
            // coordinate; their second derivatives in y are second and
            // third derivatives of s(q)).
            let mut dual_y = [G::from_re(0.0); MAX_N];
            let mut out = [G::from_re(0.0); MAX_L];
            for first in (0..n).step_by(LANES) {
                for (i, (d, v)) in dual_y.iter_mut().zip(y).enumerate() {
                    let mut eps = Lanes::zero();
                    if (first..first + LANES).contains(&i) {
                        eps.0[i - first] = 1.0;
                    }
                    *d = G::new(*v, eps);
                }
                frame_rows(
                    frames,
                    q0,
                    y0,
                    &dual_y[..n],
                    h,
                    self.kd,
                    self.kp,
                    &mut out[..l],
                );
                for c in first..n.min(first + LANES) {
                    for (row, _) in &frames.rows {
                        j[c * s + n + m + row] = out[*row].eps.0[c - first];
                    }
                }
            }
        }
    }

    fn record(&mut self, residual: f64) {
        if self.history_len < RESIDUAL_HISTORY {
            self.history[self.history_len] = residual;
            self.history_len += 1;
        }
    }

    /// Row then column equilibration of the Jacobian into `scaled`.
    fn equilibrate(&mut self) {
        let s = self.jacobian.nrows();
        let a = self.scaled.as_mut_slice();
        a.copy_from_slice(self.jacobian.as_slice());
        for i in 0..s {
            let row_max = (0..s).fold(0.0_f64, |x, j| x.max(a[j * s + i].abs()));
            let scale = power_of_two_scale(row_max);
            self.row_scale[i] = scale;
            for j in 0..s {
                a[j * s + i] *= scale;
            }
        }
        for (column, scale) in a.chunks_exact_mut(s).zip(&mut self.column_scale) {
            let column_max = column.iter().fold(0.0_f64, |x, v| x.max(v.abs()));
            *scale = power_of_two_scale(column_max);
            for v in column {
                *v *= *scale;
            }
        }
    }
}

impl<Mo: Equations> Controller for BackwardEuler<Mo> {
    fn step(&mut self, q0: &[f64], y0: &[f64], t0: f64) -> Result<Command, StepError> {
        let Sizes { n, m, l } = self.data.sizes;
        if !usable(q0, y0, t0, n) {
            return Err(StepError::NonFiniteInput);
        }
        let s = n + l + m;
        let t = t0 + self.h;
        let z = self.z.as_mut_slice();
        z[..n].copy_from_slice(y0);
        z[n..n + l].copy_from_slice(&self.last_u);
        z[n + l..].copy_from_slice(&self.last_lambda);
        self.history_len = 0;
        let l3 = self.desired.len();
        let (position, rest) = self.desired[..l3].split_at_mut(l);
        let (velocity, acceleration) = rest.split_at_mut(l);
        self.servo.desired(t, position, velocity, acceleration);

        self.evaluate_residual(q0, y0);
        let mut norm = amax(self.residual.as_slice());
        self.record(norm);
        let mut diagnostics = Diagnostics::default();
        // A NaN norm enters the loop and is reported by the check below.
        while norm > self.settings.tolerance || norm.is_nan() {
            if diagnostics.iterations == self.settings.max_iterations || !norm.is_finite() {
                return Err(StepError::NotConverged {
                    iterations: diagnostics.iterations,
                    residual: norm,
                });
            }
            if !(self.jacobian_constant && self.jacobian_ready) {
                self.evaluate_jacobian(q0, y0);
                // Equilibrate: the rows mix units (momenta per h, the constraint,
                // the servo per h^2), which inflates the condition estimate by
                // orders of magnitude and would send regular steps to the SVD path.
                self.equilibrate();
                self.jacobian_ready = true;
            }
            for i in 0..s {
                self.newton_step[i] = -self.residual[i] * self.row_scale[i];
            }
            let regular = self.lu.factor(self.scaled.as_slice(), s);
            let condition = if regular {
                self.lu.condition()
            } else {
                f64::INFINITY
            };
            if regular && condition <= self.settings.svd_fallback_condition {
                self.lu.solve(&mut self.newton_step);
                diagnostics.rank = s as u32;
                diagnostics.condition = condition;
            } else {
                self.svd_rhs.copy_from_slice(&self.newton_step);
                let ls = self
                    .svd
                    .solve(
                        self.scaled.as_slice(),
                        s,
                        s,
                        &self.svd_rhs,
                        f64::EPSILON * s as f64,
                        &mut self.newton_step,
                    )
                    .ok_or(StepError::NonFiniteOutput)?;
                diagnostics.used_svd = true;
                diagnostics.rank = ls.rank;
                diagnostics.condition = ls.condition;
            }
            for i in 0..s {
                self.z[i] += self.newton_step[i] * self.column_scale[i];
            }
            diagnostics.iterations += 1;
            self.evaluate_residual(q0, y0);
            norm = amax(self.residual.as_slice());
            self.record(norm);
        }
        diagnostics.residual = norm;
        let u =
            Inputs::from_slice(&self.z.as_slice()[n..n + l]).ok_or(StepError::NonFiniteOutput)?;
        if !u.iter().all(|x| x.is_finite()) {
            return Err(StepError::NonFiniteOutput);
        }
        self.last_u.copy_from_slice(&u);
        self.last_lambda
            .copy_from_slice(&self.z.as_slice()[n + l..]);
        Ok(Command { u, diagnostics })
    }

    fn reset(&mut self) {
        self.last_u.fill(0.0);
        self.last_lambda.fill(0.0);
        self.history_len = 0;
    }
}

/// The frame rows' part of the servo equation (SPEC §2) at y, with
/// q = q0 + h y, into `out[row]`:
///
/// ```text
/// s_q(q) (y - y0) / h + (d/dt s_q)(q, y) y + K_D s_q(q) y + K_P s(q)
/// ```
///
/// s_q v and (d/dt s_q) y = y^T s_qq y are
/// the derivatives of s(q + r v) and s(q + r y) in r at r = 0, by dual
/// numbers over the scalar T (f64 for the residual, a dual y for its
/// Jacobian).
#[allow(clippy::too_many_arguments)]
fn frame_rows<T: Real>(
    frames: &FrameOutputs,
    q0: &[f64],
    y0: &[f64],
    y: &[T],
    h: f64,
    kd: f64,
    kp: f64,
    out: &mut [T],
) {
    let n = q0.len();
    let zero = T::from(0.0);
    let mut along_y = [Dual2::from_re(zero); MAX_N];
    let mut along_dy = [Dual::from_re(zero); MAX_N];
    for i in 0..n {
        let q = y[i] * h + q0[i];
        along_y[i] = Dual2::new(q, y[i], zero);
        along_dy[i] = Dual::new(q, y[i] - y0[i]);
    }
    let l = out.len();
    let mut second = [Dual2::from_re(zero); MAX_L];
    let mut first = [Dual::from_re(zero); MAX_L];
    frames.evaluate(&along_y[..n], &mut second[..l]);
    frames.evaluate(&along_dy[..n], &mut first[..l]);
    for (row, _) in &frames.rows {
        let (s2, s1) = (&second[*row], &first[*row]);
        out[*row] = s1.eps / h + s2.v2 + s2.v1 * kd + s2.re * kp;
    }
}

/// out[..n] = M v for the column-major n x n M, column by column.
#[inline(always)]
fn mass_times(mass: &[f64], v: &[f64], out: &mut [f64], n: usize) {
    let (mass, v, out) = (&mass[..n * n], &v[..n], &mut out[..n]);
    for o in out.iter_mut() {
        *o = 0.0;
    }
    for (column, vj) in mass.chunks_exact(n).zip(v) {
        for (o, mij) in out.iter_mut().zip(column) {
            *o += mij * vj;
        }
    }
}

/// 2^-ceil(log2 x), read off the exponent bits (no libm calls): the power
/// of two that brings x into (0.5, 1]. 1 for zero, subnormal, non-finite
/// or out-of-range x.
fn power_of_two_scale(x: f64) -> f64 {
    if !x.is_normal() || x < 0.0 {
        return 1.0;
    }
    let bits = x.to_bits();
    let exponent = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let exact = bits & ((1 << 52) - 1) == 0;
    let ceil_log2 = if exact { exponent } else { exponent + 1 };
    let biased = 1023 - ceil_log2;
    if (1..=2046).contains(&biased) {
        f64::from_bits((biased as u64) << 52)
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::power_of_two_scale;
    use super::BackwardEuler;
    use ctc_shared::scenario::Scenario;

    /// The acrobot from URDF with its tip's height and horizontal position
    /// as outputs (nonlinear s(q)), both joints driven.
    fn tip_scenario() -> Scenario {
        let urdf = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/urdf/double_pendulum.urdf"
        );
        let text = format!(
            r#"
name = "tip"
[model]
urdf = "{urdf}"
[model.robot]
actuated = ["shoulder", "elbow"]
[[model.robot.outputs]]
frame = "tip"
coordinate = "z"
[[model.robot.outputs]]
frame = "tip"
along = [3.0, 0.0, 4.0]
weight = 0.8
[task]
kind = "outputs"
[trajectory]
kind = "quintic"
from = 0.2
to = 0.3
duration = 1.0
[controller]
method = "backward-euler"
kp = 4.0
kd = 4.0
[timing]
h = 0.01
horizon = 1.0
"#
        );
        Scenario::from_toml(&text, "/tmp/tip.toml").expect("the tip scenario loads")
    }

    /// The servo rows of the Newton Jacobian (second and third derivatives
    /// of s(q) among them) equal central differences of the residual.
    #[test]
    fn frame_rows_of_the_jacobian_are_the_residuals_derivative() {
        let scenario = tip_scenario();
        let c = &scenario.controller;
        let mut be = BackwardEuler::new(
            scenario.model(),
            scenario.servo(),
            c.kp,
            c.kd,
            scenario.h,
            c.newton,
        );
        let (n, l) = (2, 2);
        let (q0, y0) = ([0.4, -0.9], [0.7, -1.3]);
        let z = [0.9, -1.1, 3.0, -2.0];
        let t = 0.3;
        {
            let (p, rest) = be.desired.split_at_mut(l);
            let (v, a) = rest.split_at_mut(l);
            be.servo.desired(t, p, v, a);
        }
        be.z.as_mut_slice().copy_from_slice(&z);
        be.evaluate_residual(&q0, &y0);
        // SPEC §2's servo row from the servo's own sigma, sigma_q and
        // (d/dt sigma_q) q' (one Jet pass, not the residual's nested duals).
        let h = scenario.h;
        let y = [z[0], z[1]];
        let q = [q0[0] + h * y[0], q0[1] + h * y[1]];
        let (mut s_q, mut bias, mut sigma) = ([0.0; 4], [0.0; 2], [0.0; 2]);
        be.servo.jacobian_and_bias(&q, &y, &mut s_q, &mut bias);
        be.servo.sigma(&q, t, &mut sigma);
        for k in 0..l {
            let (w, zd) = (be.servo.weights[k], &be.servo.desired[k]);
            let row = |v: &[f64]| s_q[k] * v[0] + s_q[l + k] * v[1];
            let dy = [y[0] - y0[0], y[1] - y0[1]];
            let expected = row(&dy) / h + bias[k] - w * zd.acceleration(t)
                + c.kd * (row(&y) - w * zd.velocity(t))
                + c.kp * sigma[k];
            let got = be.residual[n + k];
            assert!(
                (got - expected).abs() <= 1e-12 * (1.0 + expected.abs()),
                "servo row {k}: {got} vs {expected}"
            );
        }
        be.evaluate_jacobian(&q0, &y0);
        let jacobian = be.jacobian.clone();
        let residual = |be: &mut BackwardEuler, z: &[f64]| {
            be.z.as_mut_slice().copy_from_slice(z);
            be.evaluate_residual(&q0, &y0);
            be.residual.clone()
        };
        let mut worst = 0.0_f64;
        for c in 0..n {
            let step = 1e-6;
            let (mut plus, mut minus) = (z, z);
            plus[c] += step;
            minus[c] -= step;
            let d = (residual(&mut be, &plus) - residual(&mut be, &minus)) / (2.0 * step);
            for row in n..n + l {
                let e = (d[row] - jacobian[(row, c)]).abs() / (1.0 + d[row].abs());
                worst = worst.max(e);
            }
        }
        assert!(
            worst < 1e-6,
            "servo rows differ from the residual's derivative by {worst:e}"
        );
        // Not the linear servo's S (1/h + K_D + h K_P): the curvature terms are there.
        let s_q = be
            .servo
            .jacobian(&[q0[0] + 0.01 * z[0], q0[1] + 0.01 * z[1]]);
        let scale = 1.0 / 0.01 + 4.0 + 0.01 * 4.0;
        let linear = (jacobian[(n, 0)] - s_q[(0, 0)] * scale).abs();
        assert!(
            linear > 1e-3,
            "the frame rows are only S's scaling: {linear:e}"
        );
    }

    #[test]
    fn power_of_two_scale_brings_values_into_half_to_one() {
        for x in [
            1.0,
            0.5,
            0.75,
            3.0,
            4.0,
            1e-300,
            1e300,
            123.456,
            1.0 + f64::EPSILON,
        ] {
            let scaled = x * power_of_two_scale(x);
            assert!(scaled > 0.5 && scaled <= 1.0, "{x}: {scaled}");
        }
        for x in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-310] {
            assert_eq!(power_of_two_scale(x), 1.0, "{x}");
        }
    }
}
