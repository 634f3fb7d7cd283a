use std::path::PathBuf;

/// Why a scenario could not be loaded. Every variant names the file; an
/// invalid value also names the field and what was wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: field `{field}` = {value}: {reason}")]
    Invalid {
        file: PathBuf,
        field: String,
        value: String,
        reason: String,
    },
    #[error("{file}: field `{field}`: {source}")]
    Urdf {
        file: PathBuf,
        field: String,
        source: Box<crate::model::urdf::UrdfError>,
    },
    #[error("{file}: missing field `{field}`: {reason}")]
    Missing {
        file: PathBuf,
        field: String,
        reason: String,
    },
}

impl ScenarioError {
    /// The dotted field name the error is about, when it is about one field.
    pub fn field(&self) -> Option<&str> {
        match self {
            ScenarioError::Invalid { field, .. }
            | ScenarioError::Missing { field, .. }
            | ScenarioError::Urdf { field, .. } => Some(field),
            _ => None,
        }
    }
}
