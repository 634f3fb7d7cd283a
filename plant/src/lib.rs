//! The plant: the physical system the controller acts on. The simulator
//! integrates the model's equations through its own path (index-1
//! constrained dynamics, RK4 sub-steps, projection), not the controllers'
//! discretised residuals.

// Dense linear algebra reads as the math with index loops over several
// matrices at once.
#![allow(clippy::needless_range_loop)]

pub mod driver;
pub mod integrator;
pub mod judge;
mod period_map;
pub mod process;
mod schur;
pub mod serve;
pub mod simulator;
mod small;

pub use judge::{Judged, PeriodJudge};
pub use simulator::{Measurement, Simulator};
