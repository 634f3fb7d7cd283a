//! LU with partial pivoting in a workspace sized once, and the 1-norm
//! condition number from its factors: up to size 8 exactly, the largest
//! column sum of the inverse from s solves (fewer operations than an
//! estimate's iterations at these sizes); above, estimated by Hager's
//! method as refined by Higham (the estimator behind LAPACK's gecon), a few
//! O(s^2) solves instead of the explicit inverse.
//!
//! A matrix bit-for-bit equal to the one last factored successfully is not
//! factored again, and its condition estimate is computed once: the factors
//! and the estimate are pure functions of the matrix, so the results are
//! identical, and the constant KKT, 1-step and Newton matrices of linear
//! models cost one O(s^2) comparison per step instead of an O(s^3) factorisation.

use crate::by_size;

/// Factors of one square matrix, reused for every solve of a step.
pub struct Lu {
    size: usize,
    /// L (unit lower, below the diagonal) and U, column-major, leading dimension `size`.
    factors: Vec<f64>,
    pivots: Vec<usize>,
    /// ||A||_1 of the matrix last factored.
    norm1: f64,
    regular: bool,
    x: Vec<f64>,
    y: Vec<f64>,
    /// The matrix of the last successful factorisation (when `cached`).
    last: Vec<f64>,
    cached: bool,
    /// Its condition estimate, once computed.
    condition_cache: Option<f64>,
}

/// Bit-for-bit equality (so that -0.0 and 0.0 differ and NaN never matches).
fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

impl Lu {
    /// A workspace for matrices up to `capacity` x `capacity`.
    pub fn new(capacity: usize) -> Self {
        Lu {
            size: 0,
            factors: vec![0.0; capacity * capacity],
            pivots: vec![0; capacity],
            norm1: 0.0,
            regular: false,
            x: vec![0.0; capacity],
            y: vec![0.0; capacity],
            last: vec![0.0; capacity * capacity],
            cached: false,
            condition_cache: None,
        }
    }

    /// Factors the `size` x `size` column-major matrix `a`. False when a
    /// pivot is zero or not finite (the matrix is singular to working precision).
    pub fn factor(&mut self, a: &[f64], size: usize) -> bool {
        assert!(a.len() == size * size && size <= self.pivots.len());
        let s = size;
        if self.cached && self.size == s && same_bits(&self.last[..s * s], a) {
            return true;
        }
        self.cached = false;
        self.condition_cache = None;
        self.size = s;
        let f = &mut self.factors[..s * s];
        f.copy_from_slice(a);
        self.norm1 = (0..s)
            .map(|j| f[j * s..(j + 1) * s].iter().map(|v| v.abs()).sum::<f64>())
            .fold(0.0, f64::max);
        self.regular = false;
        if !by_size!(s, decompose(f, &mut self.pivots[..s])) {
            return false;
        }
        self.regular = true;
        self.last[..s * s].copy_from_slice(a);
        self.cached = true;
        true
    }

    /// Solves A x = b in place (after a successful `factor`).
    pub fn solve(&self, b: &mut [f64]) {
        let s = self.size;
        by_size!(
            s,
            substitute(&self.factors[..s * s], &self.pivots[..s], &mut b[..s])
        );
    }

    /// Solves A^T x = b in place.
    pub fn solve_transpose(&self, b: &mut [f64]) {
        let s = self.size;
        by_size!(
            s,
            substitute_transpose(&self.factors[..s * s], &self.pivots[..s], &mut b[..s])
        );
    }

    /// The 1-norm condition number ||A||_1 ||A^-1||_1 of the matrix last
    /// factored (exact up to size 8, estimated above); infinite when it
    /// was singular.
    pub fn condition(&mut self) -> f64 {
        if !self.regular {
            return f64::INFINITY;
        }
        if let Some(condition) = self.condition_cache {
            return condition;
        }
        let condition = self.estimate_condition();
        self.condition_cache = Some(condition);
        condition
    }

