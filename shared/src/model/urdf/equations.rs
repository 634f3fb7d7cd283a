//! A URDF robot as `Equations`: M(q) by the composite rigid body algorithm,
//! C(q, q') = C(q, q') q' (Newton-Euler without gravity) + the joint
//! dampers D q' + the joint springs K (q - q_rest) (a flexible joint, which
//! URDF cannot say and the scenario adds), Q(q) = -g(q), H the selection of
//! the actuated joints, phi(q) the scenario's loop closures (two frames held
//! together; none for a tree). Each evaluation works in a workspace on the stack, sized
//! for the robot (8, 16 or `MAX_N` bodies): nothing allocates.

use std::sync::Arc;

use super::closure::{closures, Closure};
use super::crba::crba;
use super::error::UrdfError;
use super::rnea::{gravity, rnea, velocity_terms};
use super::robot::Robot;
use super::with_workspace;
use crate::capacity::MAX_L;
use crate::model::{Equations, Real, Sizes, Structure};

#[derive(Clone, Debug, PartialEq)]
pub struct UrdfModel {
    pub robot: Arc<Robot>,
    /// The actuated joints' bodies, in input order.
    pub actuated: Vec<usize>,
    /// Springs and dampers on joints beyond the URDF's own `<dynamics>`.
    pub springs: Vec<JointSpring>,
    /// Pairs of frames held together: the constraints phi(q) = 0.
    pub closures: Vec<Closure>,
}

/// A torsional (or, on a prismatic joint, linear) spring and damper on one
/// joint: generalised force -stiffness (q - rest) - damping q'.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointSpring {
    /// The joint's body (and coordinate).
    pub body: usize,
    pub stiffness: f64,
    pub rest: f64,
    pub damping: f64,
}

impl UrdfModel {
    /// The robot with the named joints actuated, in that order.
    pub fn new(robot: Robot, actuated: &[&str]) -> Result<Self, UrdfError> {
        let mut bodies = Vec::with_capacity(actuated.len());
        for name in actuated {
            match robot.joint(name) {
                Some(b) if !bodies.contains(&b) => bodies.push(b),
                _ => {
                    return Err(UrdfError::UnknownActuated {
                        file: robot.file.clone(),
                        joint: name.to_string(),
                    })
                }
            }
        }
        Self::with_bodies(robot, bodies)
    }

    /// The robot with the joints `<ros2_control>` commands by effort
    /// actuated, or, without `<ros2_control>`, every joint.
    pub fn with_default_inputs(robot: Robot) -> Result<Self, UrdfError> {
        let bodies = match &robot.effort_joints {
            Some(list) => list.clone(),
            None => (0..robot.dofs()).collect(),
        };
        Self::with_bodies(robot, bodies)
    }

    fn with_bodies(robot: Robot, actuated: Vec<usize>) -> Result<Self, UrdfError> {
        if actuated.len() > MAX_L {
            return Err(UrdfError::TooManyInputs {
                file: robot.file.clone(),
                count: actuated.len(),
                max: MAX_L,
            });
        }
        Ok(UrdfModel {
            robot: Arc::new(robot),
            actuated,
            springs: Vec::new(),
            closures: Vec::new(),
        })
    }

    /// The same robot with `springs` on its joints.
    pub fn with_springs(mut self, springs: Vec<JointSpring>) -> Self {
        self.springs = springs;
        self
    }

    /// The URDF dampers and the scenario's springs, added to `out`.
    fn joint_forces<T: Real>(&self, q: &[T], qd: &[T], out: &mut [T]) {
        for ((o, body), v) in out.iter_mut().zip(&self.robot.bodies).zip(qd) {
            if body.damping != 0.0 {
                *o += *v * body.damping;
            }
        }
        for s in &self.springs {
            out[s.body] += (q[s.body] - T::from(s.rest)) * s.stiffness + qd[s.body] * s.damping;
        }
    }

    /// The same robot with `closures` holding its frames together.
    pub fn with_closures(mut self, closures: Vec<Closure>) -> Self {
        self.closures = closures;
        self
    }
}

impl Equations for UrdfModel {
    fn sizes(&self) -> Sizes {
        Sizes {
            n: self.robot.dofs(),
            m: self.closures.iter().map(Closure::equations).sum(),
            l: self.actuated.len(),
        }
    }
    fn structure(&self) -> Structure {
        Structure {
            constant_mass: false,
            constant_input: true,
            // A tree has no constraints: trivially affine.
            affine_constraints: self.closures.is_empty(),
            quadratic_constraints: false,
            linear_forces: false,
            recursive_inverse_dynamics: true,
        }
    }
    // Not inlined: three workspace sizes of CRBA or RNEA would grow
    // `AnyModel`'s dispatch, which the other models' steps go through.
    #[inline(never)]
    fn mass<T: Real>(&self, q: &[T], out: &mut [T]) {
        with_workspace!(self.robot.dofs(), T, |ws| crba(
            &self.robot,
            &mut ws,
            q,
            out
        ))
    }
    // Not inlined: three workspace sizes of CRBA or RNEA would grow
    // `AnyModel`'s dispatch, which the other models' steps go through.
    #[inline(never)]
    fn coupling<T: Real>(&self, q: &[T], qd: &[T], out: &mut [T]) {
        with_workspace!(self.robot.dofs(), T, |ws| velocity_terms(
            &self.robot,
            &mut ws,
            q,
            qd,
            out
        ));
        self.joint_forces(q, qd, out);
    }
    // Not inlined: three workspace sizes of CRBA or RNEA would grow
    // `AnyModel`'s dispatch, which the other models' steps go through.
    #[inline(never)]
    fn applied<T: Real>(&self, q: &[T], out: &mut [T]) {
        with_workspace!(self.robot.dofs(), T, |ws| gravity(
            &self.robot,
            &mut ws,
            q,
            out
        ));
        for o in out.iter_mut() {
            *o = -*o;
        }
    }
    /// Newton-Euler with the acceleration and gravity: M a + C q' + g in
    /// one pass, and the dampers and springs of `coupling`.
    #[inline(never)]
    fn inverse_dynamics<T: Real>(&self, q: &[T], qd: &[T], a: &[T], out: &mut [T]) {
        with_workspace!(self.robot.dofs(), T, |ws| rnea(
            &self.robot,
            &mut ws,
            q,
            Some(qd),
            Some(a),
            true,
            out
        ));
        self.joint_forces(q, qd, out);
    }
    fn input<T: Real>(&self, _q: &[T], out: &mut [T]) {
        let n = self.robot.dofs();
        for (k, b) in self.actuated.iter().enumerate() {
            out[k * n + b] = T::from(1.0);
        }
    }
    #[inline(never)]
    fn constraint<T: Real>(&self, q: &[T], out: &mut [T]) {
        if self.closures.is_empty() {
            return;
        }
        with_workspace!(self.robot.dofs(), T, |ws| closures(
            &self.robot,
            &self.closures,
            &mut ws,
            q,
            out
        ))
    }
}
