//! Minimum-norm least squares by a one-sided Jacobi SVD (Hestenes): the
//! columns of A V are rotated until orthogonal; their norms are the
//! singular values. Accurate for the small, possibly rank-deficient
//! systems of the 2-step method, and free of allocation once sized.
//! Columns start in order of decreasing norm (de Rijk), which saves sweeps;
//! square matrices up to 8 are swept in stack arrays compiled per size,
//! with the same arithmetic as the general sweeps (a test holds the two to
//! the bit).
//!
//! A matrix bit-for-bit equal to the one of the previous solve is not
//! rotated again: the rotated columns and the rotations are a pure function
//! of the matrix, so the answer is identical, and the constant 2-step
//! matrix of a linear model costs one O(rows cols) comparison per step
//! instead of the Jacobi sweeps.

use crate::by_size;

/// What a least-squares solve found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeastSquares {
    /// Singular values above rank_tolerance * sigma_max.
    pub rank: u32,
    /// sigma_max / sigma_min (infinite when sigma_min = 0).
    pub condition: f64,
}

/// Workspace for matrices up to `rows` x `cols`.
pub struct Svd {
    /// A V, column-major.
    w: Vec<f64>,
    /// The accumulated rotations V (cols x cols).
    v: Vec<f64>,
    /// The matrix whose rotations `w` and `v` hold (when `cached`).
    last: Vec<f64>,
    last_shape: (usize, usize),
    cached: bool,
    /// Column norms and their order, for matrices wider than the stack's.
    norms: Vec<f64>,
    order: Vec<usize>,
}

/// Widths whose singular values are kept on the stack.
const MAX_NORMS: usize = 16;

/// Sweeps before giving up (Jacobi converges quadratically; 3-10 are typical).
const MAX_SWEEPS: usize = 60;

impl Svd {
    pub fn new(rows: usize, cols: usize) -> Self {
        Svd {
            w: vec![0.0; rows * cols],
            v: vec![0.0; cols * cols],
            last: vec![0.0; rows * cols],
            last_shape: (0, 0),
            cached: false,
            norms: vec![0.0; cols],
            order: vec![0; cols],
        }
    }

    /// x = A^+ b with singular values at or below `rank_tolerance * sigma_max`
    /// taken as zero; `a` is `rows` x `cols`, column-major. None when the
    /// matrix or the answer is not finite.
    pub fn solve(
        &mut self,
        a: &[f64],
        rows: usize,
        cols: usize,
        b: &[f64],
        rank_tolerance: f64,
        x: &mut [f64],
    ) -> Option<LeastSquares> {
        assert!(a.len() == rows * cols && b.len() == rows && x.len() == cols);
        assert!(rows * cols <= self.w.len() && cols * cols <= self.v.len());
        // The 2-step systems are square: the small ones compiled per size
        // (loops unrolled, columns swept in stack arrays).
        if rows == cols {
            by_size!(cols, solve_square(self, a, b, rank_tolerance, x))
        } else {
            self.solve_sized(a, rows, cols, b, rank_tolerance, x)
        }
    }

