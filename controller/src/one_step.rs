//! The 1-step method of Lagrange multipliers (paper 57, SPEC §2): one square
//! system of size n+m+l in (q'', lambda, u):
//!
//! ```text
//! [ M      phi_q^T  -H ] [q''   ]   [ Q - C                      ]
//! [ phi_q  0         0 ] [lambda] = [ -gamma                     ]
//! [ S      0         0 ] [u     ]   [ w zd'' - K_D sigma' - K_P sigma ]
//! ```
//!
//! For a constant M the hyper-matrix is inverted by blocks through the
//! Schur complement of M (see [`Blocks`]): the inverse is explicit at
//! O((n + k)^2 k) cost with k = m + l, and with it the condition number
//! ||A||_1 ||A^-1||_1 is exact. For a q-dependent M the assembled matrix is
//! factored by LU with its condition number from the factors.

use ctc_shared::by_size;
use ctc_shared::dense::Lu;
use ctc_shared::servo::ServoRows;
use ctc_shared::{AnyModel, Equations, Inputs, ModelData, Servo, Sizes};
use nalgebra::{DMatrix, DVector};

use crate::command::{usable, Command, Controller, Diagnostics, StepError};

pub struct OneStepMlm<Mo: Equations = AnyModel> {
    model: Mo,
    data: ModelData,
    servo: Servo,
    kp: f64,
    kd: f64,
    singular_condition: f64,
    /// The right-hand side [Q - C; -gamma; servo target].
    b: DVector<f64>,
    /// The assembled hyper-matrix and its factors (a q-dependent M).
    a: DMatrix<f64>,
    lu: Lu,
    /// The block inverse (a constant, regular M, a linear servo).
    blocks: Option<Blocks>,
    /// The servo rows and their target at the step's state.
    servo_rows: ServoRows,
}

impl<Mo: Equations> OneStepMlm<Mo> {
    /// `singular_condition`: above this condition number the step reports `Singular`.
    pub fn new(model: Mo, servo: Servo, kp: f64, kd: f64, singular_condition: f64) -> Self {
        let Sizes { n, m, l } = model.sizes();
        let s = n + m + l;
        let data = ModelData::new(&model);
        let st = data.structure;
        let blocks = if st.constant_mass && servo.is_linear() {
            Blocks::new(
                &data,
                &servo.selection,
                st.affine_constraints && st.constant_input,
            )
        } else {
            None
        };
        let servo_rows = ServoRows::new(&servo);
        OneStepMlm {
            data,
            model,
            servo,
            kp,
            kd,
            singular_condition,
            b: DVector::zeros(s),
            a: if blocks.is_some() {
                DMatrix::zeros(0, 0)
            } else {
                DMatrix::zeros(s, s)
            },
            lu: Lu::new(s),
            blocks,
            servo_rows,
        }
    }

    /// The hyper-matrix of the last step, assembled from its terms (for
    /// analysis; allocates).
    pub fn matrix(&self) -> DMatrix<f64> {
        let Sizes { n, m, l } = self.data.sizes;
        let mut a = DMatrix::zeros(n + m + l, n + m + l);
        assemble(
            &self.data,
            self.servo_rows.rows(&self.servo),
            a.as_mut_slice(),
        );
        a
    }

    /// M, C, Q, H, phi_q, gamma at (q, q') and the right-hand side.
    fn terms(&mut self, q: &[f64], qd: &[f64], t: f64) {
        let Sizes { n, m, .. } = self.data.sizes;
        let d = &mut self.data;
        d.acceleration_terms(&self.model, q, qd);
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
        self.servo_rows
            .evaluate(&self.servo, q, qd, t, self.kp, self.kd, &mut b[n + m..]);
    }
}

/// The hyper-matrix of `data`'s terms and the servo rows `selection`
/// (sigma_q, l x n) into `a` (column-major s x s, zeroed here).
fn assemble(data: &ModelData, selection: &[f64], a: &mut [f64]) {
    let Sizes { n, m, l } = data.sizes;
    let s = n + m + l;
    a.fill(0.0);
    let (mass, jacobian) = (data.mass.as_slice(), data.constraint_jacobian.as_slice());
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
    for (k, h) in data.input.as_slice().chunks_exact(n).enumerate() {
        let column = &mut a[(n + m + k) * s..(n + m + k) * s + n];
        for (v, hik) in column.iter_mut().zip(h) {
            *v = -hik;
        }
    }
}

