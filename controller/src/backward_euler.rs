//! Backward-Euler direct discretization of the control law (paper 49-54,
//! SPEC §2), solved by Newton-Raphson with an analytic Jacobian.
//!
//! Unknowns z = [q_i, y_i, u_i, lambda_i] (2n + l + m). Given the measured
//! (q_{i-1}, y_{i-1}) at t_{i-1} and t_i = t_{i-1} + h:
//!
//! ```text
//! F1 = q - q0 - h y
//! F2 = M(q)(y - y0) - h [Q(q) + H(q) u - C(q, y) - phi_q(q)^T lambda]
//! F3 = phi(q)
//! F4 = sigma_q (y - y0)/h + (d/dt sigma_q) y + c' + K_D (sigma_q y + c) + K_P sigma
//! ```
//!
//! Warm start: q = q0 + h y0, y = y0, u and lambda from the previous step.
//! When the Jacobian's condition estimate exceeds `svd_fallback_condition`
//! the Newton step is the SVD least-squares step instead of the LU one.

use ctc_shared::scenario::NewtonSettings;
use ctc_shared::{Matrix, Model, ServoConstraint, Vector};

use crate::command::{Command, Controller, Diagnostics, StepError};
use crate::solve::SquareSolve;

/// How many residuals of the last step are kept for inspection.
pub const RESIDUAL_HISTORY: usize = 16;

/// `Z` = 2n + l + m.
pub struct BackwardEuler<Mo, Se, const N: usize, const M: usize, const L: usize, const Z: usize> {
    model: Mo,
    servo: Se,
    kp: f64,
    kd: f64,
    h: f64,
    settings: NewtonSettings,
    /// Newton workspace, allocated once: unknowns, residual, Jacobian.
    z: Vector<Z>,
    residual: Vector<Z>,
    jacobian: Matrix<Z, Z>,
    /// Warm start for u and lambda.
    last_u: Vector<L>,
    last_lambda: Vector<M>,
    history: [f64; RESIDUAL_HISTORY],
    history_len: usize,
}

impl<Mo, Se, const N: usize, const M: usize, const L: usize, const Z: usize>
    BackwardEuler<Mo, Se, N, M, L, Z>
where
    Mo: Model<N, M, L>,
    Se: ServoConstraint<N, L>,
    Matrix<Z, Z>: SquareSolve<Z>,
{
    pub fn new(model: Mo, servo: Se, kp: f64, kd: f64, h: f64, settings: NewtonSettings) -> Self {
        const { assert!(Z == 2 * N + L + M, "Z must be 2n + l + m") };
        Self {
            model,
            servo,
            kp,
            kd,
            h,
            settings,
            z: Vector::zeros(),
            residual: Vector::zeros(),
            jacobian: Matrix::zeros(),
            last_u: Vector::zeros(),
            last_lambda: Vector::zeros(),
            history: [0.0; RESIDUAL_HISTORY],
            history_len: 0,
        }
    }

    /// Infinity norms of the residual of the last step: before the first
    /// iteration, then after each.
    pub fn residual_history(&self) -> &[f64] {
        &self.history[..self.history_len]
    }

    /// The Newton Jacobian at the last iterate of the last step (for analysis).
    pub fn jacobian(&self) -> &Matrix<Z, Z> {
        &self.jacobian
    }

    /// The predicted state [q_i, y_i] of the last step's solution.
    pub fn predicted_state(&self) -> (Vector<N>, Vector<N>) {
        (
            self.z.fixed_rows::<N>(0).into(),
            self.z.fixed_rows::<N>(N).into(),
        )
    }

    fn split(z: &Vector<Z>) -> (Vector<N>, Vector<N>, Vector<L>, Vector<M>) {
        (
            z.fixed_rows::<N>(0).into(),
            z.fixed_rows::<N>(N).into(),
            z.fixed_rows::<L>(2 * N).into(),
            z.fixed_rows::<M>(2 * N + L).into(),
        )
    }

    fn evaluate_residual(&mut self, q0: &Vector<N>, y0: &Vector<N>, t: f64) {
        let (q, y, u, lambda) = Self::split(&self.z);
        let (h, m) = (self.h, &self.model);
        let sigma_q = self.servo.jacobian(&q, t);
        let f2 = m.mass(&q) * (y - y0)
            - (m.applied_forces(&q) + m.input_matrix(&q) * u
                - m.coupling_forces(&q, &y)
                - m.constraint_jacobian(&q).transpose() * lambda)
                * h;
        let f4 = sigma_q * (y - y0) / h
            + self.servo.acceleration_bias(&q, &y, t)
            + (sigma_q * y + self.servo.time_rate(&q, t)) * self.kd
            + self.servo.sigma(&q, t) * self.kp;
        let r = &mut self.residual;
        r.fixed_rows_mut::<N>(0).copy_from(&(q - q0 - y * h));
        r.fixed_rows_mut::<N>(N).copy_from(&f2);
        r.fixed_rows_mut::<M>(2 * N).copy_from(&m.constraint(&q));
        r.fixed_rows_mut::<L>(2 * N + M).copy_from(&f4);
    }

    fn evaluate_jacobian(&mut self, y0: &Vector<N>, t: f64) {
        let (q, y, u, lambda) = Self::split(&self.z);
        let (h, m) = (self.h, &self.model);
        let (c_q, c_y) = m.coupling_forces_derivatives(&q, &y);
        let phi_q = m.constraint_jacobian(&q);
        let sigma_q = self.servo.jacobian(&q, t);
        let w = (y - y0) / h + y * self.kd;
        let (servo_q, servo_y) = self.servo.level_derivatives(&q, &y, &w, self.kd, t);
        let identity = Matrix::<N, N>::identity();

        let j = &mut self.jacobian;
        j.fill(0.0);
        // Rows F1 (columns q, y).
        j.fixed_view_mut::<N, N>(0, 0).copy_from(&identity);
        j.fixed_view_mut::<N, N>(0, N).copy_from(&(-identity * h));
        // Rows F2 (columns q, y, u, lambda).
        let f2_q = m.mass_times_derivative(&q, &(y - y0))
            - (m.applied_forces_derivative(&q) + m.input_times_derivative(&q, &u)
                - c_q
                - m.constraint_force_derivative(&q, &lambda))
                * h;
        j.fixed_view_mut::<N, N>(N, 0).copy_from(&f2_q);
        j.fixed_view_mut::<N, N>(N, N)
            .copy_from(&(m.mass(&q) + c_y * h));
        j.fixed_view_mut::<N, L>(N, 2 * N)
            .copy_from(&(-m.input_matrix(&q) * h));
        j.fixed_view_mut::<N, M>(N, 2 * N + L)
            .copy_from(&(phi_q.transpose() * h));
        // Rows F3 (columns q).
        j.fixed_view_mut::<M, N>(2 * N, 0).copy_from(&phi_q);
        // Rows F4 (columns q, y).
        j.fixed_view_mut::<L, N>(2 * N + M, 0)
            .copy_from(&(servo_q + sigma_q * self.kp));
        j.fixed_view_mut::<L, N>(2 * N + M, N)
            .copy_from(&(sigma_q / h + servo_y + sigma_q * self.kd));
    }

    fn record(&mut self, residual: f64) {
        if self.history_len < RESIDUAL_HISTORY {
            self.history[self.history_len] = residual;
            self.history_len += 1;
        }
    }
}