    /// `solve`, inlined into each call so that constant sizes fold.
    #[inline(always)]
    fn solve_sized(
        &mut self,
        a: &[f64],
        rows: usize,
        cols: usize,
        b: &[f64],
        rank_tolerance: f64,
        x: &mut [f64],
    ) -> Option<LeastSquares> {
        let (a, b, x) = (&a[..rows * cols], &b[..rows], &mut x[..cols]);
        if !a.iter().all(|v| v.is_finite()) || !b.iter().all(|v| v.is_finite()) {
            return None;
        }
        let (r, c) = (rows, cols);
        let hit = self.cached
            && self.last_shape == (r, c)
            && self.last[..r * c]
                .iter()
                .zip(a)
                .all(|(x, y)| x.to_bits() == y.to_bits());
        if !hit {
            self.cached = false;
            let (w, v) = (&mut self.w[..r * c], &mut self.v[..c * c]);
            if r == c && c <= 8 {
                jacobi_square(c, w, v, a);
            } else {
                jacobi(w, v, a, r, c, &mut self.norms, &mut self.order);
            }
            self.last[..r * c].copy_from_slice(a);
            self.last_shape = (r, c);
            self.cached = true;
        }
        let w = &self.w[..r * c];
        let v = &self.v[..c * c];
        // The singular values: the rotated columns' norms.
        let mut norms = [0.0; MAX_NORMS];
        let norms = if c <= MAX_NORMS {
            &mut norms[..c]
        } else {
            &mut self.norms[..c]
        };
        let (mut s_max, mut s_min) = (0.0_f64, f64::INFINITY);
        for (j, s) in norms.iter_mut().enumerate() {
            *s = squared_norm(&w[j * r..(j + 1) * r]).sqrt();
            s_max = s_max.max(*s);
            s_min = s_min.min(*s);
        }
        let threshold = rank_tolerance * s_max;
        x.fill(0.0);
        let mut rank = 0;
        for (j, &s) in norms.iter().enumerate() {
            if s <= threshold || s == 0.0 {
                continue;
            }
            rank += 1;
            let wj = &w[j * r..(j + 1) * r];
            let coefficient = dot(wj, b) / (s * s);
            for (xi, vij) in x.iter_mut().zip(&v[j * c..(j + 1) * c]) {
                *xi += coefficient * vij;
            }
        }
        if !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        let condition = if s_min > 0.0 {
            s_max / s_min
        } else {
            f64::INFINITY
        };
        Some(LeastSquares { rank, condition })
    }
}

/// `Svd::solve` of a square matrix of size `s` (a `by_size!` kernel).
#[inline(always)]
fn solve_square(
    svd: &mut Svd,
    a: &[f64],
    b: &[f64],
    rank_tolerance: f64,
    x: &mut [f64],
    s: usize,
) -> Option<LeastSquares> {
    svd.solve_sized(a, s, s, b, rank_tolerance, x)
}

/// `jacobi_fixed` for a square matrix of size 1 to 8.
fn jacobi_square(s: usize, w: &mut [f64], v: &mut [f64], a: &[f64]) {
    match s {
        1 => jacobi_fixed::<1>(w, v, a),
        2 => jacobi_fixed::<2>(w, v, a),
        3 => jacobi_fixed::<3>(w, v, a),
        4 => jacobi_fixed::<4>(w, v, a),
        5 => jacobi_fixed::<5>(w, v, a),
        6 => jacobi_fixed::<6>(w, v, a),
        7 => jacobi_fixed::<7>(w, v, a),
        8 => jacobi_fixed::<8>(w, v, a),
        _ => panic!("jacobi_square: size {s} above 8"),
    }
}

/// The sweeps of `jacobi` for an S x S matrix on stack arrays: the same
/// arithmetic in the same order, so the same answer to the bit.
fn jacobi_fixed<const S: usize>(w_out: &mut [f64], v_out: &mut [f64], a: &[f64]) {
    let mut w = [[0.0; S]; S];
    let mut v = [[0.0; S]; S];
    let mut norm = [0.0; S];
    let mut order = [0usize; S];
    for (j, n) in norm.iter_mut().enumerate() {
        *n = squared_norm(&a[j * S..(j + 1) * S]);
    }
    decreasing_order(&norm, &mut order);
    let unsorted = norm;
    for j in 0..S {
        let o = order[j];
        w[j].copy_from_slice(&a[o * S..(o + 1) * S]);
        v[j][o] = 1.0;
        norm[j] = unsorted[o];
    }
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..S {
            for q in p + 1..S {
                // Columns by value: a few registers, no aliasing to prove.
                let (wp, wq) = (w[p], w[q]);
                let Some((cs, sn)) = rotation(norm[p], norm[q], dot(&wp, &wq)) else {
                    continue;
                };
                rotated = true;
                (w[p], w[q]) = rotated_pair(&wp, &wq, cs, sn);
                (v[p], v[q]) = rotated_pair(&v[p], &v[q], cs, sn);
                (norm[p], norm[q]) = (squared_norm(&w[p]), squared_norm(&w[q]));
            }
        }
        if !rotated {
            break;
        }
    }
    for j in 0..S {
        w_out[j * S..(j + 1) * S].copy_from_slice(&w[j]);
        v_out[j * S..(j + 1) * S].copy_from_slice(&v[j]);
    }
}

