//! The KKT system of a model with a constant mass matrix, solved through
//! the Schur complement of M: M is factored once, and per evaluation only
//! the m x m matrix S = phi_q M^-1 phi_q^T is formed and factored (once per
//! phi_q: they are kept with the version of phi_q they belong to, so a
//! constant phi_q costs nothing after the first).
//!
//! ```text
//! [ M      phi_q^T ] [ x  ]   [ f ]       a  = M^-1 f,   B = M^-1 phi_q^T
//! [ phi_q  0       ] [ mu ] = [ g ]  =>   mu = S^-1 (phi_q a - g),   x = a - B mu
//! ```
//!
//! The same solution as the assembled (n + m) system, with O(n^2 m) work
//! instead of an O((n + m)^3) factorisation at every RK4 stage. A diagonal
//! M (point masses in natural or absolute coordinates) is applied by its
//! diagonal (the same divisions as its LU solve), and one constraint by
//! its 1 x 1 S (the division of the 1 x 1 LU solve).

use ctc_shared::dense::Lu;
use nalgebra::DMatrix;

/// How M^-1 is applied.
enum MassInverse {
    /// M is diagonal: divide by its diagonal.
    Diagonal(Vec<f64>),
    Factored(Lu),
}

impl MassInverse {
    #[inline(always)]
    fn apply(&self, x: &mut [f64], n: usize) {
        match self {
            MassInverse::Diagonal(d) => {
                for (xi, di) in x[..n].iter_mut().zip(&d[..n]) {
                    *xi /= di;
                }
            }
            MassInverse::Factored(lu) => lu.solve(x),
        }
    }
}

pub struct MassSchur {
    n: usize,
    m: usize,
    mass: MassInverse,
    /// B = M^-1 phi_q^T, n x m, column-major.
    b: Vec<f64>,
    /// S = phi_q B, m x m, column-major.
    s: Vec<f64>,
    s_lu: Lu,
    /// The version of phi_q that B and S belong to, and whether S is regular.
    prepared: Option<(u64, bool)>,
    r: Vec<f64>,
}

impl MassSchur {
    /// None when M is singular (the assembled system then decides).
    pub fn new(mass: &DMatrix<f64>, m: usize) -> Option<Self> {
        let n = mass.nrows();
        let diagonal = (0..n).all(|j| (0..n).all(|i| i == j || mass[(i, j)] == 0.0));
        let inverse = if diagonal {
            let d: Vec<f64> = (0..n).map(|i| mass[(i, i)]).collect();
            if !d.iter().all(|v| *v != 0.0 && v.is_finite()) {
                return None;
            }
            MassInverse::Diagonal(d)
        } else {
            let mut lu = Lu::new(n);
            if !lu.factor(mass.as_slice(), n) {
                return None;
            }
            MassInverse::Factored(lu)
        };
        Some(MassSchur {
            n,
            m,
            mass: inverse,
            b: vec![0.0; n * m],
            s: vec![0.0; m * m],
            s_lu: Lu::new(m),
            prepared: None,
            r: vec![0.0; m],
        })
    }

    /// a := M^-1 a. The methods below take n (the size M was made with)
    /// as their last argument, so that a caller compiled per size unrolls them.
    #[inline(always)]
    pub fn apply_mass_inverse(&self, a: &mut [f64], n: usize) {
        self.mass.apply(a, n);
    }

