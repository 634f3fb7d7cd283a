//! Servo constraints sigma(q, t) = 0: the control task (paper 16, 43, 44).

use crate::linalg::{Matrix, Vector};
use crate::trajectory::Trajectory;

/// A servo constraint with the terms the controllers need (SPEC §1).
pub trait ServoConstraint<const N: usize, const L: usize> {
    /// sigma(q, t).
    fn sigma(&self, q: &Vector<N>, t: f64) -> Vector<L>;
    /// sigma_q(q, t) = dsigma/dq.
    fn jacobian(&self, q: &Vector<N>, t: f64) -> Matrix<L, N>;
    /// c(q, t) = dsigma/dt, the explicit time derivative.
    fn time_rate(&self, q: &Vector<N>, t: f64) -> Vector<L>;
    /// (d/dt sigma_q) q' + dc/dt: the acceleration-level terms free of q''.
    fn acceleration_bias(&self, q: &Vector<N>, qd: &Vector<N>, t: f64) -> Vector<L>;
    /// Derivatives for the backward-Euler Jacobian at (q, q', t) with a fixed w:
    /// d(sigma_q w)/dq + d(acceleration_bias)/dq + k_d dc/dq, and d(acceleration_bias)/dq'.
    fn level_derivatives(
        &self,
        q: &Vector<N>,
        qd: &Vector<N>,
        w: &Vector<N>,
        k_d: f64,
        t: f64,
    ) -> (Matrix<L, N>, Matrix<L, N>);

    /// sigma' = sigma_q q' + c.
    fn rate(&self, q: &Vector<N>, qd: &Vector<N>, t: f64) -> Vector<L> {
        self.jacobian(q, t) * qd + self.time_rate(q, t)
    }
}

/// sigma = S q - w zd(t): a linear combination of coordinates following a
/// weighted desired trajectory. All tasks of the paper and of the crane are of this form.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearServo<const N: usize, const L: usize> {
    pub selection: Matrix<L, N>,
    pub weights: Vector<L>,
    pub desired: Trajectory,
}

impl<const N: usize, const L: usize> ServoConstraint<N, L> for LinearServo<N, L> {
    fn sigma(&self, q: &Vector<N>, t: f64) -> Vector<L> {
        self.selection * q - self.weights * self.desired.position(t)
    }

    fn jacobian(&self, _q: &Vector<N>, _t: f64) -> Matrix<L, N> {
        self.selection
    }

    fn time_rate(&self, _q: &Vector<N>, t: f64) -> Vector<L> {
        -self.weights * self.desired.velocity(t)
    }

    fn acceleration_bias(&self, _q: &Vector<N>, _qd: &Vector<N>, t: f64) -> Vector<L> {
        -self.weights * self.desired.acceleration(t)
    }

    fn level_derivatives(
        &self,
        _q: &Vector<N>,
        _qd: &Vector<N>,
        _w: &Vector<N>,
        _k_d: f64,
        _t: f64,
    ) -> (Matrix<L, N>, Matrix<L, N>) {
        // sigma_q and c do not depend on q for a linear servo constraint.
        (Matrix::zeros(), Matrix::zeros())
    }
}
