//! Dual numbers that carry several directions in one pass, on the stack:
//! the forward mode of `ModelData` with K = [`LANES`] directions at once
//! instead of one `Dual64` evaluation per coordinate.
//!
//! - [`Grad`]: the value and K first derivatives (num-dual's `Dual` with a
//!   vector of K derivative parts; the lanes follow `Dual`'s product and
//!   quotient rules term by term, so each lane is bit-for-bit the `eps` of
//!   a `Dual64` pass seeded with that direction);
//! - [`Jet`]: a `Grad` that also carries the first and second derivative
//!   along one more direction s (num-dual's `Dual2` parts `v1`, `v2`,
//!   again term by term). Seeded with the coordinates in the lanes and q'
//!   along s, one pass gives phi, phi_q and gamma = d^2/ds^2 phi(q + s q').
//!
//! Both are truncated Taylor polynomials: `Grad` in K variables e_k with
//! e_i e_j = 0, `Jet` in e_k and s with e_i e_j = e_k s = s^3 = 0. These are
//! commutative algebras, so every function's chain rule is the scalar one
//! (f(x) = f0 + f1 dx + f2 dx^2 / 2): num-dual's own macros implement
//! `DualNum` for them from the product and quotient rules and the chain
//! rule below.

use std::fmt;
use std::iter::{Product, Sum};
use std::ops::{
    Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Rem, RemAssign, Sub, SubAssign,
};

use num_dual::{
    chain_rule, first, forward_binop, impl_add_sub_rem, impl_assign_ops, impl_comparisons,
    impl_derivatives, impl_dual, impl_dual_struct, impl_first_derivatives, impl_float_const,
    impl_from_f, impl_from_primitive, impl_inv, impl_iterator, impl_neg, impl_num, impl_scalar_op,
    impl_second_derivatives, impl_signed, impl_zero_one, second, third, zeroth, DualNum,
    DualNumFloat, DualStruct,
};
use num_traits::{FloatConst, FromPrimitive, Inv, Num, One, Signed, Zero};

/// Directions per pass.
pub const LANES: usize = 4;

/// K derivative parts, with the vector operations the dual numbers need.
#[derive(Clone, Copy, Debug)]
pub struct Lanes<T, const K: usize>(pub [T; K]);

impl<T: DualNum, const K: usize> Lanes<T, K> {
    #[inline]
    pub fn zero() -> Self {
        Lanes(std::array::from_fn(|_| T::zero()))
    }

    /// a * x + b * y, lane by lane, in this order (Dual's product rule).
    #[inline]
    fn combine(x: &Self, a: &T, y: &Self, b: &T) -> Self {
        Lanes(std::array::from_fn(|k| {
            x.0[k].clone() * a.clone() + y.0[k].clone() * b.clone()
        }))
    }
}

impl<T: DualNum, const K: usize> Add<&Lanes<T, K>> for Lanes<T, K> {
    type Output = Self;
    #[inline]
    fn add(self, other: &Self) -> Self {
        Lanes(std::array::from_fn(|k| self.0[k].clone() + &other.0[k]))
    }
}

impl<T: DualNum, const K: usize> Sub<&Lanes<T, K>> for Lanes<T, K> {
    type Output = Self;
    #[inline]
    fn sub(self, other: &Self) -> Self {
        Lanes(std::array::from_fn(|k| self.0[k].clone() - &other.0[k]))
    }
}

impl<T: DualNum, const K: usize> Neg for Lanes<T, K> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        Lanes(std::array::from_fn(|k| -self.0[k].clone()))
    }
}

impl<T: DualNum, const K: usize> AddAssign for Lanes<T, K> {
    #[inline]
    fn add_assign(&mut self, other: Self) {
        for (a, b) in self.0.iter_mut().zip(other.0) {
            *a += b;
        }
    }
}

impl<T: DualNum, const K: usize> SubAssign for Lanes<T, K> {
    #[inline]
    fn sub_assign(&mut self, other: Self) {
        for (a, b) in self.0.iter_mut().zip(other.0) {
            *a -= b;
        }
    }
}

impl<T: DualNum, const K: usize> MulAssign<T> for Lanes<T, K> {
    #[inline]
    fn mul_assign(&mut self, factor: T) {
        for a in self.0.iter_mut() {
            *a *= factor.clone();
        }
    }
}

impl<T: DualNum, const K: usize> DivAssign<T> for Lanes<T, K> {
    #[inline]
    fn div_assign(&mut self, factor: T) {
        for a in self.0.iter_mut() {
            *a /= factor.clone();
        }
    }
}

impl<T: DualNum, const K: usize> Mul<&T> for Lanes<T, K> {
    type Output = Self;
    #[inline]
    fn mul(self, factor: &T) -> Self {
        Lanes(std::array::from_fn(|k| self.0[k].clone() * factor.clone()))
    }
}