    fn estimate_condition(&mut self) -> f64 {
        let s = self.size;
        if s == 0 {
            return 1.0;
        }
        if s <= EXACT_CONDITION_SIZE {
            let inverse = by_size!(
                s,
                inverse_norm1(&self.factors[..s * s], &self.pivots[..s], &mut self.x[..s])
            );
            let condition = self.norm1 * inverse;
            return if condition.is_finite() {
                condition
            } else {
                f64::INFINITY
            };
        }
        // Moved out for the solves (which borrow self) and put back: no allocation.
        let mut x_buffer = std::mem::take(&mut self.x);
        let mut y_buffer = std::mem::take(&mut self.y);
        let (x, y) = (&mut x_buffer[..s], &mut y_buffer[..s]);
        // Hager: maximise ||A^-1 x||_1 over the unit 1-norm ball by moving to
        // the vertex the subgradient points at.
        x.fill(1.0 / s as f64);
        let mut estimate = 0.0_f64;
        for iteration in 0..5 {
            y.copy_from_slice(x);
            self.solve(y);
            let norm: f64 = y.iter().map(|v| v.abs()).sum();
            if iteration > 0 && norm <= estimate {
                break;
            }
            estimate = norm;
            for (xi, yi) in x.iter_mut().zip(y.iter()) {
                *xi = if *yi >= 0.0 { 1.0 } else { -1.0 };
            }
            self.solve_transpose(x);
            let (mut j, mut zj) = (0, 0.0);
            for (i, z) in x.iter().enumerate() {
                if z.abs() > zj {
                    (j, zj) = (i, z.abs());
                }
            }
            // Stop when the best vertex does not improve on the current point.
            let zx: f64 = x
                .iter()
                .zip(y.iter())
                .map(|(z, yi)| z * yi.signum())
                .sum::<f64>()
                / s as f64;
            if iteration > 0 && zj <= zx.abs() {
                break;
            }
            x.fill(0.0);
            x[j] = 1.0;
        }
        // Higham's alternating vector guards against the cases Hager misses.
        for (i, xi) in x.iter_mut().enumerate() {
            let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
            *xi = sign * (1.0 + i as f64 / (s.max(2) - 1) as f64);
        }
        self.solve(x);
        let alternative = 2.0 * x.iter().map(|v| v.abs()).sum::<f64>() / (3.0 * s as f64);
        estimate = estimate.max(alternative);
        self.x = x_buffer;
        self.y = y_buffer;
        let condition = self.norm1 * estimate;
        if condition.is_finite() {
            condition
        } else {
            f64::INFINITY
        }
    }
}

/// Up to this size the condition number is computed exactly.
const EXACT_CONDITION_SIZE: usize = 8;

/// ||A^-1||_1: the largest absolute column sum of A^-1, column j solved
/// from e_j (NaN when a column is not finite).
#[inline(always)]
fn inverse_norm1(f: &[f64], pivots: &[usize], x: &mut [f64], s: usize) -> f64 {
    let x = &mut x[..s];
    let mut worst = 0.0_f64;
    for j in 0..s {
        x.fill(0.0);
        x[j] = 1.0;
        substitute(f, pivots, x, s);
        let norm: f64 = x.iter().map(|v| v.abs()).sum();
        if norm.is_nan() || norm > worst {
            worst = norm;
        }
    }
    worst
}

