//! Gantry crane in natural coordinates q = [xc, xp, yp]: a cart of mass mc
//! driven by a horizontal force, a point payload mp on a rigid massless cable
//! of length L, phi = (xp - xc)^2 + yp^2 - L^2, gravity along -y.
//! The constraint is nonlinear, so Newton-Raphson iterates for real.

use serde::{Deserialize, Serialize};

use crate::linalg::{Matrix, Vector};
use crate::model::Model;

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
    pub fn servo_row(self) -> (Matrix<1, 3>, f64) {
        let s = match self {
            CraneTask::CartPosition => [1.0, 0.0, 0.0],
            CraneTask::PayloadPosition => [0.0, 1.0, 0.0],
        };
        (Matrix::<1, 3>::from_row_slice(&s), 1.0)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crane {
    pub p: CraneParameters,
}

impl Crane {
    /// Cart at x = 0, cable vertical, at rest.
    pub fn rest_configuration(&self) -> Vector<3> {
        Vector::<3>::new(0.0, 0.0, -self.p.length)
    }
}

impl Model<3, 1, 1> for Crane {
    fn mass(&self, _q: &Vector<3>) -> Matrix<3, 3> {
        Matrix::<3, 3>::from_diagonal(&Vector::<3>::new(self.p.mc, self.p.mp, self.p.mp))
    }
    fn mass_times_derivative(&self, _q: &Vector<3>, _v: &Vector<3>) -> Matrix<3, 3> {
        Matrix::zeros()
    }
    fn coupling_forces(&self, _q: &Vector<3>, _qd: &Vector<3>) -> Vector<3> {
        Vector::zeros()
    }
    fn coupling_forces_derivatives(
        &self,
        _q: &Vector<3>,
        _qd: &Vector<3>,
    ) -> (Matrix<3, 3>, Matrix<3, 3>) {
        (Matrix::zeros(), Matrix::zeros())
    }
    fn applied_forces(&self, _q: &Vector<3>) -> Vector<3> {
        Vector::<3>::new(0.0, 0.0, -self.p.mp * self.p.g)
    }
    fn applied_forces_derivative(&self, _q: &Vector<3>) -> Matrix<3, 3> {
        Matrix::zeros()
    }
    fn input_matrix(&self, _q: &Vector<3>) -> Matrix<3, 1> {
        Matrix::<3, 1>::new(1.0, 0.0, 0.0)
    }
    fn input_times_derivative(&self, _q: &Vector<3>, _u: &Vector<1>) -> Matrix<3, 3> {
        Matrix::zeros()
    }
    fn input_matrix_is_constant(&self) -> bool {
        true
    }
    fn constraint(&self, q: &Vector<3>) -> Vector<1> {
        let dx = q[1] - q[0];
        Vector::<1>::new(dx * dx + q[2] * q[2] - self.p.length * self.p.length)
    }
    fn constraint_jacobian(&self, q: &Vector<3>) -> Matrix<1, 3> {
        let dx = q[1] - q[0];
        Matrix::<1, 3>::new(-2.0 * dx, 2.0 * dx, 2.0 * q[2])
    }
    fn constraint_bias(&self, _q: &Vector<3>, qd: &Vector<3>) -> Vector<1> {
        let dv = qd[1] - qd[0];
        Vector::<1>::new(2.0 * dv * dv + 2.0 * qd[2] * qd[2])
    }
    fn constraint_force_derivative(&self, _q: &Vector<3>, lambda: &Vector<1>) -> Matrix<3, 3> {
        // lambda times the Hessian of phi.
        let l2 = 2.0 * lambda[0];
        Matrix::<3, 3>::new(l2, -l2, 0.0, -l2, l2, 0.0, 0.0, 0.0, l2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crane() -> Crane {
        Crane {
            p: CraneParameters {
                mc: 10.0,
                mp: 1.0,
                length: 1.0,
                g: 9.81,
            },
        }
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        let c = crane();
        let q = Vector::<3>::new(0.1, 0.5, -0.8);
        let qd = Vector::<3>::new(0.3, -0.2, 0.4);
        let lambda = Vector::<1>::new(1.7);
        let e = 1e-6;
        let jac = c.constraint_jacobian(&q);
        let hess = c.constraint_force_derivative(&q, &lambda);
        for j in 0..3 {
            let mut dq = Vector::<3>::zeros();
            dq[j] = e;
            let fd_phi = (c.constraint(&(q + dq)) - c.constraint(&(q - dq)))[0] / (2.0 * e);
            assert!((fd_phi - jac[(0, j)]).abs() < 1e-8);
            let f = |x: &Vector<3>| c.constraint_jacobian(x).transpose() * lambda;
            let fd_force = (f(&(q + dq)) - f(&(q - dq))) / (2.0 * e);
            assert!((fd_force - hess.column(j)).norm() < 1e-8);
        }
        // gamma = (d/dt phi_q) q' along a path q + s q'.
        let s = 1e-6;
        let dphi_q = (c.constraint_jacobian(&(q + qd * s)) - c.constraint_jacobian(&(q - qd * s)))
            / (2.0 * s);
        assert!(((dphi_q * qd)[0] - c.constraint_bias(&q, &qd)[0]).abs() < 1e-7);
    }
}
