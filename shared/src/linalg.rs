//! Fixed-size linear algebra aliases: the type carries the dimension.

/// A column vector of `N` reals.
pub type Vector<const N: usize> = nalgebra::SVector<f64, N>;
