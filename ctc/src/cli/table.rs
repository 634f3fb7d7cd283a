//! `ctc table`: the paper's Tables 1 and 2, through the two processes or in-process.

use std::path::PathBuf;
use std::process::ExitCode;

use super::fail;
use crate::launch::Binaries;
use ctc_shared::scenario::{Letter, Scenario};

/// `ctc table --model-files` without a folder: `models/` of the working
/// folder when it has one, else the built-in model files.
const MODELS: &str = "models";

#[derive(clap::Args)]
pub struct Args {
    /// Table file (default: scenarios/paper_tables.toml).
    #[arg(long)]
    tables: Option<PathBuf>,
    /// Run the cells in-process instead (no IPC).
    #[arg(long)]
    in_process: bool,
    /// The chain described by the model files `chain-absolute.toml` and
    /// `chain-relative.toml` in this folder (default: models/, or the
    /// built-in model files where there is no such folder) instead of the built-in model.
    #[arg(long, value_name = "FOLDER", num_args = 0..=1, default_missing_value = MODELS)]
    model_files: Option<PathBuf>,
}

pub fn run(args: Args) -> ExitCode {
    let Args {
        tables,
        in_process,
        model_files,
    } = args;
    let spec = match crate::shipped::tables(tables.as_deref()) {
        Ok(s) => s,
        Err(e) => return fail(e, 2),
    };
    // A folder on disk by its absolute path, as the in-process cells
    // read it (the processes' cells name it in a scenario elsewhere);
    // one that is not there names the built-in model files.
    let model_files = model_files.map(|f| std::fs::canonicalize(&f).unwrap_or(f));
    let results = match (in_process, &model_files) {
        (true, Some(folder)) => crate::table::evaluate_files(&spec, folder, in_process_cell)
            .map_err(|e| crate::LaunchError::from(crate::DocumentError::from(e))),
        (true, None) => crate::table::evaluate(&spec, |s| Ok(in_process_cell(s))),
        (false, _) => match Binaries::locate() {
            Ok(binaries) => {
                crate::table::evaluate_through_processes(&spec, &binaries, model_files.as_deref())
            }
            Err(e) => Err(e),
        },
    };
    let results = match results {
        Ok(r) => r,
        Err(e) => return fail(e, 1),
    };
    let how = if in_process {
        "in-process"
    } else {
        "two processes, lockstep"
    };
    println!("({how})");
    print!("{}", crate::table::format(&results));
    if results.iter().all(|r| r.matches()) {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn in_process_cell(s: &Scenario) -> (Letter, String) {
    let r = crate::run(s);
    (r.letter, crate::runner::describe(&r))
}
