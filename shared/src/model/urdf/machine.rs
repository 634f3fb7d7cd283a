//! A URDF robot as a machine of the loop: its equations (`UrdfModel`, with
//! the scenario's springs), the servo outputs of its task, the reference
//! configuration the run starts from, and the numbers that identify it to
//! the other end of the loop. The scenario's `[model.robot]` table says
//! what the URDF does not (`crate::scenario`'s `robot.rs` checks it).

use std::path::PathBuf;
use std::sync::Arc;

use super::closure::ClosureKind;
use super::equations::UrdfModel;
use super::robot::JointKind;
use crate::servo::{Output, Servo};
use crate::trajectory::Trajectory;

#[derive(Clone, Debug, PartialEq)]
pub struct RobotModel {
    /// The URDF file it was read from.
    pub path: PathBuf,
    pub equations: Arc<UrdfModel>,
    /// The task's outputs, one per input.
    pub outputs: Vec<Output>,
    /// The configuration at t = 0 unless `[initial] q` says otherwise.
    pub reference: Vec<f64>,
}

impl RobotModel {
    /// The robot's name in its URDF.
    pub fn name(&self) -> &str {
        &self.equations.robot.name
    }

    /// The names of the coordinates: the moving joints, in body order.
    pub fn coordinate_names(&self) -> Vec<String> {
        let robot = &self.equations.robot;
        robot.bodies.iter().map(|b| b.joint.clone()).collect()
    }

    /// The names of the inputs: the actuated joints, in input order.
    pub fn input_names(&self) -> Vec<String> {
        let robot = &self.equations.robot;
        let bodies = &self.equations.actuated;
        bodies
            .iter()
            .map(|b| robot.bodies[*b].joint.clone())
            .collect()
    }

    /// The servo constraint of the task following `desired`.
    pub fn servo(&self, desired: Trajectory) -> Servo {
        Servo::of_outputs(&self.outputs, self.reference.len(), desired)
            .with_frames(self.equations.robot.clone(), &self.outputs)
    }

    /// Every number of the robot and of what the scenario adds, by key: the
    /// loop identity compares them, so a plant with another URDF (or another
    /// mass, spring or input) is told apart from the controller's.
    pub fn parameters(&self) -> Vec<(String, f64)> {
        let m = &self.equations;
        let robot = &m.robot;
        let mut p = Vec::new();
        for (k, g) in ["x", "y", "z"].iter().zip(robot.gravity) {
            p.push((format!("gravity.{k}"), g));
        }
        for b in &robot.bodies {
            let key = |field: &str| format!("{}.{field}", b.joint);
            let kind = match b.kind {
                JointKind::Revolute => 0.0,
                JointKind::Prismatic => 1.0,
            };
            p.push((key("prismatic"), kind));
            for (k, v) in ["x", "y", "z"].iter().zip(b.axis) {
                p.push((key(&format!("axis.{k}")), v));
            }
            for (k, v) in ["x", "y", "z"].iter().zip(b.tree.pos) {
                p.push((key(&format!("origin.{k}")), v));
            }
            for (i, row) in b.tree.rot.0.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    p.push((key(&format!("origin.r{i}{j}")), *v));
                }
            }
            p.push((key("mass"), b.inertia.mass));
            for (k, v) in ["x", "y", "z"].iter().zip(b.inertia.first) {
                p.push((key(&format!("first_moment.{k}")), v));
            }
            for (i, row) in b.inertia.rot.0.iter().enumerate() {
                for (j, v) in row.iter().enumerate().skip(i) {
                    p.push((key(&format!("inertia.i{i}{j}")), *v));
                }
            }
            p.push((key("damping"), b.damping));
        }
        for (k, b) in m.actuated.iter().enumerate() {
            p.push((format!("input{k}.joint"), *b as f64));
        }
        for s in &m.springs {
            let joint = &robot.bodies[s.body].joint;
            p.push((format!("{joint}.spring.stiffness"), s.stiffness));
            p.push((format!("{joint}.spring.rest"), s.rest));
            p.push((format!("{joint}.spring.damping"), s.damping));
        }
        for (k, c) in m.closures.iter().enumerate() {
            for (end, f) in ["a", "b"].iter().zip(c.frames) {
                p.push((format!("closure{k}.{end}"), f as f64));
            }
            match c.kind {
                ClosureKind::Point { axes } => {
                    for (axis, held) in ["x", "y", "z"].iter().zip(axes) {
                        p.push((format!("closure{k}.{axis}"), f64::from(u8::from(held))));
                    }
                }
                ClosureKind::Distance { length } => {
                    p.push((format!("closure{k}.distance"), length))
                }
            }
        }
        p
    }
}
