//! Issue 10, hostile model files: mutated copies of every shipped model
//! file go through the model-file loader. It never panics; every rejection
//! names the file and a field (or, for TOML and schema errors, toml's
//! line); whatever it accepts has finite equations at its reference
//! configuration. Reproducible: splitmix64 with a fixed seed
//! (`HOSTILE_SEED`, `HOSTILE_CASES` run another sample).

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

use ctc_shared::model::file::FileModel;
use ctc_shared::scenario::ScenarioError;
use ctc_shared::{Equations, ModelData};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Values that a number, a name or a list in a model file may be replaced with.
const HOSTILE: &[&str] = &[
    "-1.0",
    "0.0",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-320",
    "\"\"",
    "\"x\"",
    "[]",
    "[0.0]",
    "[1.0, 2.0, 3.0]",
    "[\"nowhere\", \"m1\"]",
    "[\"m1\", \"m1\"]",
    "{}",
    "true",
    "\"cart.y\"",
    "\"m1.x\"",
    "\"nowhere.y\"",
    "[[1.0]]",
    "1",
    "[nan, 0.0]",
    "[\"x\", \"x\"]",
    "[\"z\"]",
    "{ \"m1.y\" = 0.0 }",
    "{ \"bad\" = 1.0 }",
    "1e10",
    "-0.0",
    "3.0",
];

fn shipped() -> Vec<(PathBuf, String)> {
    let folder = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&folder)
        .expect("models/")
        .map(|e| e.expect("entry").path())
        // The model files (models/urdf/ holds URDFs, tested elsewhere).
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).expect("readable");
            (p, text)
        })
        .collect()
}

/// One mutation of one line: a value replaced, a line dropped, duplicated,
/// a key renamed, or a table header repeated.
fn mutate(text: &str, rng: &mut Rng) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for _ in 0..1 + rng.below(3) {
        let i = rng.below(lines.len());
        let line = lines[i].clone();
        match rng.below(6) {
            0..=2 => {
                if let Some((key, _)) = line.split_once(" = ") {
                    lines[i] = format!("{key} = {}", HOSTILE[rng.below(HOSTILE.len())]);
                }
            }
            3 => {
                lines.remove(i);
            }
            4 => lines.insert(i, line),
            _ => {
                if let Some((key, value)) = line.split_once(" = ") {
                    lines[i] = format!("{key}x = {value}");
                }
            }
        }
        if lines.is_empty() {
            break;
        }
    }
    lines.join("\n")
}

#[test]
fn hostile_model_files_are_refused_with_file_and_field_never_a_panic() {
    let seed = std::env::var("HOSTILE_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x5eed_0010);
    let cases: usize = std::env::var("HOSTILE_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3000);
    let files = shipped();
    let mut rng = Rng(seed);
    let (mut accepted, mut refused) = (0, 0);
    for case in 0..cases {
        let (path, text) = &files[rng.below(files.len())];
        let doc = mutate(text, &mut rng);
        let name = path.display().to_string();
        let result = catch_unwind(AssertUnwindSafe(|| FileModel::from_toml(&doc, path)));
        let Ok(result) = result else {
            panic!("seed {seed:#x} case {case}: the loader panicked on {name}:\n{doc}");
        };
        match result {
            Ok(model) => {
                accepted += 1;
                let eq = &model.equations;
                let mut data = ModelData::new(eq.as_ref());
                data.dynamics(eq.as_ref(), &model.reference, &vec![0.0; eq.sizes().n]);
                assert!(
                    data.mass
                        .iter()
                        .chain(data.coupling.iter())
                        .chain(data.input.iter())
                        .all(|v| v.is_finite()),
                    "case {case}: accepted with non-finite equations:\n{doc}"
                );
                assert!(!model.tasks.is_empty());
            }
            Err(e) => {
                refused += 1;
                let message = e.to_string();
                assert!(
                    message.starts_with(&name),
                    "case {case}: {message} does not name {name}"
                );
                let located = match &e {
                    ScenarioError::Invalid { .. } | ScenarioError::Missing { .. } => {
                        e.field().is_some_and(|f| !f.is_empty())
                    }
                    ScenarioError::Parse { message, .. } => {
                        message.contains("line") || message.contains("field `")
                    }
                    ScenarioError::Read { .. } => false,
                    ScenarioError::Urdf { field, .. } => !field.is_empty(),
                };
                assert!(
                    located,
                    "case {case}: {message} names no field or line:\n{doc}"
                );
            }
        }
    }
    println!(
        "{cases} mutated model files: {accepted} accepted, {refused} refused with file and field"
    );
    assert!(
        refused > cases / 3 && accepted > 0,
        "{accepted} accepted, {refused} refused"
    );
}

#[test]
fn scenario_naming_a_missing_or_broken_model_file_names_it() {
    let dir = std::env::temp_dir().join(ctc_tests::unique("hostile-model"));
    std::fs::create_dir_all(dir.join("models")).expect("temp dir");
    let scenario = |model: &str| {
        format!(
            "[model]\nfile = \"{model}\"\n[task]\nkind = \"cart-position\"\n[trajectory]\nkind = \"constant\"\nvalue = 0.0\n\
             [controller]\nmethod = \"backward-euler\"\nkp = 4.0\nkd = 4.0\n[timing]\nh = 0.001\nhorizon = 1.0\n"
        )
    };
    let path = dir.join("s.toml");
    let e = ctc_shared::scenario::Scenario::from_toml(&scenario("models/none.toml"), &path)
        .expect_err("no such file");
    assert_eq!(e.field(), Some("model.file"), "{e}");
    std::fs::write(
        dir.join("models/bad.toml"),
        "name = \"bad\"\n[[points]]\nname = \"a\"\nat = [0.0]\n",
    )
    .expect("write");
    let e = ctc_shared::scenario::Scenario::from_toml(&scenario("models/bad.toml"), &path)
        .expect_err("bad file");
    assert!(e.to_string().contains("bad.toml"), "{e}");
    assert_eq!(e.field(), Some("points[0].at"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
