//! Bad scenario files: one test (at least) per rule of `raw.rs`, `validate.rs`
//! and `table.rs`. Every document is a shipped scenario with one line
//! changed, and every test checks that the message names the file, the
//! field and (when there is one) the offending value.

use std::path::{Path, PathBuf};

use super::*;

const CANONICAL: &str = include_str!("../../../scenarios/canonical.toml");
const CRANE: &str = include_str!("../../../scenarios/crane.toml");

/// `text` with the line whose key is `key` (inside `[section]`, or before
/// any section when `section` is empty) replaced by `line` (removed when
/// `line` is empty). Panics when there is no such line, so that a test
/// can never silently check the unchanged document.
fn replace(text: &str, section: &str, key: &str, line: &str) -> String {
    let mut current = String::new();
    let mut found = false;
    let mut out = String::new();
    for l in text.lines() {
        let trimmed = l.trim();
        if trimmed.starts_with('[') {
            current = trimmed.trim_matches(|c| c == '[' || c == ']').to_string();
        }
        let this_key = trimmed.split('=').next().unwrap_or("").trim();
        if !found && current == section && this_key == key && trimmed.contains('=') {
            found = true;
            if !line.is_empty() {
                out.push_str(line);
                out.push('\n');
            }
            continue;
        }
        out.push_str(l);
        out.push('\n');
    }
    assert!(found, "test bug: no `{key}` in [{section}]");
    out
}

/// `text` with `line` added as the first line of `[section]` (or at the top).
fn insert(text: &str, section: &str, line: &str) -> String {
    if section.is_empty() {
        return format!("{line}\n{text}");
    }
    let header = format!("[{section}]");
    let mut found = false;
    let mut out = String::new();
    for l in text.lines() {
        out.push_str(l);
        out.push('\n');
        if !found && l.trim() == header {
            found = true;
            out.push_str(line);
            out.push('\n');
        }
    }
    assert!(found, "test bug: no [{section}]");
    out
}

/// `text` without the whole `[section]` table.
fn drop_section(text: &str, section: &str) -> String {
    let header = format!("[{section}]");
    let mut skipping = false;
    let mut found = false;
    let mut out = String::new();
    for l in text.lines() {
        let trimmed = l.trim();
        if trimmed.starts_with('[') {
            skipping = trimmed == header;
            found |= skipping;
        }
        if !skipping {
            out.push_str(l);
            out.push('\n');
        }
    }
    assert!(found, "test bug: no [{section}]");
    out
}

fn file(tag: &str) -> PathBuf {
    PathBuf::from(format!("bad/{tag}.toml"))
}

fn load(text: &str, tag: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml(text, file(tag))
}

/// The document must be refused with `Invalid` on `field`, and the message
/// must name the file, the field and the value.
fn assert_invalid(text: &str, tag: &str, field: &str, value: &str) -> String {
    let error = load(text, tag).expect_err("the document must be refused");
    let message = error.to_string();
    assert!(
        matches!(error, ScenarioError::Invalid { .. }),
        "{tag}: expected an invalid value, got {error:?}"
    );
    assert_eq!(error.field(), Some(field), "{message}");
    assert!(
        message.contains(&format!("bad/{tag}.toml")),
        "file not named: {message}"
    );
    assert!(
        message.contains(&format!("`{field}`")),
        "field not named: {message}"
    );
    assert!(
        message.contains(value),
        "value {value} not named: {message}"
    );
    message
}

/// The document must be refused with `Missing` on `field`, naming file and field.
fn assert_missing(text: &str, tag: &str, field: &str) -> String {
    let error = load(text, tag).expect_err("the document must be refused");
    let message = error.to_string();
    assert!(
        matches!(error, ScenarioError::Missing { .. }),
        "{tag}: expected a missing field, got {error:?}"
    );
    assert_eq!(error.field(), Some(field), "{message}");
    assert!(
        message.contains(&format!("bad/{tag}.toml")),
        "file not named: {message}"
    );
    assert!(
        message.contains(&format!("`{field}`")),
        "field not named: {message}"
    );
    message
}

/// The document must be refused by the TOML/serde layer; the message names
/// the file and contains every one of `needles` (field name, value).
fn assert_parse(text: &str, tag: &str, needles: &[&str]) -> String {
    let error = load(text, tag).expect_err("the document must be refused");
    let message = error.to_string();
    assert!(
        matches!(error, ScenarioError::Parse { .. }),
        "{tag}: expected a parse error, got {error:?}"
    );
    assert!(
        message.contains(&format!("bad/{tag}.toml")),
        "file not named: {message}"
    );
    for needle in needles {
        assert!(message.contains(needle), "`{needle}` not named: {message}");
    }
    message
}

// ---------------------------------------------------------------- baseline

