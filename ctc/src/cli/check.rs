//! `ctc check`: each method's letter predicted from the structure of its equations.

use std::path::PathBuf;
use std::process::ExitCode;

use super::{document, fail};

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file, or the name of a shipped one (`ctc scenarios`; default: canonical).
    scenario: Option<PathBuf>,
    #[arg(long = "set", value_name = "FIELD=VALUE")]
    set: Vec<String>,
    /// Predict all 24 cells of the paper's tables and compare with the paper and with runs.
    #[arg(long)]
    tables: bool,
}

pub fn run(args: Args) -> ExitCode {
    if args.tables {
        return check_tables();
    }
    match document(args.scenario, &args.set) {
        Ok(d) => {
            print!("{}", crate::check::check(d.scenario()));
            ExitCode::SUCCESS
        }
        Err(code) => code,
    }
}

/// Predicted letters of the 24 cells beside the paper's and the in-process runs'.
fn check_tables() -> ExitCode {
    let spec = match crate::shipped::tables(None) {
        Ok(s) => s,
        Err(e) => return fail(e, 2),
    };
    let mut agree = 0;
    for cell in &spec.cells {
        let scenario = spec
            .base
            .with_cell(cell.coordinates, cell.task, cell.method);
        let report = crate::check::check(&scenario);
        let Some(prediction) = report.methods.iter().find(|m| m.method == cell.method) else {
            continue;
        };
        let ran = crate::run(&scenario).letter;
        let ok = prediction.predicted == Some(cell.expected) && prediction.predicted == Some(ran);
        agree += ok as usize;
        println!(
            "{:<40} predicted {} paper {} run {} {}\n    {}",
            scenario.name,
            crate::check::verdict(prediction.predicted),
            cell.expected,
            ran,
            if ok { "" } else { "MISMATCH" },
            prediction.reason
        );
    }
    println!(
        "{agree} of {} predictions agree with the paper and the runs",
        spec.cells.len()
    );
    if agree == spec.cells.len() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
