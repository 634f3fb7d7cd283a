//! The files that ship with ctc, compiled into the binary: an installed
//! `ctc` (`cargo install --path ctc`) runs them from any folder, by name
//! (`ctc run crane`, `ctc run crane-file`, `ctc run four-bar`), without the
//! source tree: the scenarios, the tables file, the machine scenarios and
//! the model files they name.
//!
//! Adding a shipped file is one line in `FILES` (`ship!("models/x.toml")`):
//! it is then found by its path relative to the repository
//! (`shipped::file("models/x.toml")`), a scenario under `scenarios/` by its
//! name, and a model file under `models/` by its name or path. A test
//! checks that every file of `models/` and `scenarios/` is in `FILES`.
//!
//! `Files` is ctc's `FileSource`: the scenario loader reads a model file
//! from disk when it is there and the shipped copy otherwise.

use std::path::{Component, Path, PathBuf};

use ctc_shared::model::file::FileModel;
use ctc_shared::scenario::{Disk, FileSource, FoundFile, Scenario, ScenarioError, TableSpec};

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
    ship!("scenarios/crane-file.toml"),
    ship!("scenarios/nchain.toml"),
    ship!("scenarios/paper_tables.toml"),
    ship!("scenarios/machines/acrobot-tip-urdf.toml"),
    ship!("scenarios/machines/acrobot-urdf.toml"),
    ship!("scenarios/machines/double-pendulum-crane.toml"),
    ship!("scenarios/machines/flexible-joint-arm.toml"),
    ship!("scenarios/machines/four-bar.toml"),
    ship!("scenarios/machines/four-bar-urdf.toml"),
    ship!("scenarios/machines/gantry-crane-3d.toml"),
    ship!("scenarios/machines/hoisting-crane.toml"),
    ship!("scenarios/machines/nchain-5.toml"),
    ship!("scenarios/machines/panda-elastic-wrist.toml"),
    ship!("scenarios/machines/panda-elastic-wrist-noncollocated.toml"),
    ship!("scenarios/machines/panda-elastic-wrist-tcp.toml"),
    ship!("scenarios/machines/panda-joint-space.toml"),
    ship!("models/chain-absolute.toml"),
    ship!("models/chain-relative.toml"),
    ship!("models/crane.toml"),
    ship!("models/double-pendulum-crane.toml"),
    ship!("models/flexible-joint-arm.toml"),
    ship!("models/four-bar.toml"),
    ship!("models/hoisting-crane.toml"),
    ship!("models/nchain-5.toml"),
    ship!("models/urdf/cart_pendulum.urdf"),
    ship!("models/urdf/double_pendulum.urdf"),
    ship!("models/urdf/four_bar.urdf"),
    ship!("models/urdf/gantry_crane.urdf"),
    ship!("models/urdf/panda.urdf"),
    ship!("models/urdf/ur5.urdf"),
];

/// Where shipped scenarios live in the repository.
const SCENARIO_DIR: &str = "scenarios/";
/// The machine scenarios (`ctc machines`), under `SCENARIO_DIR`.
const MACHINES: &str = "machines/";
/// Where shipped model files live in the repository.
const MODEL_DIR: &str = "models/";
/// The tables file: a scenario folder's file that is not a scenario.
pub const TABLES: &str = "scenarios/paper_tables.toml";
pub const DEFAULT_SCENARIO: &str = "canonical";
/// How messages name a shipped file: `built-in:models/crane.toml`.
const PREFIX: &str = "built-in:";

/// How a shipped file is named in messages: `built-in:scenarios/crane.toml`.
pub fn label(path: &str) -> PathBuf {
    PathBuf::from(format!("{PREFIX}{path}"))
}

/// The repository path of a shipped file's label (`built-in:models/x.toml`
/// -> `models/x.toml`); `None` for a path on disk.
pub fn labelled(file: &Path) -> Option<&str> {
    file.to_str()?.strip_prefix(PREFIX)
}

/// The shipped file at `path` (relative to the repository).
pub fn file(path: &str) -> Option<&'static Shipped> {
    FILES.iter().find(|f| f.path == path)
}

/// The shipped file a label names (`built-in:models/x.toml`); `None` for
/// a path on disk.
pub fn built_in(path: &Path) -> Option<&'static Shipped> {
    labelled(path).and_then(|inner| file(&normalise(Path::new(inner))?))
}

/// The shipped file a path names: its repository path (`models/x.toml`,
/// `./models/x.toml`, `scenarios/../models/x.toml`) or its label
/// (`built-in:models/x.toml`).
pub fn file_at(path: &Path) -> Option<&'static Shipped> {
    built_in(path).or_else(|| file(&normalise(path)?))
}

