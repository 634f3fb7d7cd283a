//! The immutable robot model built from a URDF description: a tree of
//! bodies from the URDF's root, one body (and one coordinate) per moving
//! joint, in depth-first order (a body's parent comes before it). A fixed
//! joint is merged into its parent: its child link's inertia is added to
//! the parent body at the parent's frame, and its frames are kept as
//! frames of that body. The root link is the world: its inertia does not
//! enter the dynamics.

use std::collections::HashMap;

use super::error::UrdfError;
use super::parse::{parse, Description, JointType};
use super::spatial::{Inertia, Mat3, Transform, V3};
use crate::capacity::MAX_N;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Revolute or continuous: a rotation about the axis.
    Revolute,
    /// A translation along the axis.
    Prismatic,
}

/// A moving joint and the rigid body it moves (its child link with every
/// link fixed to it).
#[derive(Clone, Debug, PartialEq)]
pub struct Body {
    pub joint: String,
    pub link: String,
    /// The parent body; `None`: the world.
    pub parent: Option<usize>,
    pub kind: JointKind,
    /// The unit axis, in the joint's (and the body's) frame.
    pub axis: V3<f64>,
    /// The joint's frame at q = 0 in the parent body's frame.
    pub tree: Transform<f64>,
    /// The body's inertia, in its frame.
    pub inertia: Inertia<f64>,
    /// A linear joint damper, generalised force -damping q'.
    pub damping: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameKind {
    Link,
    Joint,
}

/// A named frame (every link and every joint of the file) fixed to a body.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub name: String,
    pub kind: FrameKind,
    /// `None`: fixed to the world.
    pub body: Option<usize>,
    /// The frame in its body's frame.
    pub placement: Transform<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Robot {
    /// The file it was read from (for errors about it later).
    pub file: String,
    pub name: String,
    pub bodies: Vec<Body>,
    pub frames: Vec<Frame>,
    /// Gravity in the world frame (Pinocchio's default, (0, 0, -9.81)).
    pub gravity: V3<f64>,
    /// The bodies whose joints `<ros2_control>` commands by effort; `None`
    /// without `<ros2_control>`.
    pub effort_joints: Option<Vec<usize>>,
    /// What the file says that the model leaves out (joint friction).
    pub notes: Vec<String>,
}

impl Robot {
    /// Reads URDF text; `file` names it in the errors.
    pub fn from_urdf(file: &str, text: &str) -> Result<Robot, UrdfError> {
        Robot::from_description(file, &parse(file, text)?)
    }

    /// Reads URDF text with the moving joints `locked` held at zero: each
    /// becomes a fixed joint, its child merged into its parent (Pinocchio's
    /// `buildReducedModel` at the zero configuration). A name that is not a
    /// moving joint of the file is an error.
    pub fn from_urdf_locked(file: &str, text: &str, locked: &[&str]) -> Result<Robot, UrdfError> {
        let mut d = parse(file, text)?;
        for name in locked {
            match d.joints.iter_mut().find(|j| j.name == *name) {
                Some(j) if j.kind != JointType::Fixed => j.kind = JointType::Fixed,
                _ => {
                    return Err(UrdfError::UnknownLocked {
                        file: file.to_string(),
                        joint: name.to_string(),
                    })
                }
            }
        }
        if let Some(effort) = &mut d.effort_joints {
            effort.retain(|j| !locked.contains(&j.as_str()));
        }
        Robot::from_description(file, &d)
    }

    /// The number of coordinates (moving joints).
    pub fn dofs(&self) -> usize {
        self.bodies.len()
    }

    /// The body (and coordinate) of a moving joint.
    pub fn joint(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.joint == name)
    }

    pub fn frame(&self, name: &str) -> Option<&Frame> {
        self.frames.iter().find(|f| f.name == name)
    }

