//! `ctc`: run scenarios and the paper's tables.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use ctc::classify::Ending;
use ctc_shared::scenario::{Scenario, TableSpec};

/// Shipped scenarios, found next to the workspace when no path is given.
const SCENARIOS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");

#[derive(Parser)]
#[command(version, about = "Computed torque control of constrained underactuated systems")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario in-process (no IPC) and print its summary.
    Simulate {
        /// Scenario file (default: the canonical scenario).
        scenario: Option<PathBuf>,
        /// Write the trajectory as CSV.
        #[arg(long)]
        csv: Option<PathBuf>,
    },
    /// Compute the paper's Tables 1 and 2 and compare them with the paper's letters.
    Table {
        /// Table file (default: scenarios/paper_tables.toml).
        #[arg(long)]
        tables: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Simulate { scenario, csv } => {
            let path = scenario.unwrap_or_else(|| PathBuf::from(SCENARIOS).join("canonical.toml"));
            let scenario = match Scenario::load(&path) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            let report = ctc::run(&scenario);
            println!("{}", summary(&scenario, &report));
            if let Some(csv) = csv {
                if let Err(e) = report.trace.write_csv(&csv) {
                    eprintln!("error: {}: cannot write CSV: {e}", csv.display());
                    return ExitCode::FAILURE;
                }
                println!("trajectory written to {}", csv.display());
            }
            ExitCode::SUCCESS
        }
        Command::Table { tables } => {
            let path = tables.unwrap_or_else(|| PathBuf::from(SCENARIOS).join("paper_tables.toml"));
            let spec = match TableSpec::load(&path) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            let results = ctc::table::evaluate(&spec, |s| {
                let r = ctc::run(s);
                Ok::<_, std::convert::Infallible>((r.letter, detail(&r)))
            });
            let Ok(results) = results;
            print!("{}", ctc::table::format(&results));
            if results.iter().all(|r| r.matches()) {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

fn detail(r: &ctc::RunReport) -> String {
    match r.ending {
        Ending::Completed => format!("tail max |sigma| {:.2e}", r.tail_max_sigma),
        Ending::Singular { t, condition } => format!("singular at t = {t} (cond {condition:.1e})"),
        Ending::Failed { t } => format!("failed at t = {t}"),
    }
}

fn summary(s: &Scenario, r: &ctc::RunReport) -> String {
    format!(
        "{}: {} {} {} {}\n  letter {}  ({})\n  steps {}  final |sigma| {:.3e} m  max plant drift {:.1e}  max Newton iterations {}",
        s.name,
        s.model_kind(),
        s.coordinate_set().key(),
        s.task.key(),
        s.controller.method.key(),
        r.letter,
        detail(r),
        r.steps,
        r.final_sigma.abs(),
        r.max_drift,
        r.max_iterations
    )
}
