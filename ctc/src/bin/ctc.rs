//! `ctc`: run scenarios through the two processes, and the paper's tables.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use ctc::classify::Ending;
use ctc::launch::{Binaries, LaunchBuilder};
use ctc::ScenarioDocument;
use ctc_shared::scenario::{Letter, LoopMode, Scenario, TableSpec};
use ctc_shared::transport::Wait;

/// Shipped scenarios, found next to the workspace when no path is given.
const SCENARIOS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");

#[derive(Parser)]
#[command(
    version,
    about = "Computed torque control of constrained underactuated systems"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum WaitArg {
    Spin,
    Event,
}

impl From<WaitArg> for Wait {
    fn from(w: WaitArg) -> Wait {
        match w {
            WaitArg::Spin => Wait::Spin,
            WaitArg::Event => Wait::Event,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    Lockstep,
    Realtime,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario through the plant and controller processes and print one summary.
    Run {
        /// Scenario file (default: scenarios/canonical.toml).
        scenario: Option<PathBuf>,
        /// Change a field first, e.g. `--set controller.kp=100` (repeatable).
        #[arg(long = "set", value_name = "FIELD=VALUE")]
        set: Vec<String>,
        /// Timing mode (default: the scenario's loop.mode).
        #[arg(long, value_enum)]
        mode: Option<ModeArg>,
        /// How the controller waits for states.
        #[arg(long, value_enum, default_value = "event")]
        wait: WaitArg,
        /// How the plant waits for commands.
        #[arg(long, value_enum, default_value = "event")]
        plant_wait: WaitArg,
        /// Loop name (default: unique, from the scenario's name).
        #[arg(long)]
        loop_name: Option<String>,
        /// Pin the plant and the controller: `--cores 0,1`.
        #[arg(long, value_delimiter = ',', num_args = 2)]
        cores: Option<Vec<usize>>,
        /// SCHED_FIFO priority for both processes (with mlockall).
        #[arg(long)]
        rt_priority: Option<i32>,
        /// Write the trajectory as CSV.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write the latency histograms (.hgrm) into this folder.
        #[arg(long)]
        hgrm_dir: Option<PathBuf>,
    },
    /// Run one scenario in-process (no IPC): the reference the processes must match.
    Simulate {
        /// Scenario file (default: scenarios/canonical.toml).
        scenario: Option<PathBuf>,
        #[arg(long = "set", value_name = "FIELD=VALUE")]
        set: Vec<String>,
        /// Write the trajectory as CSV.
        #[arg(long)]
        csv: Option<PathBuf>,
    },
    /// The paper's Tables 1 and 2, every cell run through the two processes in lockstep.
    Table {
        /// Table file (default: scenarios/paper_tables.toml).
        #[arg(long)]
        tables: Option<PathBuf>,
        /// Run the cells in-process instead (no IPC).
        #[arg(long)]
        in_process: bool,
    },
}

fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Run {
            scenario,
            set,
            mode,
            wait,
            plant_wait,
            loop_name,
            cores,
            rt_priority,
            csv,
            hgrm_dir,
        } => {
            let document = match document(scenario, &set) {
                Ok(d) => d,
                Err(code) => return code,
            };
            let binaries = match Binaries::locate() {
                Ok(b) => b,
                Err(e) => return fail(e, 2),
            };
            let mut launch = LaunchBuilder::new(binaries, document)
                .controller_wait(wait.into())
                .plant_wait(plant_wait.into());
            if let Some(mode) = mode {
                launch = launch.mode(match mode {
                    ModeArg::Lockstep => LoopMode::Lockstep,
                    ModeArg::Realtime => LoopMode::Realtime,
                });
            }
            if let Some(name) = loop_name {
                launch = launch.loop_name(name);
            }
            if let Some([p, c]) = cores.as_deref() {
                launch = launch.cores(*p, *c);
            }
            if let Some(priority) = rt_priority {
                launch = launch.rt_priority(priority);
            }
            if let Some(csv) = &csv {
                launch = launch.csv(csv);
            }
            if let Some(dir) = &hgrm_dir {
                launch = launch.hgrm_dir(dir);
            }
            match launch.run() {
                Ok(run) => {
                    print!("{run}");
                    if let Some(csv) = csv {
                        println!("  trajectory written to {}", csv.display());
                    }
                    if let Some(dir) = hgrm_dir {
                        println!("  histograms written to {}", dir.display());
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => fail(e, 1),
            }
        }
        Command::Simulate { scenario, set, csv } => {
            let document = match document(scenario, &set) {
                Ok(d) => d,
                Err(code) => return code,
            };
            let scenario = document.scenario();
            let report = ctc::run(scenario);
            println!("{}", summary(scenario, &report));
            if let Some(csv) = csv {
                if let Err(e) = report.trace.write_csv(&csv) {
                    eprintln!("error: {}: cannot write CSV: {e}", csv.display());
                    return ExitCode::FAILURE;
                }
                println!("trajectory written to {}", csv.display());
            }
            ExitCode::SUCCESS
        }
        Command::Table { tables, in_process } => {
            let path = tables.unwrap_or_else(|| PathBuf::from(SCENARIOS).join("paper_tables.toml"));
            let spec = match TableSpec::load(&path) {
                Ok(s) => s,
                Err(e) => return fail(e, 2),
            };
            let results = if in_process {
                ctc::table::evaluate(&spec, |s| Ok(in_process_cell(s)))
            } else {
                match Binaries::locate() {
                    Ok(binaries) => ctc::table::evaluate_through_processes(&spec, &binaries),
                    Err(e) => Err(e),
                }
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
            print!("{}", ctc::table::format(&results));
            if results.iter().all(|r| r.matches()) {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// The scenario file (default: canonical) with the `--set` assignments applied.
fn document(path: Option<PathBuf>, set: &[String]) -> Result<ScenarioDocument, ExitCode> {
    let path = path.unwrap_or_else(|| PathBuf::from(SCENARIOS).join("canonical.toml"));
    let mut document = ScenarioDocument::load(&path).map_err(|e| fail(e, 2))?;
    for assignment in set {
        document.assign(assignment).map_err(|e| fail(e, 2))?;
    }
    Ok(document)
}

fn fail(e: impl std::fmt::Display, code: u8) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(code)
}

fn in_process_cell(s: &Scenario) -> (Letter, String) {
    let r = ctc::run(s);
    (r.letter, detail(&r))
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
        "{}: {} {} {} {} (in-process)\n  letter {}  ({})\n  steps {}  final |sigma| {:.3e} m  max plant drift {:.1e}  max Newton iterations {}",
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
