//! The control period of a model whose equations are all affine (constant
//! M and H, affine phi, C and Q: every linear model). Each RK4 sub-step
//! and each projection is then an affine map of x = (q, q') and u, so the
//! whole period is
//!
//! ```text
//! x+ = A x + B u + c
//! ```
//!
//! The map is taken once from the integrator itself, by superposition of
//! its periods from the unit states and inputs; a period then costs one
//! 2n x (2n + l) product instead of 4 RK4 stages per sub-step. The results
//! equal the step-by-step integration up to rounding.

use crate::integrator::Integrator;

pub struct PeriodMap {
    n: usize,
    /// [A B], 2n x (2n + l), column-major.
    ab: Vec<f64>,
    c: Vec<f64>,
    x: Vec<f64>,
    next: Vec<f64>,
}

impl PeriodMap {
    /// The map of `substeps` RK4 sub-steps of length `dt`, or None when a
    /// period from a unit state is not finite.
    pub fn new(integrator: &mut Integrator, dt: f64, substeps: u32) -> Option<Self> {
        let sizes = integrator.sizes();
        let (n, l) = (sizes.n, sizes.l);
        let rows = 2 * n;
        let mut q = vec![0.0; n];
        let mut qd = vec![0.0; n];
        let mut u = vec![0.0; l];
        let mut period = |x: &[f64], u: &[f64], out: &mut [f64]| {
            q.copy_from_slice(&x[..n]);
            qd.copy_from_slice(&x[n..]);
            for _ in 0..substeps {
                integrator.rk4_step(&mut q, &mut qd, u, dt);
            }
            out[..n].copy_from_slice(&q);
            out[n..].copy_from_slice(&qd);
        };
        let mut x = vec![0.0; rows];
        let mut c = vec![0.0; rows];
        period(&x, &u, &mut c);
        let mut ab = vec![0.0; rows * (rows + l)];
        for j in 0..rows + l {
            x.fill(0.0);
            u.fill(0.0);
            if j < rows {
                x[j] = 1.0;
            } else {
                u[j - rows] = 1.0;
            }
            let column = &mut ab[j * rows..(j + 1) * rows];
            period(&x, &u, column);
            for (a, c) in column.iter_mut().zip(&c) {
                *a -= c;
            }
        }
        let finite = ab.iter().chain(&c).all(|v| v.is_finite());
        finite.then_some(PeriodMap {
            n,
            ab,
            c,
            x,
            next: vec![0.0; rows],
        })
    }

    /// One period from (q, q') under u.
    pub fn advance(&mut self, q: &mut [f64], qd: &mut [f64], u: &[f64]) {
        let n = self.n;
        let rows = 2 * n;
        self.x[..n].copy_from_slice(q);
        self.x[n..].copy_from_slice(qd);
        let next = &mut self.next;
        next.copy_from_slice(&self.c);
        let inputs = self.x.iter().chain(u);
        for (column, xj) in self.ab.chunks_exact(rows).zip(inputs) {
            for (o, a) in next.iter_mut().zip(column) {
                *o += a * xj;
            }
        }
        q.copy_from_slice(&next[..n]);
        qd.copy_from_slice(&next[n..]);
    }
}
