//! The workspace of the algorithms: per body, its placement in its parent
//! and in the world, its velocity, acceleration, force and composite
//! inertia. Fixed capacity `B` bodies (at least the robot's dofs), on the
//! stack or kept by the caller: nothing allocates per evaluation.

use super::spatial::{Force, Inertia, Motion, Transform};
use crate::model::Real;

pub struct Workspace<T, const B: usize> {
    /// parent body M body, at the current q.
    pub local: [Transform<T>; B],
    /// world M body (after `forward_kinematics`).
    pub world: [Transform<T>; B],
    pub velocity: [Motion<T>; B],
    pub acceleration: [Motion<T>; B],
    pub force: [Force<T>; B],
    pub composite: [Inertia<T>; B],
}

impl<T: Real, const B: usize> Workspace<T, B> {
    pub fn new() -> Self {
        Workspace {
            local: [Transform::identity(); B],
            world: [Transform::identity(); B],
            velocity: [Motion::zero(); B],
            acceleration: [Motion::zero(); B],
            force: [Force::zero(); B],
            composite: [Inertia::zero(); B],
        }
    }
}

impl<T: Real, const B: usize> Default for Workspace<T, B> {
    fn default() -> Self {
        Self::new()
    }
}

/// Runs `$body` with `$ws` a workspace of the smallest capacity that holds
/// `$n` bodies.
macro_rules! with_workspace {
    ($n:expr, $t:ty, |$ws:ident| $body:expr) => {{
        let n = $n;
        if n <= 8 {
            let mut $ws = $crate::model::urdf::Workspace::<$t, 8>::new();
            $body
        } else if n <= 16 {
            let mut $ws = $crate::model::urdf::Workspace::<$t, 16>::new();
            $body
        } else {
            let mut $ws = $crate::model::urdf::Workspace::<$t, { $crate::capacity::MAX_N }>::new();
            $body
        }
    }};
}
pub(crate) use with_workspace;
