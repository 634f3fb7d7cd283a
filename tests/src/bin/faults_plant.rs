//! The plant with the test fault layer from `CTC_TEST_NET_FAULTS`
//! (`ctc_tests::FAULTS_VAR`): the zenoh tests' plant. The `plant` binary
//! itself never reads the variable.

use std::process::ExitCode;

use clap::Parser as _;
use ctc_plant::process::{main as run, Args};

fn main() -> ExitCode {
    let mut args = Args::parse();
    match ctc_tests::faults_from_env() {
        Ok(faults) => args.transport.faults = faults,
        Err(e) => {
            eprintln!("plant: error: {e}");
            return ExitCode::from(2);
        }
    }
    run(args)
}