/// In-place LU with partial pivoting of the s x s column-major `f`. False
/// when a pivot is zero or not finite.
#[inline(always)]
fn decompose(f: &mut [f64], pivots: &mut [usize], s: usize) -> bool {
    let f = &mut f[..s * s];
    let pivots = &mut pivots[..s];
    for k in 0..s {
        let mut p = k;
        let mut best = f[k * s + k].abs();
        for i in k + 1..s {
            let v = f[k * s + i].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        pivots[k] = p;
        if best == 0.0 || !best.is_finite() {
            return false;
        }
        if p != k {
            for j in 0..s {
                f.swap(j * s + k, j * s + p);
            }
        }
        let inv = 1.0 / f[k * s + k];
        for i in k + 1..s {
            f[k * s + i] *= inv;
        }
        for j in k + 1..s {
            let akj = f[j * s + k];
            if akj != 0.0 {
                let (left, right) = f.split_at_mut(j * s);
                let lk = &left[k * s + k + 1..k * s + s];
                for (aij, lik) in right[k + 1..s].iter_mut().zip(lk) {
                    *aij -= lik * akj;
                }
            }
        }
    }
    true
}

/// Solves A x = b in place from the factors.
#[inline(always)]
fn substitute(f: &[f64], pivots: &[usize], b: &mut [f64], s: usize) {
    let (f, pivots, b) = (&f[..s * s], &pivots[..s], &mut b[..s]);
    for (k, p) in pivots.iter().enumerate() {
        b.swap(k, *p);
    }
    // Column-oriented substitutions on slices (no index checks in the
    // inner loops); the same operations in the same order as indexing.
    for k in 0..s {
        let bk = b[k];
        if bk != 0.0 {
            let column = &f[k * s + k + 1..(k + 1) * s];
            for (bi, lik) in b[k + 1..].iter_mut().zip(column) {
                *bi -= lik * bk;
            }
        }
    }
    for k in (0..s).rev() {
        let column = &f[k * s..k * s + k + 1];
        let (upper, diagonal) = column.split_at(k);
        b[k] /= diagonal[0];
        let bk = b[k];
        if bk != 0.0 {
            for (bi, uik) in b[..k].iter_mut().zip(upper) {
                *bi -= uik * bk;
            }
        }
    }
}

/// Solves A^T x = b in place from the factors.
#[inline(always)]
fn substitute_transpose(f: &[f64], pivots: &[usize], b: &mut [f64], s: usize) {
    let (f, pivots, b) = (&f[..s * s], &pivots[..s], &mut b[..s]);
    for k in 0..s {
        let column = &f[k * s..k * s + k];
        let dot: f64 = column.iter().zip(&b[..k]).map(|(u, y)| u * y).sum();
        b[k] = (b[k] - dot) / f[k * s + k];
    }
    for k in (0..s).rev() {
        let column = &f[k * s + k + 1..k * s + s];
        let dot: f64 = column.iter().zip(&b[k + 1..s]).map(|(l, z)| l * z).sum();
        b[k] -= dot;
    }
    for k in (0..s).rev() {
        b.swap(k, pivots[k]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// 1-norm of a matrix: the largest absolute column sum.
    fn norm1(a: &DMatrix<f64>) -> f64 {
        a.column_iter()
            .map(|c| c.iter().map(|x| x.abs()).sum::<f64>())
            .fold(0.0, f64::max)
    }

    fn exact_condition(a: &DMatrix<f64>) -> f64 {
        let inverse = a.clone().try_inverse().expect("regular");
        norm1(a) * norm1(&inverse)
    }

    #[test]
    fn solves_and_transposed_solves_match_nalgebra() {
        for s in [1, 2, 3, 5, 8, 13] {
            let a = DMatrix::from_fn(s, s, |i, j| {
                ((i * 7 + j * 3) % 11) as f64 - 5.0 + if i == j { 0.5 } else { 0.0 }
            });
            let mut lu = Lu::new(16);
            assert!(lu.factor(a.as_slice(), s), "size {s}");
            let b: Vec<f64> = (0..s).map(|i| i as f64 - 1.5).collect();
            let mut x = b.clone();
            lu.solve(&mut x);
            let r = &a * nalgebra::DVector::from_column_slice(&x)
                - nalgebra::DVector::from_column_slice(&b);
            assert!(r.amax() < 1e-10, "size {s}: {r}");
            let mut x = b.clone();
            lu.solve_transpose(&mut x);
            let r = a.transpose() * nalgebra::DVector::from_column_slice(&x)
                - nalgebra::DVector::from_column_slice(&b);
            assert!(r.amax() < 1e-10, "transpose, size {s}: {r}");
        }
    }

    #[test]
    fn condition_is_exact_up_to_size_8_and_a_tight_lower_bound_above() {
        for (s, scale) in [
            (2, 1.0),
            (3, 1e-6),
            (5, 1e3),
            (8, 1.0),
            (13, 1e-9),
            (16, 1.0),
        ] {
            let mut a = DMatrix::from_fn(s, s, |i, j| 1.0 / (i + j + 1) as f64);
            a[(0, 0)] += scale;
            let mut lu = Lu::new(16);
            assert!(lu.factor(a.as_slice(), s));
            let estimate = lu.condition();
            let exact = exact_condition(&a);
            assert!(
                estimate <= exact * (1.0 + 1e-6),
                "size {s}: {estimate} > {exact}"
            );
            assert!(estimate >= exact / 10.0, "size {s}: {estimate} << {exact}");
            if s <= EXACT_CONDITION_SIZE {
                assert!(
                    (estimate - exact).abs() <= 1e-6 * exact,
                    "size {s}: {estimate} != {exact}"
                );
            }
        }
    }

    #[test]
    fn an_unchanged_matrix_reuses_its_factors_and_a_changed_one_does_not() {
        let a = DMatrix::from_fn(4, 4, |i, j| {
            1.0 / (i + j + 1) as f64 + if i == j { 1.0 } else { 0.0 }
        });
        let mut b = a.clone();
        b[(2, 1)] += 0.25;
        let mut lu = Lu::new(8);
        let mut fresh = Lu::new(8);
        for m in [&a, &a, &b, &b, &a] {
            assert!(lu.factor(m.as_slice(), 4));
            assert!(fresh.factor(m.as_slice(), 4));
            let mut x = [1.0, -2.0, 0.5, 3.0];
            let mut y = x;
            lu.solve(&mut x);
            fresh.solve(&mut y);
            assert_eq!(x, y);
            assert_eq!(lu.condition().to_bits(), fresh.condition().to_bits());
            assert_eq!(lu.condition().to_bits(), fresh.condition().to_bits());
            // A fresh workspace for every matrix: nothing cached.
            fresh = Lu::new(8);
        }
        // A smaller matrix with the same leading entries is factored anew.
        assert!(lu.factor(&a.as_slice()[..9], 3));
        let mut reference = Lu::new(8);
        assert!(reference.factor(&a.as_slice()[..9], 3));
        assert_eq!(lu.condition().to_bits(), reference.condition().to_bits());
        // A singular matrix after a regular one is reported.
        assert!(!lu.factor(&[0.0; 9], 3));
        assert_eq!(lu.condition(), f64::INFINITY);
    }

    #[test]
    fn singular_matrices_are_reported() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        let mut lu = Lu::new(4);
        let regular = lu.factor(a.as_slice(), 2);
        assert!(!regular || lu.condition() > 1e15);
        let zero = DMatrix::<f64>::zeros(3, 3);
        assert!(!lu.factor(zero.as_slice(), 3));
        assert_eq!(lu.condition(), f64::INFINITY);
        let nan = DMatrix::from_element(2, 2, f64::NAN);
        assert!(!lu.factor(nan.as_slice(), 2));
    }
}
