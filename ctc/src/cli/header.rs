//! `ctc header`: the samples' C header as this build lays them out.

use std::process::ExitCode;

pub fn run() -> ExitCode {
    print!("{}", ctc_shared::sample::C_HEADER);
    ExitCode::SUCCESS
}
