//! A scenario file as a TOML document that the launcher can change
//! (`--set controller.kp=100`, a table cell, lockstep mode) and write out for
//! the two processes, which both read the same file. Its model files are
//! found as `shipped::Files` finds them: on disk, else built in.

use std::path::{Path, PathBuf};

use ctc_shared::scenario::{Scenario, ScenarioError};

use crate::shipped;

/// The scenario file `write_in` writes in its folder.
pub const SCENARIO_FILE: &str = "scenario.toml";

/// Why a scenario document could not be read, changed or written.
#[derive(Debug, thiserror::Error)]
pub enum DocumentError {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error("`--set {assignment}`: expected `section.field=value`")]
    Assignment { assignment: String },
    #[error("`--set {key}`: `{section}` is not a table in {file}")]
    NotATable {
        file: PathBuf,
        key: String,
        section: String,
    },
    #[error("{file}: cannot write the scenario: {source}")]
    Write {
        file: PathBuf,
        source: std::io::Error,
    },
}

/// A checked scenario together with the document it came from.
#[derive(Clone, Debug)]
pub struct ScenarioDocument {
    file: PathBuf,
    table: toml::Table,
    scenario: Scenario,
}

impl ScenarioDocument {
    pub fn load(path: impl AsRef<Path>) -> Result<Self, DocumentError> {
        let file = path.as_ref().to_path_buf();
        let text = std::fs::read_to_string(&file).map_err(|source| ScenarioError::Read {
            file: file.clone(),
            source,
        })?;
        Self::from_text(&text, file)
    }