#[test]
fn shipped_documents_load_unchanged() {
    let s = load(CANONICAL, "canonical").expect("canonical loads");
    assert_eq!(s.name, "canonical");
    assert_eq!(s.h, 0.001);
    assert_eq!(s.steps(), 15_000);
    assert_eq!(s.plant_substeps, 4);
    assert_eq!(s.task, Task::Chain(ChainTask::NonCollocated1));
    assert_eq!(s.controller.method, Method::BackwardEuler);
    assert_eq!(s.control_loop.mode, LoopMode::Realtime);
    assert_eq!(s.control_loop.safe_command, SafeCommand::Gravity);
    let c = load(CRANE, "crane").expect("crane loads");
    assert_eq!(c.task, Task::Crane(CraneTask::PayloadPosition));
    assert_eq!(c.coordinate_set(), CoordinateSet::Natural);
    // The helpers really change the document they are given.
    assert_ne!(replace(CANONICAL, "model", "m1", "m1 = 2.0"), CANONICAL);
}

#[test]
fn defaults_fill_optional_fields() {
    // Without `name` the file stem names the scenario; without [plant] and
    // [loop] the defaults apply.
    let text = replace(CANONICAL, "", "name", "");
    let text = drop_section(&drop_section(&text, "plant"), "loop");
    let s = Scenario::from_toml(&text, Path::new("dir/my-run.toml")).expect("loads");
    assert_eq!(s.name, "my-run");
    assert_eq!(s.plant_substeps, 4);
    assert_eq!(s.control_loop.mode, LoopMode::Lockstep);
    assert_eq!(s.control_loop.late_command, SafeCommand::HoldLast);
    assert_eq!(s.control_loop.actuator_limit, f64::INFINITY);
    assert_eq!(s.controller.newton.max_iterations, 20);
    assert_eq!(s.controller.newton.tolerance, 1e-9);
}

// ------------------------------------------------------ raw.rs: the syntax

#[test]
fn not_toml_at_all() {
    let text = replace(CANONICAL, "timing", "h", "h = = 0.001");
    assert_parse(&text, "syntax", &["h = = 0.001"]);
}

#[test]
fn unknown_top_level_field() {
    let text = insert(CANONICAL, "", "colour = \"blue\"");
    assert_parse(
        &text,
        "unknown-top",
        &["unknown field `colour`", "\"blue\""],
    );
}

#[test]
fn unknown_table() {
    let text = format!("{CANONICAL}\n[solver]\nkind = \"lu\"\n");
    assert_parse(&text, "unknown-table", &["unknown field `solver`"]);
}

#[test]
fn unknown_field_in_each_table() {
    for (section, line, field) in [
        ("model", "mass1 = 1.0", "mass1"),
        ("task", "weight = 2.0", "weight"),
        ("trajectory", "speed = 1.0", "speed"),
        ("controller", "ki = 1.0", "ki"),
        ("timing", "dt = 0.001", "dt"),
        ("initial", "sigma_dot = 0.0", "sigma_dot"),
        ("plant", "integrator = \"rk4\"", "integrator"),
        ("loop", "period = 0.001", "period"),
    ] {
        let text = insert(CANONICAL, section, line);
        let tag = format!("unknown-{section}");
        assert_parse(&text, &tag, &[&format!("unknown field `{field}`"), line]);
    }
}

#[test]
fn wrong_types() {
    for (section, key, line, value) in [
        ("timing", "h", "h = \"fast\"", "\"fast\""),
        ("model", "m1", "m1 = true", "true"),
        ("model", "kind", "kind = 3", "3"),
        ("controller", "kp", "kp = [4.0]", "[4.0]"),
        ("plant", "substeps", "substeps = 4.5", "4.5"),
        ("initial", "sigma", "sigma = \"0.05 m\"", "\"0.05 m\""),
    ] {
        let text = replace(CANONICAL, section, key, line);
        let tag = format!("type-{section}-{key}");
        let message = assert_parse(&text, &tag, &[line, value]);
        assert!(message.contains("invalid type"), "{message}");
    }
}

#[test]
fn a_table_given_as_a_value() {
    let text = replace(
        drop_section(CANONICAL, "task").as_str(),
        "",
        "name",
        "name = \"x\"\ntask = \"collocated\"",
    );
    assert_parse(
        &text,
        "task-value",
        &["task = \"collocated\"", "invalid type"],
    );
}

#[test]
fn a_vector_of_the_wrong_element_type() {
    let text = replace(CANONICAL, "initial", "sigma", "q = [0.0, \"a\", -0.5]");
    assert_parse(&text, "q-type", &["q = [0.0, \"a\", -0.5]", "invalid type"]);
}

// ------------------------------------------------------- validate.rs: name

