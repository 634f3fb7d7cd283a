//! The input side of the 2-step method: a QR factorisation of H by modified
//! Gram-Schmidt gives both V, orthonormal rows spanning null(H^T) (paper
//! 10), and the least-squares inverse u = R^-1 Q^T f. In workspaces sized
//! once: recomputing it for an H that depends on q does not allocate.

use nalgebra::DMatrix;

/// Columns of H below this norm (after orthogonalisation) count as dependent.
const RANK_TOLERANCE: f64 = 1e-8;

pub struct InputProjection {
    /// Q of H = Q R, n x l.
    basis: DMatrix<f64>,
    /// R, l x l upper triangular.
    r: DMatrix<f64>,
    /// V, (n - l) x n.
    pub null_rows: DMatrix<f64>,
    scratch: Vec<f64>,
}

impl InputProjection {
    pub fn new(n: usize, l: usize) -> Self {
        InputProjection {
            basis: DMatrix::zeros(n, l),
            r: DMatrix::zeros(l, l),
            null_rows: DMatrix::zeros(n.saturating_sub(l), n),
            scratch: vec![0.0; n],
        }
    }

    /// Factors H; false when it has not full column rank.
    pub fn update(&mut self, h: &DMatrix<f64>) -> bool {
        let (n, l) = h.shape();
        self.basis.copy_from(h);
        self.r.fill(0.0);
        for k in 0..l {
            for i in 0..k {
                let d = self.basis.column(i).dot(&self.basis.column(k));
                self.r[(i, k)] = d;
                for row in 0..n {
                    self.basis[(row, k)] -= d * self.basis[(row, i)];
                }
            }
            let norm = self.basis.column(k).norm();
            if norm <= RANK_TOLERANCE {
                return false;
            }
            self.r[(k, k)] = norm;
            self.basis.column_mut(k).scale_mut(1.0 / norm);
        }
        // Gram-Schmidt on the columns of I - Q Q^T: e_j minus its components
        // along H and along the rows already found.
        let p = n - l;
        let mut found = 0;
        for j in 0..n {
            if found == p {
                break;
            }
            let c = &mut self.scratch;
            c.fill(0.0);
            c[j] = 1.0;
            // Twice ("twice is enough", Kahan-Parlett): one pass leaves
            // components along H of the rounding over the residual's norm,
            // which for an e_j close to range(H) (a torque on a bar in
            // natural coordinates) are far above rounding.
            for _pass in 0..2 {
                for k in 0..l {
                    let d: f64 = (0..n).map(|row| self.basis[(row, k)] * c[row]).sum();
                    for (row, ci) in c.iter_mut().enumerate() {
                        *ci -= d * self.basis[(row, k)];
                    }
                }
                for i in 0..found {
                    let d: f64 = (0..n).map(|col| self.null_rows[(i, col)] * c[col]).sum();
                    for (col, ci) in c.iter_mut().enumerate() {
                        *ci -= d * self.null_rows[(i, col)];
                    }
                }
            }
            let norm = c.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm > RANK_TOLERANCE {
                for (col, ci) in c.iter().enumerate() {
                    self.null_rows[(found, col)] = ci / norm;
                }
                found += 1;
            }
        }
        found == p
    }

    /// u = argmin |H u - f| into `u` (after a successful `update`).
    pub fn least_squares(&self, f: &[f64], u: &mut [f64]) {
        let l = u.len();
        for (k, uk) in u.iter_mut().enumerate() {
            *uk = self.basis.column(k).iter().zip(f).map(|(a, b)| a * b).sum();
        }
        for k in (0..l).rev() {
            let mut v = u[k];
            for j in k + 1..l {
                v -= self.r[(k, j)] * u[j];
            }
            u[k] = v / self.r[(k, k)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn null_space_is_orthonormal_and_annihilates_h() {
        let h = DMatrix::from_column_slice(4, 2, &[1.0, 2.0, -0.5, 0.0, 0.0, 1.0, 1.0, 3.0]);
        let mut p = InputProjection::new(4, 2);
        assert!(p.update(&h));
        let v = &p.null_rows;
        assert!((v * &h).norm() < 1e-14);
        assert!((v * v.transpose() - DMatrix::<f64>::identity(2, 2)).norm() < 1e-14);
        let f = [0.3, -1.0, 2.0, 0.7];
        let mut u = [0.0; 2];
        p.least_squares(&f, &mut u);
        let expected = (h.transpose() * &h).try_inverse().expect("regular")
            * h.transpose()
            * nalgebra::DVector::from_column_slice(&f);
        assert!((u[0] - expected[0]).abs() < 1e-12 && (u[1] - expected[1]).abs() < 1e-12);
        assert!(!p.update(&DMatrix::zeros(4, 2)));
        // A column close to e_0 (a torque on a bar in natural coordinates
        // gives such H): e_0's residual has norm 1e-6, and one Gram-Schmidt
        // pass leaves components along H of 1e-16 / 1e-6.
        let h = DMatrix::from_column_slice(4, 1, &[1.0, 1e-6, 3e-7, -2e-7]);
        let mut p = InputProjection::new(4, 1);
        assert!(p.update(&h));
        let v = &p.null_rows;
        assert!((v * &h).amax() < 1e-15, "{}", (v * &h).amax());
        assert!((v * v.transpose() - DMatrix::<f64>::identity(3, 3)).amax() < 1e-15);
    }
}