/// A relative path with `.` and `..` worked out, `/`-separated; `None` for
/// an absolute one or one that climbs above its start.
fn normalise(path: &Path) -> Option<String> {
    let mut parts: Vec<&str> = Vec::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                parts.pop()?;
            }
            Component::Normal(p) => parts.push(p.to_str()?),
            Component::RootDir | Component::Prefix(_) => return None,
        }
    }
    Some(parts.join("/"))
}

fn found(shipped: &Shipped) -> FoundFile {
    FoundFile {
        path: label(shipped.path),
        text: shipped.text.to_string(),
    }
}

/// ctc's files: the disk first, then the shipped files. A scenario on disk
/// finds a model file in its folder or a folder above it; failing that,
/// the shipped file of that repository path (`models/x.toml`). A shipped
/// scenario has no folder on disk: its model file is a file of that path
/// relative to the working folder, failing that the shipped one found from
/// its folder in the repository and the folders above it, as on disk
/// (`scenarios/machines/x.toml` finds `models/x.toml`). An explicit
/// `built-in:models/x.toml` is the shipped file.
#[derive(Clone, Copy, Debug, Default)]
pub struct Files;

impl FileSource for Files {
    fn model_file(&self, scenario: &Path, given: &str) -> Result<Option<FoundFile>, ScenarioError> {
        if let Some(shipped) = built_in(Path::new(given)) {
            return Ok(Some(found(shipped)));
        }
        let Some(repository_path) = labelled(scenario) else {
            if let Some(on_disk) = Disk.model_file(scenario, given)? {
                return Ok(Some(on_disk));
            }
            return Ok(file_at(Path::new(given)).map(found));
        };
        if let Some(path) = Disk::find(Path::new(""), given) {
            return Disk::read(path).map(Some);
        }
        if Path::new(given).is_absolute() {
            return Ok(None);
        }
        let folder = Path::new(repository_path).parent().unwrap_or(Path::new(""));
        Ok(folder
            .ancestors()
            .find_map(|a| file_at(&a.join(given)))
            .map(found))
    }

    fn searched(&self) -> String {
        let shipped: Vec<&str> = FILES
            .iter()
            .map(|f| f.path)
            .filter(|p| p.starts_with(MODEL_DIR))
            .collect();
        format!(
            "the scenario's folder or any folder above it (the working folder, for a built-in \
             scenario), nor among ctc's built-in model files ({})",
            shipped.join(", ")
        )
    }
}

/// The names of the shipped scenarios (the tables file is not one):
/// `crane`, `machines/four-bar`.
pub fn scenario_names() -> Vec<&'static str> {
    FILES
        .iter()
        .filter(|f| f.path != TABLES)
        .filter_map(|f| f.path.strip_prefix(SCENARIO_DIR))
        .filter_map(|f| f.strip_suffix(".toml"))
        .collect()
}

/// The names of the shipped model files: `crane` for `models/crane.toml`.
pub fn model_names() -> Vec<&'static str> {
    FILES
        .iter()
        .filter_map(|f| f.path.strip_prefix(MODEL_DIR))
        .filter_map(|f| f.strip_suffix(".toml"))
        .collect()
}

/// The shipped scenario called `name` (`crane`, `crane.toml` or
/// `scenarios/crane.toml`; a machine as `machines/four-bar`, or `four-bar`
/// when no scenario above the machines has that name).
pub fn scenario(name: &str) -> Option<&'static Shipped> {
    let bare = name.strip_prefix(SCENARIO_DIR).unwrap_or(name);
    let bare = bare.strip_suffix(".toml").unwrap_or(bare);
    let names = scenario_names();
    [bare.to_string(), format!("{MACHINES}{bare}")]
        .into_iter()
        .find(|n| names.contains(&n.as_str()))
        .and_then(|n| file(&format!("{SCENARIO_DIR}{n}.toml")))
}

/// The shipped model file called `name` (`crane`, `crane.toml`,
/// `models/crane.toml` or `built-in:models/crane.toml`).
pub fn model(name: &str) -> Option<&'static Shipped> {
    let bare = name.strip_prefix(PREFIX).unwrap_or(name);
    let bare = bare.strip_prefix(MODEL_DIR).unwrap_or(bare);
    let bare = bare.strip_suffix(".toml").unwrap_or(bare);
    model_names()
        .contains(&bare)
        .then(|| file(&format!("{MODEL_DIR}{bare}.toml")))
        .flatten()
}