#[test]
fn empty_name() {
    let text = replace(CANONICAL, "", "name", "name = \"  \"");
    assert_invalid(&text, "empty-name", "name", "\"\"");
}

// ------------------------------------------------------ validate.rs: model

#[test]
fn missing_tables() {
    for section in ["model", "task", "trajectory", "controller", "timing"] {
        let text = drop_section(CANONICAL, section);
        assert_missing(&text, &format!("no-{section}"), section);
    }
}

#[test]
fn model_kind_missing_or_unknown() {
    assert_missing(
        &replace(CANONICAL, "model", "kind", ""),
        "no-kind",
        "model.kind",
    );
    let message = assert_invalid(
        &replace(CANONICAL, "model", "kind", "kind = \"pendulum\""),
        "kind",
        "model.kind",
        "\"pendulum\"",
    );
    assert!(message.contains("chain, crane"), "{message}");
}

#[test]
fn chain_coordinates_missing_or_unknown() {
    assert_missing(
        &replace(CANONICAL, "model", "coordinates", ""),
        "no-coordinates",
        "model.coordinates",
    );
    let message = assert_invalid(
        &replace(
            CANONICAL,
            "model",
            "coordinates",
            "coordinates = \"natural\"",
        ),
        "chain-natural",
        "model.coordinates",
        "\"natural\"",
    );
    assert!(message.contains("absolute, relative"), "{message}");
}

#[test]
fn chain_masses_lengths_and_stiffness_must_be_positive() {
    for key in ["m1", "m2", "m3", "k", "l23"] {
        for value in ["-1.0", "0.0"] {
            let text = replace(CANONICAL, "model", key, &format!("{key} = {value}"));
            let tag = format!("chain-{key}{value}");
            let message = assert_invalid(
                &text,
                &tag,
                &format!("model.{key}"),
                value.trim_end_matches(".0"),
            );
            assert!(message.contains("must be positive"), "{message}");
        }
    }
}

#[test]
fn chain_damping_and_gravity_must_not_be_negative() {
    for key in ["d", "g"] {
        let text = replace(CANONICAL, "model", key, &format!("{key} = -0.5"));
        let message = assert_invalid(
            &text,
            &format!("chain-{key}"),
            &format!("model.{key}"),
            "-0.5",
        );
        assert!(message.contains("must not be negative"), "{message}");
        // Zero is physical (no damper, no gravity).
        let text = replace(CANONICAL, "model", key, &format!("{key} = 0.0"));
        load(&text, "zero").expect("zero damping / gravity is allowed");
    }
}

#[test]
fn chain_parameters_must_be_finite() {
    for (value, shown) in [("nan", "NaN"), ("inf", "inf"), ("-inf", "-inf")] {
        let text = replace(CANONICAL, "model", "k", &format!("k = {value}"));
        let message = assert_invalid(&text, &format!("chain-k-{value}"), "model.k", shown);
        assert!(message.contains("finite"), "{message}");
    }
}

#[test]
fn chain_refuses_crane_fields() {
    for (line, field, value) in [
        ("mc = 10.0", "model.mc", "10.0"),
        ("mp = 1.0", "model.mp", "1.0"),
        ("length = 1.0", "model.length", "1.0"),
    ] {
        let text = insert(CANONICAL, "model", line);
        let message = assert_invalid(&text, &format!("chain-{field}"), field, value);
        assert!(
            message.contains("not a field of the chain model"),
            "{message}"
        );
    }
}

#[test]
fn crane_refuses_chain_fields() {
    for (line, field) in [
        ("m1 = 1.0", "model.m1"),
        ("m2 = 1.0", "model.m2"),
        ("m3 = 1.0", "model.m3"),
        ("k = 100.0", "model.k"),
        ("d = 10.0", "model.d"),
        ("l23 = 0.5", "model.l23"),
    ] {
        let text = insert(CRANE, "model", line);
        let message = assert_invalid(
            &text,
            &format!("crane-{field}"),
            field,
            line.split(" = ").nth(1).unwrap_or(""),
        );
        assert!(
            message.contains("not a field of the crane model"),
            "{message}"
        );
    }
}

#[test]
fn crane_coordinates_must_be_natural() {
    let text = replace(CRANE, "model", "coordinates", "coordinates = \"absolute\"");
    let message = assert_invalid(&text, "crane-absolute", "model.coordinates", "\"absolute\"");
    assert!(message.contains("natural"), "{message}");
    // It may be left out.
    load(
        &replace(CRANE, "model", "coordinates", ""),
        "crane-implicit",
    )
    .expect("loads");
}

