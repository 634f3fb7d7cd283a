//! `ctc simulate`: one scenario in-process, the reference the processes must match.

use std::path::PathBuf;
use std::process::ExitCode;

use super::{document, fail, summary};

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file, or the name of a shipped one (`ctc scenarios`; default: canonical).
    scenario: Option<PathBuf>,
    #[arg(long = "set", value_name = "FIELD=VALUE")]
    set: Vec<String>,
    /// Write the trajectory as CSV.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write the run as MCAP (for Foxglove, `ctc plot --mcap`, `ctc replay`).
    #[arg(long)]
    mcap: Option<PathBuf>,
}

pub fn run(args: Args) -> ExitCode {
    let document = match document(args.scenario, &args.set) {
        Ok(d) => d,
        Err(code) => return code,
    };
    let scenario = document.scenario();
    let report = crate::run(scenario);
    println!("{}", summary(scenario, &report));
    if let Some(csv) = args.csv {
        if let Err(e) = report.trace.write_csv(&csv) {
            eprintln!("error: {}: cannot write CSV: {e}", csv.display());
            return ExitCode::FAILURE;
        }
        println!("trajectory written to {}", csv.display());
    }
    if let Some(mcap) = args.mcap {
        let text = document.text();
        let info = ctc_record::RunInfo {
            recorder: "ctc simulate",
            mode: "in-process",
            scenario_text: &text,
        };
        if let Err(e) = ctc_record::write(&mcap, scenario, &info, &report.trace, &report.periods) {
            return fail(e, 1);
        }
        println!("recording written to {}", mcap.display());
    }
    ExitCode::SUCCESS
}