impl<T: DualNum, const K: usize> Mul<T> for Lanes<T, K> {
    type Output = Self;
    #[inline]
    fn mul(self, factor: T) -> Self {
        self * &factor
    }
}

/// The value and K first derivatives.
#[derive(Clone, Copy, Debug)]
pub struct Grad<T, const K: usize> {
    pub re: T,
    pub eps: Lanes<T, K>,
}

/// The value, K first derivatives and the first and second derivative
/// along one more direction.
#[derive(Clone, Copy, Debug)]
pub struct Jet<T, const K: usize> {
    pub re: T,
    pub eps: Lanes<T, K>,
    pub v1: T,
    pub v2: T,
}

impl<T: DualNum, const K: usize> Grad<T, K> {
    #[inline]
    pub fn new(re: T, eps: Lanes<T, K>) -> Self {
        Grad { re, eps }
    }

    #[inline]
    pub fn from_re(re: T) -> Self {
        Grad::new(re, Lanes::zero())
    }

    #[inline]
    fn chain_rule(&self, f0: T, f1: T) -> Self {
        Grad::new(f0, self.eps.clone() * f1)
    }
}

impl<T: DualNum, const K: usize> Jet<T, K> {
    #[inline]
    pub fn new(re: T, eps: Lanes<T, K>, v1: T, v2: T) -> Self {
        Jet { re, eps, v1, v2 }
    }

    #[inline]
    pub fn from_re(re: T) -> Self {
        Jet::new(re, Lanes::zero(), T::zero(), T::zero())
    }

    #[inline]
    fn chain_rule(&self, f0: T, f1: T, f2: T) -> Self {
        Jet::new(
            f0,
            self.eps.clone() * f1.clone(),
            self.v1.clone() * f1.clone(),
            self.v2.clone() * f1 + self.v1.clone() * self.v1.clone() * f2,
        )
    }
}

/* product rules (Dual's for the lanes, Dual2's for v1 and v2) */
impl<T: DualNum, const K: usize> Mul<&Grad<T, K>> for &Grad<T, K> {
    type Output = Grad<T, K>;
    #[inline]
    fn mul(self, other: &Grad<T, K>) -> Grad<T, K> {
        Grad::new(
            self.re.clone() * other.re.clone(),
            Lanes::combine(&self.eps, &other.re, &other.eps, &self.re),
        )
    }
}

impl<T: DualNum, const K: usize> Mul<&Jet<T, K>> for &Jet<T, K> {
    type Output = Jet<T, K>;
    #[inline]
    fn mul(self, other: &Jet<T, K>) -> Jet<T, K> {
        Jet::new(
            self.re.clone() * other.re.clone(),
            Lanes::combine(&self.eps, &other.re, &other.eps, &self.re),
            other.v1.clone() * self.re.clone() + self.v1.clone() * other.re.clone(),
            other.v2.clone() * self.re.clone()
                + self.v1.clone() * other.v1.clone()
                + other.v1.clone() * self.v1.clone()
                + self.v2.clone() * other.re.clone(),
        )
    }
}

/* quotient rules */
#[allow(clippy::suspicious_arithmetic_impl)]
impl<T: DualNum, const K: usize> Div<&Grad<T, K>> for &Grad<T, K> {
    type Output = Grad<T, K>;
    #[inline]
    fn div(self, other: &Grad<T, K>) -> Grad<T, K> {
        let inv = other.re.recip();
        Grad::new(
            self.re.clone() * inv.clone(),
            Lanes(std::array::from_fn(|k| {
                (self.eps.0[k].clone() * other.re.clone()
                    - other.eps.0[k].clone() * self.re.clone())
                    * inv.clone()
                    * inv.clone()
            })),
        )
    }
}

#[allow(clippy::suspicious_arithmetic_impl)]
impl<T: DualNum, const K: usize> Div<&Jet<T, K>> for &Jet<T, K> {
    type Output = Jet<T, K>;
    #[inline]
    fn div(self, other: &Jet<T, K>) -> Jet<T, K> {
        let inv = other.re.recip();
        let inv2 = inv.clone() * inv.clone();
        Jet::new(
            self.re.clone() * inv.clone(),
            Lanes(std::array::from_fn(|k| {
                (self.eps.0[k].clone() * other.re.clone()
                    - other.eps.0[k].clone() * self.re.clone())
                    * inv.clone()
                    * inv.clone()
            })),
            (self.v1.clone() * other.re.clone() - other.v1.clone() * self.re.clone())
                * inv2.clone(),
            self.v2.clone() * inv.clone()
                - (other.v2.clone() * self.re.clone()
                    + self.v1.clone() * other.v1.clone()
                    + other.v1.clone() * self.v1.clone())
                    * inv2.clone()
                + other.v1.clone()
                    * other.v1.clone()
                    * ((T::one() + T::one()) * self.re.clone() * inv2 * inv),
        )
    }
}