#[test]
fn crane_parameters_are_required_and_positive() {
    for key in ["mc", "mp", "length"] {
        let field = format!("model.{key}");
        assert_missing(
            &replace(CRANE, "model", key, ""),
            &format!("crane-no-{key}"),
            &field,
        );
        let text = replace(CRANE, "model", key, &format!("{key} = -2.0"));
        let message = assert_invalid(&text, &format!("crane-{key}"), &field, "-2");
        assert!(message.contains("must be positive"), "{message}");
    }
    let text = replace(CRANE, "model", "g", "g = -9.81");
    assert_invalid(&text, "crane-g", "model.g", "-9.81");
}

// ------------------------------------------------------- validate.rs: task

#[test]
fn task_kind_missing() {
    assert_missing(
        &replace(CANONICAL, "task", "kind", ""),
        "no-task-kind",
        "task.kind",
    );
}

#[test]
fn task_must_exist_for_the_model() {
    // A crane task on the chain, a chain task on the crane, and a typo.
    let message = assert_invalid(
        &replace(CANONICAL, "task", "kind", "kind = \"payload-position\""),
        "chain-payload",
        "task.kind",
        "\"payload-position\"",
    );
    assert!(
        message.contains("collocated, non-collocated-1, non-collocated-2, general"),
        "{message}"
    );
    let message = assert_invalid(
        &replace(CRANE, "task", "kind", "kind = \"collocated\""),
        "crane-collocated",
        "task.kind",
        "\"collocated\"",
    );
    assert!(
        message.contains("cart-position, payload-position"),
        "{message}"
    );
    assert_invalid(
        &replace(CANONICAL, "task", "kind", "kind = \"non-collocated-3\""),
        "typo",
        "task.kind",
        "\"non-collocated-3\"",
    );
}

// ------------------------------------------------- validate.rs: trajectory

#[test]
fn trajectory_kind_missing_or_unknown() {
    assert_missing(
        &replace(CANONICAL, "trajectory", "kind", ""),
        "no-trajectory-kind",
        "trajectory.kind",
    );
    let message = assert_invalid(
        &replace(CANONICAL, "trajectory", "kind", "kind = \"step\""),
        "step",
        "trajectory.kind",
        "\"step\"",
    );
    assert!(message.contains("quintic, sine, constant"), "{message}");
}

#[test]
fn trajectory_refuses_fields_of_other_kinds() {
    for (line, field) in [
        ("amplitude = 0.1", "trajectory.amplitude"),
        ("frequency = 0.5", "trajectory.frequency"),
        ("offset = 0.1", "trajectory.offset"),
        ("value = 0.1", "trajectory.value"),
    ] {
        let text = insert(CANONICAL, "trajectory", line);
        let message = assert_invalid(
            &text,
            &format!("quintic-{field}"),
            field,
            line.split(" = ").nth(1).unwrap_or(""),
        );
        assert!(
            message.contains("not a field of this trajectory kind"),
            "{message}"
        );
    }
    // And a sine with a quintic field.
    let sine = replace(
        CANONICAL,
        "trajectory",
        "kind",
        "kind = \"sine\"\namplitude = 0.1\nfrequency = 0.5",
    );
    let sine = replace(
        &replace(&sine, "trajectory", "to", ""),
        "trajectory",
        "duration",
        "",
    );
    assert_invalid(&sine, "sine-from", "trajectory.from", "0.0");
}

#[test]
fn quintic_fields() {
    for key in ["from", "to", "duration"] {
        assert_missing(
            &replace(CANONICAL, "trajectory", key, ""),
            &format!("quintic-no-{key}"),
            &format!("trajectory.{key}"),
        );
    }
    for value in ["0.0", "-2.0"] {
        let text = replace(
            CANONICAL,
            "trajectory",
            "duration",
            &format!("duration = {value}"),
        );
        assert_invalid(
            &text,
            &format!("duration{value}"),
            "trajectory.duration",
            value.trim_end_matches(".0"),
        );
    }
    let text = insert(CANONICAL, "trajectory", "start = -1.0");
    assert_invalid(&text, "start", "trajectory.start", "-1");
    let text = replace(CANONICAL, "trajectory", "to", "to = nan");
    assert_invalid(&text, "to-nan", "trajectory.to", "NaN");
}

#[test]
fn sine_fields() {
    let sine = replace(CANONICAL, "trajectory", "kind", "kind = \"sine\"");
    let sine = replace(&sine, "trajectory", "from", "");
    let sine = replace(&sine, "trajectory", "to", "amplitude = 0.1");
    let sine = replace(&sine, "trajectory", "duration", "frequency = 0.5");
    load(&sine, "sine").expect("the sine document itself is valid");
    assert_missing(
        &replace(&sine, "trajectory", "amplitude", ""),
        "sine-no-amplitude",
        "trajectory.amplitude",
    );
    assert_missing(
        &replace(&sine, "trajectory", "frequency", ""),
        "sine-no-frequency",
        "trajectory.frequency",
    );
    assert_invalid(
        &replace(&sine, "trajectory", "frequency", "frequency = -0.5"),
        "sine-frequency",
        "trajectory.frequency",
        "-0.5",
    );
    assert_invalid(
        &replace(&sine, "trajectory", "amplitude", "amplitude = inf"),
        "sine-amplitude",
        "trajectory.amplitude",
        "inf",
    );
}

