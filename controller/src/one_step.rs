//! The 1-step method of Lagrange multipliers (paper 57, SPEC §2): one square
//! system of size n+m+l in (q'', lambda, u), solved by LU:
//!
//! ```text
//! [ M      phi_q^T  -H ] [q''   ]   [ Q - C                      ]
//! [ phi_q  0         0 ] [lambda] = [ -gamma                     ]
//! [ S      0         0 ] [u     ]   [ w zd'' - K_D sigma' - K_P sigma ]
//! ```

use ctc_shared::dense::Lu;
use ctc_shared::{AnyModel, Equations, Inputs, LinearServo, ModelData, Sizes};
use nalgebra::{DMatrix, DVector};

use crate::command::{usable, Command, Controller, Diagnostics, StepError};

pub struct OneStepMlm<Mo: Equations = AnyModel> {
    model: Mo,
    data: ModelData,
    servo: LinearServo,
    kp: f64,
    kd: f64,
    singular_condition: f64,
    /// The hyper-matrix and right-hand side, assembled in place each step.
    a: DMatrix<f64>,
    b: DVector<f64>,
    lu: Lu,
}

impl<Mo: Equations> OneStepMlm<Mo> {
    /// `singular_condition`: above this condition estimate the step reports `Singular`.
    pub fn new(model: Mo, servo: LinearServo, kp: f64, kd: f64, singular_condition: f64) -> Self {
        let Sizes { n, m, l } = model.sizes();
        let s = n + m + l;
        OneStepMlm {
            data: ModelData::new(&model),
            model,
            servo,
            kp,
            kd,
            singular_condition,
            a: DMatrix::zeros(s, s),
            b: DVector::zeros(s),
            lu: Lu::new(s),
        }
    }

    /// The hyper-matrix of the last step (for analysis).
    pub fn matrix(&self) -> &DMatrix<f64> {
        &self.a
    }

    fn assemble(&mut self, q: &[f64], qd: &[f64], t: f64) {
        let Sizes { n, m, l } = self.data.sizes;
        let d = &mut self.data;
        d.acceleration_terms(&self.model, q, qd);
        // Column-major s x s, written by columns on slices.
        let s = n + m + l;
        let a = self.a.as_mut_slice();
        a.fill(0.0);
        let (mass, jacobian) = (d.mass.as_slice(), d.constraint_jacobian.as_slice());
        let selection = self.servo.selection.as_slice();
        for j in 0..n {
            let column = &mut a[j * s..(j + 1) * s];
            column[..n].copy_from_slice(&mass[j * n..(j + 1) * n]);
            column[n..n + m].copy_from_slice(&jacobian[j * m..(j + 1) * m]);
            column[n + m..].copy_from_slice(&selection[j * l..(j + 1) * l]);
        }
        for c in 0..m {
            let column = &mut a[(n + c) * s..(n + c) * s + n];
            for (i, v) in column.iter_mut().enumerate() {
                *v = jacobian[i * m + c];
            }
        }
        for (k, h) in d.input.as_slice().chunks_exact(n).enumerate() {
            let column = &mut a[(n + m + k) * s..(n + m + k) * s + n];
            for (v, hik) in column.iter_mut().zip(h) {
                *v = -hik;
            }
        }
        let b = self.b.as_mut_slice();
        for ((bi, applied), coupling) in b[..n]
            .iter_mut()
            .zip(d.applied.as_slice())
            .zip(d.coupling.as_slice())
        {
            *bi = applied - coupling;
        }
        for (bi, gamma) in b[n..n + m].iter_mut().zip(d.constraint_bias.as_slice()) {
            *bi = -gamma;
        }
        self.servo.target_acceleration(
            q,
            qd,
            t,
            self.kp,
            self.kd,
            &mut self.b.as_mut_slice()[n + m..],
        );
    }
}

impl<Mo: Equations> Controller for OneStepMlm<Mo> {
    fn step(&mut self, q: &[f64], qd: &[f64], t: f64) -> Result<Command, StepError> {
        let Sizes { n, m, l } = self.data.sizes;
        if !usable(q, qd, t, n) {
            return Err(StepError::NonFiniteInput);
        }
        self.assemble(q, qd, t);
        let s = n + m + l;
        if !self.lu.factor(self.a.as_slice(), s) {
            return Err(StepError::Singular {
                condition: f64::INFINITY,
            });
        }
        let condition = self.lu.condition();
        if condition > self.singular_condition {
            return Err(StepError::Singular { condition });
        }
        self.lu.solve(self.b.as_mut_slice());
        let u =
            Inputs::from_slice(&self.b.as_slice()[n + m..]).ok_or(StepError::NonFiniteOutput)?;
        if !u.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFiniteOutput);
        }
        Ok(Command {
            u,
            diagnostics: Diagnostics {
                condition,
                rank: s as u32,
                ..Diagnostics::default()
            },
        })
    }

    fn reset(&mut self) {}
}
