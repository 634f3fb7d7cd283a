//! Where the scenario loader reads the files a scenario names (`[model]
//! file = "models/x.toml"`). The loader checks what it reads; a
//! `FileSource` only says where the text comes from: the disk (`Disk`,
//! what `Scenario::load` and `Scenario::from_toml` use, and what the
//! `plant` and `controller` processes use), or the disk and the files
//! compiled into `ctc` (its own source, for scenarios by name).

use std::path::{Path, PathBuf};

use super::ScenarioError;

/// A file a scenario names, found: how messages (and the loaded model's
/// `path`) name it, and its text.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FoundFile {
    pub path: PathBuf,
    pub text: String,
}

/// Where the loader finds the model files a scenario names.
pub trait FileSource {
    /// The model file `given` (as the scenario writes it) of the scenario
    /// `scenario` (its path, or the label it is known by): `Ok(None)` when
    /// there is no such file, an error naming the file when it is there but
    /// cannot be read.
    fn model_file(&self, scenario: &Path, given: &str) -> Result<Option<FoundFile>, ScenarioError>;

    /// Where `model_file` looked, for the message when it found nothing
    /// ("no such file in ...").
    fn searched(&self) -> String {
        "the scenario's folder or any folder above it".into()
    }
}

/// Files on disk: a relative path is looked up in the scenario's folder,
/// then in each folder above it (nearest first), so a scenario in
/// `scenarios/` finds `models/x.toml` of the project; an absolute path is
/// taken as it is. A found file is named by its canonical path.
#[derive(Clone, Copy, Debug, Default)]
pub struct Disk;

impl Disk {
    /// The file `given` names, looked up from `folder` and the folders above it.
    pub fn find(folder: &Path, given: &str) -> Option<PathBuf> {
        let given = Path::new(given);
        if given.is_absolute() {
            return given.is_file().then(|| given.to_path_buf());
        }
        folder
            .ancestors()
            .map(|a| a.join(given))
            .find(|candidate| candidate.is_file())
            .map(|found| std::fs::canonicalize(&found).unwrap_or(found))
    }

    /// Reads a file `find` found; the error names it.
    pub fn read(path: PathBuf) -> Result<FoundFile, ScenarioError> {
        match std::fs::read_to_string(&path) {
            Ok(text) => Ok(FoundFile { path, text }),
            Err(source) => Err(ScenarioError::Read { file: path, source }),
        }
    }
}

impl FileSource for Disk {
    fn model_file(&self, scenario: &Path, given: &str) -> Result<Option<FoundFile>, ScenarioError> {
        let folder = scenario.parent().unwrap_or(Path::new(""));
        Disk::find(folder, given).map(Disk::read).transpose()
    }
}
