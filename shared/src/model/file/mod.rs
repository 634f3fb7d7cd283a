//! Model files: a planar machine in natural coordinates described in TOML
//! (`models/*.toml`), checked field by field into a `NaturalModel` and what
//! a scenario needs around it (the reference configuration, the rigid
//! translation `initial.sigma` shifts along, the servo outputs and tasks).
//! Errors name the model file, the field and the value.

mod build;
pub mod nchain;
mod raw;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::linear::LinearModel;
use super::natural::{NaturalModel, Pair};
use crate::scenario::ScenarioError;
pub use crate::servo::Output;
use crate::servo::Servo;
use crate::trajectory::Trajectory;

/// A task: l outputs, one per input.
#[derive(Clone, Debug, PartialEq)]
pub struct FileTask {
    pub name: String,
    pub outputs: Vec<Output>,
}

/// A checked model file.
#[derive(Clone, Debug, PartialEq)]
pub struct FileModel {
    /// Where it was read from.
    pub path: PathBuf,
    pub name: String,
    pub description: String,
    pub equations: Arc<NaturalModel>,
    /// The same equations as a linear model, when they are all linear
    /// (`LinearModel::of`): what the controllers and the plant evaluate
    /// then, the representation and the code of the built-in linear models.
    pub linear: Option<LinearModel>,
    pub point_names: Vec<String>,
    /// Rigid bars (for the sketch): name and points.
    pub bars: Vec<(String, Pair)>,
    pub actuator_names: Vec<String>,
    /// Names of the descriptor coordinates q.
    pub coordinate_names: Vec<String>,
    /// The reference configuration in descriptor coordinates.
    pub reference: Vec<f64>,
    /// The descriptor direction of the rigid translation (zero when the file declares none).
    pub translation: Vec<f64>,
    pub tasks: Vec<FileTask>,
    /// Every number of the file by its field (the loop identity compares them).
    pub parameters: Vec<(String, f64)>,
}

impl FileModel {
    /// Reads and checks a model file.
    pub fn load(path: impl AsRef<Path>) -> Result<FileModel, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// Checks a model file given as TOML text; `file` names it in messages.
    pub fn from_toml(text: &str, file: impl AsRef<Path>) -> Result<FileModel, ScenarioError> {
        build::model_file(text, file.as_ref())
    }

    pub fn task(&self, name: &str) -> Option<usize> {
        self.tasks.iter().position(|t| t.name == name)
    }

    /// The servo constraint of task `index` following `desired`.
    pub fn servo(&self, index: usize, desired: Trajectory) -> Servo {
        let task = &self.tasks[index.min(self.tasks.len().saturating_sub(1))];
        Servo::of_outputs(&task.outputs, self.reference.len(), desired)
    }
}