    /// Forms B and S for phi_q (m x n) of version `generation`, unless they
    /// already belong to it. False when S is singular (redundant constraints).
    #[inline(always)]
    pub fn prepare(&mut self, jacobian: &DMatrix<f64>, generation: u64, n: usize) -> bool {
        if let Some((g, regular)) = self.prepared {
            if g == generation {
                return regular;
            }
        }
        let m = self.m;
        let j = &jacobian.as_slice()[..m * n];
        let regular = if m == 1 {
            // phi_q is one row: B = M^-1 phi_q^T, S = phi_q B, and the 1 x 1
            // LU's test (a zero or non-finite pivot is singular).
            let b = &mut self.b[..n];
            b.copy_from_slice(j);
            self.mass.apply(b, n);
            let s: f64 = j.iter().zip(b.iter()).map(|(j, b)| j * b).sum();
            self.s[0] = s;
            s != 0.0 && s.is_finite()
        } else {
            for c in 0..m {
                let column = &mut self.b[c * n..(c + 1) * n];
                for (i, bi) in column.iter_mut().enumerate() {
                    *bi = j[i * m + c];
                }
                self.mass.apply(column, n);
            }
            for c2 in 0..m {
                let column = &self.b[c2 * n..(c2 + 1) * n];
                for c1 in 0..m {
                    self.s[c2 * m + c1] = (0..n).map(|i| j[i * m + c1] * column[i]).sum();
                }
            }
            self.s_lu.factor(&self.s, m)
        };
        self.prepared = Some((generation, regular));
        regular
    }

    /// x := the first block of the KKT solution for right-hand side
    /// [M a; -gamma], given a = M^-1 f (after a successful `prepare` for
    /// the same phi_q).
    #[inline(always)]
    pub fn solve_from_free(
        &mut self,
        jacobian: &DMatrix<f64>,
        a: &[f64],
        gamma: &[f64],
        x: &mut [f64],
        n: usize,
    ) {
        let m = self.m;
        let (j, a, x) = (&jacobian.as_slice()[..m * n], &a[..n], &mut x[..n]);
        if m == 1 {
            let r: f64 = j.iter().zip(a).map(|(j, a)| j * a).sum::<f64>() + gamma[0];
            let mu = r / self.s[0];
            for ((xi, ai), bi) in x.iter_mut().zip(a).zip(&self.b[..n]) {
                *xi = ai - bi * mu;
            }
            return;
        }
        for c in 0..m {
            self.r[c] = (0..n).map(|i| j[i * m + c] * a[i]).sum::<f64>() + gamma[c];
        }
        x.copy_from_slice(a);
        self.subtract_b_s_inverse(x, n);
    }

    /// x := the first block of the KKT solution for right-hand side [x; g]
    /// (after a successful `prepare` for the same phi_q).
    pub fn solve(&mut self, jacobian: &DMatrix<f64>, x: &mut [f64], g: &[f64]) {
        let (n, m) = (self.n, self.m);
        self.mass.apply(x, n);
        let j = jacobian.as_slice();
        for c in 0..m {
            self.r[c] = (0..n).map(|i| j[i * m + c] * x[i]).sum::<f64>() - g[c];
        }
        self.subtract_b_s_inverse(x, n);
    }

    /// x := the first block of the KKT solution for right-hand side [0; -r]:
    /// -B S^-1 r, the mass-weighted least correction with phi_q x = -r.
    #[inline(always)]
    pub fn correction(&mut self, r: &[f64], x: &mut [f64], n: usize) {
        let x = &mut x[..n];
        if self.m == 1 {
            let mu = r[0] / self.s[0];
            for (xi, bi) in x.iter_mut().zip(&self.b[..n]) {
                *xi = 0.0 - bi * mu;
            }
            return;
        }
        self.r.copy_from_slice(r);
        x.fill(0.0);
        self.subtract_b_s_inverse(x, n);
    }

    /// x -= B S^-1 r.
    #[inline(always)]
    fn subtract_b_s_inverse(&mut self, x: &mut [f64], n: usize) {
        if self.m == 1 {
            self.r[0] /= self.s[0];
        } else {
            self.s_lu.solve(&mut self.r);
        }
        for (c, mu) in self.r.iter().enumerate() {
            for (xi, bi) in x[..n].iter_mut().zip(&self.b[c * n..(c + 1) * n]) {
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
            schur.correction(&unit, &mut c[k * n..(k + 1) * n], n);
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
