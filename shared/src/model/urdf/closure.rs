//! Loop closures: two frames of the robot held together. A URDF is a tree,
//! so a closed chain (a four-bar) is written as the tree it becomes when
//! one joint is cut, and the scenario says which two frames the cut joint
//! held together. The closure's equations are the robot's constraints
//! phi(q) = 0, evaluated from forward kinematics over the generic scalar;
//! phi_q, gamma and the Hessians come from automatic differentiation as for
//! every model.

use super::kinematics::{forward_kinematics, frame_placement};
use super::robot::Robot;
use super::spatial::{dot, sub};
use super::workspace::Workspace;
use crate::model::Real;

/// What a closure holds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ClosureKind {
    /// The two origins coincide along the world axes marked (x, y, z): all
    /// three in 3D; the two of its plane for a planar loop, whose third
    /// equation would repeat the others.
    Point { axes: [bool; 3] },
    /// The two origins at a fixed distance (a massless bar between them).
    Distance { length: f64 },
}

/// Two frames (indices into `Robot::frames`) and what holds them together.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Closure {
    pub frames: [usize; 2],
    pub kind: ClosureKind,
}

impl Closure {
    /// The number of its equations.
    pub fn equations(&self) -> usize {
        match self.kind {
            ClosureKind::Point { axes } => axes.iter().filter(|a| **a).count(),
            ClosureKind::Distance { .. } => 1,
        }
    }

    /// Its equations into `out` (length `equations()`), after
    /// `forward_kinematics`: the origins' difference along each held axis,
    /// or (|d|^2 - L^2) / (2 L), which is |d| - L to first order (metres,
    /// as the point equations are).
    pub fn evaluate<T: Real, const B: usize>(
        &self,
        robot: &Robot,
        ws: &Workspace<T, B>,
        out: &mut [T],
    ) {
        let [a, b] = self
            .frames
            .map(|f| frame_placement(ws, &robot.frames[f]).pos);
        let d = sub(a, b);
        match self.kind {
            ClosureKind::Point { axes } => {
                let held = (0..3).filter(|k| axes[*k]);
                for (o, k) in out.iter_mut().zip(held) {
                    *o = d[k];
                }
            }
            ClosureKind::Distance { length } => {
                out[0] = (dot(d, d) - length * length) / (2.0 * length);
            }
        }
    }
}

/// Every closure's equations, in order, into `out`.
pub fn closures<T: Real, const B: usize>(
    robot: &Robot,
    closures: &[Closure],
    ws: &mut Workspace<T, B>,
    q: &[T],
    out: &mut [T],
) {
    forward_kinematics(robot, ws, q);
    let mut at = 0;
    for c in closures {
        let k = c.equations();
        c.evaluate(robot, ws, &mut out[at..at + k]);
        at += k;
    }
}