/// `rotate` on two columns held by value.
#[inline(always)]
fn rotated_pair<const S: usize>(
    a: &[f64; S],
    b: &[f64; S],
    cs: f64,
    sn: f64,
) -> ([f64; S], [f64; S]) {
    let (mut x, mut y) = ([0.0; S], [0.0; S]);
    for i in 0..S {
        x[i] = cs * a[i] - sn * b[i];
        y[i] = sn * a[i] + cs * b[i];
    }
    (x, y)
}

/// The rotation (cos, sin) that makes two columns with squared norms alpha,
/// beta and product gamma orthogonal; None when they already are.
#[inline(always)]
fn rotation(alpha: f64, beta: f64, gamma: f64) -> Option<(f64, f64)> {
    if gamma == 0.0 || gamma.abs() <= f64::EPSILON * (alpha * beta).sqrt() {
        return None;
    }
    let zeta = (beta - alpha) / (2.0 * gamma);
    let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
    let cs = 1.0 / (1.0 + t * t).sqrt();
    Some((cs, cs * t))
}

/// Summed in index order, so a column's norm has the same bits wherever it
/// is computed.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |sum, (x, y)| sum + x * y)
}

#[inline(always)]
fn squared_norm(a: &[f64]) -> f64 {
    dot(a, a)
}

/// The column indices by decreasing norm, ties in index order (de Rijk's
/// ordering: the sweeps converge in fewer rounds).
#[inline(always)]
fn decreasing_order(norm: &[f64], order: &mut [usize]) {
    for (j, o) in order.iter_mut().enumerate() {
        *o = j;
    }
    for i in 1..order.len() {
        let mut k = i;
        while k > 0 && norm[order[k - 1]] < norm[order[k]] {
            order.swap(k - 1, k);
            k -= 1;
        }
    }
}

/// The one-sided Jacobi sweeps: `w` = A V with orthogonal columns, `v` = V;
/// `norm` and `order` are workspaces of `c`.
#[inline(always)]
fn jacobi(
    w: &mut [f64],
    v: &mut [f64],
    a: &[f64],
    r: usize,
    c: usize,
    norm: &mut [f64],
    order: &mut [usize],
) {
    let (w, v) = (&mut w[..r * c], &mut v[..c * c]);
    let (norm, order) = (&mut norm[..c], &mut order[..c]);
    for (j, n) in norm.iter_mut().enumerate() {
        *n = squared_norm(&a[j * r..(j + 1) * r]);
    }
    decreasing_order(norm, order);
    v.fill(0.0);
    for (j, &o) in order.iter().enumerate() {
        w[j * r..(j + 1) * r].copy_from_slice(&a[o * r..(o + 1) * r]);
        v[j * c + o] = 1.0;
    }
    for (j, n) in norm.iter_mut().enumerate() {
        *n = squared_norm(&w[j * r..(j + 1) * r]);
    }
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..c {
            for q in p + 1..c {
                let (wp, wq) = column_pair(w, r, p, q);
                let Some((cs, sn)) = rotation(norm[p], norm[q], dot(wp, wq)) else {
                    continue;
                };
                rotated = true;
                rotate(wp, wq, cs, sn);
                (norm[p], norm[q]) = (squared_norm(wp), squared_norm(wq));
                let (vp, vq) = column_pair(v, c, p, q);
                rotate(vp, vq, cs, sn);
            }
        }
        if !rotated {
            break;
        }
    }
}

/// Columns p < q of a column-major matrix with `rows` rows, both mutable.
#[inline(always)]
fn column_pair(m: &mut [f64], rows: usize, p: usize, q: usize) -> (&mut [f64], &mut [f64]) {
    let (left, right) = m.split_at_mut(q * rows);
    (&mut left[p * rows..(p + 1) * rows], &mut right[..rows])
}