#[test]
fn constant_fields() {
    let constant = replace(CANONICAL, "trajectory", "kind", "kind = \"constant\"");
    let constant = replace(&constant, "trajectory", "from", "");
    let constant = replace(&constant, "trajectory", "duration", "");
    let without_value = replace(&constant, "trajectory", "to", "");
    assert_missing(&without_value, "constant-no-value", "trajectory.value");
    assert_invalid(&constant, "constant-to", "trajectory.to", "0.2");
    let with_value = replace(&constant, "trajectory", "to", "value = 0.3");
    let s = load(&with_value, "constant").expect("valid");
    assert_eq!(
        s.trajectory,
        crate::trajectory::Trajectory::Constant { value: 0.3 }
    );
}

// ------------------------------------------------- validate.rs: controller

#[test]
fn controller_method_missing_or_unknown() {
    assert_missing(
        &replace(CANONICAL, "controller", "method", ""),
        "no-method",
        "controller.method",
    );
    let message = assert_invalid(
        &replace(CANONICAL, "controller", "method", "method = \"pid\""),
        "pid",
        "controller.method",
        "\"pid\"",
    );
    assert!(
        message.contains("backward-euler, two-step-mlm, one-step-mlm"),
        "{message}"
    );
}

#[test]
fn gains_required_and_not_negative() {
    for key in ["kp", "kd"] {
        let field = format!("controller.{key}");
        assert_missing(
            &replace(CANONICAL, "controller", key, ""),
            &format!("no-{key}"),
            &field,
        );
        let text = replace(CANONICAL, "controller", key, &format!("{key} = -4.0"));
        let message = assert_invalid(&text, &format!("gain-{key}"), &field, "-4");
        assert!(message.contains("must not be negative"), "{message}");
        let text = replace(CANONICAL, "controller", key, &format!("{key} = nan"));
        assert_invalid(&text, &format!("gain-{key}-nan"), &field, "NaN");
    }
}

#[test]
fn newton_settings() {
    for (line, field, value) in [
        (
            "newton_max_iterations = 0",
            "controller.newton_max_iterations",
            "0",
        ),
        (
            "newton_max_iterations = 1001",
            "controller.newton_max_iterations",
            "1001",
        ),
        (
            "newton_max_iterations = -3",
            "controller.newton_max_iterations",
            "-3",
        ),
        ("newton_tolerance = 0.0", "controller.newton_tolerance", "0"),
        (
            "newton_tolerance = -1e-9",
            "controller.newton_tolerance",
            "-0.000000001",
        ),
        (
            "svd_fallback_condition = -1.0",
            "controller.svd_fallback_condition",
            "-1",
        ),
        (
            "svd_fallback_condition = nan",
            "controller.svd_fallback_condition",
            "NaN",
        ),
    ] {
        let text = insert(CANONICAL, "controller", line);
        assert_invalid(&text, &format!("newton-{line}"), field, value);
    }
    let text = insert(CANONICAL, "controller", "newton_max_iterations = 1000");
    let s = load(&text, "newton-ok").expect("1000 iterations is allowed");
    assert_eq!(s.controller.newton.max_iterations, 1000);
}

#[test]
fn rank_tolerance_and_singular_condition() {
    for (line, field, value) in [
        ("rank_tolerance = 0.0", "controller.rank_tolerance", "0"),
        ("rank_tolerance = 1.0", "controller.rank_tolerance", "1"),
        ("rank_tolerance = 2.5", "controller.rank_tolerance", "2.5"),
        (
            "singular_condition = 0.0",
            "controller.singular_condition",
            "0",
        ),
        (
            "singular_condition = -1e12",
            "controller.singular_condition",
            "-1000000000000",
        ),
    ] {
        let text = insert(CANONICAL, "controller", line);
        assert_invalid(&text, &format!("solver-{line}"), field, value);
    }
}

// ----------------------------------------------------- validate.rs: timing

#[test]
fn period_must_be_positive() {
    assert_missing(&replace(CANONICAL, "timing", "h", ""), "no-h", "timing.h");
    for (value, shown) in [
        ("0.0", "0"),
        ("-0.001", "-0.001"),
        ("nan", "NaN"),
        ("inf", "inf"),
    ] {
        let text = replace(CANONICAL, "timing", "h", &format!("h = {value}"));
        assert_invalid(&text, &format!("h{value}"), "timing.h", shown);
    }
}