    /// A scenario given as TOML text (a shipped one, or one from a
    /// recording); `file` names it in messages.
    pub fn from_text(text: &str, file: impl Into<PathBuf>) -> Result<Self, DocumentError> {
        let file = file.into();
        let scenario = Scenario::from_toml_with(text, &file, &shipped::Files)?;
        // The loader accepted the text, so it is a TOML table.
        let table = text
            .parse::<toml::Table>()
            .map_err(|e| ScenarioError::Parse {
                file: file.clone(),
                message: e.to_string(),
            })?;
        Ok(ScenarioDocument {
            file,
            table,
            scenario,
        })
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    pub fn file(&self) -> &Path {
        &self.file
    }

    /// Sets `section.field` (any depth) to `value`, a TOML value (`100`,
    /// `"gravity"`, or a bare word taken as a string), and re-checks the
    /// scenario: a bad value is reported as the loader reports it.
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), DocumentError> {
        let parsed = format!("v = {value}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        let mut table = self.table.clone();
        let mut parts: Vec<&str> = key.split('.').collect();
        let Some(field) = parts.pop().filter(|f| !f.is_empty()) else {
            return Err(DocumentError::Assignment {
                assignment: key.to_string(),
            });
        };
        let mut node = &mut table;
        for (depth, part) in parts.iter().enumerate() {
            let entry = node
                .entry(part.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            node = entry
                .as_table_mut()
                .ok_or_else(|| DocumentError::NotATable {
                    file: self.file.clone(),
                    key: key.to_string(),
                    section: parts[..=depth].join("."),
                })?;
        }
        node.insert(field.to_string(), parsed);
        self.scenario = Scenario::from_toml_with(
            &toml::to_string(&table).unwrap_or_default(),
            &self.file,
            &shipped::Files,
        )?;
        self.table = table;
        Ok(())
    }

    /// Applies one `section.field=value` assignment.
    pub fn assign(&mut self, assignment: &str) -> Result<(), DocumentError> {
        match assignment.split_once('=') {
            Some((key, value)) if !key.trim().is_empty() => self.set(key.trim(), value.trim()),
            _ => Err(DocumentError::Assignment {
                assignment: assignment.to_string(),
            }),
        }
    }

    /// Replaces `[model]` (and any `[plant.model]`) by a model file, and
    /// re-checks the scenario.
    pub fn set_model_file(&mut self, model: &Path) -> Result<(), DocumentError> {
        let mut table = self.table.clone();
        let mut model_table = toml::Table::new();
        model_table.insert(
            "file".into(),
            toml::Value::String(model.display().to_string()),
        );
        table.insert("model".into(), toml::Value::Table(model_table));
        if let Some(plant) = table.get_mut("plant").and_then(|p| p.as_table_mut()) {
            plant.remove("model");
        }
        self.scenario = Scenario::from_toml_with(
            &toml::to_string(&table).unwrap_or_default(),
            &self.file,
            &shipped::Files,
        )?;
        self.table = table;
        Ok(())
    }

    /// The document as TOML text, as `write` writes it. A model file is
    /// named by the absolute path it was found at, so the copy loads it
    /// from any folder (a built-in one by its label,
    /// `built-in:models/x.toml`, which ctc finds and the processes do not:
    /// `write_in` is for them).
    pub fn text(&self) -> String {
        self.text_naming(|path| path.display().to_string())
    }

    /// The document as TOML text, each model (or URDF) file named by `name`.
    fn text_naming(&self, name: impl Fn(&Path) -> String) -> String {
        let mut table = self.table.clone();
        for (spec, keys) in [
            (&self.scenario.model, &["model"][..]),
            (&self.scenario.plant_model, &["plant", "model"][..]),
        ] {
            if let Some((key, path)) = spec.source() {
                let mut node = Some(&mut table);
                for key in keys {
                    node = node
                        .and_then(|t| t.get_mut(*key))
                        .and_then(|v| v.as_table_mut());
                }
                if let Some(t) = node.filter(|t| t.contains_key(key)) {
                    t.insert(key.into(), toml::Value::String(name(path)));
                }
            }
        }
        format!(
            "# Written by ctc from {}\n{}",
            self.file.display(),
            toml::to_string(&table).unwrap_or_default()
        )
    }

    /// Writes the document to `path`.
    pub fn write(&self, path: &Path) -> Result<(), DocumentError> {
        write_file(path, &self.text())
    }

    /// Writes the document into `dir` (as `scenario.toml`, which it
    /// returns) for the `plant` and `controller` processes, which read only
    /// the disk: each built-in model file it names is written beside it
    /// (`dir/models/x.toml`, the shipped text as it is) and named by that
    /// relative path, so both processes integrate the model ctc checked.
    pub fn write_in(&self, dir: &Path) -> Result<PathBuf, DocumentError> {
        for spec in [&self.scenario.model, &self.scenario.plant_model] {
            let Some((_, path)) = spec.source() else {
                continue;
            };
            let Some(shipped) = shipped::built_in(path) else {
                continue;
            };
            let copy = dir.join(shipped.path);
            if let Some(folder) = copy.parent() {
                std::fs::create_dir_all(folder).map_err(|source| DocumentError::Write {
                    file: folder.to_path_buf(),
                    source,
                })?;
            }
            write_file(&copy, shipped.text)?;
        }
        let text = self.text_naming(|path| match shipped::built_in(path) {
            Some(shipped) => shipped.path.to_string(),
            None => path.display().to_string(),
        });
        let path = dir.join(SCENARIO_FILE);
        write_file(&path, &text)?;
        Ok(path)
    }
}

fn write_file(path: &Path, text: &str) -> Result<(), DocumentError> {
    std::fs::write(path, text).map_err(|source| DocumentError::Write {
        file: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn canonical() -> ScenarioDocument {
        ScenarioDocument::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/canonical.toml"
        ))
        .expect("canonical scenario loads")
    }

    #[test]
    fn set_changes_the_scenario() {
        let mut doc = canonical();
        doc.assign("controller.kp=100").expect("valid gain");
        doc.assign("controller.method=one-step-mlm")
            .expect("valid method");
        assert_eq!(doc.scenario().controller.kp, 100.0);
        assert_eq!(doc.scenario().controller.method.key(), "one-step-mlm");
    }

    #[test]
    fn bad_value_is_refused_and_named() {
        let mut doc = canonical();
        let err = doc.assign("timing.h=-1").expect_err("negative period");
        let text = err.to_string();
        assert!(text.contains("timing.h") && text.contains("-1"), "{text}");
        // The document is unchanged after a refused assignment.
        assert_eq!(doc.scenario().h, 0.001);
    }

    #[test]
    fn malformed_assignment_is_refused() {
        let mut doc = canonical();
        assert!(matches!(
            doc.assign("kp"),
            Err(DocumentError::Assignment { .. })
        ));
        assert!(matches!(
            doc.assign("name.x=1"),
            Err(DocumentError::NotATable { .. })
        ));
    }

    #[test]
    fn written_document_loads_as_the_same_scenario() {
        let mut doc = canonical();
        doc.assign("loop.mode=lockstep").expect("valid mode");
        let path = std::env::temp_dir().join(format!("ctc-doc-test-{}.toml", std::process::id()));
        doc.write(&path).expect("temp dir is writable");
        let back = Scenario::load(&path).expect("written scenario loads");
        let _ = std::fs::remove_file(&path);
        let mut expected = doc.scenario().clone();
        expected.file = path;
        assert_eq!(back, expected);
    }
}