/// Why a scenario or model argument names nothing.
#[derive(Debug, thiserror::Error)]
pub enum LookupError {
    #[error(
        "`{given}`: no such file, and no shipped scenario has that name (shipped: {})",
        scenario_names().join(", ")
    )]
    Unknown { given: String },
    #[error(
        "`{given}`: no such file, and no built-in model file has that name (built-in: {})",
        model_names().join(", ")
    )]
    UnknownModel { given: String },
    #[error(transparent)]
    Document(#[from] DocumentError),
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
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

/// A model file argument (`ctc plot --model`): a file that exists is read
/// from disk; otherwise the built-in model file of that name or path.
pub fn model_file(given: &Path) -> Result<FileModel, LookupError> {
    if given.exists() {
        return Ok(FileModel::load(given)?);
    }
    let shipped = file_at(given)
        .filter(|f| f.path.starts_with(MODEL_DIR))
        .or_else(|| model(&given.to_string_lossy()))
        .ok_or_else(|| LookupError::UnknownModel {
            given: given.display().to_string(),
        })?;
    Ok(FileModel::from_toml(shipped.text, label(shipped.path))?)
}

/// A model file by path only (`ctc table --model-files FOLDER`): from disk
/// when it is there, else the shipped file of that repository path.
pub fn model_file_at(path: &Path) -> Result<FileModel, ScenarioError> {
    match file_at(path).filter(|_| !path.exists()) {
        Some(shipped) => FileModel::from_toml(shipped.text, label(shipped.path)),
        None => FileModel::load(path),
    }
}

/// The shipped machine scenarios (`ctc machines`), by file name.
pub fn machines() -> Result<Vec<Scenario>, ScenarioError> {
    let prefix = format!("{SCENARIO_DIR}{MACHINES}");
    FILES
        .iter()
        .filter(|f| f.path.starts_with(&prefix))
        .map(|f| Scenario::from_toml_with(f.text, label(f.path), &Files))
        .collect()
}

/// The document of a file named by `label` (a shipped one) or on disk.
pub fn load_document(file: &Path) -> Result<ScenarioDocument, DocumentError> {
    match built_in(file) {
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
        Some(s) => Scenario::from_toml_with(s.text, label(s.path), &Files)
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
    use ctc_shared::scenario::ModelSpec;

    const NAMES: [&str; 17] = [
        "canonical",
        "crane",
        "crane-file",
        "nchain",
        "machines/acrobot-tip-urdf",
        "machines/acrobot-urdf",
        "machines/double-pendulum-crane",
        "machines/flexible-joint-arm",
        "machines/four-bar",
        "machines/four-bar-urdf",
        "machines/gantry-crane-3d",
        "machines/hoisting-crane",
        "machines/nchain-5",
        "machines/panda-elastic-wrist",
        "machines/panda-elastic-wrist-noncollocated",
        "machines/panda-elastic-wrist-tcp",
        "machines/panda-joint-space",
    ];

    #[test]
    fn every_shipped_scenario_loads_by_name() {
        let names = scenario_names();
        assert_eq!(names, NAMES);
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
        // A machine also by its last part.
        let doc = document(Some(Path::new("four-bar"))).expect("a machine by its last part");
        assert_eq!(doc.file(), label("scenarios/machines/four-bar.toml"));
        assert_eq!(
            document(None).expect("default").scenario().name,
            "canonical"
        );
        assert_eq!(tables(None).expect("shipped tables").cells.len(), 24);
    }

    #[test]
    fn a_shipped_scenario_finds_its_shipped_model_file() {
        // The tests run in ctc/, which has no models/ folder: the shipped ones.
        for name in ["crane-file", "machines/four-bar", "nchain-5"] {
            let doc = document(Some(Path::new(name))).expect("loads");
            let ModelSpec::File { model } = &doc.scenario().model else {
                panic!("{name}: not a model file");
            };
            let path = model.path.display().to_string();
            assert!(path.starts_with("built-in:models/"), "{name}: {path}");
            let shipped = built_in(&model.path).expect("a shipped file");
            assert_eq!(
                *model.as_ref(),
                FileModel::from_toml(shipped.text, label(shipped.path)).expect("loads")
            );
        }
        let machines = machines().expect("the shipped machines load");
        let names: Vec<&str> = machines.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "acrobot-tip-urdf",
                "acrobot-urdf",
                "double-pendulum-crane",
                "flexible-joint-arm",
                "four-bar",
                "four-bar-urdf",
                "gantry-crane-3d",
                "hoisting-crane",
                "nchain-5",
                "panda-elastic-wrist",
                "panda-elastic-wrist-noncollocated",
                "panda-elastic-wrist-tcp",
                "panda-joint-space"
            ]
        );
        // A model file by name, path or label; an unknown one names the list.
        for given in [
            "crane",
            "crane.toml",
            "models/crane.toml",
            "./models/crane.toml",
            "built-in:models/crane.toml",
        ] {
            let model = model_file(Path::new(given)).unwrap_or_else(|e| panic!("{given}: {e}"));
            assert_eq!(model.path, label("models/crane.toml"), "{given}");
        }
        let e = model_file(Path::new("models/cranes.toml")).expect_err("no such model");
        let text = e.to_string();
        assert!(
            text.contains("`models/cranes.toml`") && text.contains("four-bar"),
            "{text}"
        );
    }

    #[test]
    fn a_scenario_on_disk_falls_back_to_the_shipped_model_file() {
        let dir = std::env::temp_dir().join(format!("ctc-shipped-test-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("models")).expect("temp dir");
        let text = file("scenarios/crane-file.toml").expect("shipped").text;
        let path = dir.join("mine.toml");
        // No models/crane.toml beside it or above it: the shipped one.
        let s = Scenario::from_toml_with(text, &path, &Files).expect("loads");
        let ModelSpec::File { model } = &s.model else {
            panic!("not a model file")
        };
        assert_eq!(model.path, label("models/crane.toml"));
        // One on disk wins, and is named by its path.
        let mine = dir.join("models/crane.toml");
        std::fs::write(&mine, file("models/crane.toml").expect("shipped").text).expect("write");
        let s = Scenario::from_toml_with(text, &path, &Files).expect("loads");
        let ModelSpec::File { model } = &s.model else {
            panic!("not a model file")
        };
        assert_eq!(model.path, std::fs::canonicalize(&mine).expect("exists"));
        // The loader without ctc's files finds only the disk's.
        std::fs::remove_file(&mine).expect("remove");
        let e = Scenario::from_toml(text, &path).expect_err("not on disk");
        assert_eq!(e.field(), Some("model.file"), "{e}");
        // Nowhere: the message names the file, the field and where it looked.
        let e = Scenario::from_toml_with(
            &text.replace("models/crane.toml", "models/nope.toml"),
            &path,
            &Files,
        )
        .expect_err("nowhere");
        let said = e.to_string();
        assert!(
            said.contains("mine.toml")
                && said.contains("model.file")
                && said.contains("\"models/nope.toml\"")
                && said.contains("built-in model files (models/chain-absolute.toml"),
            "{said}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_built_in_model_is_written_beside_the_processes_scenario() {
        let doc = document(Some(Path::new("crane-file"))).expect("loads");
        let dir = std::env::temp_dir().join(format!("ctc-write-in-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let written = doc.write_in(&dir).expect("writes");
        assert_eq!(
            std::fs::read_to_string(dir.join("models/crane.toml")).expect("written"),
            file("models/crane.toml").expect("shipped").text
        );
        // What the processes load (from disk only): the same model.
        let back = Scenario::load(&written).expect("the processes' scenario loads");
        let (ModelSpec::File { model: a }, ModelSpec::File { model: b }) =
            (&back.model, &doc.scenario().model)
        else {
            panic!("not model files")
        };
        assert_eq!(a.parameters, b.parameters);
        assert_eq!(a.equations, b.equations);
        assert_eq!(
            back.model.parameter_hash(),
            doc.scenario().model.parameter_hash()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn every_file_of_models_and_scenarios_is_shipped() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        for folder in ["models", "models/urdf", "scenarios", "scenarios/machines"] {
            let entries = std::fs::read_dir(root.join(folder)).expect("a repository folder");
            for entry in entries {
                let path = entry.expect("an entry").path();
                if path.extension().is_some_and(|e| e == "toml" || e == "urdf") {
                    let name = path.file_name().expect("a name").to_string_lossy();
                    let shipped = format!("{folder}/{name}");
                    assert!(file(&shipped).is_some(), "{shipped} is not in FILES");
                }
            }
        }
    }

    #[test]
    fn an_unknown_name_is_refused_with_the_list() {
        let e = document(Some(Path::new("cranes"))).expect_err("no such scenario");
        let text = e.to_string();
        assert!(
            text.contains("`cranes`") && text.contains(&NAMES.join(", ")),
            "{text}"
        );
        // The tables file is not a scenario.
        assert!(document(Some(Path::new("paper_tables"))).is_err());
    }
}