#[test]
fn horizon_must_be_positive_and_at_least_one_period() {
    assert_missing(
        &replace(CANONICAL, "timing", "horizon", ""),
        "no-horizon",
        "timing.horizon",
    );
    let text = replace(CANONICAL, "timing", "horizon", "horizon = -15.0");
    assert_invalid(&text, "horizon-negative", "timing.horizon", "-15");
    let text = replace(CANONICAL, "timing", "horizon", "horizon = 0.0005");
    let message = assert_invalid(&text, "horizon-short", "timing.horizon", "0.0005");
    assert!(message.contains("shorter than one period"), "{message}");
}

// ------------------------------------------------------ validate.rs: plant

#[test]
fn plant_substeps_range() {
    for value in ["0", "-4", "10001"] {
        let text = replace(
            CANONICAL,
            "plant",
            "substeps",
            &format!("substeps = {value}"),
        );
        let message = assert_invalid(&text, &format!("substeps{value}"), "plant.substeps", value);
        assert!(message.contains("between 1 and 10000"), "{message}");
    }
}

// ------------------------------------------------------- validate.rs: loop

#[test]
fn loop_choices() {
    for (key, line, value, options) in [
        ("mode", "mode = \"fast\"", "\"fast\"", "lockstep, realtime"),
        (
            "late_command",
            "late_command = \"brake\"",
            "\"brake\"",
            "hold-last, zero, gravity",
        ),
        (
            "safe_command",
            "safe_command = \"last\"",
            "\"last\"",
            "hold-last, zero, gravity",
        ),
    ] {
        let text = replace(CANONICAL, "loop", key, line);
        let message = assert_invalid(&text, &format!("loop-{key}"), &format!("loop.{key}"), value);
        assert!(message.contains(options), "{message}");
    }
}

#[test]
fn actuator_limit_must_be_positive() {
    for (value, shown) in [("0.0", "0"), ("-100.0", "-100"), ("nan", "NaN")] {
        let text = insert(CANONICAL, "loop", &format!("actuator_limit = {value}"));
        assert_invalid(
            &text,
            &format!("limit{value}"),
            "loop.actuator_limit",
            shown,
        );
    }
    let text = insert(CANONICAL, "loop", "actuator_limit = 500.0");
    assert_eq!(
        load(&text, "limit")
            .expect("valid")
            .control_loop
            .actuator_limit,
        500.0
    );
}

// ---------------------------------------------------- validate.rs: initial

#[test]
fn initial_sigma_must_be_finite() {
    let text = replace(CANONICAL, "initial", "sigma", "sigma = inf");
    assert_invalid(&text, "sigma-inf", "initial.sigma", "inf");
}

#[test]
fn initial_state_dimension_mismatch() {
    // The chain has n = 3 descriptor coordinates.
    for (key, line, value) in [
        ("q", "q = [0.0, -0.5]", "[0.0, -0.5]"),
        ("q", "q = [0.0, 0.0, -0.5, 1.0]", "[0.0, 0.0, -0.5, 1.0]"),
        ("qd", "qd = [0.0]", "[0.0]"),
        ("qd", "qd = []", "[]"),
    ] {
        let text = insert(&replace(CANONICAL, "initial", "sigma", ""), "initial", line);
        let message = assert_invalid(
            &text,
            &format!("dim-{key}-{value}"),
            &format!("initial.{key}"),
            value,
        );
        assert!(
            message.contains("the model has n = 3 coordinates"),
            "{message}"
        );
    }
}

#[test]
fn initial_state_entries_must_be_finite() {
    let text = replace(CANONICAL, "initial", "sigma", "q = [0.1, nan, -0.5]");
    assert_invalid(&text, "q-nan", "initial.q", "NaN");
}

#[test]
fn initial_sigma_and_q_are_exclusive() {
    // Relative coordinates: q3 = z3 - z2 = -l23 satisfies the rod constraint.
    let text = insert(CANONICAL, "initial", "q = [0.1, -0.2, -0.5]");
    let message = assert_invalid(&text, "both", "initial.sigma", "0.05");
    assert!(message.contains("not both"), "{message}");
    let text = replace(CANONICAL, "initial", "sigma", "q = [0.1, -0.2, -0.5]");
    let s = load(&text, "q-only").expect("a consistent q alone is valid");
    assert_eq!(s.initial_state().0, vec![0.1, -0.2, -0.5]);
}

