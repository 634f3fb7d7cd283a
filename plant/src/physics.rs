//! The physical systems as the plant sees them: point masses in Cartesian
//! coordinates, applied forces and holonomic constraints G(x) = 0. This is
//! the plant's own formulation, written from the physics, not from the
//! controllers' descriptor models.

use ctc_shared::benchmark::ChainParameters;
use ctc_shared::crane::CraneParameters;
use ctc_shared::{Matrix, Vector};

/// `P` Cartesian coordinates (diagonal masses), `C` constraints, `L` inputs.
pub trait Physics<const P: usize, const C: usize, const L: usize> {
    fn masses(&self) -> Vector<P>;
    /// All applied forces (gravity, springs, dampers, actuators).
    fn forces(&self, x: &Vector<P>, v: &Vector<P>, u: &Vector<L>) -> Vector<P>;
    fn constraint(&self, x: &Vector<P>) -> Vector<C>;
    fn constraint_jacobian(&self, x: &Vector<P>) -> Matrix<C, P>;
    /// (d/dt G_x) v, so that G_x a + bias = 0 at acceleration level.
    fn constraint_bias(&self, x: &Vector<P>, v: &Vector<P>) -> Vector<C>;
    /// Total mechanical energy (kinetic + gravity + elastic).
    fn energy(&self, x: &Vector<P>, v: &Vector<P>) -> f64;
}

/// The three-block chain: x = [z1, z2, z3] (heights), F on block 1.
#[derive(Clone, Copy, Debug)]
pub struct Chain(pub ChainParameters);

impl Physics<3, 1, 1> for Chain {
    fn masses(&self) -> Vector<3> {
        Vector::<3>::new(self.0.m1, self.0.m2, self.0.m3)
    }
    fn forces(&self, x: &Vector<3>, v: &Vector<3>, u: &Vector<1>) -> Vector<3> {
        let p = &self.0;
        // Spring-damper pull on block 2 towards block 1.
        let pull = p.k * (x[0] - x[1]) + p.d * (v[0] - v[1]);
        Vector::<3>::new(u[0] - p.m1 * p.g - pull, pull - p.m2 * p.g, -p.m3 * p.g)
    }
    fn constraint(&self, x: &Vector<3>) -> Vector<1> {
        Vector::<1>::new(x[1] - x[2] - self.0.l23)
    }
    fn constraint_jacobian(&self, _x: &Vector<3>) -> Matrix<1, 3> {
        Matrix::<1, 3>::new(0.0, 1.0, -1.0)
    }
    fn constraint_bias(&self, _x: &Vector<3>, _v: &Vector<3>) -> Vector<1> {
        Vector::zeros()
    }
    fn energy(&self, x: &Vector<3>, v: &Vector<3>) -> f64 {
        let p = &self.0;
        let m = self.masses();
        let kinetic = 0.5 * (0..3).map(|i| m[i] * v[i] * v[i]).sum::<f64>();
        let gravity = p.g * (0..3).map(|i| m[i] * x[i]).sum::<f64>();
        kinetic + gravity + 0.5 * p.k * (x[0] - x[1]).powi(2)
    }
}

/// The crane: x = [cart x, payload x, payload y], horizontal F on the cart.
#[derive(Clone, Copy, Debug)]
pub struct CraneRig(pub CraneParameters);

impl Physics<3, 1, 1> for CraneRig {
    fn masses(&self) -> Vector<3> {
        Vector::<3>::new(self.0.mc, self.0.mp, self.0.mp)
    }
    fn forces(&self, _x: &Vector<3>, _v: &Vector<3>, u: &Vector<1>) -> Vector<3> {
        Vector::<3>::new(u[0], 0.0, -self.0.mp * self.0.g)
    }
    fn constraint(&self, x: &Vector<3>) -> Vector<1> {
        // Cable length, written as a length difference (not squared), so the
        // plant's constraint function differs from the controller's model.
        let dx = x[1] - x[0];
        Vector::<1>::new((dx * dx + x[2] * x[2]).sqrt() - self.0.length)
    }
    fn constraint_jacobian(&self, x: &Vector<3>) -> Matrix<1, 3> {
        let dx = x[1] - x[0];
        let r = (dx * dx + x[2] * x[2]).sqrt();
        Matrix::<1, 3>::new(-dx / r, dx / r, x[2] / r)
    }
    fn constraint_bias(&self, x: &Vector<3>, v: &Vector<3>) -> Vector<1> {
        // d/dt of the unit vector e = (dx, y)/r, dotted with the relative velocity.
        let (dx, y) = (x[1] - x[0], x[2]);
        let (dvx, vy) = (v[1] - v[0], v[2]);
        let r = (dx * dx + y * y).sqrt();
        let radial = (dx * dvx + y * vy) / r;
        Vector::<1>::new((dvx * dvx + vy * vy - radial * radial) / r)
    }
    fn energy(&self, x: &Vector<3>, v: &Vector<3>) -> f64 {
        let m = self.masses();
        let kinetic = 0.5 * (0..3).map(|i| m[i] * v[i] * v[i]).sum::<f64>();
        kinetic + self.0.mp * self.0.g * x[2]
    }
}