/// The inverse of the hyper-matrix A = [M G; R 0] of a constant, regular
/// M by blocks, with G = [phi_q^T, -H] (n x k) and R = [phi_q; S] (k x n):
///
/// ```text
/// W = -R M^-1 G (k x k),   E = M^-1 G,   F = R M^-1,
/// A^-1 = [ M^-1 + E W^-1 F   -E W^-1 ]
///        [ -W^-1 F            W^-1   ]
/// ```
///
/// A is singular exactly when W is. u is the last l rows of A^-1 b; the
/// other blocks enter ||A^-1||_1 only. The n x k blocks are kept as n x k
/// (R and F transposed), so that every long loop runs over n. When phi_q
/// and H are constant as well (a linear model), all of it is computed once.
struct Blocks {
    n: usize,
    k: usize,
    /// M^-1 and its transpose, n x n, column-major.
    minv: Vec<f64>,
    minv_t: Vec<f64>,
    /// The absolute column sums of M (for ||A||_1).
    mass_columns: Vec<f64>,
    /// G, R^T, E = M^-1 G, F^T, -E W^-1 and (-W^-1 F)^T: n x k, column-major.
    g: Vec<f64>,
    rt: Vec<f64>,
    e: Vec<f64>,
    ft: Vec<f64>,
    tr: Vec<f64>,
    blt: Vec<f64>,
    /// W and W^-1, k x k, column-major.
    w: Vec<f64>,
    winv: Vec<f64>,
    /// phi_q and H constant: the inverse and its condition number are computed once.
    constant: bool,
    /// H constant: the columns of G and E for the inputs are computed once.
    constant_input: bool,
    /// The condition number of the constant inverse, once computed (infinite: singular).
    constant_condition: Option<f64>,
}

impl Blocks {
    /// None when M is singular (the assembled path then decides).
    fn new(data: &ModelData, selection: &DMatrix<f64>, constant: bool) -> Option<Self> {
        let Sizes { n, m, l } = data.sizes;
        let k = m + l;
        let mut lu = Lu::new(n);
        if !lu.factor(data.mass.as_slice(), n) {
            return None;
        }
        let mut minv = vec![0.0; n * n];
        for (j, column) in minv.chunks_exact_mut(n).enumerate() {
            column[j] = 1.0;
            lu.solve(column);
        }
        if !minv.iter().all(|v| v.is_finite()) {
            return None;
        }
        let minv_t = (0..n * n).map(|e| minv[(e % n) * n + e / n]).collect();
        let mass_columns = data
            .mass
            .as_slice()
            .chunks_exact(n)
            .map(|c| c.iter().map(|v| v.abs()).sum())
            .collect();
        let block = || vec![0.0; n * k];
        let mut blocks = Blocks {
            n,
            k,
            minv,
            minv_t,
            mass_columns,
            g: block(),
            rt: block(),
            e: block(),
            ft: block(),
            tr: block(),
            blt: block(),
            w: vec![0.0; k * k],
            winv: vec![0.0; k * k],
            constant,
            constant_input: data.structure.constant_input,
            constant_condition: None,
        };
        // The columns of S (always constant) and of H (when constant).
        blocks.input_columns(data, selection, true);
        Some(blocks)
    }

    /// The columns m.. of R^T (S^T) and, when `with_s` or H depends on q,
    /// of G (-H), and their E and F^T columns.
    fn input_columns(&mut self, data: &ModelData, selection: &DMatrix<f64>, with_s: bool) {
        let (n, k) = (self.n, self.k);
        let Sizes { m, l, .. } = data.sizes;
        for (g, h) in self.g[m * n..k * n].iter_mut().zip(data.input.as_slice()) {
            *g = -h;
        }
        let columns = m * n..k * n;
        times(
            &self.minv,
            &self.g[columns.clone()],
            &mut self.e[columns.clone()],
            n,
            l,
        );
        if with_s {
            let selection = selection.as_slice();
            for c in 0..l {
                for i in 0..n {
                    self.rt[(m + c) * n + i] = selection[i * l + c];
                }
            }
            times(
                &self.minv_t,
                &self.rt[columns.clone()],
                &mut self.ft[columns],
                n,
                l,
            );
        }
    }

