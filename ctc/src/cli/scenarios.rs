//! `ctc scenarios`: the shipped scenarios, one line each.

use std::process::ExitCode;

use super::fail;

pub fn run() -> ExitCode {
    let names = crate::shipped::scenario_names();
    let width = names.iter().map(|n| n.len()).max().unwrap_or(0);
    for name in names {
        match crate::shipped::document(Some(std::path::Path::new(name))) {
            Ok(d) => {
                let s = d.scenario();
                let n = s.sizes().n;
                let model = match s.model.source() {
                    Some((key, path)) => format!("{key} {}", path.display()),
                    None => s.model_kind().to_string(),
                };
                println!(
                    "{name:<width$} {model} ({} coordinates, n = {n}), task {}, {}, {} at h = {} s for {} s",
                    s.coordinate_set().key(),
                    s.task_key(),
                    s.controller.method.key(),
                    s.control_loop.mode.key(),
                    s.h,
                    s.horizon
                );
            }
            Err(e) => return fail(e, 1),
        }
    }
    println!(
        "(and the tables file {}, for `ctc table`; the model files {}, for `ctc plot --model NAME`; \
         `ctc run NAME` runs a scenario by name, a machine also by its last part, a path still works)",
        crate::shipped::TABLES,
        crate::shipped::model_names().join(", ")
    );
    ExitCode::SUCCESS
}
