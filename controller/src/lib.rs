//! The three computed torque controllers of the paper behind one step API.
//! Plain library code: no I/O, no IPC; every workspace is allocated at
//! construction, so `Controller::step` does not allocate.

// Dense linear algebra reads as the math with index loops over several
// matrices at once.
#![allow(clippy::needless_range_loop)]

pub mod any;
pub mod backward_euler;
pub mod command;
pub mod one_step;
pub mod process;
pub mod serve;
pub mod slow;
pub mod solve;
pub mod two_step;

pub use any::AnyController;
pub use command::{Command, Controller, Diagnostics, StepError};
