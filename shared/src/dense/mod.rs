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

use nalgebra::DMatrix;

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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    #[test]
    fn products_agree_with_nalgebra() {
        let a = DMatrix::from_fn(3, 4, |i, j| (i as f64 + 1.0) * 0.7 - j as f64 * 1.3);
        let x = [0.5, -1.0, 2.0, 0.25];
        let mut out = [0.0; 3];
        mul_to(&a, &x, &mut out);
        let expected = &a * DVector::from_column_slice(&x);
        assert!((DVector::from_column_slice(&out) - expected).norm() < 1e-14);
        assert_eq!(amax(&[1.0, -3.0, 2.0]), 3.0);
        assert!(amax(&[1.0, f64::NAN]).is_nan());
    }
}
