//! Gantry crane in natural coordinates q = [xc, xp, yp]: a cart of mass mc
//! driven by a horizontal force, a point payload mp on a rigid massless cable
//! of length L, phi = (xp - xc)^2 + yp^2 - L^2, gravity along -y.
//! The constraint is nonlinear, so Newton-Raphson iterates for real.

use serde::{Deserialize, Serialize};

use super::{Equations, Real, Sizes, Structure};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CraneParameters {
    /// Cart mass (kg).
    pub mc: f64,
    /// Payload mass (kg).
    pub mp: f64,
    /// Cable length (m).
    pub length: f64,
    pub g: f64,
}

/// The crane tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CraneTask {
    /// sigma = xc - zd (collocated).
    CartPosition,
    /// sigma = xp - zd (non-collocated).
    PayloadPosition,
}

impl CraneTask {
    pub fn servo_row(self) -> ([f64; 3], f64) {
        let s = match self {
            CraneTask::CartPosition => [1.0, 0.0, 0.0],
            CraneTask::PayloadPosition => [0.0, 1.0, 0.0],
        };
        (s, 1.0)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crane {
    pub p: CraneParameters,
}

impl Crane {
    /// Cart at x = 0, cable vertical, at rest.
    pub fn rest_configuration(&self) -> [f64; 3] {
        [0.0, 0.0, -self.p.length]
    }
}

impl Equations for Crane {
    fn sizes(&self) -> Sizes {
        Sizes { n: 3, m: 1, l: 1 }
    }
    fn structure(&self) -> Structure {
        Structure {
            constant_mass: true,
            constant_input: true,
            affine_constraints: false,
            // (xp - xc)^2 + yp^2 - L^2.
            quadratic_constraints: true,
            // No coupling forces; gravity is constant.
            linear_forces: true,
            recursive_inverse_dynamics: false,
        }
    }
    fn mass<T: Real>(&self, _q: &[T], out: &mut [T]) {
        out[0] = T::from(self.p.mc);
        out[4] = T::from(self.p.mp);
        out[8] = T::from(self.p.mp);
    }
    fn coupling<T: Real>(&self, _q: &[T], _qd: &[T], _out: &mut [T]) {}
    fn applied<T: Real>(&self, _q: &[T], out: &mut [T]) {
        out[2] = T::from(-self.p.mp * self.p.g);
    }
    fn input<T: Real>(&self, _q: &[T], out: &mut [T]) {
        out[0] = T::from(1.0);
    }
    fn constraint<T: Real>(&self, q: &[T], out: &mut [T]) {
        let dx = q[1] - q[0];
        out[0] = dx * dx + q[2] * q[2] - self.p.length * self.p.length;
    }
}
