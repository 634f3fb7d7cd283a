//! The paper's Tables 1 and 2: a base scenario and the expected letters.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::{Method, Scenario, ScenarioError};
use crate::model::chain::{ChainCoordinates, ChainTask};

/// The paper's classification of one run (SPEC §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Letter {
    /// Completes and max |sigma| over the last 20 % of the horizon is below 1e-3 m.
    A,
    /// Completes with sigma not driven to zero, or diverges.
    B,
    /// A controller step reported a singular system.
    C,
}

impl std::fmt::Display for Letter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = match self {
            Letter::A => "A",
            Letter::B => "B",
            Letter::C => "C",
        };
        f.write_str(s)
    }
}

impl std::str::FromStr for Letter {
    type Err = String;
    fn from_str(s: &str) -> Result<Letter, String> {
        match s {
            "A" => Ok(Letter::A),
            "B" => Ok(Letter::B),
            "C" => Ok(Letter::C),
            other => Err(format!("`{other}` is not one of the letters A, B, C")),
        }
    }
}

/// One cell of the tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cell {
    pub coordinates: ChainCoordinates,
    pub task: ChainTask,
    pub method: Method,
    pub expected: Letter,
}

#[derive(Clone, Debug)]
pub struct TableSpec {
    pub base: Scenario,
    /// The base scenario's file (the processes read cells from files).
    pub base_file: PathBuf,
    /// All 24 cells: absolute then relative, tasks in the paper's order, methods BE, 2-step, 1-step.
    pub cells: Vec<Cell>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTable {
    base: String,
    expected: BTreeMap<String, BTreeMap<String, String>>,
}

impl TableSpec {
    pub fn load(path: impl AsRef<Path>) -> Result<TableSpec, ScenarioError> {
        let path = path.as_ref();
        let file = path.to_path_buf();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            file: file.clone(),
            source,
        })?;
        let folder = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        Self::from_toml(&text, path, |base| {
            let base_path: PathBuf = folder.join(base);
            Scenario::load(&base_path).map(|s| (s, base_path))
        })
    }

    /// A table file given as TOML text; `base` loads the scenario its `base`
    /// field names (a file beside it, or a shipped one) and says where it is.
    pub fn from_toml(
        text: &str,
        path: impl AsRef<Path>,
        base: impl FnOnce(&str) -> Result<(Scenario, PathBuf), ScenarioError>,
    ) -> Result<TableSpec, ScenarioError> {
        let file = path.as_ref().to_path_buf();
        let raw: RawTable = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: file.clone(),
            message: e.to_string(),
        })?;
        let (base, base_path) = base(&raw.base)?;
        // Unknown keys are typos of the ones below: refuse them.
        for (ckey, rows) in &raw.expected {
            if !["absolute", "relative"].contains(&ckey.as_str()) {
                return Err(ScenarioError::Invalid {
                    file: file.clone(),
                    field: format!("expected.{ckey}"),
                    value: "a table".into(),
                    reason: "not a coordinate set of the tables (absolute, relative)".into(),
                });
            }
            if let Some(tkey) = rows.keys().find(|k| {
                !ChainTask::ALL
                    .iter()
                    .any(|t| super::task_key(*t) == k.as_str())
            }) {
                return Err(ScenarioError::Invalid {
                    file: file.clone(),
                    field: format!("expected.{ckey}.{tkey}"),
                    value: format!("{:?}", rows[tkey]),
                    reason: "not a task of the tables".into(),
                });
            }
        }
        let mut cells = Vec::with_capacity(24);
        for (coordinates, ckey) in [
            (ChainCoordinates::Absolute, "absolute"),
            (ChainCoordinates::Relative, "relative"),
        ] {
            let rows = raw
                .expected
                .get(ckey)
                .ok_or_else(|| ScenarioError::Missing {
                    file: file.clone(),
                    field: format!("expected.{ckey}"),
                    reason: "the letters of this coordinate set".into(),
                })?;
            for task in ChainTask::ALL {
                let tkey = super::task_key(task);
                let field = format!("expected.{ckey}.{tkey}");
                let letters = rows.get(tkey).ok_or_else(|| ScenarioError::Missing {
                    file: file.clone(),
                    field: field.clone(),
                    reason: "three letters for BE, 2-step MLM, 1-step MLM".into(),
                })?;
                let parsed: Vec<Letter> = letters
                    .chars()
                    .filter_map(|c| match c {
                        'A' => Some(Letter::A),
                        'B' => Some(Letter::B),
                        'C' => Some(Letter::C),
                        _ => None,
                    })
                    .collect();
                if parsed.len() != 3 || letters.chars().count() != 3 {
                    return Err(ScenarioError::Invalid {
                        file: file.clone(),
                        field,
                        value: format!("\"{letters}\""),
                        reason: "expected three letters from A, B, C".into(),
                    });
                }
                for (method, expected) in Method::ALL.into_iter().zip(parsed) {
                    cells.push(Cell {
                        coordinates,
                        task,
                        method,
                        expected,
                    });
                }
            }
        }
        Ok(TableSpec {
            base,
            base_file: base_path,
            cells,
        })
    }
}