impl<Mo, Se, const N: usize, const M: usize, const L: usize, const Z: usize> Controller<N, L>
    for BackwardEuler<Mo, Se, N, M, L, Z>
where
    Mo: Model<N, M, L>,
    Se: ServoConstraint<N, L>,
    Matrix<Z, Z>: SquareSolve<Z>,
{
    fn step(&mut self, q0: &Vector<N>, y0: &Vector<N>, t0: f64) -> Result<Command<L>, StepError> {
        if !q0.iter().chain(y0.iter()).all(|x| x.is_finite()) || !t0.is_finite() {
            return Err(StepError::NonFiniteInput);
        }
        let t = t0 + self.h;
        self.z.fixed_rows_mut::<N>(0).copy_from(&(q0 + y0 * self.h));
        self.z.fixed_rows_mut::<N>(N).copy_from(y0);
        self.z.fixed_rows_mut::<L>(2 * N).copy_from(&self.last_u);
        self.z
            .fixed_rows_mut::<M>(2 * N + L)
            .copy_from(&self.last_lambda);
        self.history_len = 0;

        self.evaluate_residual(q0, y0, t);
        let mut norm = self.residual.amax();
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
            self.evaluate_jacobian(y0, t);
            // Equilibrate: the rows mix units (positions, momenta per h, the
            // servo per h^2), which inflates the condition estimate by orders
            // of magnitude and would send regular steps to the SVD path.
            let (scaled, row_scale, column_scale) = equilibrate(&self.jacobian);
            let rhs = -self.residual.component_mul(&row_scale);
            let (lu_step, condition) = scaled.lu_solve(&rhs);
            let step = match lu_step {
                Some(w) if condition <= self.settings.svd_fallback_condition => {
                    diagnostics.rank = Z as u32;
                    diagnostics.condition = condition;
                    w.component_mul(&column_scale)
                }
                _ => {
                    let ls = scaled
                        .svd_solve(&rhs, f64::EPSILON * Z as f64)
                        .ok_or(StepError::NonFiniteOutput)?;
                    diagnostics.used_svd = true;
                    diagnostics.rank = ls.rank;
                    diagnostics.condition = ls.condition;
                    ls.x.component_mul(&column_scale)
                }
            };
            self.z += step;
            diagnostics.iterations += 1;
            self.evaluate_residual(q0, y0, t);
            norm = self.residual.amax();
            self.record(norm);
        }
        diagnostics.residual = norm;
        let (_, _, u, lambda) = Self::split(&self.z);
        if !u.iter().all(|x| x.is_finite()) {
            return Err(StepError::NonFiniteOutput);
        }
        self.last_u = u;
        self.last_lambda = lambda;
        Ok(Command { u, diagnostics })
    }

    fn reset(&mut self) {
        self.last_u = Vector::zeros();
        self.last_lambda = Vector::zeros();
        self.history_len = 0;
    }
}

/// Row then column scaling by powers of two (exact in floating point) so
/// that every row and column has its largest entry in [0.5, 1]: returns
/// (D_r J D_c, D_r, D_c). A zero row or column keeps scale 1.
fn equilibrate<const Z: usize>(j: &Matrix<Z, Z>) -> (Matrix<Z, Z>, Vector<Z>, Vector<Z>) {
    let rows = Vector::<Z>::from_fn(|i, _| power_of_two_scale(j.row(i).amax()));
    let mut scaled = *j;
    for i in 0..Z {
        scaled.row_mut(i).scale_mut(rows[i]);
    }
    let columns = Vector::<Z>::from_fn(|c, _| power_of_two_scale(scaled.column(c).amax()));
    for c in 0..Z {
        scaled.column_mut(c).scale_mut(columns[c]);
    }
    (scaled, rows, columns)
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
