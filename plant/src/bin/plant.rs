//! The plant process: the simulator (or any `PlantDriver`) on one end of a loop.

use std::process::ExitCode;

use clap::Parser as _;
use ctc_plant::process::{main as run, Args};

fn main() -> ExitCode {
    run(Args::parse())
}
