//! Small dense solves on fixed-size matrices, with the condition estimates
//! the controllers report. Nothing here allocates.
//!
//! nalgebra's LU and SVD need type-level dimension arithmetic that a generic
//! `const S: usize` cannot prove, so `SquareSolve` is implemented for each
//! concrete size by a macro; generic code asks for `Matrix<S, S>: SquareSolve<S>`.

use ctc_shared::{Matrix, Vector};

/// A least-squares solution found by the SVD.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeastSquares<const S: usize> {
    pub x: Vector<S>,
    /// Singular values above rank_tolerance * sigma_max.
    pub rank: u32,
    /// sigma_max / sigma_min (infinite when sigma_min = 0).
    pub condition: f64,
}

pub trait SquareSolve<const S: usize> {
    /// LU solve of a x = b. Returns x (None when the matrix cannot be inverted)
    /// and the 1-norm condition number ||a||_1 ||a^-1||_1 (infinite when singular).
    fn lu_solve(&self, b: &Vector<S>) -> (Option<Vector<S>>, f64);

    /// Minimum-norm least-squares solve by the SVD: singular values at or
    /// below rank_tolerance * sigma_max count as zero.
    fn svd_solve(&self, b: &Vector<S>, rank_tolerance: f64) -> Option<LeastSquares<S>>;
}

/// 1-norm of a matrix: the largest absolute column sum.
pub fn norm1<const R: usize, const C: usize>(a: &Matrix<R, C>) -> f64 {
    a.column_iter()
        .map(|c| c.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

macro_rules! square_solve {
    ($($s:literal),*) => {$(
        impl SquareSolve<$s> for Matrix<$s, $s> {
            fn lu_solve(&self, b: &Vector<$s>) -> (Option<Vector<$s>>, f64) {
                let Some(inverse) = self.lu().try_inverse() else {
                    return (None, f64::INFINITY);
                };
                let condition = norm1(self) * norm1(&inverse);
                if !condition.is_finite() {
                    return (None, f64::INFINITY);
                }
                (Some(inverse * b), condition)
            }

            fn svd_solve(&self, b: &Vector<$s>, rank_tolerance: f64) -> Option<LeastSquares<$s>> {
                let svd = nalgebra::SVD::new(*self, true, true);
                let s_max = svd.singular_values.max();
                let s_min = svd.singular_values.min();
                let threshold = rank_tolerance * s_max;
                let rank = svd.singular_values.iter().filter(|s| **s > threshold).count() as u32;
                let x = svd.solve(b, threshold).ok()?;
                let condition = if s_min > 0.0 { s_max / s_min } else { f64::INFINITY };
                Some(LeastSquares { x, rank, condition })
            }
        }
    )*};
}

square_solve!(1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16);

/// Orthonormal rows spanning null(H^T): V of paper (10), (n - l) x n.
/// Gram-Schmidt on the columns of the projector I - H (H^T H)^-1 H^T.
/// None when H has not full column rank.
pub fn null_space_rows<const N: usize, const L: usize, const P: usize>(
    h: &Matrix<N, L>,
) -> Option<Matrix<P, N>> {
    let hth_inv = (h.transpose() * h).try_inverse()?;
    let projector = Matrix::<N, N>::identity() - h * hth_inv * h.transpose();
    let mut v = Matrix::<P, N>::zeros();
    let mut found = 0;
    for j in 0..N {
        if found == P {
            break;
        }
        let mut c: Vector<N> = projector.column(j).into();
        for i in 0..found {
            let row: Vector<N> = v.row(i).transpose();
            c -= row * row.dot(&c);
        }
        let norm = c.norm();
        if norm > 1e-8 {
            v.row_mut(found).copy_from(&(c / norm).transpose());
            found += 1;
        }
    }
    (found == P).then_some(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn null_space_is_orthonormal_and_annihilates_h() {
        let h = Matrix::<3, 1>::new(1.0, 2.0, -0.5);
        let v: Matrix<2, 3> = null_space_rows(&h).expect("full rank");
        assert!((v * h).norm() < 1e-14);
        assert!((v * v.transpose() - Matrix::<2, 2>::identity()).norm() < 1e-14);
        assert!(null_space_rows::<3, 1, 2>(&Matrix::<3, 1>::zeros()).is_none());
    }

    #[test]
    fn lu_reports_singular_and_condition() {
        let a = Matrix::<2, 2>::new(1.0, 2.0, 2.0, 4.0);
        let (x, c) = a.lu_solve(&Vector::<2>::new(1.0, 1.0));
        assert!(x.is_none() || c > 1e15, "{x:?} {c}");
        let a = Matrix::<2, 2>::new(2.0, 0.0, 0.0, 1.0);
        let (x, c) = a.lu_solve(&Vector::<2>::new(2.0, 3.0));
        assert_eq!(x, Some(Vector::<2>::new(1.0, 3.0)));
        assert!((c - 2.0).abs() < 1e-12);
    }

    #[test]
    fn svd_gives_minimum_norm_least_squares() {
        // x1 + x2 = 2 (twice, rank 1): minimum norm answer is (1, 1).
        let a = Matrix::<2, 2>::new(1.0, 1.0, 1.0, 1.0);
        let s = a.svd_solve(&Vector::<2>::new(2.0, 2.0), 1e-9).expect("svd");
        assert_eq!(s.rank, 1);
        assert!((s.x - Vector::<2>::new(1.0, 1.0)).norm() < 1e-12);
    }
}
