//! The controller with the test fault layer from `CTC_TEST_NET_FAULTS`
//! (`ctc_tests::FAULTS_VAR`): the zenoh tests' controller. The `controller` binary
//! itself never reads the variable.

use std::process::ExitCode;

use clap::Parser as _;
use ctc_controller::process::{main as run, Args};

fn main() -> ExitCode {
    let mut args = Args::parse();
    match ctc_tests::faults_from_env() {
        Ok(faults) => args.transport.faults = faults,
        Err(e) => {
            eprintln!("controller: error: {e}");
            return ExitCode::from(2);
        }
    }
    run(args)
}
