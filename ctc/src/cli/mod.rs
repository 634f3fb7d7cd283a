//! `ctc`'s command line: one file per subcommand, each with its arguments and
//! its call into the library; the `ctc` binary is `cli::main()`.
//!
//! Exit codes: 0 done, 1 a runtime failure (or a result that is not the
//! expected one: a table cell that does not match, a replay that does not
//! reproduce), 2 bad arguments or input files; `ctc monitor` adds its own.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::ScenarioDocument;
use ctc_shared::scenario::Scenario;

pub mod check;
pub mod doctor;
pub mod header;
pub mod machines;
pub mod monitor;
pub mod nchain;
pub mod plant_description;
pub mod plot;
pub mod replay;
pub mod run;
pub mod scenarios;
pub mod simulate;
pub mod sweep;
pub mod table;

#[derive(Parser)]
#[command(
    version,
    about = "Computed torque control of constrained underactuated systems"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario through the plant and controller processes and print one summary.
    Run(run::Args),
    /// Watch a running loop, read-only: sigma, u, the latency percentiles and
    /// the deadline misses in a terminal UI, refreshed 5 times a second
    /// (q quits). `--list` lists the loops running on this machine.
    Monitor(monitor::Args),
    /// Run one scenario in-process (no IPC): the reference the processes must match.
    Simulate(simulate::Args),
    /// The shipped scenarios (compiled in): `ctc run NAME` runs one from any folder.
    Scenarios,
    /// Feed a recording's states (`--mcap`) to a fresh controller offline and
    /// check that its answers equal the recorded ones bit for bit; with
    /// `--set`, show how other settings would have answered the same states
    /// (CSV and a picture of both).
    Replay(replay::Args),
    /// Predict each method's letter from the structure of its equations, before any run.
    Check(check::Args),
    /// The paper's Tables 1 and 2, every cell run through the two processes in lockstep.
    Table(table::Args),
    /// The library of machines (scenarios/machines/*.toml, each naming a model
    /// file; built in): every task with all three methods, the letters, and
    /// `check`'s prediction with its reason.
    Machines(machines::Args),
    /// Writes a model file of the N-mass chain (issue 9's machine) to stdout.
    Nchain(nchain::Args),
    /// Writes `ctc_samples.h`, the samples for C and C++ drivers as this build
    /// lays them out, to stdout (`ctc header > include/ctc_samples.h`).
    Header,
    /// Pictures (PNG and SVG) of a run in the paper's Fig. 2 layout, of Fig. 2
    /// itself (`--fig2`), or of latency distributions (`--hgrm`).
    Plot(plot::Args),
    /// Letters A/B/C over a grid of two scenario fields (default K_P and K_D), in
    /// parallel, written as CSV and a heat map.
    Sweep(sweep::Args),
    /// Is this machine ready for a real-time run? Kernel, RT throttling,
    /// governor, isolated cores, SMT siblings, limits, timer slack,
    /// clocksource, each with what to change; then timer wake-up lateness on
    /// the chosen cores (the floor the plant's tick can reach). Exit code 0
    /// when it could measure, whatever it found.
    Doctor(doctor::Args),
    /// A scenario's loop as a plant written outside this project sees it, as
    /// TOML: the identity to announce, timing, safe commands, the initial
    /// state, the robot (URDF, joints, inputs, springs) and the outputs with
    /// their desired values per sample. The Python package `ctc_plant` reads it.
    PlantDescription(plant_description::Args),
}

/// The `ctc` binary: parses the command line and runs the subcommand.
pub fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Run(args) => run::run(args),
        Command::Monitor(args) => monitor::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Scenarios => scenarios::run(),
        Command::Replay(args) => replay::run(args),
        Command::Check(args) => check::run(args),
        Command::Table(args) => table::run(args),
        Command::Machines(args) => machines::run(args),
        Command::Nchain(args) => nchain::run(args),
        Command::Header => header::run(),
        Command::Plot(args) => plot::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Doctor(args) => doctor::run(args),
        Command::PlantDescription(args) => plant_description::run(args),
    }
}

/// The scenario file or shipped name (default: canonical) with the `--set` assignments applied.
fn document(path: Option<PathBuf>, set: &[String]) -> Result<ScenarioDocument, ExitCode> {
    let mut document = crate::shipped::document(path.as_deref()).map_err(|e| fail(e, 2))?;
    for assignment in set {
        document.assign(assignment).map_err(|e| fail(e, 2))?;
    }
    Ok(document)
}

fn fail(e: impl std::fmt::Display, code: u8) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(code)
}

/// An in-process run's one-paragraph summary (`ctc simulate`, `ctc plot`).
fn summary(s: &Scenario, r: &crate::RunReport) -> String {
    format!(
        "{}: {} {} {} {} (in-process)\n  letter {}  ({})\n  steps {}  final |sigma| {:.3e}{}  max plant drift {:.1e}  max Newton iterations {}",
        s.name,
        s.model_kind(),
        s.coordinate_set().key(),
        s.task_key(),
        s.controller.method.key(),
        r.letter,
        crate::runner::describe(r),
        r.steps,
        r.final_sigma.abs(),
        ctc_plant::serve::unit_suffix(s.sigma_unit()),
        r.max_drift,
        r.max_iterations
    )
}
