//! The recursive Newton-Euler algorithm: the joint forces
//! tau = M(q) q'' + C(q, q') q' - (the generalised gravity force) that give
//! the accelerations q'', and with q'' = 0 the bias terms. Gravity enters as
//! the base's acceleration -g (Featherstone's trick).

use super::kinematics::{joint_placements, subspace};
use super::robot::Robot;
use super::spatial::{cast3, scale, Motion};
use super::workspace::Workspace;
use crate::model::Real;

/// tau for (q, q', q''); `None` stands for zero velocities or
/// accelerations, `gravity: false` for zero gravity. `tau` is overwritten.
pub fn rnea<T: Real, const B: usize>(
    robot: &Robot,
    ws: &mut Workspace<T, B>,
    q: &[T],
    qd: Option<&[T]>,
    qdd: Option<&[T]>,
    gravity: bool,
    tau: &mut [T],
) {
    joint_placements(robot, ws, q);
    let base = Motion {
        lin: if gravity {
            scale(T::from(-1.0), cast3(robot.gravity))
        } else {
            [T::from(0.0); 3]
        },
        ang: [T::from(0.0); 3],
    };
    for (i, body) in robot.bodies.iter().enumerate() {
        let x = &ws.local[i];
        let s = subspace::<T>(body);
        let (v_parent, a_parent) = match body.parent {
            Some(p) => (ws.velocity[p], ws.acceleration[p]),
            None => (Motion::zero(), base),
        };
        let mut a = x.inverse_act_motion(&a_parent);
        if let Some(qdd) = qdd {
            a = a.add(&s.scaled(qdd[i]));
        }
        let inertia = super::spatial::Inertia::<T>::cast(&body.inertia);
        let force = match qd {
            Some(qd) => {
                let vj = s.scaled(qd[i]);
                let v = x.inverse_act_motion(&v_parent).add(&vj);
                a = a.add(&v.cross_motion(&vj));
                ws.velocity[i] = v;
                inertia.times(&a).add(&v.cross_force(&inertia.times(&v)))
            }
            None => {
                ws.velocity[i] = Motion::zero();
                inertia.times(&a)
            }
        };
        ws.acceleration[i] = a;
        ws.force[i] = force;
    }
    for (i, body) in robot.bodies.iter().enumerate().rev() {
        let f = ws.force[i];
        tau[i] = subspace::<T>(body).dot(&f);
        if let Some(p) = body.parent {
            let to_parent = ws.local[i].act_force(&f);
            ws.force[p] = ws.force[p].add(&to_parent);
        }
    }
}

/// C(q, q') q' - (the generalised gravity force): Pinocchio's nonLinearEffects.
pub fn bias<T: Real, const B: usize>(
    robot: &Robot,
    ws: &mut Workspace<T, B>,
    q: &[T],
    qd: &[T],
    tau: &mut [T],
) {
    rnea(robot, ws, q, Some(qd), None, true, tau);
}

/// g(q), the joint forces that hold the robot still against gravity:
/// Pinocchio's computeGeneralizedGravity.
pub fn gravity<T: Real, const B: usize>(
    robot: &Robot,
    ws: &mut Workspace<T, B>,
    q: &[T],
    tau: &mut [T],
) {
    rnea(robot, ws, q, None, None, true, tau);
}

/// C(q, q') q', the velocity terms alone (no gravity).
pub fn velocity_terms<T: Real, const B: usize>(
    robot: &Robot,
    ws: &mut Workspace<T, B>,
    q: &[T],
    qd: &[T],
    tau: &mut [T],
) {
    rnea(robot, ws, q, Some(qd), None, false, tau);
}