    /// Inverts the hyper-matrix of `data`'s terms; its condition number
    /// (infinite when W is singular).
    fn invert(&mut self, data: &ModelData, selection: &DMatrix<f64>) -> f64 {
        if self.constant {
            if let Some(condition) = self.constant_condition {
                return condition;
            }
        }
        if !self.constant_input {
            self.input_columns(data, selection, false);
        }
        let condition = by_size!(self.n, invert_blocks(self, data));
        if self.constant {
            self.constant_condition = Some(condition);
        }
        condition
    }

    /// u = the last l rows of A^-1 b (after a regular `invert`).
    fn inputs(&self, b: &[f64], m: usize, u: &mut [f64]) {
        by_size!(self.n, block_inputs(self, b, m, u))
    }
}

/// The body of `Blocks::invert`, compiled for each n up to 8 and each k
/// up to 4.
#[inline(always)]
fn invert_blocks(this: &mut Blocks, data: &ModelData, n: usize) -> f64 {
    match this.k {
        1 => invert_sized(this, data, n, 1),
        2 => invert_sized(this, data, n, 2),
        3 => invert_sized(this, data, n, 3),
        4 => invert_sized(this, data, n, 4),
        k => invert_sized(this, data, n, k),
    }
}

#[inline(always)]
fn invert_sized(this: &mut Blocks, data: &ModelData, n: usize, k: usize) -> f64 {
    let m = data.sizes.m;
    let jacobian = &data.constraint_jacobian.as_slice()[..m * n];
    let (minv, minv_t) = (&this.minv[..n * n], &this.minv_t[..n * n]);
    let (g, rt) = (&mut this.g[..n * k], &mut this.rt[..n * k]);
    let (e, ft) = (&mut this.e[..n * k], &mut this.ft[..n * k]);
    // The phi_q columns of G = [phi_q^T, -H] and R^T = [phi_q^T, S^T], and
    // of E = M^-1 G and F^T = M^-T R^T (the input columns are kept).
    for c in 0..m {
        for i in 0..n {
            let v = jacobian[i * m + c];
            g[c * n + i] = v;
            rt[c * n + i] = v;
        }
    }
    times(minv, &g[..m * n], &mut e[..m * n], n, m);
    times(minv_t, &rt[..m * n], &mut ft[..m * n], n, m);
    // W = -R E.
    let w = &mut this.w[..k * k];
    for c in 0..k {
        let e = &e[c * n..(c + 1) * n];
        for r in 0..k {
            let rt = &rt[r * n..(r + 1) * n];
            w[c * k + r] = -rt.iter().zip(e).map(|(a, b)| a * b).sum::<f64>();
        }
    }
    if !gauss_jordan(w, &mut this.winv[..k * k], k) {
        return f64::INFINITY;
    }
    let (g, rt, e, ft) = (
        &this.g[..n * k],
        &this.rt[..n * k],
        &this.e[..n * k],
        &this.ft[..n * k],
    );
    let winv = &this.winv[..k * k];
    let (tr, blt) = (&mut this.tr[..n * k], &mut this.blt[..n * k]);
    // TR = -E W^-1 and BL^T = -F^T W^-T, column by column of n.
    for c in 0..k {
        let tr = &mut tr[c * n..(c + 1) * n];
        let blt = &mut blt[c * n..(c + 1) * n];
        tr.fill(0.0);
        blt.fill(0.0);
        for r in 0..k {
            let (a, b) = (winv[c * k + r], winv[r * k + c]);
            let (e, ft) = (&e[r * n..(r + 1) * n], &ft[r * n..(r + 1) * n]);
            for (((t, bl), e), f) in tr.iter_mut().zip(blt.iter_mut()).zip(e).zip(ft) {
                *t -= e * a;
                *bl -= f * b;
            }
        }
    }
    // ||A^-1||_1 over the columns of [TL; BL] (TL = M^-1 - TR F, formed
    // column by column) and of [TR; W^-1].
    let mut inverse = 0.0_f64;
    let mut worst = |sum: f64| {
        if sum.is_nan() || sum > inverse {
            inverse = sum;
        }
    };
    let mut column = [0.0; 8];
    for j in 0..n {
        let mut sum = 0.0;
        let tl = &mut column[..n.min(8)];
        if tl.len() == n {
            tl.copy_from_slice(&minv[j * n..(j + 1) * n]);
            for r in 0..k {
                let f = ft[r * n + j];
                for (t, tr) in tl.iter_mut().zip(&tr[r * n..(r + 1) * n]) {
                    *t -= tr * f;
                }
            }
            sum += tl.iter().map(|v| v.abs()).sum::<f64>();
        } else {
            for i in 0..n {
                let mut v = minv[j * n + i];
                for r in 0..k {
                    v -= tr[r * n + i] * ft[r * n + j];
                }
                sum += v.abs();
            }
        }
        for r in 0..k {
            sum += blt[r * n + j].abs();
        }
        worst(sum);
    }
    for c in 0..k {
        let top: f64 = tr[c * n..(c + 1) * n].iter().map(|v| v.abs()).sum();
        let bottom: f64 = winv[c * k..(c + 1) * k].iter().map(|v| v.abs()).sum();
        worst(top + bottom);
    }
    // ||A||_1: the columns [M; R] and [G; 0].
    let mut norm = 0.0_f64;
    for j in 0..n {
        let r: f64 = (0..k).map(|r| rt[r * n + j].abs()).sum();
        norm = norm.max(this.mass_columns[j] + r);
    }
    for c in 0..k {
        norm = norm.max(g[c * n..(c + 1) * n].iter().map(|v| v.abs()).sum());
    }
    let condition = norm * inverse;
    if condition.is_finite() {
        condition
    } else {
        f64::INFINITY
    }
}

