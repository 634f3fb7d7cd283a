//! `ctc plant-description`: a scenario's loop as a plant written outside
//! this project sees it (TOML on stdout; `ctc_plant` reads it).

use std::path::PathBuf;
use std::process::ExitCode;

use super::{document, fail};
use crate::plant_description::PlantDescription;

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file, or the name of a shipped one (`ctc scenarios`; default: canonical).
    scenario: Option<PathBuf>,
    #[arg(long = "set", value_name = "FIELD=VALUE")]
    set: Vec<String>,
}

pub fn run(args: Args) -> ExitCode {
    let d = match document(args.scenario, &args.set) {
        Ok(d) => d,
        Err(code) => return code,
    };
    match PlantDescription::of(d.scenario()) {
        Ok(description) => {
            print!("{}", description.to_toml());
            ExitCode::SUCCESS
        }
        Err(e) => fail(e, 2),
    }
}
