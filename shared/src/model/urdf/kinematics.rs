//! Forward kinematics (each body's and frame's placement in the world) and
//! frame Jacobians in Pinocchio's LOCAL_WORLD_ALIGNED convention: the
//! velocity of the frame's origin and the angular velocity, both in world
//! axes, rows (linear; angular).

use super::robot::{Body, Frame, JointKind, Robot};
use super::spatial::{cast3, cross, zero, Mat3, Motion, Transform};
use super::workspace::Workspace;
use crate::model::Real;

/// The joint's motion subspace S in the body's frame (a unit twist).
pub fn subspace<T: Real>(body: &Body) -> Motion<T> {
    let axis = cast3(body.axis);
    match body.kind {
        JointKind::Revolute => Motion {
            lin: [zero(); 3],
            ang: axis,
        },
        JointKind::Prismatic => Motion {
            lin: axis,
            ang: [zero(); 3],
        },
    }
}

/// parent M body at joint value q: the joint's origin, then its motion.
pub fn joint_placement<T: Real>(body: &Body, q: T) -> Transform<T> {
    let tree = Transform::<T>::cast(&body.tree);
    let axis = cast3(body.axis);
    match body.kind {
        JointKind::Revolute => Transform {
            rot: tree.rot.mul(&Mat3::about(axis, q)),
            pos: tree.pos,
        },
        JointKind::Prismatic => Transform {
            rot: tree.rot,
            pos: super::spatial::add(tree.pos, tree.rot.apply(super::spatial::scale(q, axis))),
        },
    }
}

fn check<T, const B: usize>(robot: &Robot, q: &[T]) {
    assert!(
        robot.dofs() <= B && q.len() == robot.dofs(),
        "a workspace of {B} bodies and {} coordinates for {} dofs",
        q.len(),
        robot.dofs()
    );
}

/// Each body's placement in its parent, into `ws.local`.
pub fn joint_placements<T: Real, const B: usize>(robot: &Robot, ws: &mut Workspace<T, B>, q: &[T]) {
    check::<T, B>(robot, q);
    for (i, body) in robot.bodies.iter().enumerate() {
        ws.local[i] = joint_placement(body, q[i]);
    }
}

/// `ws.local` and each body's placement in the world, `ws.world`.
pub fn forward_kinematics<T: Real, const B: usize>(
    robot: &Robot,
    ws: &mut Workspace<T, B>,
    q: &[T],
) {
    joint_placements(robot, ws, q);
    for (i, body) in robot.bodies.iter().enumerate() {
        ws.world[i] = match body.parent {
            Some(p) => ws.world[p].compose(&ws.local[i]),
            None => ws.local[i],
        };
    }
}

/// world M frame, after `forward_kinematics`.
pub fn frame_placement<T: Real, const B: usize>(
    ws: &Workspace<T, B>,
    frame: &Frame,
) -> Transform<T> {
    let placement = Transform::<T>::cast(&frame.placement);
    match frame.body {
        Some(b) => ws.world[b].compose(&placement),
        None => placement,
    }
}

/// The frame's 6 x n Jacobian (column-major, rows: the origin's velocity,
/// then the angular velocity, in world axes), after `forward_kinematics`.
/// `out` arrives zeroed; the columns of joints that do not move the frame
/// stay zero.
pub fn frame_jacobian<T: Real, const B: usize>(
    robot: &Robot,
    ws: &Workspace<T, B>,
    frame: &Frame,
    out: &mut [T],
) {
    let origin = frame_placement(ws, frame).pos;
    let mut next = frame.body;
    while let Some(j) = next {
        let body = &robot.bodies[j];
        let world = &ws.world[j];
        let z = world.rot.apply(cast3(body.axis));
        let column = &mut out[6 * j..6 * j + 6];
        match body.kind {
            JointKind::Revolute => {
                let lin = cross(z, super::spatial::sub(origin, world.pos));
                column[..3].copy_from_slice(&lin);
                column[3..].copy_from_slice(&z);
            }
            JointKind::Prismatic => column[..3].copy_from_slice(&z),
        }
        next = body.parent;
    }
}
