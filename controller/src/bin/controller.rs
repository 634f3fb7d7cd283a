//! The controller process: one of the three controllers on one end of a loop.

use std::process::ExitCode;

use clap::Parser as _;
use ctc_controller::process::{main as run, Args};

fn main() -> ExitCode {
    run(Args::parse())
}
