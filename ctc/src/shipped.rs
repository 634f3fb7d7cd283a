//! The files that ship with ctc, compiled into the binary: an installed
//! `ctc` (`cargo install --path ctc`) runs them from any folder, by name
//! (`ctc run crane`), without the source tree.
//!
//! Adding a shipped file is one line in `FILES` (`ship!("models/x.toml")`):
//! it is then found by its path relative to the repository
//! (`shipped::file("models/x.toml")`), and a scenario under `scenarios/` by
//! its name.

use std::path::{Path, PathBuf};

use ctc_shared::scenario::{ScenarioError, TableSpec};

use crate::document::{DocumentError, ScenarioDocument};

/// One file compiled in: its path in the repository and its text.
#[derive(Clone, Copy, Debug)]
pub struct Shipped {
    pub path: &'static str,
    pub text: &'static str,
}

macro_rules! ship {
    ($path:literal) => {
        Shipped {
            path: $path,
            text: include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/../", $path)),
        }
    };
}

/// Every shipped file.
pub const FILES: &[Shipped] = &[
    ship!("scenarios/canonical.toml"),
    ship!("scenarios/crane.toml"),
    ship!("scenarios/nchain.toml"),
    ship!("scenarios/paper_tables.toml"),
];

/// Where shipped scenarios live in the repository.
const SCENARIO_DIR: &str = "scenarios/";
/// The tables file: a scenario folder's file that is not a scenario.
pub const TABLES: &str = "scenarios/paper_tables.toml";
pub const DEFAULT_SCENARIO: &str = "canonical";

/// How a shipped file is named in messages: `built-in:scenarios/crane.toml`.
pub fn label(path: &str) -> PathBuf {
    PathBuf::from(format!("built-in:{path}"))
}

/// The shipped file at `path` (relative to the repository).
pub fn file(path: &str) -> Option<&'static Shipped> {
    FILES.iter().find(|f| f.path == path)
}

/// The names of the shipped scenarios (the tables file is not one).
pub fn scenario_names() -> Vec<&'static str> {
    FILES
        .iter()
        .filter(|f| f.path != TABLES)
        .filter_map(|f| f.path.strip_prefix(SCENARIO_DIR))
        .filter_map(|f| f.strip_suffix(".toml"))
        .collect()
}

/// The shipped scenario called `name` (`crane`, `crane.toml` or `scenarios/crane.toml`).
pub fn scenario(name: &str) -> Option<&'static Shipped> {
    let bare = name.strip_prefix(SCENARIO_DIR).unwrap_or(name);
    let bare = bare.strip_suffix(".toml").unwrap_or(bare);
    scenario_names()
        .contains(&bare)
        .then(|| file(&format!("{SCENARIO_DIR}{bare}.toml")))
        .flatten()
}

/// Why a scenario argument names nothing.
#[derive(Debug, thiserror::Error)]
pub enum LookupError {
    #[error(
        "`{given}`: no such file, and no shipped scenario has that name (shipped: {})",
        scenario_names().join(", ")
    )]
    Unknown { given: String },
    #[error(transparent)]
    Document(#[from] DocumentError),
}

/// A scenario argument: a file that exists is read from disk; otherwise
/// the shipped scenario of that name; no argument is the canonical one.
pub fn document(given: Option<&Path>) -> Result<ScenarioDocument, LookupError> {
    let given = match given {
        None => return shipped_document(DEFAULT_SCENARIO),
        Some(path) if path.exists() => return Ok(ScenarioDocument::load(path)?),
        Some(path) => path,
    };
    let name = given.to_string_lossy();
    match scenario(&name) {
        Some(_) => shipped_document(&name),
        None => Err(LookupError::Unknown {
            given: name.into_owned(),
        }),
    }
}

fn shipped_document(name: &str) -> Result<ScenarioDocument, LookupError> {
    let shipped = scenario(name).ok_or_else(|| LookupError::Unknown {
        given: name.to_string(),
    })?;
    Ok(ScenarioDocument::from_text(
        shipped.text,
        label(shipped.path),
    )?)
}

/// The document of a file named by `label` (a shipped one) or on disk.
pub fn load_document(file: &Path) -> Result<ScenarioDocument, DocumentError> {
    let shipped = file
        .to_str()
        .and_then(|f| f.strip_prefix("built-in:"))
        .and_then(self::file);
    match shipped {
        Some(s) => ScenarioDocument::from_text(s.text, label(s.path)),
        None => ScenarioDocument::load(file),
    }
}

/// A tables file: from disk when given, else the shipped one (whose base
/// scenario is the shipped scenario it names).
pub fn tables(given: Option<&Path>) -> Result<TableSpec, ScenarioError> {
    if let Some(path) = given {
        return TableSpec::load(path);
    }
    let shipped = file(TABLES).ok_or_else(|| ScenarioError::Parse {
        file: label(TABLES),
        message: "not compiled in".into(),
    })?;
    TableSpec::from_toml(shipped.text, label(TABLES), |base| match scenario(base) {
        Some(s) => ctc_shared::scenario::Scenario::from_toml(s.text, label(s.path))
            .map(|scenario| (scenario, label(s.path))),
        None => Err(ScenarioError::Invalid {
            file: label(TABLES),
            field: "base".into(),
            value: format!("{base:?}"),
            reason: format!("not a shipped scenario ({})", scenario_names().join(", ")),
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_scenario_loads_by_name() {
        let names = scenario_names();
        assert_eq!(names, ["canonical", "crane", "nchain"]);
        for name in names {
            for given in [
                name.to_string(),
                format!("{name}.toml"),
                format!("scenarios/{name}.toml"),
            ] {
                // Not a file in the crate's folder, where the tests run: the shipped copy.
                let doc = document(Some(Path::new(&given))).expect("a shipped scenario");
                assert!(
                    doc.file().display().to_string().starts_with("built-in:"),
                    "{given}: {}",
                    doc.file().display()
                );
            }
        }
        assert_eq!(
            document(None).expect("default").scenario().name,
            "canonical"
        );
        assert_eq!(tables(None).expect("shipped tables").cells.len(), 24);
    }

    #[test]
    fn an_unknown_name_is_refused_with_the_list() {
        let e = document(Some(Path::new("cranes"))).expect_err("no such scenario");
        let text = e.to_string();
        assert!(
            text.contains("`cranes`") && text.contains("canonical, crane, nchain"),
            "{text}"
        );
        // The tables file is not a scenario.
        assert!(document(Some(Path::new("paper_tables"))).is_err());
    }
}