impl<T: DualNum, const K: usize> fmt::Display for Grad<T, K> {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "{}", self.re)?;
        for (k, e) in self.eps.0.iter().enumerate() {
            write!(f, " + {e}ε{k}")?;
        }
        Ok(())
    }
}

impl<T: DualNum, const K: usize> fmt::Display for Jet<T, K> {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "{}", self.re)?;
        for (k, e) in self.eps.0.iter().enumerate() {
            write!(f, " + {e}ε{k}")?;
        }
        write!(f, " + {}s + {}s²", self.v1, self.v2)
    }
}

/// `Grad` with [`LANES`] lanes (num-dual's macros name one type).
pub type Grad4<T> = Grad<T, LANES>;
/// `Jet` with [`LANES`] lanes.
pub type Jet4<T> = Jet<T, LANES>;

impl_first_derivatives!(Grad4, [eps]);
impl_dual!(Grad4, [eps]);
impl_second_derivatives!(Jet4, [eps, v1, v2]);
impl_dual!(Jet4, [eps, v1, v2]);

#[cfg(test)]
mod tests {
    use super::*;
    use num_dual::{Dual2_64, Dual64};

    /// A function using every kind of operation the models use.
    fn f<T: DualNum<Primitive = f64> + Copy>(x: &[T]) -> T {
        let d = x[1] - x[0];
        let r = (d * d + x[2] * x[2]).sqrt();
        let a = x[2].atan2(d);
        let q = (x[3] * 3.0 - 1.0) / (r + x[0] * x[1]);
        r * a + q.sin() - x[3].powi(3) * 0.5 + (x[0] * x[2]).cos() / 2.0 - d.abs()
    }

    const X: [f64; 4] = [0.3, -0.7, 1.1, 0.45];
    const DIR: [f64; 4] = [0.2, 0.9, -0.4, 1.3];

    #[test]
    fn each_lane_is_bit_for_bit_a_dual64_pass() {
        let g: Vec<Grad4<f64>> = (0..4)
            .map(|i| {
                let mut e = Lanes::zero();
                e.0[i] = 1.0;
                Grad::new(X[i], e)
            })
            .collect();
        let out = f(&g);
        for k in 0..4 {
            let d: Vec<Dual64> = (0..4)
                .map(|i| Dual64::new(X[i], if i == k { 1.0 } else { 0.0 }))
                .collect();
            let reference = f(&d);
            assert_eq!(out.re.to_bits(), reference.re.to_bits());
            assert_eq!(out.eps.0[k].to_bits(), reference.eps.to_bits(), "lane {k}");
        }
    }

    #[test]
    fn a_jet_carries_the_lanes_and_a_dual2_pass_along_its_direction() {
        let j: Vec<Jet4<f64>> = (0..4)
            .map(|i| {
                let mut e = Lanes::zero();
                e.0[i] = 1.0;
                Jet::new(X[i], e, DIR[i], 0.0)
            })
            .collect();
        let out = f(&j);
        let s: Vec<Dual2_64> = (0..4).map(|i| Dual2_64::new(X[i], DIR[i], 0.0)).collect();
        let reference = f(&s);
        assert_eq!(out.re.to_bits(), reference.re.to_bits());
        assert_eq!(out.v1.to_bits(), reference.v1.to_bits());
        assert_eq!(out.v2.to_bits(), reference.v2.to_bits());
        for k in 0..4 {
            let d: Vec<Dual64> = (0..4)
                .map(|i| Dual64::new(X[i], if i == k { 1.0 } else { 0.0 }))
                .collect();
            assert_eq!(out.eps.0[k].to_bits(), f(&d).eps.to_bits(), "lane {k}");
        }
    }

    #[test]
    fn nested_grads_give_the_hessian() {
        // Grad of Grad: the outer lanes of the inner lanes are the second derivatives.
        let g: Vec<Grad4<Grad4<f64>>> = (0..4)
            .map(|i| {
                let mut inner = Lanes::zero();
                inner.0[i] = 1.0;
                let mut outer = Lanes::zero();
                outer.0[i] = Grad::from_re(1.0);
                Grad::new(Grad::new(X[i], inner), outer)
            })
            .collect();
        let out = f(&g);
        for i in 0..4 {
            for j in 0..4 {
                // Central differences of the AD gradient.
                let h = 1e-6;
                let grad_at = |x: &[f64]| {
                    let d: Vec<Dual64> = (0..4)
                        .map(|k| Dual64::new(x[k], if k == j { 1.0 } else { 0.0 }))
                        .collect();
                    f(&d).eps
                };
                let (mut xp, mut xm) = (X, X);
                xp[i] += h;
                xm[i] -= h;
                let fd = (grad_at(&xp) - grad_at(&xm)) / (2.0 * h);
                let ad = out.eps.0[i].eps.0[j];
                assert!(
                    (ad - fd).abs() < 1e-7 * (1.0 + fd.abs()),
                    "{i} {j}: {ad} {fd}"
                );
            }
        }
    }
}
