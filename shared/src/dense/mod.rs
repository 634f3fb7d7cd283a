//! Dense linear algebra on runtime sizes with explicit workspaces, allocated
//! once at construction and reused every step (faer's discipline, sized for
//! the small systems of a control loop): LU with partial pivoting and an
//! O(s^2) condition estimate (LAPACK's gecon idea), and a one-sided Jacobi
//! SVD for rank-revealing minimum-norm least squares.
//!
//! Matrices are nalgebra `DMatrix` (column-major); the kernels read and
//! write their slices in place and never allocate.

mod lu;
mod svd;

/// `by_size!(s, kernel(args..))` calls `kernel(args.., s)` with s a
/// constant for each s up to 8, and with the runtime s above: a kernel
/// marked `#[inline(always)]` that takes its size as its last argument is
/// compiled for each small size (loops unrolled, bounds checks gone); the
/// arithmetic is the same for every size.
#[macro_export]
macro_rules! by_size {
    ($s:expr, $kernel:ident($($arg:expr),*)) => {
        match $s {
            1 => $kernel($($arg,)* 1),
            2 => $kernel($($arg,)* 2),
            3 => $kernel($($arg,)* 3),
            4 => $kernel($($arg,)* 4),
            5 => $kernel($($arg,)* 5),
            6 => $kernel($($arg,)* 6),
            7 => $kernel($($arg,)* 7),
            8 => $kernel($($arg,)* 8),
            s => $kernel($($arg,)* s),
        }
    };
}

pub use lu::Lu;
pub use svd::{LeastSquares, Svd};

use nalgebra::{DMatrix, DVector};

/// 1-norm of a matrix: the largest absolute column sum.
pub fn norm1(a: &DMatrix<f64>) -> f64 {
    a.column_iter()
        .map(|c| c.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// out = a x (no allocation; sizes must agree).
pub fn mul_to(a: &DMatrix<f64>, x: &[f64], out: &mut [f64]) {
    let (r, c) = a.shape();
    debug_assert!(x.len() == c && out.len() == r);
    out.fill(0.0);
    let data = a.as_slice();
    for (j, xj) in x.iter().enumerate() {
        if *xj != 0.0 {
            let column = &data[j * r..(j + 1) * r];
            for (o, aij) in out.iter_mut().zip(column) {
                *o += aij * xj;
            }
        }
    }
}

/// out = a^T x (no allocation).
pub fn tr_mul_to(a: &DMatrix<f64>, x: &[f64], out: &mut [f64]) {
    let (r, c) = a.shape();
    debug_assert!(x.len() == r && out.len() == c);
    let data = a.as_slice();
    for (j, o) in out.iter_mut().enumerate() {
        let column = &data[j * r..(j + 1) * r];
        *o = column.iter().zip(x).map(|(a, b)| a * b).sum();
    }
}

/// Largest absolute entry (0 for an empty slice, NaN if any entry is NaN).
pub fn amax(x: &[f64]) -> f64 {
    x.iter().fold(0.0_f64, |m, v| {
        if v.is_nan() || m.is_nan() {
            f64::NAN
        } else {
            m.max(v.abs())
        }
    })
}

/// A zero vector of length `len` (for workspaces, at construction).
pub fn zeros(len: usize) -> DVector<f64> {
    DVector::zeros(len)
}

/// Orthonormal rows spanning null(H^T): V of paper (10), (n - l) x n, by
/// Gram-Schmidt on the columns of the projector I - H (H^T H)^-1 H^T.
/// None when H has not full column rank. Allocates: called at construction,
/// or by a step only for an input matrix that depends on q (into `out`).
pub fn null_space_rows(h: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let (n, l) = h.shape();
    let hth_inv = (h.transpose() * h).try_inverse()?;
    let projector = DMatrix::<f64>::identity(n, n) - h * hth_inv * h.transpose();
    let p = n - l;
    let mut v = DMatrix::<f64>::zeros(p, n);
    let mut found = 0;
    for j in 0..n {
        if found == p {
            break;
        }
        let mut c: DVector<f64> = projector.column(j).into();
        for i in 0..found {
            let row: DVector<f64> = v.row(i).transpose();
            let d = row.dot(&c);
            c -= row * d;
        }
        let norm = c.norm();
        if norm > 1e-8 {
            v.row_mut(found).copy_from(&(c / norm).transpose());
            found += 1;
        }
    }
    (found == p).then_some(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn null_space_is_orthonormal_and_annihilates_h() {
        let h = DMatrix::from_column_slice(3, 1, &[1.0, 2.0, -0.5]);
        let v = null_space_rows(&h).expect("full rank");
        assert_eq!(v.shape(), (2, 3));
        assert!((&v * &h).norm() < 1e-14);
        assert!((&v * v.transpose() - DMatrix::<f64>::identity(2, 2)).norm() < 1e-14);
        assert!(null_space_rows(&DMatrix::zeros(3, 1)).is_none());
    }

    #[test]
    fn products_agree_with_nalgebra() {
        let a = DMatrix::from_fn(3, 4, |i, j| (i as f64 + 1.0) * 0.7 - j as f64 * 1.3);
        let x = [0.5, -1.0, 2.0, 0.25];
        let mut out = [0.0; 3];
        mul_to(&a, &x, &mut out);
        let expected = &a * DVector::from_column_slice(&x);
        assert!((DVector::from_column_slice(&out) - expected).norm() < 1e-14);
        let y = [1.0, -2.0, 0.5];
        let mut out = [0.0; 4];
        tr_mul_to(&a, &y, &mut out);
        let expected = a.transpose() * DVector::from_column_slice(&y);
        assert!((DVector::from_column_slice(&out) - expected).norm() < 1e-14);
        assert_eq!(amax(&[1.0, -3.0, 2.0]), 3.0);
        assert!(amax(&[1.0, f64::NAN]).is_nan());
    }
}
