//! Minimum-norm least squares by a one-sided Jacobi SVD (Hestenes): the
//! columns of A V are rotated until orthogonal; their norms are the
//! singular values. Accurate for the small, possibly rank-deficient
//! systems of the 2-step method, and free of allocation once sized.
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
}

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
            if r == c {
                // The 2-step systems are square: the sweeps compiled per size.
                by_size!(c, jacobi_square(w, v, a));
            } else {
                jacobi(w, v, a, r, c);
            }
            self.last[..r * c].copy_from_slice(a);
            self.last_shape = (r, c);
            self.cached = true;
        }
        let w = &self.w[..r * c];
        let v = &self.v[..c * c];
        let norm = |j: usize| -> f64 {
            w[j * r..(j + 1) * r]
                .iter()
                .map(|x| x * x)
                .sum::<f64>()
                .sqrt()
        };
        let (mut s_max, mut s_min) = (0.0_f64, f64::INFINITY);
        for j in 0..c {
            let s = norm(j);
            s_max = s_max.max(s);
            s_min = s_min.min(s);
        }
        let threshold = rank_tolerance * s_max;
        x.fill(0.0);
        let mut rank = 0;
        for j in 0..c {
            let s = norm(j);
            if s <= threshold || s == 0.0 {
                continue;
            }
            rank += 1;
            let wj = &w[j * r..(j + 1) * r];
            let coefficient = wj.iter().zip(b).map(|(u, b)| u * b).sum::<f64>() / (s * s);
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

/// The one-sided Jacobi sweeps of a square matrix, compiled per size.
#[inline(always)]
fn jacobi_square(w: &mut [f64], v: &mut [f64], a: &[f64], s: usize) {
    jacobi(w, v, a, s, s);
}

/// The one-sided Jacobi sweeps: `w` = A V with orthogonal columns, `v` = V.
#[inline(always)]
fn jacobi(w: &mut [f64], v: &mut [f64], a: &[f64], r: usize, c: usize) {
    let (w, v) = (&mut w[..r * c], &mut v[..c * c]);
    w.copy_from_slice(&a[..r * c]);
    v.fill(0.0);
    for j in 0..c {
        v[j * c + j] = 1.0;
    }
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..c {
            for q in p + 1..c {
                let (wp, wq) = column_pair(w, r, p, q);
                let (mut alpha, mut beta, mut gamma) = (0.0, 0.0, 0.0);
                for (a, b) in wp.iter().zip(wq.iter()) {
                    alpha += a * a;
                    beta += b * b;
                    gamma += a * b;
                }
                if gamma == 0.0 || gamma.abs() <= f64::EPSILON * (alpha * beta).sqrt() {
                    continue;
                }
                rotated = true;
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let cs = 1.0 / (1.0 + t * t).sqrt();
                let sn = cs * t;
                rotate(wp, wq, cs, sn);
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
