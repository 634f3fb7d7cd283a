//! Forward kinematics (each body's and frame's placement in the world) and
//! frame Jacobians in Pinocchio's LOCAL_WORLD_ALIGNED convention: the
//! velocity of the frame's origin and the angular velocity, both in world
//! axes, rows (linear; angular).

use super::robot::{Body, Frame, JointKind, Robot};
use super::spatial::{cast3, cross, zero, Mat3, Motion, Transform, V3};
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

/// The world position of `frame`'s origin at q, from the frame up to the
/// root: one joint placement per body on the way, applied to the point,
/// with no workspace (what a frame output needs, at the cost of a few
/// products per body, where `forward_kinematics` places every body).
pub fn frame_origin<T: Real>(robot: &Robot, frame: &Frame, q: &[T]) -> V3<T> {
    let mut p: V3<T> = cast3(frame.placement.pos);
    let mut next = frame.body;
    while let Some(j) = next {
        let body = &robot.bodies[j];
        let axis: V3<T> = cast3(body.axis);
        // The joint's motion: p + s (a x p) + (1 - c) a x (a x p) (Rodrigues,
        // `Mat3::about`), or p + q a; then the joint's origin in its parent.
        let moved = match body.kind {
            JointKind::Revolute => {
                let (s, c) = q[j].sin_cos();
                let ap = cross(axis, p);
                let aap = cross(axis, ap);
                let one_c = T::from(1.0) - c;
                [0, 1, 2].map(|k| p[k] + s * ap[k] + one_c * aap[k])
            }
            JointKind::Prismatic => [0, 1, 2].map(|k| p[k] + q[j] * body.axis[k]),
        };
        let (r, t) = (&body.tree.rot.0, body.tree.pos);
        p = [0, 1, 2].map(|i| moved[0] * r[i][0] + moved[1] * r[i][1] + moved[2] * r[i][2] + t[i]);
        next = body.parent;
    }
    p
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Leaf to root gives each frame's origin as the whole tree's forward
    /// kinematics does, for revolute, continuous, prismatic and fixed
    /// joints with rotated origins.
    #[test]
    fn frame_origin_is_forward_kinematics_placement() {
        for file in ["panda.urdf", "cart_pendulum.urdf", "gantry_crane.urdf"] {
            let path = format!("{}/../models/urdf/{file}", env!("CARGO_MANIFEST_DIR"));
            let text = std::fs::read_to_string(&path).expect("reads");
            let robot = Robot::from_urdf(&path, &text).expect("parses");
            let n = robot.dofs();
            let mut ws = Workspace::<f64, 16>::new();
            for k in 0..5 {
                let q: Vec<f64> = (0..n)
                    .map(|i| ((i * 7 + k * 3) as f64).sin() * 1.3)
                    .collect();
                forward_kinematics(&robot, &mut ws, &q);
                for frame in &robot.frames {
                    let expected = frame_placement(&ws, frame).pos;
                    let got = frame_origin(&robot, frame, &q);
                    for i in 0..3 {
                        assert!(
                            (got[i] - expected[i]).abs() < 1e-14,
                            "{file} {}: {got:?} vs {expected:?}",
                            frame.name
                        );
                    }
                }
            }
        }
    }
}
