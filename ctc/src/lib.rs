//! The launcher's library: the in-process reference runner, classification,
//! run records, the paper's tables, and the launcher of the two processes.

// Dense linear algebra reads as the math with index loops over several
// matrices at once.
#![allow(clippy::needless_range_loop)]

pub mod check;
pub mod cli;
pub mod doctor;
pub mod document;
pub mod foreign_record;
pub mod grants;
pub mod latency_plot;
pub mod launch;
pub mod linearise;
pub mod machines;
pub mod monitor;
pub mod motion;
pub mod picture;
pub mod plant_description;
pub mod plot;
pub mod replay;
pub mod runner;
pub mod shipped;
pub mod sketch;
pub mod sweep;
pub mod table;
pub mod timeline_plot;

pub use document::{DocumentError, ScenarioDocument};
pub use launch::{Binaries, LaunchBuilder, LaunchError, LoopRun, PlantKind};
pub use runner::{run, RunReport};

pub use ctc_shared::{classify, trace};