/// inverse := a^-1 for a column-major k x k `a` (destroyed) by Gauss-Jordan
/// elimination with partial pivoting; false when a pivot is zero or not
/// finite (a is singular to working precision, as for an LU).
#[inline(always)]
fn gauss_jordan(a: &mut [f64], inverse: &mut [f64], k: usize) -> bool {
    let (a, inverse) = (&mut a[..k * k], &mut inverse[..k * k]);
    inverse.fill(0.0);
    for i in 0..k {
        inverse[i * k + i] = 1.0;
    }
    for c in 0..k {
        let mut p = c;
        let mut best = a[c * k + c].abs();
        for r in c + 1..k {
            let v = a[c * k + r].abs();
            if v > best {
                best = v;
                p = r;
            }
        }
        if best == 0.0 || !best.is_finite() {
            return false;
        }
        if p != c {
            for j in 0..k {
                a.swap(j * k + c, j * k + p);
                inverse.swap(j * k + c, j * k + p);
            }
        }
        let pivot = a[c * k + c];
        for j in 0..k {
            a[j * k + c] /= pivot;
            inverse[j * k + c] /= pivot;
        }
        for r in 0..k {
            let factor = a[c * k + r];
            if r != c && factor != 0.0 {
                for j in 0..k {
                    let (arc, irc) = (a[j * k + c], inverse[j * k + c]);
                    a[j * k + r] -= factor * arc;
                    inverse[j * k + r] -= factor * irc;
                }
            }
        }
    }
    true
}

/// u = the last l rows of A^-1 b: BL f + W^-1 g in those rows.
#[inline(always)]
fn block_inputs(this: &Blocks, b: &[f64], m: usize, u: &mut [f64], n: usize) {
    let k = this.k;
    let (f, g) = b.split_at(n);
    for (row, uk) in (m..k).zip(u.iter_mut()) {
        let blt = &this.blt[row * n..(row + 1) * n];
        let mut v: f64 = blt.iter().zip(f).map(|(a, b)| a * b).sum();
        for (c, gc) in g.iter().enumerate() {
            v += this.winv[c * k + row] * gc;
        }
        *uk = v;
    }
}