#[test]
fn initial_q_must_satisfy_the_geometric_constraint() {
    // Relative coordinates: the rod needs q3 = -l23 = -0.5.
    let text = replace(CANONICAL, "initial", "sigma", "q = [0.1, -0.2, -0.4]");
    let message = assert_invalid(&text, "q-rod", "initial.q", "[0.1, -0.2, -0.4]");
    assert!(
        message.contains("violates the geometric constraint by 1.000e-1"),
        "{message}"
    );
    // Crane: a 1 m cable, payload 0.8 m below the cart is 0.2 m short.
    let text = replace(CRANE, "initial", "sigma", "q = [0.0, 0.0, -0.8]");
    let message = assert_invalid(&text, "q-cable", "initial.q", "[0.0, 0.0, -0.8]");
    assert!(message.contains("geometric constraint"), "{message}");
}

#[test]
fn initial_qd_must_satisfy_the_velocity_constraint() {
    // Relative coordinates: the rod length q3 cannot change, q3' = 0.
    let text = insert(CANONICAL, "initial", "qd = [0.0, 0.0, 0.3]");
    let message = assert_invalid(&text, "qd-rod", "initial.qd", "[0.0, 0.0, 0.3]");
    assert!(
        message.contains("violates the velocity constraint by 3.000e-1"),
        "{message}"
    );
    let text = insert(CANONICAL, "initial", "qd = [0.3, -0.1, 0.0]");
    load(&text, "qd-ok").expect("a consistent velocity is valid");
    // Crane at rest hangs straight down: the payload cannot move vertically.
    let text = insert(CRANE, "initial", "qd = [0.0, 0.0, 0.2]");
    assert_invalid(&text, "qd-cable", "initial.qd", "[0.0, 0.0, 0.2]");
}

// ---------------------------------------------------- table.rs: the tables

/// A table file beside a copy of the canonical scenario in a fresh folder.
struct TableDir(PathBuf);

