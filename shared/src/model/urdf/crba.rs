//! The composite rigid body algorithm: M(q), both triangles.

use super::kinematics::{joint_placements, subspace};
use super::robot::Robot;
use super::spatial::Inertia;
use super::workspace::Workspace;
use crate::model::Real;

/// M(q) into `out` (n x n, column-major; every entry written).
pub fn crba<T: Real, const B: usize>(
    robot: &Robot,
    ws: &mut Workspace<T, B>,
    q: &[T],
    out: &mut [T],
) {
    let n = robot.dofs();
    joint_placements(robot, ws, q);
    for (i, body) in robot.bodies.iter().enumerate() {
        ws.composite[i] = Inertia::cast(&body.inertia);
    }
    for v in out[..n * n].iter_mut() {
        *v = T::from(0.0);
    }
    // Children come after their parents: from the back, a body's composite
    // inertia is complete when it is reached.
    for (i, body) in robot.bodies.iter().enumerate().rev() {
        let mut force = ws.composite[i].times(&subspace(body));
        out[i * n + i] = subspace::<T>(body).dot(&force);
        let mut j = i;
        while let Some(p) = robot.bodies[j].parent {
            force = ws.local[j].act_force(&force);
            j = p;
            let m = subspace::<T>(&robot.bodies[j]).dot(&force);
            out[i * n + j] = m;
            out[j * n + i] = m;
        }
        if let Some(p) = body.parent {
            let moved = ws.composite[i].transformed(&ws.local[i]);
            ws.composite[p] = ws.composite[p].add(&moved);
        }
    }
}
