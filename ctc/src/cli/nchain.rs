//! `ctc nchain`: a model file of the N-mass chain on stdout.

use std::process::ExitCode;

use super::fail;

#[derive(clap::Args)]
pub struct Args {
    /// N, the number of masses (3 to 32).
    #[arg(long, default_value_t = 5)]
    masses: usize,
}

pub fn run(args: Args) -> ExitCode {
    match ctc_shared::model::file::nchain::model_file(
        &ctc_shared::model::nchain::NChainParameters::canonical(args.masses),
    ) {
        Ok(text) => {
            print!("{text}");
            ExitCode::SUCCESS
        }
        Err(e) => fail(e, 2),
    }
}
