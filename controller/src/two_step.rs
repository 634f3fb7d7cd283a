//! The 2-step method of Lagrange multipliers (paper 55, 56, SPEC §2): the
//! internal dynamics projected by V = null(H^T)^T, joined to the constraint
//! and the servo constraint, solved for (q'', lambda) by the SVD
//! pseudo-inverse; then u = H^+ (M q'' + C + phi_q^T lambda - Q).
//!
//! Rank tolerance: singular values at or below `rank_tolerance * sigma_max`
//! count as zero (the minimum-norm least-squares answer ignores them). The
//! matrix is rank deficient in the non-collocated cases by construction;
//! the least-squares answer there is what the paper's A and B come from.

use ctc_shared::dense::Svd;
use ctc_shared::servo::ServoRows;
use ctc_shared::{AnyModel, Equations, Inputs, ModelData, Servo, Sizes};
use nalgebra::{DMatrix, DVector};

use crate::command::{usable, Command, Controller, Diagnostics, StepError};
use crate::solve::InputProjection;

/// Unknowns (q'', lambda), n + m; rows (n - l) + m + l.
pub struct TwoStepMlm<Mo: Equations = AnyModel> {
    model: Mo,
    data: ModelData,
    servo: Servo,
    kp: f64,
    kd: f64,
    rank_tolerance: f64,
    /// V and H^+, computed once when H is constant.
    projection: InputProjection,
    projection_ready: bool,
    a: DMatrix<f64>,
    b: DVector<f64>,
    x: DVector<f64>,
    svd: Svd,
    /// V M and the force balance, scratch.
    force: Vec<f64>,
    /// The servo rows and their target at the step's state.
    servo_rows: ServoRows,
}

impl<Mo: Equations> TwoStepMlm<Mo> {
    pub fn new(model: Mo, servo: Servo, kp: f64, kd: f64, rank_tolerance: f64) -> Self {
        let Sizes { n, m, l } = model.sizes();
        let k = n + m;
        let data = ModelData::new(&model);
        let mut projection = InputProjection::new(n, l);
        let projection_ready = data.structure.constant_input && projection.update(&data.input);
        let servo_rows = ServoRows::new(&servo);
        TwoStepMlm {
            model,
            data,
            servo,
            kp,
            kd,
            rank_tolerance,
            projection,
            projection_ready,
            a: DMatrix::zeros(k, k),
            b: DVector::zeros(k),
            x: DVector::zeros(k),
            svd: Svd::new(k, k),
            force: vec![0.0; n],
            servo_rows,
        }
    }

    /// The system matrix of the last step (for analysis).
    pub fn matrix(&self) -> &DMatrix<f64> {
        &self.a
    }
}

impl<Mo: Equations> Controller for TwoStepMlm<Mo> {
    fn step(&mut self, q: &[f64], qd: &[f64], t: f64) -> Result<Command, StepError> {
        let Sizes { n, m, l } = self.data.sizes;
        if !usable(q, qd, t, n) {
            return Err(StepError::NonFiniteInput);
        }
        let d = &mut self.data;
        d.acceleration_terms(&self.model, q, qd);
        if !d.structure.constant_input && !self.projection.update(&d.input) {
            return Err(StepError::Singular {
                condition: f64::INFINITY,
            });
        }
        if d.structure.constant_input && !self.projection_ready {
            return Err(StepError::Singular {
                condition: f64::INFINITY,
            });
        }
        let p = n - l;
        let k = n + m;
        // Column-major k x k on slices: row r of column j at j * k + r; V is
        // p x n, M n x n, phi_q m x n, S l x n (the sums in the same order
        // as the matrix products).
        let v = self.projection.null_rows.as_slice();
        let (mass, jacobian) = (d.mass.as_slice(), d.constraint_jacobian.as_slice());
        let (applied, coupling) = (d.applied.as_slice(), d.coupling.as_slice());
        let a = self.a.as_mut_slice();
        let b = self.b.as_mut_slice();
        a.fill(0.0);
        for r in 0..p {
            let vr = |kk: usize| v[kk * p + r];
            for j in 0..n {
                let mj = &mass[j * n..(j + 1) * n];
                a[j * k + r] = (0..n).map(|kk| vr(kk) * mj[kk]).sum();
            }
            for i in 0..m {
                a[(n + i) * k + r] = (0..n).map(|kk| vr(kk) * jacobian[kk * m + i]).sum();
            }
            b[r] = (0..n).map(|kk| vr(kk) * (applied[kk] - coupling[kk])).sum();
        }
        for i in 0..m {
            for j in 0..n {
                a[j * k + p + i] = jacobian[j * m + i];
            }
            b[p + i] = -d.constraint_bias[i];
        }
        let selection = self.servo_rows.evaluate(
            &self.servo,
            q,
            qd,
            t,
            self.kp,
            self.kd,
            &mut self.b.as_mut_slice()[p + m..],
        );
        for j in 0..n {
            a[j * k + p + m..j * k + p + m + l].copy_from_slice(&selection[j * l..(j + 1) * l]);
        }

        let solution = self
            .svd
            .solve(
                self.a.as_slice(),
                k,
                k,
                self.b.as_slice(),
                self.rank_tolerance,
                self.x.as_mut_slice(),
            )
            .ok_or(StepError::NonFiniteOutput)?;
        // u = H^+ (M q'' + C + phi_q^T lambda - Q).
        let (qdd, lambda) = self.x.as_slice().split_at(n);
        let (mass, jacobian) = (d.mass.as_slice(), d.constraint_jacobian.as_slice());
        for i in 0..n {
            let mut f = d.coupling[i] - d.applied[i];
            for j in 0..n {
                f += mass[j * n + i] * qdd[j];
            }
            for c in 0..m {
                f += jacobian[i * m + c] * lambda[c];
            }
            self.force[i] = f;
        }
        let mut u = Inputs::zeros(l);
        self.projection.least_squares(&self.force, &mut u);
        if !u.iter().all(|x| x.is_finite()) {
            return Err(StepError::NonFiniteOutput);
        }
        let mut residual = 0.0_f64;
        let (a, x) = (self.a.as_slice(), self.x.as_slice());
        for r in 0..k {
            let ax: f64 = (0..k).map(|j| a[j * k + r] * x[j]).sum();
            residual = residual.max((ax - self.b[r]).abs());
        }
        Ok(Command {
            u,
            diagnostics: Diagnostics {
                iterations: 0,
                residual,
                condition: solution.condition,
                rank: solution.rank,
                used_svd: true,
            },
        })
    }

    fn reset(&mut self) {}
}