    /// The tree of a parsed description.
    pub fn from_description(file: &str, d: &Description) -> Result<Robot, UrdfError> {
        let f = || file.to_string();
        let mut link_index = HashMap::new();
        for (i, link) in d.links.iter().enumerate() {
            if link_index.insert(link.name.as_str(), i).is_some() {
                return Err(UrdfError::Duplicate {
                    file: f(),
                    kind: "link",
                    name: link.name.clone(),
                });
            }
            if let Some(inertial) = &link.inertial {
                let bad = |field, problem| UrdfError::BadInertia {
                    file: f(),
                    link: link.name.clone(),
                    field,
                    problem,
                };
                if inertial.mass < 0.0 {
                    return Err(bad("mass", "is negative"));
                }
                if (0..3).any(|i| inertial.tensor.0[i][i] < 0.0) {
                    return Err(bad("inertia", "has a negative diagonal entry"));
                }
            }
        }
        if d.links.is_empty() {
            return Err(UrdfError::NoLinks { file: f() });
        }
        let mut joint_names = HashMap::new();
        let mut parent_joint: Vec<Option<usize>> = vec![None; d.links.len()];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); d.links.len()];
        for (j, joint) in d.joints.iter().enumerate() {
            if joint_names.insert(joint.name.as_str(), j).is_some() {
                return Err(UrdfError::Duplicate {
                    file: f(),
                    kind: "joint",
                    name: joint.name.clone(),
                });
            }
            let find = |field, link: &str| {
                link_index
                    .get(link)
                    .copied()
                    .ok_or_else(|| UrdfError::UnknownLink {
                        file: f(),
                        joint: joint.name.clone(),
                        field,
                        link: link.into(),
                    })
            };
            let parent = find("parent", &joint.parent)?;
            let child = find("child", &joint.child)?;
            if let Some(first) = parent_joint[child] {
                return Err(UrdfError::TwoParents {
                    file: f(),
                    link: joint.child.clone(),
                    first: d.joints[first].name.clone(),
                    second: joint.name.clone(),
                });
            }
            parent_joint[child] = Some(j);
            children[parent].push(j);
        }
        let roots: Vec<usize> = (0..d.links.len())
            .filter(|l| parent_joint[*l].is_none())
            .collect();
        let root = match roots[..] {
            [root] => root,
            [] => {
                return Err(UrdfError::Cycle {
                    file: f(),
                    joint: d.joints[0].name.clone(),
                })
            }
            _ => {
                let names: Vec<String> = roots
                    .iter()
                    .map(|l| format!("`{}`", d.links[*l].name))
                    .collect();
                return Err(UrdfError::TwoRoots {
                    file: f(),
                    links: names.join(", "),
                });
            }
        };
        let moving = d
            .joints
            .iter()
            .filter(|j| j.kind != JointType::Fixed)
            .count();
        if moving > MAX_N {
            return Err(UrdfError::TooManyJoints {
                file: f(),
                count: moving,
                max: MAX_N,
            });
        }

        let mut robot = Robot {
            file: f(),
            name: d.name.clone(),
            bodies: Vec::with_capacity(moving),
            frames: Vec::with_capacity(d.links.len() + d.joints.len()),
            gravity: [0.0, 0.0, -9.81],
            effort_joints: None,
            notes: Vec::new(),
        };
        // Does any link of a body's subtree have an <inertial>?
        let mut has_inertial = Vec::with_capacity(moving);
        // Depth first with an explicit stack (a deep file cannot overflow
        // it): (link, its body, the link's frame in the body's frame).
        let mut stack = vec![(root, None::<usize>, Transform::<f64>::identity())];
        let mut visited = 0;
        while let Some((l, body, at)) = stack.pop() {
            visited += 1;
            let link = &d.links[l];
            robot.frames.push(Frame {
                name: link.name.clone(),
                kind: FrameKind::Link,
                body,
                placement: at,
            });
            if let (Some(b), Some(i)) = (body, &link.inertial) {
                let own = Inertia::from_com(i.mass, i.xyz, &Mat3::from_rpy(i.rpy), &i.tensor);
                robot.bodies[b].inertia = robot.bodies[b].inertia.add(&own.transformed(&at));
                has_inertial[b] = true;
            }
            // Reversed onto the stack: the children are visited in document order.
            for &j in children[l].iter().rev() {
                let joint = &d.joints[j];
                let origin = Transform {
                    rot: Mat3::from_rpy(joint.rpy),
                    pos: joint.xyz,
                };
                let placement = at.compose(&origin);
                let child = link_index[joint.child.as_str()];
                if joint.friction != 0.0 {
                    robot.notes.push(format!(
                        "{file}: joint `{}`: friction {} is not modelled",
                        joint.name, joint.friction
                    ));
                }
                let kind = match joint.kind {
                    JointType::Fixed => {
                        robot.frames.push(Frame {
                            name: joint.name.clone(),
                            kind: FrameKind::Joint,
                            body,
                            placement,
                        });
                        stack.push((child, body, placement));
                        continue;
                    }
                    JointType::Revolute | JointType::Continuous => JointKind::Revolute,
                    JointType::Prismatic => JointKind::Prismatic,
                };
                let norm = joint.axis.iter().map(|a| a * a).sum::<f64>().sqrt();
                if norm == 0.0 {
                    return Err(UrdfError::ZeroAxis {
                        file: f(),
                        joint: joint.name.clone(),
                    });
                }
                let b = robot.bodies.len();
                robot.bodies.push(Body {
                    joint: joint.name.clone(),
                    link: joint.child.clone(),
                    parent: body,
                    kind,
                    axis: joint.axis.map(|a| a / norm),
                    tree: placement,
                    inertia: Inertia::zero(),
                    damping: joint.damping,
                });
                has_inertial.push(false);
                robot.frames.push(Frame {
                    name: joint.name.clone(),
                    kind: FrameKind::Joint,
                    body: Some(b),
                    placement: Transform::identity(),
                });
                stack.push((child, Some(b), Transform::identity()));
            }
        }
        if visited < d.links.len() {
            // Every link has one parent, so what the root does not reach
            // hangs on a cycle.
            let mut reached = vec![false; d.links.len()];
            for frame in robot.frames.iter().filter(|f| f.kind == FrameKind::Link) {
                reached[link_index[frame.name.as_str()]] = true;
            }
            let l = reached.iter().position(|r| !r).unwrap_or(0);
            let joint = parent_joint[l].map_or(String::new(), |j| d.joints[j].name.clone());
            return Err(UrdfError::Cycle { file: f(), joint });
        }
        // The stack visits depth first, so the bodies are numbered in an
        // order where parent < child: the subtrees fold from the back.
        for b in (0..robot.bodies.len()).rev() {
            if let Some(p) = robot.bodies[b].parent {
                has_inertial[p] |= has_inertial[b];
            }
        }
        if let Some(b) = has_inertial.iter().position(|h| !h) {
            return Err(UrdfError::MissingInertial {
                file: f(),
                joint: robot.bodies[b].joint.clone(),
                link: robot.bodies[b].link.clone(),
            });
        }
        if let Some(names) = &d.effort_joints {
            let mut list = Vec::with_capacity(names.len());
            for name in names {
                let b = robot
                    .joint(name)
                    .ok_or_else(|| UrdfError::UnknownActuated {
                        file: f(),
                        joint: name.clone(),
                    })?;
                list.push(b);
            }
            robot.effort_joints = Some(list);
        }
        Ok(robot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot(body: &str) -> String {
        format!("<robot name=\"r\">{body}</robot>")
    }

    const MASS: &str = r#"<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>"#;

    fn joint(name: &str, kind: &str, parent: &str, child: &str) -> String {
        format!(
            r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/></joint>"#
        )
    }

    #[test]
    fn fixed_joints_merge_into_their_parent_and_keep_their_frames() {
        let text = robot(&format!(
            r#"<link name="world"/><link name="a">{MASS}</link>
               <link name="tip"><inertial><mass value="2"/>
                 <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
               {}
               <joint name="weld" type="fixed"><parent link="a"/><child link="tip"/>
                 <origin xyz="0 0 1"/></joint>"#,
            joint("j", "revolute", "world", "a")
        ));
        let r = Robot::from_urdf("m.urdf", &text).expect("builds");
        assert_eq!(r.dofs(), 1);
        let body = &r.bodies[0];
        // 1 kg at the origin and 2 kg at z = 1: 3 kg, first moment (0, 0, 2),
        // about the origin ixx = 1 + 2 * 1^2.
        assert_eq!(body.inertia.mass, 3.0);
        assert_eq!(body.inertia.first, [0.0, 0.0, 2.0]);
        assert_eq!(body.inertia.rot.0[0][0], 3.0);
        assert_eq!(body.inertia.rot.0[2][2], 1.0);
        let tip = r.frame("tip").expect("the merged link is a frame");
        assert_eq!((tip.body, tip.placement.pos), (Some(0), [0.0, 0.0, 1.0]));
        assert_eq!(r.frame("weld").map(|f| f.kind), Some(FrameKind::Joint));
        assert_eq!(r.frame("world").map(|f| f.body), Some(None));
    }

    #[test]
    fn a_moving_joint_with_nothing_to_move_is_refused() {
        let text = robot(&format!(
            r#"<link name="world"/><link name="a"/><link name="b"/>{}{}"#,
            joint("shoulder", "revolute", "world", "a"),
            joint("weld", "fixed", "a", "b")
        ));
        let e = Robot::from_urdf("m.urdf", &text).unwrap_err();
        assert_eq!(
            e,
            UrdfError::MissingInertial {
                file: "m.urdf".into(),
                joint: "shoulder".into(),
                link: "a".into()
            }
        );
        assert!(e.to_string().contains("add <inertial> to link `a`"));
        // A link without inertial is fine when something beyond it has one.
        let text = robot(&format!(
            r#"<link name="world"/><link name="a"/><link name="b">{MASS}</link>{}{}"#,
            joint("shoulder", "revolute", "world", "a"),
            joint("elbow", "revolute", "a", "b")
        ));
        assert!(Robot::from_urdf("m.urdf", &text).is_ok());
    }

    #[test]
    fn a_joint_whose_parent_does_not_exist_is_named() {
        let text = robot(&format!(
            r#"<link name="world"/><link name="a">{MASS}</link>{}"#,
            joint("shoulder", "revolute", "base", "a")
        ));
        let e = Robot::from_urdf("m.urdf", &text).unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.urdf: joint `shoulder`: parent link `base` is not a link of the file"
        );
    }

    #[test]
    fn two_roots_a_cycle_and_two_parents_are_refused() {
        let text = robot(&format!(
            r#"<link name="world"/><link name="a">{MASS}</link><link name="stray"/>{}"#,
            joint("j", "revolute", "world", "a")
        ));
        let e = Robot::from_urdf("m.urdf", &text).unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.urdf: the links `world`, `stray` have no parent joint: a URDF is one tree with one root"
        );
        // world -> a, and b <-> c in a loop beside the tree.
        let text = robot(&format!(
            r#"<link name="world"/><link name="a">{MASS}</link><link name="b">{MASS}</link>
               <link name="c">{MASS}</link>{}{}{}"#,
            joint("j", "revolute", "world", "a"),
            joint("bc", "revolute", "b", "c"),
            joint("cb", "revolute", "c", "b")
        ));
        let e = Robot::from_urdf("m.urdf", &text).unwrap_err();
        assert!(
            matches!(&e, UrdfError::Cycle { joint, .. } if joint == "cb" || joint == "bc"),
            "{e:?}"
        );
        // Every link with a parent: no root at all.
        let text = robot(&format!(
            r#"<link name="a">{MASS}</link><link name="b">{MASS}</link>{}{}"#,
            joint("ab", "revolute", "a", "b"),
            joint("ba", "revolute", "b", "a")
        ));
        let e = Robot::from_urdf("m.urdf", &text).unwrap_err();
        assert!(matches!(e, UrdfError::Cycle { .. }), "{e:?}");
        let text = robot(&format!(
            r#"<link name="world"/><link name="a">{MASS}</link>{}{}"#,
            joint("j", "revolute", "world", "a"),
            joint("k", "revolute", "world", "a")
        ));
        let e = Robot::from_urdf("m.urdf", &text).unwrap_err().to_string();
        assert_eq!(
            e,
            "m.urdf: link `a` is the child of two joints, `j` and `k`"
        );
    }

    #[test]
    fn friction_is_reported_and_unknown_effort_joints_refused() {
        let text = robot(&format!(
            r#"<link name="world"/><link name="a">{MASS}</link>
               <joint name="j" type="revolute"><parent link="world"/><child link="a"/>
                 <dynamics damping="0.2" friction="0.5"/></joint>"#
        ));
        let r = Robot::from_urdf("m.urdf", &text).expect("builds");
        assert_eq!(r.bodies[0].damping, 0.2);
        assert_eq!(r.notes, ["m.urdf: joint `j`: friction 0.5 is not modelled"]);
        let text = robot(&format!(
            r#"<link name="world"/><link name="a">{MASS}</link>{}
               <ros2_control name="s"><joint name="wrist"><command_interface name="effort"/></joint></ros2_control>"#,
            joint("j", "revolute", "world", "a")
        ));
        let e = Robot::from_urdf("m.urdf", &text).unwrap_err().to_string();
        assert_eq!(
            e,
            "m.urdf: actuated joint `wrist` is not a moving joint of the file"
        );
    }
}
