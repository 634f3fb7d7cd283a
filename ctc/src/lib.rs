//! The launcher's library: the in-process reference runner, classification,
//! run records and the paper's tables.

pub mod runner;
pub mod table;

pub use runner::{run, RunReport};

pub use ctc_shared::{classify, trace};
