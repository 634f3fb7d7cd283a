//! What can be wrong with a URDF file: each error names the file, the
//! element (a joint or link, by name) and the field.

use thiserror::Error;

#[derive(Clone, Debug, PartialEq, Error)]
pub enum UrdfError {
    #[error("{file}: not well-formed XML: {message}")]
    Xml { file: String, message: String },
    #[error("{file}: the document's root element is <{found}>, not <robot>")]
    NotRobot { file: String, found: String },
    #[error("{file}: {element}: {field} is missing")]
    Missing {
        file: String,
        element: String,
        field: String,
    },
    #[error("{file}: {element}: {field} = \"{value}\" is not {expected}")]
    Number {
        file: String,
        element: String,
        field: String,
        value: String,
        expected: &'static str,
    },
    #[error("{file}: two {kind}s are named `{name}`")]
    Duplicate {
        file: String,
        kind: &'static str,
        name: String,
    },
    #[error("{file}: joint `{joint}`: {field} link `{link}` is not a link of the file")]
    UnknownLink {
        file: String,
        joint: String,
        field: &'static str,
        link: String,
    },
    #[error(
        "{file}: joint `{joint}`: type \"{kind}\" is not supported (a floating or planar base is \
         refused for now: fix the robot's base to the world)"
    )]
    FloatingBase {
        file: String,
        joint: String,
        kind: String,
    },
    #[error(
        "{file}: joint `{joint}`: type \"{kind}\" is not a URDF joint type (revolute, continuous, \
         prismatic, fixed)"
    )]
    UnknownType {
        file: String,
        joint: String,
        kind: String,
    },
    #[error("{file}: joint `{joint}`: axis is the zero vector")]
    ZeroAxis { file: String, joint: String },
    #[error("{file}: link `{link}`: inertial {field} {problem}")]
    BadInertia {
        file: String,
        link: String,
        field: &'static str,
        problem: &'static str,
    },
    #[error(
        "{file}: joint `{joint}` moves link `{link}`, but neither it nor any link beyond it has \
         an <inertial>: the joint would have no inertia (add <inertial> to link `{link}`)"
    )]
    MissingInertial {
        file: String,
        joint: String,
        link: String,
    },
    #[error("{file}: link `{link}` is the child of two joints, `{first}` and `{second}`")]
    TwoParents {
        file: String,
        link: String,
        first: String,
        second: String,
    },
    #[error("{file}: the links {links} have no parent joint: a URDF is one tree with one root")]
    TwoRoots { file: String, links: String },
    #[error(
        "{file}: every link has a parent joint: the joints form a cycle through joint `{joint}`"
    )]
    Cycle { file: String, joint: String },
    #[error("{file}: no <link> element")]
    NoLinks { file: String },
    #[error("{file}: {count} moving joints, more than the {max} coordinates a machine may have")]
    TooManyJoints {
        file: String,
        count: usize,
        max: usize,
    },
    #[error("{file}: locked joint `{joint}` is not a moving joint of the file")]
    UnknownLocked { file: String, joint: String },
    #[error("{file}: actuated joint `{joint}` is not a moving joint of the file")]
    UnknownActuated { file: String, joint: String },
    #[error("{file}: {count} actuated joints, more than the {max} inputs a machine may have")]
    TooManyInputs {
        file: String,
        count: usize,
        max: usize,
    },
}
