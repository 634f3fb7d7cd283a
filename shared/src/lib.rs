//! What the plant and the controller share: the models of the paper and of
//! the crane, servo constraints and trajectories, and scenarios.
//! Plain library code: no I/O in the math, nothing allocates in a model evaluation.

pub mod benchmark;
pub mod crane;
pub mod linalg;
pub mod linear;
pub mod model;
pub mod scenario;
pub mod servo;
pub mod system;
pub mod trajectory;

pub use linalg::{Matrix, Vector};
pub use model::Model;
pub use servo::ServoConstraint;
pub mod classify;
pub mod cpu;
pub mod deadline;
pub mod latency;
pub mod rt;
pub mod sample;
pub mod throttling;
pub mod trace;
pub mod transport;
pub mod wait;