#[inline(always)]
fn rotate(a: &mut [f64], b: &mut [f64], cs: f64, sn: f64) {
    for (x, y) in a.iter_mut().zip(b.iter_mut()) {
        let (xv, yv) = (*x, *y);
        *x = cs * xv - sn * yv;
        *y = sn * xv + cs * yv;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    #[test]
    fn minimum_norm_answer_of_a_rank_one_system() {
        // x1 + x2 = 2 (twice, rank 1): minimum norm answer is (1, 1).
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        let mut svd = Svd::new(2, 2);
        let mut x = [0.0; 2];
        let ls = svd
            .solve(a.as_slice(), 2, 2, &[2.0, 2.0], 1e-9, &mut x)
            .expect("finite");
        assert_eq!(ls.rank, 1);
        assert!(
            (x[0] - 1.0).abs() < 1e-12 && (x[1] - 1.0).abs() < 1e-12,
            "{x:?}"
        );
        assert_eq!(ls.condition, f64::INFINITY);
    }

    #[test]
    fn an_unchanged_matrix_gives_the_same_answer_as_a_fresh_workspace() {
        let a = DMatrix::from_fn(4, 4, |i, j| ((i * 5 + j * 7) % 13) as f64 - 6.0);
        let mut b = a.clone();
        b[(0, 3)] = 0.5;
        let mut svd = Svd::new(4, 4);
        for (m, rhs) in [
            (&a, [1.0, 2.0, 3.0, 4.0]),
            (&a, [0.5, -1.0, 0.0, 2.0]),
            (&b, [1.0; 4]),
            (&a, [1.0; 4]),
        ] {
            let mut x = [0.0; 4];
            let mut y = [0.0; 4];
            let ls = svd
                .solve(m.as_slice(), 4, 4, &rhs, 1e-9, &mut x)
                .expect("finite");
            let fresh = Svd::new(4, 4)
                .solve(m.as_slice(), 4, 4, &rhs, 1e-9, &mut y)
                .expect("finite");
            assert_eq!(ls, fresh);
            assert_eq!(x, y);
        }
    }

    #[test]
    fn the_sweeps_per_size_equal_the_general_sweeps_to_the_bit() {
        for s in 1..=8 {
            for deficient in [false, true] {
                let mut a = DMatrix::from_fn(s, s, |i, j| {
                    ((i * 7 + j * 11 + s) % 17) as f64 * 0.37 - 3.0 + (i * j) as f64 * 1e-7
                });
                if deficient && s > 1 {
                    let c0 = a.column(0).clone_owned();
                    a.column_mut(s - 1).copy_from(&(c0 * -0.5));
                }
                let (mut w1, mut v1) = (vec![0.0; s * s], vec![0.0; s * s]);
                let (mut w2, mut v2) = (vec![0.0; s * s], vec![0.0; s * s]);
                jacobi_square(s, &mut w1, &mut v1, a.as_slice());
                let (mut norm, mut order) = (vec![0.0; s], vec![0; s]);
                jacobi(&mut w2, &mut v2, a.as_slice(), s, s, &mut norm, &mut order);
                let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&w1), bits(&w2), "size {s}, deficient {deficient}");
                assert_eq!(bits(&v1), bits(&v2), "size {s}, deficient {deficient}");
                // And they are a decomposition: W = A V with V orthogonal.
                let w = DMatrix::from_column_slice(s, s, &w1);
                let v = DMatrix::from_column_slice(s, s, &v1);
                assert!((&a * &v - &w).amax() < 1e-12, "size {s}");
                let identity = DMatrix::<f64>::identity(s, s);
                assert!((v.transpose() * &v - identity).amax() < 1e-12, "size {s}");
            }
        }
    }

    #[test]
    fn agrees_with_nalgebra_on_regular_and_deficient_matrices() {
        for (s, deficient) in [(3, false), (4, true), (6, false), (9, true)] {
            let mut a = DMatrix::from_fn(s, s, |i, j| ((i * 5 + j * 7) % 13) as f64 - 6.0);
            if deficient {
                let c0 = a.column(0).clone_owned();
                a.column_mut(s - 1).copy_from(&(c0 * 2.0));
            }
            let b = DVector::from_fn(s, |i, _| i as f64 * 0.3 - 1.0);
            let reference = nalgebra::SVD::new(a.clone(), true, true);
            let s_max = reference.singular_values.max();
            let expected = reference.solve(&b, 1e-9 * s_max).expect("svd");
            let mut svd = Svd::new(s, s);
            let mut x = vec![0.0; s];
            let ls = svd
                .solve(a.as_slice(), s, s, b.as_slice(), 1e-9, &mut x)
                .expect("finite");
            let rank = reference
                .singular_values
                .iter()
                .filter(|v| **v > 1e-9 * s_max)
                .count();
            assert_eq!(ls.rank as usize, rank, "size {s}");
            assert!(
                (DVector::from_column_slice(&x) - expected).amax() < 1e-9,
                "size {s}"
            );
        }
    }
}
