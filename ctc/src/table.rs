//! The paper's Tables 1 and 2, computed and printed beside the paper's letters.

use std::fmt::Write;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use ctc_shared::model::chain::{ChainCoordinates, ChainTask};
use ctc_shared::scenario::{
    Cell, CoordinateSet, Letter, LoopMode, Method, ModelSpec, Scenario, ScenarioError, TableSpec,
    Task,
};

use crate::launch::{Binaries, LaunchBuilder, LaunchError};

/// One computed cell.
#[derive(Clone, Debug)]
pub struct CellResult {
    pub cell: Cell,
    pub got: Letter,
    /// Short explanation (final |sigma|, where it stopped).
    pub detail: String,
}

impl CellResult {
    pub fn matches(&self) -> bool {
        self.got == self.cell.expected
    }
}

/// Runs every cell of the tables with `run_cell` (in-process or through the processes).
pub fn evaluate<E>(
    spec: &TableSpec,
    mut run_cell: impl FnMut(&Scenario) -> Result<(Letter, String), E>,
) -> Result<Vec<CellResult>, E> {
    spec.cells
        .iter()
        .map(|cell| {
            let scenario = spec
                .base
                .with_cell(cell.coordinates, cell.task, cell.method);
            let (got, detail) = run_cell(&scenario)?;
            Ok(CellResult {
                cell: *cell,
                got,
                detail,
            })
        })
        .collect()
}

/// The model file of the chain in `coordinates` (`models/chain-absolute.toml`
/// or `models/chain-relative.toml` in `folder`).
pub fn chain_file(folder: &Path, coordinates: ChainCoordinates) -> PathBuf {
    folder.join(match coordinates {
        ChainCoordinates::Absolute => "chain-absolute.toml",
        ChainCoordinates::Relative => "chain-relative.toml",
    })
}

/// A cell of the tables with the chain described by its model file in
/// `folder` instead of the built-in model: the same base scenario, the
/// task of the same name.
pub fn file_cell(spec: &TableSpec, cell: &Cell, folder: &Path) -> Result<Scenario, ScenarioError> {
    let path = chain_file(folder, cell.coordinates);
    let model = Arc::new(crate::shipped::model_file_at(&path)?);
    let mut s = spec
        .base
        .with_cell(cell.coordinates, cell.task, cell.method);
    let key = s.task.key();
    let index = model.task(key).ok_or_else(|| ScenarioError::Missing {
        file: path.clone(),
        field: "outputs".into(),
        reason: format!("an output named `{key}` (a task of the paper's tables)"),
    })?;
    s.model = ModelSpec::File {
        model: model.clone(),
    };
    s.plant_model = ModelSpec::File { model };
    s.task = Task::File(index);
    Ok(s)
}

/// Every cell in-process with the chain of the model files in `folder`.
pub fn evaluate_files(
    spec: &TableSpec,
    folder: &Path,
    mut run_cell: impl FnMut(&Scenario) -> (Letter, String),
) -> Result<Vec<CellResult>, ScenarioError> {
    spec.cells
        .iter()
        .map(|cell| {
            let (got, detail) = run_cell(&file_cell(spec, cell, folder)?);
            Ok(CellResult {
                cell: *cell,
                got,
                detail,
            })
        })
        .collect()
}

/// Every cell through the `plant` and `controller` processes in lockstep,
/// one after the other, each on its own loop; with `model_files`, the chain
/// described by the model files in that folder.
pub fn evaluate_through_processes(
    spec: &TableSpec,
    binaries: &Binaries,
    model_files: Option<&Path>,
) -> Result<Vec<CellResult>, LaunchError> {
    let base = crate::shipped::load_document(&spec.base_file)?;
    evaluate(spec, |cell| {
        let mut document = base.clone();
        if let Some(folder) = model_files {
            let coordinates = match cell.coordinate_set() {
                CoordinateSet::Relative => ChainCoordinates::Relative,
                _ => ChainCoordinates::Absolute,
            };
            document.set_model_file(&chain_file(folder, coordinates))?;
        }
        for (key, value) in [
            ("name", cell.name.as_str()),
            ("model.coordinates", cell.coordinate_set().key()),
            ("task.kind", cell.task.key()),
            ("controller.method", cell.controller.method.key()),
        ] {
            if model_files.is_some() && key == "model.coordinates" {
                continue;
            }
            document.set(key, &format!("{value:?}"))?;
        }
        let run = LaunchBuilder::new(binaries.clone(), document)
            .mode(LoopMode::Lockstep)
            .run()?;
        let letter = run
            .plant
            .letter
            .parse::<Letter>()
            .map_err(|reason| LaunchError::Report {
                name: "plant",
                file: spec.base_file.clone(),
                reason,
            })?;
        let detail = format!(
            "{}, tail max |sigma| {:.2e}",
            run.plant.ending, run.plant.tail_max_sigma
        );
        Ok((letter, detail))
    })
}

fn task_label(t: ChainTask) -> &'static str {
    match t {
        ChainTask::Collocated => "Collocated",
        ChainTask::NonCollocated1 => "Non-collocated, type 1",
        ChainTask::NonCollocated2 => "Non-collocated, type 2",
        ChainTask::General => "General",
    }
}

/// The two tables, each cell as "got (paper)", mismatches marked with `!`.
pub fn format(results: &[CellResult]) -> String {
    let mut out = String::new();
    for (number, coordinates, title) in [
        (1, ChainCoordinates::Absolute, "absolute coordinates"),
        (2, ChainCoordinates::Relative, "relative coordinates"),
    ] {
        let _ = writeln!(out, "Tab. {number}. {title}: computed (paper)");
        let _ = write!(out, "  {:<24}", "");
        for m in Method::ALL {
            let _ = write!(out, "{:>13}", m.label());
        }
        let _ = writeln!(out);
        for task in ChainTask::ALL {
            let _ = write!(out, "  {:<24}", task_label(task));
            for method in Method::ALL {
                let cell = results.iter().find(|r| {
                    r.cell.coordinates == coordinates
                        && r.cell.task == task
                        && r.cell.method == method
                });
                let text = match cell {
                    Some(r) => format!(
                        "{} ({}){}",
                        r.got,
                        r.cell.expected,
                        if r.matches() { " " } else { "!" }
                    ),
                    None => "-".to_string(),
                };
                let _ = write!(out, "{text:>13}");
            }
            let _ = writeln!(out);
        }
        let _ = writeln!(out);
    }
    let mismatches = results.iter().filter(|r| !r.matches()).count();
    let _ = writeln!(
        out,
        "{} of {} cells match the paper",
        results.len() - mismatches,
        results.len()
    );
    out
}