/// out = a x for a column-major n x n `a` and n x k `x`, `out` n x k.
#[inline(always)]
fn times(a: &[f64], x: &[f64], out: &mut [f64], n: usize, k: usize) {
    for c in 0..k {
        let column = &mut out[c * n..(c + 1) * n];
        column.fill(0.0);
        for (j, xj) in x[c * n..(c + 1) * n].iter().enumerate() {
            for (o, aij) in column.iter_mut().zip(&a[j * n..(j + 1) * n]) {
                *o += aij * xj;
            }
        }
    }
}

impl<Mo: Equations> Controller for OneStepMlm<Mo> {
    fn step(&mut self, q: &[f64], qd: &[f64], t: f64) -> Result<Command, StepError> {
        let Sizes { n, m, l } = self.data.sizes;
        if !usable(q, qd, t, n) {
            return Err(StepError::NonFiniteInput);
        }
        self.terms(q, qd, t);
        let s = n + m + l;
        let mut u = Inputs::zeros(l);
        let condition = if let Some(blocks) = &mut self.blocks {
            let condition = blocks.invert(&self.data, &self.servo.selection);
            if condition > self.singular_condition {
                return Err(StepError::Singular { condition });
            }
            blocks.inputs(self.b.as_slice(), m, &mut u);
            condition
        } else {
            assemble(
                &self.data,
                self.servo_rows.rows(&self.servo),
                self.a.as_mut_slice(),
            );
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
            u.copy_from_slice(&self.b.as_slice()[n + m..]);
            condition
        };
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

#[cfg(test)]
mod tests {
    use super::*;
    use ctc_shared::model::crane::{Crane, CraneParameters};
    use ctc_shared::trajectory::Trajectory;

    fn crane() -> Crane {
        Crane {
            p: CraneParameters {
                mc: 10.0,
                mp: 1.0,
                length: 1.0,
                g: 9.81,
            },
        }
    }

    /// The block inverse gives the assembled system's u and its exact
    /// 1-norm condition number, and the exact singularity at rest.
    #[test]
    fn blocks_agree_with_the_assembled_hyper_matrix() {
        for row in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
            let desired = Trajectory::Constant { value: 0.1 };
            let servo = Servo::single(&row, 1.0, desired);
            let mut controller = OneStepMlm::new(crane(), servo, 4.0, 4.0, 1e12);
            assert!(controller.blocks.is_some());
            for tilt in [0.3_f64, -0.7, 1.2] {
                let q = [0.2, 0.2 + tilt.sin(), -tilt.cos()];
                let qd = [0.1, -0.4, 0.3];
                let command = controller.step(&q, &qd, 0.5).expect("regular");
                let a = controller.matrix();
                let b = controller.b.clone();
                let inverse = a.clone().try_inverse().expect("regular");
                let x = &inverse * &b;
                let u = x[4];
                assert!(
                    (command.u[0] - u).abs() <= 1e-12 * u.abs().max(1.0),
                    "{} vs {u}",
                    command.u[0]
                );
                let norm1 = |m: &DMatrix<f64>| {
                    m.column_iter()
                        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
                        .fold(0.0, f64::max)
                };
                let condition = norm1(&a) * norm1(&inverse);
                let got = command.diagnostics.condition;
                assert!(
                    (got - condition).abs() <= 1e-9 * condition,
                    "{got} vs {condition}"
                );
            }
        }
        // The payload task with the cable vertical: exactly singular.
        let servo = Servo::single(&[0.0, 1.0, 0.0], 1.0, Trajectory::Constant { value: 0.0 });
        let mut controller = OneStepMlm::new(crane(), servo, 4.0, 4.0, 1e12);
        let step = controller.step(&[0.0, 0.0, -1.0], &[0.0; 3], 0.0);
        assert!(
            matches!(step, Err(StepError::Singular { condition }) if condition == f64::INFINITY),
            "{step:?}"
        );
    }
}
