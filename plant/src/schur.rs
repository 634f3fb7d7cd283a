//! The KKT system of a model with a constant mass matrix, solved through
//! the Schur complement of M: M is factored once, and per evaluation only
//! the m x m matrix S = phi_q M^-1 phi_q^T is formed and factored (once as
//! well, when phi_q is constant too).
//!
//! ```text
//! [ M      phi_q^T ] [ x  ]   [ f ]       a  = M^-1 f,   B = M^-1 phi_q^T
//! [ phi_q  0       ] [ mu ] = [ g ]  =>   mu = S^-1 (phi_q a - g),   x = a - B mu
//! ```
//!
//! The same solution as the assembled (n + m) system, with O(n^2 m) work
//! instead of an O((n + m)^3) factorisation at every RK4 stage.

use ctc_shared::dense::Lu;
use nalgebra::DMatrix;

pub struct MassSchur {
    n: usize,
    m: usize,
    mass: Lu,
    /// B = M^-1 phi_q^T, n x m, column-major.
    b: Vec<f64>,
    /// S = phi_q B, m x m, column-major.
    s: Vec<f64>,
    s_lu: Lu,
    /// phi_q is constant: B and S are formed once.
    constant_jacobian: bool,
    /// B and S belong to the current phi_q and S is regular.
    ready: bool,
    r: Vec<f64>,
}

impl MassSchur {
    /// None when M is singular (the assembled system then decides).
    pub fn new(mass: &DMatrix<f64>, m: usize, constant_jacobian: bool) -> Option<Self> {
        let n = mass.nrows();
        let mut lu = Lu::new(n);
        if !lu.factor(mass.as_slice(), n) {
            return None;
        }
        Some(MassSchur {
            n,
            m,
            mass: lu,
            b: vec![0.0; n * m],
            s: vec![0.0; m * m],
            s_lu: Lu::new(m),
            constant_jacobian,
            ready: false,
            r: vec![0.0; m],
        })
    }

    /// Forms B and S for phi_q (m x n), unless phi_q is constant and they
    /// already are. False when S is singular (redundant constraints).
    pub fn prepare(&mut self, jacobian: &DMatrix<f64>) -> bool {
        if self.constant_jacobian && self.ready {
            return true;
        }
        let (n, m) = (self.n, self.m);
        let j = jacobian.as_slice();
        for c in 0..m {
            let column = &mut self.b[c * n..(c + 1) * n];
            for (i, bi) in column.iter_mut().enumerate() {
                *bi = j[i * m + c];
            }
            self.mass.solve(column);
        }
        for c2 in 0..m {
            let column = &self.b[c2 * n..(c2 + 1) * n];
            for c1 in 0..m {
                self.s[c2 * m + c1] = (0..n).map(|i| j[i * m + c1] * column[i]).sum();
            }
        }
        self.ready = self.s_lu.factor(&self.s, m);
        self.ready
    }

    /// x := the first block of the KKT solution for right-hand side [x; g]
    /// (after a successful `prepare` for the same phi_q).
    pub fn solve(&mut self, jacobian: &DMatrix<f64>, x: &mut [f64], g: &[f64]) {
        let (n, m) = (self.n, self.m);
        self.mass.solve(x);
        let j = jacobian.as_slice();
        for c in 0..m {
            self.r[c] = (0..n).map(|i| j[i * m + c] * x[i]).sum::<f64>() - g[c];
        }
        self.subtract_b_s_inverse(x);
    }

    /// x := the first block of the KKT solution for right-hand side [0; -r]:
    /// -B S^-1 r, the mass-weighted least correction with phi_q x = -r.
    pub fn correction(&mut self, r: &[f64], x: &mut [f64]) {
        self.r.copy_from_slice(r);
        x.fill(0.0);
        self.subtract_b_s_inverse(x);
    }

    /// x -= B S^-1 r.
    fn subtract_b_s_inverse(&mut self, x: &mut [f64]) {
        let n = self.n;
        self.s_lu.solve(&mut self.r);
        for (c, mu) in self.r.iter().enumerate() {
            for (xi, bi) in x.iter_mut().zip(&self.b[c * n..(c + 1) * n]) {
                *xi -= bi * mu;
            }
        }
    }
}

/// The KKT solution as two constant maps, for a constant mass matrix and
/// affine constraints (gamma = 0): x = G f at acceleration level and the
/// correction x = C r that removes a residual r of phi or of phi_q q'.
/// Each RK4 stage then costs one n x n product.
pub struct ConstantKkt {
    n: usize,
    m: usize,
    /// G, n x n, column-major.
    g: Vec<f64>,
    /// C = -M^-1 phi_q^T S^-1, n x m, column-major.
    c: Vec<f64>,
}

impl ConstantKkt {
    /// The maps of a prepared Schur complement (columns of G and C are its
    /// solutions for unit right-hand sides).
    pub fn new(schur: &mut MassSchur, jacobian: &DMatrix<f64>) -> Self {
        let (n, m) = (schur.n, schur.m);
        let mut g = vec![0.0; n * n];
        let zero = vec![0.0; m];
        for j in 0..n {
            let column = &mut g[j * n..(j + 1) * n];
            column[j] = 1.0;
            schur.solve(jacobian, column, &zero);
        }
        let mut c = vec![0.0; n * m];
        let mut unit = vec![0.0; m];
        for k in 0..m {
            unit.fill(0.0);
            unit[k] = 1.0;
            schur.correction(&unit, &mut c[k * n..(k + 1) * n]);
        }
        ConstantKkt { n, m, g, c }
    }

    /// out = G f.
    pub fn acceleration(&self, f: &[f64], out: &mut [f64]) {
        product(&self.g, self.n, f, out);
    }

    /// out = C r.
    pub fn correction(&self, r: &[f64], out: &mut [f64]) {
        product(&self.c, self.m, r, out);
    }
}

/// out = A x for a column-major A with `columns` columns of out.len() rows.
fn product(a: &[f64], columns: usize, x: &[f64], out: &mut [f64]) {
    let rows = out.len();
    out.fill(0.0);
    for (column, xj) in a.chunks_exact(rows).take(columns).zip(x) {
        for (o, aij) in out.iter_mut().zip(column) {
            *o += aij * xj;
        }
    }
}
