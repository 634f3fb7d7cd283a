//! Robots from URDF files: the file parsed into an immutable model (a tree
//! of rigid bodies in joint coordinates), and its dynamics written once over
//! the generic scalar, in Pinocchio's split: the model (`Robot`), a
//! workspace (`Workspace`, fixed capacity, no allocation per evaluation),
//! and the algorithms as free functions over both (`forward_kinematics`,
//! `frame_jacobian`, `crba`, `rnea`). `UrdfModel` gives them as `Equations`.
//!
//! The XML is read with `roxmltree`: a small, maintained, read-only XML
//! tree with byte positions in its errors and no dependencies. `urdf-rs`
//! maps URDF onto serde structs, whose errors name neither the joint nor the
//! link, and which fills defaults silently where a number was malformed or
//! missing; here every field is read by hand and every error names the
//! file, the joint or link, and the field.

mod closure;
mod crba;
mod equations;
mod error;
mod kinematics;
mod machine;
mod parse;
mod rnea;
mod robot;
pub mod spatial;
mod workspace;

pub use closure::{closures, Closure, ClosureKind};
pub use crba::crba;
pub use equations::{JointSpring, UrdfModel};
pub use error::UrdfError;
pub use kinematics::{
    forward_kinematics, frame_jacobian, frame_origin, frame_placement, joint_placements,
};
pub use machine::RobotModel;
pub use parse::{parse, Description, Inertial, Joint, JointType, Link};
pub use rnea::{bias, gravity, rnea, velocity_terms};
pub use robot::{Body, Frame, FrameKind, JointKind, Robot};
pub(crate) use workspace::with_workspace;
pub use workspace::Workspace;
