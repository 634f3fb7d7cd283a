//! Nonlinear outputs: a frame origin's coordinate in the world along a
//! direction, s(q) = d . p(q), from the robot's forward kinematics over the
//! generic scalar. Its Jacobian s_q and the acceleration term
//! (d/dt s_q) q' = d^2/ds^2 s(q + s q') come from one pass of dual numbers
//! per four coordinates (`Jet`), as phi_q and gamma do.

use std::sync::Arc;

use crate::capacity::{MAX_L, MAX_N};
use crate::model::jet::{Jet, Lanes, LANES};
use crate::model::urdf::{frame_origin, Robot};
use crate::model::Real;

/// The coordinate of one frame's origin along `direction` (world axes, unit length).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameCoordinate {
    /// Index into `Robot::frames`.
    pub frame: usize,
    pub direction: [f64; 3],
}

/// The servo rows that are frame coordinates of one robot.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameOutputs {
    pub robot: Arc<Robot>,
    /// (servo row, what it measures).
    pub rows: Vec<(usize, FrameCoordinate)>,
}

type J = Jet<f64, LANES>;

impl FrameOutputs {
    /// s(q) of each frame row into `out[row]` (other entries untouched).
    pub fn evaluate<T: Real>(&self, q: &[T], out: &mut [T]) {
        let robot = &*self.robot;
        for (row, c) in &self.rows {
            let p = frame_origin(robot, &robot.frames[c.frame], q);
            out[*row] = p[0] * c.direction[0] + p[1] * c.direction[1] + p[2] * c.direction[2];
        }
    }

    /// s_q added into the rows of `jacobian` (l x n, column-major) and
    /// (d/dt s_q) q' written into `bias[row]`, at (q, q').
    pub fn jacobian_and_bias(&self, q: &[f64], qd: &[f64], jacobian: &mut [f64], bias: &mut [f64]) {
        let n = q.len();
        let l = bias.len();
        let mut x = [J::from_re(0.0); MAX_N];
        let mut out = [J::from_re(0.0); MAX_L];
        for start in (0..n.max(1)).step_by(LANES) {
            for (i, (xi, (qi, qdi))) in x.iter_mut().zip(q.iter().zip(qd)).enumerate() {
                let mut eps = Lanes([0.0; LANES]);
                if (start..start + LANES).contains(&i) {
                    eps.0[i - start] = 1.0;
                }
                *xi = J::new(*qi, eps, *qdi, 0.0);
            }
            self.evaluate(&x[..n], &mut out[..l]);
            for (row, _) in &self.rows {
                let o = &out[*row];
                for k in 0..LANES.min(n - start) {
                    jacobian[(start + k) * l + row] += o.eps.0[k];
                }
                bias[*row] = o.v2;
            }
        }
    }
}
