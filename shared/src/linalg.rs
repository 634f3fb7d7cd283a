//! Fixed-size linear algebra aliases: the type carries the dimension.

/// A column vector of `N` reals.
pub type Vector<const N: usize> = nalgebra::SVector<f64, N>;
/// An `R` x `C` matrix of reals.
pub type Matrix<const R: usize, const C: usize> = nalgebra::SMatrix<f64, R, C>;
