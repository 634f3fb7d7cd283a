//! `ctc machines`: every machine scenario with all three methods, the letters and `check`'s prediction.

use std::path::PathBuf;
use std::process::ExitCode;

use super::fail;

#[derive(clap::Args)]
pub struct Args {
    /// A folder of machine scenarios (default: the built-in scenarios/machines).
    #[arg(long)]
    dir: Option<PathBuf>,
}

pub fn run(args: Args) -> ExitCode {
    let scenarios = match args.dir {
        Some(dir) => crate::machines::load(&dir),
        None => crate::shipped::machines(),
    };
    let scenarios = match scenarios {
        Ok(s) => s,
        Err(e) => return fail(e, 2),
    };
    let cells: Vec<_> = scenarios
        .iter()
        .flat_map(crate::machines::evaluate)
        .collect();
    print!("{}", crate::machines::format(&cells));
    ExitCode::SUCCESS
}
