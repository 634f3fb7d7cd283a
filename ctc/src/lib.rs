//! The launcher's library: the in-process reference runner, classification,
//! run records and the paper's tables.

pub mod classify;
pub mod runner;
pub mod table;
pub mod trace;

pub use runner::{run, RunReport};