impl TableDir {
    fn new(tag: &str, table: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("ctc-table-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        std::fs::write(dir.join("canonical.toml"), CANONICAL).expect("write base");
        std::fs::write(dir.join("tables.toml"), table).expect("write table");
        TableDir(dir)
    }
    fn load(&self) -> Result<TableSpec, ScenarioError> {
        TableSpec::load(self.0.join("tables.toml"))
    }
}

impl Drop for TableDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const TABLES: &str = include_str!("../../../scenarios/paper_tables.toml");

#[test]
fn table_file_lists_24_cells_with_the_paper_letters() {
    let dir = TableDir::new("ok", TABLES);
    let spec = dir.load().expect("shipped table loads");
    assert_eq!(spec.cells.len(), 24);
    let letters: String = spec.cells.iter().map(|c| c.expected.to_string()).collect();
    assert_eq!(letters, "AAAABCABCAAAAAAAACAACAAA");
}

#[test]
fn table_rows_must_be_complete() {
    let text = replace(TABLES, "expected.absolute", "general", "");
    let dir = TableDir::new("no-row", &text);
    let error = dir.load().expect_err("refused");
    assert_eq!(error.field(), Some("expected.absolute.general"), "{error}");
    assert!(error.to_string().contains("tables.toml"), "{error}");

    let text = drop_section(TABLES, "expected.relative");
    let dir = TableDir::new("no-set", &text);
    let error = dir.load().expect_err("refused");
    assert_eq!(error.field(), Some("expected.relative"), "{error}");
}

#[test]
fn table_letters_must_be_three_of_a_b_c() {
    for (value, tag) in [
        ("\"AB\"", "short"),
        ("\"ABD\"", "letter"),
        ("\"ABCA\"", "long"),
        ("\"AbC\"", "case"),
    ] {
        let text = replace(
            TABLES,
            "expected.relative",
            "collocated",
            &format!("collocated = {value}"),
        );
        let dir = TableDir::new(tag, &text);
        let error = dir.load().expect_err("refused");
        let message = error.to_string();
        assert_eq!(
            error.field(),
            Some("expected.relative.collocated"),
            "{message}"
        );
        assert!(message.contains(value), "{message}");
        assert!(message.contains("tables.toml"), "{message}");
    }
}

#[test]
fn table_refuses_unknown_fields_and_a_broken_base() {
    let dir = TableDir::new("unknown", &format!("horizon = 3.0\n{TABLES}"));
    let message = dir.load().expect_err("refused").to_string();
    assert!(message.contains("unknown field `horizon`"), "{message}");
    let text = replace(TABLES, "", "base", "base = \"missing.toml\"");
    let dir = TableDir::new("base", &text);
    let message = dir.load().expect_err("refused").to_string();
    assert!(
        message.contains("missing.toml") && message.contains("cannot read"),
        "{message}"
    );
}

#[test]
fn horizon_may_not_exceed_the_step_limit() {
    // 1e8 periods of 1 ms: the records would need about 10 GB.
    let text = replace(CANONICAL, "timing", "horizon", "horizon = 100000.0");
    let message = assert_invalid(&text, "horizon-long", "timing.horizon", "100000");
    assert!(message.contains("10000000 periods"), "{message}");
    let text = replace(CANONICAL, "timing", "h", "h = 1e-12");
    assert_invalid(&text, "h-tiny", "timing.horizon", "15");
}

#[test]
fn table_refuses_unknown_tasks_and_coordinate_sets() {
    let text = replace(
        TABLES,
        "expected.absolute",
        "collocated",
        "collocated = \"AAA\"\ncolocated = \"AAA\"",
    );
    let dir = TableDir::new("typo", &text);
    let error = dir.load().expect_err("refused");
    assert_eq!(
        error.field(),
        Some("expected.absolute.colocated"),
        "{error}"
    );
    let dir = TableDir::new(
        "natural",
        &format!("{TABLES}\n[expected.natural]\ncollocated = \"AAA\"\n"),
    );
    let error = dir.load().expect_err("refused");
    assert_eq!(error.field(), Some("expected.natural"), "{error}");
}

#[test]
fn values_that_overflow_together_are_refused() {
    // Each field is finite and positive; the rest configuration overflows.
    let text = replace(CANONICAL, "model", "g", "g = 1.7976931348623157e308");
    let error = load(&text, "g-max").expect_err("refused");
    assert_eq!(error.field(), Some("model"), "{error}");
    assert!(error.to_string().contains("non-finite"), "{error}");
    // A quintic this short has a non-finite acceleration at its start.
    let text = replace(CRANE, "trajectory", "duration", "duration = 1e-300");
    let error = load(&text, "short-quintic").expect_err("refused");
    assert_eq!(error.field(), Some("trajectory"), "{error}");
}

#[test]
fn nan_constraint_residuals_are_refused() {
    let text = replace(
        &replace(CRANE, "model", "length", "length = 1e300"),
        "initial",
        "sigma",
        "q = [0.0, 1e300, 1e300]",
    );
    let error = load(&text, "nan-residual").expect_err("refused");
    assert_eq!(error.field(), Some("initial.q"), "{error}");
}

#[test]
fn type_errors_name_the_dotted_field() {
    let text = replace(CANONICAL, "timing", "h", "h = \"fast\"");
    let message = assert_parse(&text, "h-string", &["\"fast\""]);
    assert!(message.contains("field `timing.h`"), "{message}");
    let text = insert(CANONICAL, "model", "foo = 3");
    let message = assert_parse(&text, "model-foo", &["foo"]);
    assert!(message.contains("field `model.foo`"), "{message}");
}

#[test]
fn smooth_trajectories_need_an_order_in_range_and_others_refuse_it() {
    let smooth = |order: &str| {
        let text = replace(CANONICAL, "trajectory", "kind", "kind = \"smooth\"");
        if order.is_empty() {
            text
        } else {
            insert(&text, "trajectory", order)
        }
    };
    let s = load(&smooth("order = 4"), "smooth").expect("a smooth trajectory of order 4");
    assert!(matches!(s.trajectory, Trajectory::Smooth { order: 4, .. }));
    assert_missing(&smooth(""), "smooth-no-order", "trajectory.order");
    for (line, value) in [("order = 0", "0"), ("order = 11", "11")] {
        let message = assert_invalid(&smooth(line), "smooth-order", "trajectory.order", value);
        assert!(message.contains("between 1 and 10"), "{message}");
    }
    let message = assert_invalid(
        &insert(CANONICAL, "trajectory", "order = 3"),
        "quintic-order",
        "trajectory.order",
        "3",
    );
    assert!(
        message.contains("not a field of this trajectory kind"),
        "{message}"
    );
}

#[test]
fn parameters_that_overflow_the_equations_or_the_plant_manifold_are_refused() {
    // A 1e300 m cable: L^2 overflows in the constraint itself.
    let text = replace(CRANE, "model", "length", "length = 1e300");
    let error = load(&text, "huge-cable").expect_err("refused");
    assert_eq!(error.field(), Some("model"), "{error}");
    assert!(
        error.to_string().contains("non-finite constraints"),
        "{error}"
    );
    let text = format!("{CRANE}\n[plant.model]\nlength = 1e300\n");
    let error = load(&text, "huge-plant-cable").expect_err("refused");
    assert_eq!(error.field(), Some("plant.model"), "{error}");
    // A plant rod no projection can reach from the model's initial state.
    let text = format!("{CANONICAL}\n[plant.model]\nl23 = 1.7976931348623157e308\n");
    let error = load(&text, "unreachable-plant-rod").expect_err("refused");
    assert_eq!(error.field(), Some("plant.model"), "{error}");
    assert!(error.to_string().contains("beyond 1e6"), "{error}");
    // A plausible override is accepted.
    let text = format!("{CANONICAL}\n[plant.model]\nl23 = 0.6\n");
    let s = load(&text, "longer-plant-rod").expect("accepted");
    assert!(s.has_plant_overrides());
}
