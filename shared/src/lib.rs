//! What the plant and the controller share: models and their automatic
//! derivatives, dense linear algebra with workspaces, servo constraints and
//! trajectories, scenarios, samples and transport.
//! Plain library code: no I/O in the math, nothing allocates in a model
//! evaluation or a solve once its workspace exists.

// Dense linear algebra reads as the math with index loops over several
// matrices at once.
#![allow(clippy::needless_range_loop)]

pub mod capacity;
pub mod classify;
pub mod cpu;
pub mod deadline;
pub mod dense;
pub mod fixed;
pub mod latency;
pub mod linalg;
pub mod model;
pub mod monitor;
pub mod offcpu;
pub mod periods;
pub mod process;
pub mod rt;
pub mod sample;
pub mod scenario;
pub mod schedstat;
pub mod servo;
pub mod steal;
pub mod throttling;
pub mod trace;
pub mod trajectory;
pub mod transport;
pub mod wait;

pub use fixed::{Coordinates, Inputs};
pub use linalg::Vector;
pub use model::{AnyModel, Equations, ModelData, Sizes};
pub use servo::Servo;
