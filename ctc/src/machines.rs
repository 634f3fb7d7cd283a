//! `ctc machines`: every machine of the library (`scenarios/machines/*.toml`,
//! each naming a model file) with every task of its model file and all
//! three methods, run in-process, beside the letter `check` predicts and
//! its reason.

use std::fmt::Write;
use std::path::{Path, PathBuf};

use ctc_shared::scenario::{Letter, Method, ModelSpec, Scenario, ScenarioError, Task};

use crate::check::check;
use crate::runner::run;

/// One machine, task and method.
#[derive(Clone, Debug)]
pub struct MachineCell {
    pub machine: String,
    pub task: String,
    pub method: Method,
    /// The run's letter.
    pub letter: Letter,
    /// How the run ended.
    pub detail: String,
    /// None: check cannot predict.
    pub predicted: Option<Letter>,
    pub reason: String,
}

/// The machine scenarios in `folder`, by file name.
pub fn load(folder: &Path) -> Result<Vec<Scenario>, ScenarioError> {
    let entries = std::fs::read_dir(folder).map_err(|source| ScenarioError::Read {
        file: folder.to_path_buf(),
        source,
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
        .iter()
        .map(|f| Scenario::load_with(f, &crate::shipped::Files))
        .collect()
}

/// The scenario with each task of its model file (its own task only for a built-in model).
pub fn tasks(scenario: &Scenario) -> Vec<Scenario> {
    match &scenario.model {
        ModelSpec::File { model } => (0..model.tasks.len())
            .map(|i| {
                let mut s = scenario.clone();
                s.task = Task::File(i);
                s
            })
            .collect(),
        _ => vec![scenario.clone()],
    }
}

/// Every task and method of one machine scenario.
pub fn evaluate(scenario: &Scenario) -> Vec<MachineCell> {
    let mut cells = Vec::new();
    for s in tasks(scenario) {
        let report = check(&s);
        for method in Method::ALL {
            let mut cell = s.clone();
            cell.controller.method = method;
            let ran = run(&cell);
            let prediction = report.methods.iter().find(|m| m.method == method);
            cells.push(MachineCell {
                machine: machine_name(&s),
                task: s.task_key(),
                method,
                letter: ran.letter,
                detail: crate::runner::describe(&ran),
                predicted: prediction.and_then(|p| p.predicted),
                reason: prediction.map_or_else(String::new, |p| p.reason.clone()),
            });
        }
    }
    cells
}

/// A model file's machine by its name; a robot by its scenario's, since
/// several machines share one URDF (the Pandas, the two acrobots).
fn machine_name(s: &Scenario) -> String {
    match &s.model {
        ModelSpec::File { model } => model.name.clone(),
        _ => s.name.clone(),
    }
}

/// The letters as a table (machine, task, BE, 2-step, 1-step), then each
/// cell's run and `check`'s prediction with its reason.
pub fn format(cells: &[MachineCell]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<34} {:<22} {:>4} {:>11} {:>11}",
        "machine", "task", "BE", "2-step MLM", "1-step MLM"
    );
    for row in cells.chunks(3) {
        let letter = |m: Method| {
            row.iter()
                .find(|c| c.method == m)
                .map_or("-".to_string(), |c| c.letter.to_string())
        };
        let _ = writeln!(
            out,
            "{:<34} {:<22} {:>4} {:>11} {:>11}",
            row[0].machine,
            row[0].task,
            letter(Method::BackwardEuler),
            letter(Method::TwoStepMlm),
            letter(Method::OneStepMlm)
        );
    }
    let _ = writeln!(out);
    for c in cells {
        let _ = writeln!(
            out,
            "{} / {} / {}: {} ({}); check predicts {}{}: {}",
            c.machine,
            c.task,
            c.method.label(),
            c.letter,
            c.detail,
            crate::check::verdict(c.predicted),
            match c.predicted {
                Some(p) if p == c.letter => "",
                Some(_) => " (DISAGREES)",
                None => " (cannot predict)",
            },
            c.reason
        );
    }
    out
}
