//! From the raw TOML to a checked `Scenario`: every rule names its field.

/// Most control periods one run may have: the records of every period are
/// reserved before the loop starts (about 100 bytes each).
pub const MAX_STEPS: usize = 10_000_000;

use std::path::{Path, PathBuf};

use super::raw::*;
use super::*;
use crate::capacity::MAX_N;
use crate::trajectory::MAX_SMOOTH_ORDER;

/// Builds errors that name the file.
/// Builds the errors of one input file, each naming the file, the field and the value.
pub(crate) struct Check {
    pub(crate) file: PathBuf,
}

type Result<T> = std::result::Result<T, ScenarioError>;

impl Check {
    pub(crate) fn invalid(
        &self,
        field: &str,
        value: impl std::fmt::Display,
        reason: &str,
    ) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.clone(),
            field: field.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        }
    }

    pub(crate) fn missing(&self, field: &str, reason: &str) -> ScenarioError {
        ScenarioError::Missing {
            file: self.file.clone(),
            field: field.to_string(),
            reason: reason.to_string(),
        }
    }

    pub(crate) fn required<T>(&self, value: Option<T>, field: &str, what: &str) -> Result<T> {
        value.ok_or_else(|| self.missing(field, what))
    }

    pub(super) fn finite(&self, value: f64, field: &str) -> Result<f64> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.invalid(field, value, "must be a finite number"))
        }
    }

    pub(super) fn positive(&self, value: f64, field: &str) -> Result<f64> {
        if self.finite(value, field)? > 0.0 {
            Ok(value)
        } else {
            Err(self.invalid(field, value, "must be positive"))
        }
    }

    pub(super) fn non_negative(&self, value: f64, field: &str) -> Result<f64> {
        if self.finite(value, field)? >= 0.0 {
            Ok(value)
        } else {
            Err(self.invalid(field, value, "must not be negative"))
        }
    }

    pub(super) fn required_positive(
        &self,
        value: Option<f64>,
        field: &str,
        what: &str,
    ) -> Result<f64> {
        self.positive(self.required(value, field, what)?, field)
    }

    /// A field that the selected kind does not use is an error, not silently ignored.
    pub(super) fn unused<T: std::fmt::Debug>(
        &self,
        value: &Option<T>,
        field: &str,
        kind: &str,
    ) -> Result<()> {
        match value {
            Some(v) => {
                Err(self.invalid(field, format!("{v:?}"), &format!("not a field of {kind}")))
            }
            None => Ok(()),
        }
    }

    pub(super) fn choice<T: Copy>(
        &self,
        value: &str,
        field: &str,
        options: &[(&str, T)],
    ) -> Result<T> {
        options
            .iter()
            .find(|(name, _)| *name == value)
            .map(|(_, v)| *v)
            .ok_or_else(|| {
                let names: Vec<&str> = options.iter().map(|(n, _)| *n).collect();
                self.invalid(
                    field,
                    format!("\"{value}\""),
                    &format!("expected one of {}", names.join(", ")),
                )
            })
    }

    pub(super) fn vector(&self, values: &[f64], field: &str, n: usize) -> Result<Vec<f64>> {
        if values.len() != n {
            return Err(self.invalid(
                field,
                format!("{values:?}"),
                &format!(
                    "has {} entries, the model has n = {n} coordinates",
                    values.len()
                ),
            ));
        }
        for v in values {
            self.finite(*v, field)?;
        }
        Ok(values.to_vec())
    }
}

/// The raw document; a type error names the dotted field it is in
/// (toml's own message gives the line and the value).
fn parse(text: &str) -> std::result::Result<RawScenario, String> {
    let deserializer = toml::Deserializer::parse(text).map_err(|e| e.to_string())?;
    serde_path_to_error::deserialize(deserializer).map_err(|e| {
        let path = e.path().to_string();
        if path.is_empty() || path == "." {
            e.into_inner().to_string()
        } else {
            format!("field `{path}`: {}", e.into_inner())
        }
    })
}

pub(super) fn scenario(text: &str, file: &Path, files: &dyn FileSource) -> Result<Scenario> {
    let check = Check {
        file: file.to_path_buf(),
    };
    let raw: RawScenario = parse(text).map_err(|message| ScenarioError::Parse {
        file: file.to_path_buf(),
        message,
    })?;

    let name = match raw.name {
        Some(name) if name.trim().is_empty() => {
            return Err(check.invalid("name", "\"\"", "must not be empty"))
        }
        Some(name) => name,
        None => file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scenario".to_string()),
    };
    let raw_model = check.required(raw.model, "model", "the [model] table")?;
    let model = model(&check, &raw_model, "model", files)?;
    let plant_model = match raw.plant.as_ref().and_then(|p| p.model.as_ref()) {
        None => model.clone(),
        Some(overrides) => plant_model(&check, &raw_model, overrides, files)?,
    };
    let task = task(
        &check,
        &check.required(raw.task, "task", "the [task] table")?,
        &model,
    )?;
    let trajectory = trajectory(
        &check,
        &check.required(raw.trajectory, "trajectory", "the [trajectory] table")?,
    )?;
    let controller = controller(
        &check,
        &check.required(raw.controller, "controller", "the [controller] table")?,
    )?;
    let timing = check.required(raw.timing, "timing", "the [timing] table")?;
    let h = check.required_positive(timing.h, "timing.h", "the control period in seconds")?;
    let horizon = check.required_positive(
        timing.horizon,
        "timing.horizon",
        "the run length in seconds",
    )?;
    if horizon < h {
        return Err(check.invalid(
            "timing.horizon",
            horizon,
            "shorter than one period timing.h",
        ));
    }
    if horizon / h > MAX_STEPS as f64 {
        return Err(check.invalid(
            "timing.horizon",
            horizon,
            &format!(
                "more than {MAX_STEPS} periods of timing.h = {h} (records are reserved up front)"
            ),
        ));
    }
    let plant_substeps = match raw.plant.as_ref().and_then(|p| p.substeps) {
        None => 4,
        Some(s) if (1..=10_000).contains(&s) => s as u32,
        Some(s) => return Err(check.invalid("plant.substeps", s, "must be between 1 and 10000")),
    };
    let control_loop = control_loop(&check, &raw.control_loop.unwrap_or_default())?;

    let mut scenario = Scenario {
        file: file.to_path_buf(),
        name,
        model,
        plant_model,
        task,
        trajectory,
        controller,
        h,
        horizon,
        initial: InitialSpec {
            sigma: 0.0,
            q: None,
            qd: None,
        },
        plant_substeps,
        control_loop,
    };
    scenario.initial = initial(&check, &raw.initial.unwrap_or_default(), &scenario)?;
    derived_values_are_finite(&check, &scenario)?;
    Ok(scenario)
}

/// Each field can be finite and in range while what they give together
/// overflows (g = 1e308, a duration of 1e-300 s): check what the loop uses.
fn derived_values_are_finite(check: &Check, s: &Scenario) -> Result<()> {
    let (q0, qd0) = s.initial_state();
    if !q0.iter().chain(qd0.iter()).all(|x| x.is_finite()) {
        return Err(check.invalid(
            "model",
            format!("initial q = {q0:?}, q' = {qd0:?}"),
            "these parameters give a non-finite initial state",
        ));
    }
    equations_are_finite(check, "model", &s.model(), &q0, &qd0)?;
    if s.has_plant_overrides() {
        equations_are_finite(check, "plant.model", &s.plant_equations(), &q0, &qd0)?;
        plant_manifold_is_reachable(check, s, &q0)?;
    }
    let gravity = s.gravity_compensation();
    if !gravity.iter().all(|x| x.is_finite()) {
        return Err(check.invalid(
            "model",
            format!("{gravity:?}"),
            "these parameters give a non-finite gravity-compensating force",
        ));
    }
    const SAMPLES: usize = 1000;
    let mut times: Vec<f64> = (0..=SAMPLES)
        .map(|k| s.horizon * k as f64 / SAMPLES as f64)
        .collect();
    if let Trajectory::Quintic {
        start, duration, ..
    }
    | Trajectory::Smooth {
        start, duration, ..
    } = s.trajectory
    {
        times.extend([start, start + 0.5 * duration, start + duration]);
    }
    for t in times {
        let t = t.min(s.horizon);
        let values = [
            s.trajectory.position(t),
            s.trajectory.velocity(t),
            s.trajectory.acceleration(t),
        ];
        if !values.iter().all(|v| v.is_finite()) {
            return Err(check.invalid(
                "trajectory",
                format!("{values:?} at t = {t} s"),
                "the desired position, velocity or acceleration is not finite",
            ));
        }
    }
    Ok(())
}

/// Every term of the equations at the initial state is finite (a cable of
/// 1e300 m overflows in its own constraint).
fn equations_are_finite(
    check: &Check,
    field: &str,
    model: &AnyModel,
    q: &[f64],
    qd: &[f64],
) -> Result<()> {
    let mut data = ModelData::new(model);
    data.dynamics(model, q, qd);
    let terms = [
        ("mass matrix", data.mass.as_slice()),
        ("coupling forces", data.coupling.as_slice()),
        ("applied forces", data.applied.as_slice()),
        ("input matrix", data.input.as_slice()),
        ("constraints", data.constraint.as_slice()),
        ("constraint Jacobian", data.constraint_jacobian.as_slice()),
    ];
    for (what, values) in terms {
        if !values.iter().all(|v| v.is_finite()) {
            return Err(check.invalid(
                field,
                format!("{values:?} at the initial state"),
                &format!("these parameters give a non-finite {what}"),
            ));
        }
    }
    Ok(())
}

/// The simulated plant starts at the initial state projected onto its own
/// constraints: that projection (Gauss-Newton, as the plant does it) must
/// land on them, with a finite state.
fn plant_manifold_is_reachable(check: &Check, s: &Scenario, q0: &[f64]) -> Result<()> {
    let model = s.plant_equations();
    let mut data = ModelData::new(&model);
    let mut q = nalgebra::DVector::from_column_slice(q0);
    let scale = q0.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
    for _ in 0..32 {
        data.constraint(&model, q.as_slice());
        if crate::dense::amax(data.constraint.as_slice()) <= 1e-12 * scale {
            if q.amax() > crate::classify::STATE_BOUND {
                return Err(check.invalid(
                    "plant.model",
                    format!("{:?}", s.plant_model.parameters()),
                    &format!(
                        "the plant's constraints put the initial state beyond {:e} (outside any sensible range)",
                        crate::classify::STATE_BOUND
                    ),
                ));
            }
            return Ok(());
        }
        data.constraint_jacobian(&model, q.as_slice());
        let g = &data.constraint_jacobian;
        let Some(step) = (g * g.transpose())
            .lu()
            .solve(&data.constraint)
            .map(|y| g.transpose() * y)
        else {
            break;
        };
        q -= step;
        if !q.iter().all(|v| v.is_finite()) {
            break;
        }
    }
    Err(check.invalid(
        "plant.model",
        format!("{:?}", s.plant_model.parameters()),
        "the plant's constraints cannot be met near the initial state",
    ))
}

/// The [model] table (or, with `prefix` = "plant.model", the plant's).
fn model(check: &Check, m: &RawModel, prefix: &str, files: &dyn FileSource) -> Result<ModelSpec> {
    let field = |name: &str| format!("{prefix}.{name}");
    if m.urdf.is_some() || m.kind.as_deref() == Some("urdf") {
        return super::robot::robot_model(check, m, prefix, files);
    }
    if m.robot.is_some() {
        return Err(check.invalid(
            &field("robot"),
            "(given)",
            "only a URDF robot ([model] urdf = \"...\") has a [model.robot] table",
        ));
    }
    if m.file.is_some() || m.kind.as_deref() == Some("file") {
        return file_model(check, m, prefix, files);
    }
    let kind = check.required(
        m.kind.as_deref(),
        &field("kind"),
        "\"chain\", \"nchain\" or \"crane\" (or `file`, a model file, or `urdf`, a URDF robot)",
    )?;
    // The value as written, for a field the kind does not have.
    let unused = |fields: &[(Option<String>, &str)], what: &str| -> Result<()> {
        for (value, name) in fields {
            if let Some(v) = value {
                return Err(check.invalid(&field(name), v, &format!("not a field of {what}")));
            }
        }
        Ok(())
    };
    match check.choice(
        kind,
        &field("kind"),
        &[("chain", 0), ("crane", 1), ("nchain", 2)],
    )? {
        0 => {
            unused(
                &[
                    (given(&m.mc), "mc"),
                    (given(&m.mp), "mp"),
                    (given(&m.length), "length"),
                    (given(&m.masses), "masses"),
                    (given(&m.mass), "mass"),
                    (given(&m.rod), "rod"),
                ],
                "the chain model",
            )?;
            let coordinates = check.required(
                m.coordinates.as_deref(),
                &field("coordinates"),
                "\"absolute\" or \"relative\"",
            )?;
            let coordinates = check.choice(
                coordinates,
                &field("coordinates"),
                &[
                    ("absolute", ChainCoordinates::Absolute),
                    ("relative", ChainCoordinates::Relative),
                ],
            )?;
            let c = ChainParameters::CANONICAL;
            let or = |v: Option<f64>, d: f64| v.unwrap_or(d);
            let params = ChainParameters {
                m1: check.positive(or(m.m1, c.m1), &field("m1"))?,
                m2: check.positive(or(m.m2, c.m2), &field("m2"))?,
                m3: check.positive(or(m.m3, c.m3), &field("m3"))?,
                k: check.positive(or(m.k, c.k), &field("k"))?,
                d: check.non_negative(or(m.d, c.d), &field("d"))?,
                l23: check.positive(or(m.l23, c.l23), &field("l23"))?,
                g: check.non_negative(or(m.g, c.g), &field("g"))?,
            };
            Ok(ModelSpec::Chain {
                params,
                coordinates,
            })
        }
        1 => {
            unused(
                &[
                    (given(&m.m1), "m1"),
                    (given(&m.m2), "m2"),
                    (given(&m.m3), "m3"),
                    (given(&m.k), "k"),
                    (given(&m.d), "d"),
                    (given(&m.l23), "l23"),
                    (given(&m.masses), "masses"),
                    (given(&m.mass), "mass"),
                    (given(&m.rod), "rod"),
                ],
                "the crane model",
            )?;
            if let Some(c) = m.coordinates.as_deref() {
                check.choice(c, &field("coordinates"), &[("natural", ())])?;
            }
            let params = CraneParameters {
                mc: check.required_positive(m.mc, &field("mc"), "the cart mass in kg")?,
                mp: check.required_positive(m.mp, &field("mp"), "the payload mass in kg")?,
                length: check.required_positive(
                    m.length,
                    &field("length"),
                    "the cable length in m",
                )?,
                g: check.non_negative(m.g.unwrap_or(9.81), &field("g"))?,
            };
            Ok(ModelSpec::Crane { params })
        }
        _ => {
            unused(
                &[
                    (given(&m.m1), "m1"),
                    (given(&m.m2), "m2"),
                    (given(&m.m3), "m3"),
                    (given(&m.l23), "l23"),
                    (given(&m.mc), "mc"),
                    (given(&m.mp), "mp"),
                    (given(&m.length), "length"),
                ],
                "the nchain model",
            )?;
            if let Some(c) = m.coordinates.as_deref() {
                check.choice(c, &field("coordinates"), &[("absolute", ())])?;
            }
            let masses = check.required(m.masses, &field("masses"), "the number of masses N")?;
            if !(3..=MAX_N as i64).contains(&masses) {
                return Err(check.invalid(
                    &field("masses"),
                    masses,
                    &format!("must be between 3 and {MAX_N} (the coordinate capacity)"),
                ));
            }
            let c = NChainParameters::canonical(masses as usize);
            let or = |v: Option<f64>, d: f64| v.unwrap_or(d);
            let params = NChainParameters {
                masses: masses as usize,
                mass: check.positive(or(m.mass, c.mass), &field("mass"))?,
                k: check.positive(or(m.k, c.k), &field("k"))?,
                d: check.non_negative(or(m.d, c.d), &field("d"))?,
                rod: check.positive(or(m.rod, c.rod), &field("rod"))?,
                g: check.non_negative(or(m.g, c.g), &field("g"))?,
            };
            Ok(ModelSpec::NChain { params })
        }
    }
}

/// `[model] file = "models/x.toml"`: `files` finds it (on disk: in the
/// scenario's folder, then in each folder above it, nearest first, so a
/// scenario in `scenarios/` finds `models/x.toml` of the project; an
/// absolute path is taken as it is).
fn file_model(
    check: &Check,
    m: &RawModel,
    prefix: &str,
    files: &dyn FileSource,
) -> Result<ModelSpec> {
    let field = |name: &str| format!("{prefix}.{name}");
    if let Some(kind) = m.kind.as_deref() {
        check.choice(kind, &field("kind"), &[("file", ())])?;
    }
    let path_given = check.required(
        m.file.as_deref(),
        &field("file"),
        "the path of a model file",
    )?;
    let others = [
        (given_str(&m.coordinates), "coordinates"),
        (given(&m.m1), "m1"),
        (given(&m.m2), "m2"),
        (given(&m.m3), "m3"),
        (given(&m.k), "k"),
        (given(&m.d), "d"),
        (given(&m.l23), "l23"),
        (given(&m.masses), "masses"),
        (given(&m.mass), "mass"),
        (given(&m.rod), "rod"),
        (given(&m.mc), "mc"),
        (given(&m.mp), "mp"),
        (given(&m.length), "length"),
        (given(&m.g), "g"),
    ];
    for (value, name) in others {
        if let Some(v) = value {
            return Err(check.invalid(
                &field(name),
                v,
                "not a field of a model file's [model]: the model file gives every parameter",
            ));
        }
    }
    let found = files.model_file(&check.file, path_given)?.ok_or_else(|| {
        check.invalid(
            &field("file"),
            format!("\"{path_given}\""),
            &format!("no such file in {}", files.searched()),
        )
    })?;
    let model = crate::model::file::FileModel::from_toml(&found.text, &found.path)?;
    Ok(ModelSpec::File {
        model: Arc::new(model),
    })
}

fn given_str(value: &Option<String>) -> Option<String> {
    value.as_ref().map(|v| format!("\"{v}\""))
}

/// `Some(value as written)` when a field is present.
fn given<T: std::fmt::Debug>(value: &Option<T>) -> Option<String> {
    value.as_ref().map(|v| format!("{v:?}"))
}

/// [plant.model]: numbers that replace the model's in the simulated plant.
/// The kind, the coordinates and the size stay the model's.
fn plant_model(
    check: &Check,
    model: &RawModel,
    overrides: &RawModel,
    files: &dyn FileSource,
) -> Result<ModelSpec> {
    if model.urdf.is_some() || model.kind.as_deref() == Some("urdf") {
        // A robot's plant is another URDF and/or another [plant.model.robot]
        // of the same size.
        let base = self::model(check, model, "model", files)?;
        // Without its own [plant.model.robot], the plant's robot has the
        // controller's table (its outputs, which only the controller uses, left out).
        let robot = overrides
            .robot
            .clone()
            .or_else(|| model.robot.clone().map(|r| RawRobot { outputs: None, ..r }));
        let merged = RawModel {
            urdf: overrides.urdf.clone().or(model.urdf.clone()),
            robot,
            ..overrides.clone()
        };
        let plant = self::model(check, &merged, "plant.model", files)?;
        if plant.equations().sizes() != base.equations().sizes() {
            return Err(check.invalid(
                "plant.model.urdf",
                format!("{:?}", merged.urdf.unwrap_or_default()),
                &format!(
                    "gives sizes {:?}, the model {:?}: the plant's robot must have the size of [model]",
                    plant.equations().sizes(),
                    base.equations().sizes()
                ),
            ));
        }
        return Ok(plant);
    }
    if overrides.urdf.is_some() || overrides.robot.is_some() {
        return Err(check.invalid(
            "plant.model.urdf",
            "(given)",
            "a URDF plant needs [model] to be a URDF robot too",
        ));
    }
    if model.file.is_some() || model.kind.as_deref() == Some("file") {
        // A model file's plant is another model file of the same size.
        let base = self::model(check, model, "model", files)?;
        let Some(file) = &overrides.file else {
            return Err(check.missing(
                "plant.model.file",
                "the plant of a model file is another model file (its parameters are in the file)",
            ));
        };
        let merged = RawModel {
            file: Some(file.clone()),
            ..overrides.clone()
        };
        let plant = self::model(check, &merged, "plant.model", files)?;
        if plant.equations().sizes() != base.equations().sizes() {
            return Err(check.invalid(
                "plant.model.file",
                format!("\"{file}\""),
                &format!(
                    "has sizes {:?}, the model {:?}: the plant's model must have the size of [model]",
                    plant.equations().sizes(),
                    base.equations().sizes()
                ),
            ));
        }
        return Ok(plant);
    }
    if let Some(file) = &overrides.file {
        return Err(check.invalid(
            "plant.model.file",
            format!("\"{file}\""),
            "a model file's plant needs [model] to be a model file too",
        ));
    }
    for (present, name) in [
        (overrides.kind.is_some(), "kind"),
        (overrides.coordinates.is_some(), "coordinates"),
        (overrides.masses.is_some(), "masses"),
    ] {
        if present {
            return Err(check.invalid(
                &format!("plant.model.{name}"),
                "(given)",
                "the plant's model must have the kind, coordinates and size of [model]; \
                 only its parameters may differ",
            ));
        }
    }
    let mut merged = model.clone();
    let pick = |o: Option<f64>, base: Option<f64>| o.or(base);
    merged.m1 = pick(overrides.m1, model.m1);
    merged.m2 = pick(overrides.m2, model.m2);
    merged.m3 = pick(overrides.m3, model.m3);
    merged.k = pick(overrides.k, model.k);
    merged.d = pick(overrides.d, model.d);
    merged.l23 = pick(overrides.l23, model.l23);
    merged.mass = pick(overrides.mass, model.mass);
    merged.rod = pick(overrides.rod, model.rod);
    merged.mc = pick(overrides.mc, model.mc);
    merged.mp = pick(overrides.mp, model.mp);
    merged.length = pick(overrides.length, model.length);
    merged.g = pick(overrides.g, model.g);
    // The base values passed as [model]; what fails now is an override,
    // named under plant.model.
    self::model(check, &merged, "plant.model", files)
}

fn task(check: &Check, t: &RawTask, model: &ModelSpec) -> Result<Task> {
    let kind = check.required(t.kind.as_deref(), "task.kind", "the servo constraint")?;
    match model {
        ModelSpec::Chain { .. } => check.choice(
            kind,
            "task.kind",
            &[
                ("collocated", Task::Chain(ChainTask::Collocated)),
                ("non-collocated-1", Task::Chain(ChainTask::NonCollocated1)),
                ("non-collocated-2", Task::Chain(ChainTask::NonCollocated2)),
                ("general", Task::Chain(ChainTask::General)),
            ],
        ),
        ModelSpec::Crane { .. } => check.choice(
            kind,
            "task.kind",
            &[
                ("cart-position", Task::Crane(CraneTask::CartPosition)),
                ("payload-position", Task::Crane(CraneTask::PayloadPosition)),
            ],
        ),
        ModelSpec::NChain { .. } => check.choice(kind, "task.kind", &[("rod-top", Task::RodTop)]),
        ModelSpec::File { model } => {
            let names: Vec<(&str, Task)> = model
                .tasks
                .iter()
                .enumerate()
                .map(|(i, t)| (t.name.as_str(), Task::File(i)))
                .collect();
            check.choice(kind, "task.kind", &names)
        }
        ModelSpec::Robot { .. } => check.choice(kind, "task.kind", &[("outputs", Task::Robot)]),
    }
}

fn trajectory(check: &Check, t: &RawTrajectory) -> Result<Trajectory> {
    let kind = check.required(
        t.kind.as_deref(),
        "trajectory.kind",
        "quintic, smooth, sine or constant",
    )?;
    let kind = check.choice(
        kind,
        "trajectory.kind",
        &[("quintic", 0), ("sine", 1), ("constant", 2), ("smooth", 3)],
    )?;
    let rest_to_rest = kind == 0 || kind == 3;
    if kind != 3 {
        check.unused(&t.order, "trajectory.order", "this trajectory kind")?;
    }
    let fields = [
        (&t.from, "trajectory.from", rest_to_rest),
        (&t.to, "trajectory.to", rest_to_rest),
        (&t.start, "trajectory.start", rest_to_rest),
        (&t.duration, "trajectory.duration", rest_to_rest),
        (&t.offset, "trajectory.offset", kind == 1),
        (&t.amplitude, "trajectory.amplitude", kind == 1),
        (&t.frequency, "trajectory.frequency", kind == 1),
        (&t.value, "trajectory.value", kind == 2),
    ];
    for (value, field, used) in fields {
        if !used {
            check.unused(value, field, "this trajectory kind")?;
        } else if let Some(v) = value {
            check.finite(*v, field)?;
        }
    }
    Ok(match kind {
        0 => Trajectory::Quintic {
            from: check.required(t.from, "trajectory.from", "the start position")?,
            to: check.required(t.to, "trajectory.to", "the end position")?,
            start: check.non_negative(t.start.unwrap_or(0.0), "trajectory.start")?,
            duration: check.required_positive(t.duration, "trajectory.duration", "seconds")?,
        },
        1 => Trajectory::Sine {
            offset: t.offset.unwrap_or(0.0),
            amplitude: check.required(t.amplitude, "trajectory.amplitude", "metres")?,
            frequency: check.non_negative(
                check.required(t.frequency, "trajectory.frequency", "hertz")?,
                "trajectory.frequency",
            )?,
        },
        2 => Trajectory::Constant {
            value: check.required(t.value, "trajectory.value", "metres")?,
        },
        _ => {
            let order = check.required(
                t.order,
                "trajectory.order",
                "r, the derivatives that vanish at both ends",
            )?;
            if !(1..=MAX_SMOOTH_ORDER as i64).contains(&order) {
                return Err(check.invalid(
                    "trajectory.order",
                    order,
                    &format!("must be between 1 and {MAX_SMOOTH_ORDER}"),
                ));
            }
            Trajectory::Smooth {
                from: check.required(t.from, "trajectory.from", "the start position")?,
                to: check.required(t.to, "trajectory.to", "the end position")?,
                start: check.non_negative(t.start.unwrap_or(0.0), "trajectory.start")?,
                duration: check.required_positive(t.duration, "trajectory.duration", "seconds")?,
                order: order as u32,
            }
        }
    })
}

fn controller(check: &Check, c: &RawController) -> Result<ControllerSpec> {
    let method = check.required(c.method.as_deref(), "controller.method", "the controller")?;
    let method = check.choice(
        method,
        "controller.method",
        &Method::ALL.map(|m| (m.key(), m)),
    )?;
    let kp = check.non_negative(
        check.required(c.kp, "controller.kp", "1/s^2")?,
        "controller.kp",
    )?;
    let kd = check.non_negative(
        check.required(c.kd, "controller.kd", "1/s")?,
        "controller.kd",
    )?;
    let max_iterations = match c.newton_max_iterations {
        None => 20,
        Some(i) if (1..=1000).contains(&i) => i as u32,
        Some(i) => {
            return Err(check.invalid(
                "controller.newton_max_iterations",
                i,
                "must be between 1 and 1000",
            ))
        }
    };
    let newton = NewtonSettings {
        tolerance: check.positive(
            c.newton_tolerance.unwrap_or(1e-9),
            "controller.newton_tolerance",
        )?,
        max_iterations,
        svd_fallback_condition: check.positive(
            c.svd_fallback_condition.unwrap_or(1e12),
            "controller.svd_fallback_condition",
        )?,
    };
    let rank_tolerance = check.positive(
        c.rank_tolerance.unwrap_or(1e-9),
        "controller.rank_tolerance",
    )?;
    if rank_tolerance >= 1.0 {
        return Err(check.invalid(
            "controller.rank_tolerance",
            rank_tolerance,
            "must be below 1",
        ));
    }
    let singular_condition = check.positive(
        c.singular_condition.unwrap_or(1e12),
        "controller.singular_condition",
    )?;
    Ok(ControllerSpec {
        method,
        kp,
        kd,
        newton,
        rank_tolerance,
        singular_condition,
    })
}

fn control_loop(check: &Check, l: &RawLoop) -> Result<LoopSpec> {
    let safe = |value: &Option<String>, field: &str| -> Result<SafeCommand> {
        match value.as_deref() {
            None => Ok(SafeCommand::HoldLast),
            Some(v) => check.choice(
                v,
                field,
                &[
                    ("hold-last", SafeCommand::HoldLast),
                    ("zero", SafeCommand::Zero),
                    ("gravity", SafeCommand::Gravity),
                ],
            ),
        }
    };
    let mode = match l.mode.as_deref() {
        None => LoopMode::Lockstep,
        Some(v) => check.choice(
            v,
            "loop.mode",
            &[
                ("lockstep", LoopMode::Lockstep),
                ("realtime", LoopMode::Realtime),
            ],
        )?,
    };
    let actuator_limit = match l.actuator_limit {
        None => f64::INFINITY,
        Some(v) if v.is_nan() || v <= 0.0 => {
            return Err(check.invalid("loop.actuator_limit", v, "must be positive"))
        }
        Some(v) => v,
    };
    Ok(LoopSpec {
        mode,
        late_command: safe(&l.late_command, "loop.late_command")?,
        safe_command: safe(&l.safe_command, "loop.safe_command")?,
        actuator_limit,
    })
}

fn initial(check: &Check, i: &RawInitial, s: &Scenario) -> Result<InitialSpec> {
    let n = s.sizes().n;
    let sigma = check.finite(i.sigma.unwrap_or(0.0), "initial.sigma")?;
    let q =
        i.q.as_deref()
            .map(|v| check.vector(v, "initial.q", n))
            .transpose()?;
    let qd =
        i.qd.as_deref()
            .map(|v| check.vector(v, "initial.qd", n))
            .transpose()?;
    if q.is_some() && i.sigma.is_some() {
        return Err(check.invalid(
            "initial.sigma",
            sigma,
            "give either initial.sigma or initial.q, not both",
        ));
    }
    let model = s.model();
    let mut data = ModelData::new(&model);
    let (base, direction) = s.rest_and_translation();
    let q_check = q.clone().unwrap_or_else(|| base.clone());
    if let Some(q) = &q {
        data.constraint(&model, q);
        let residual = crate::dense::amax(data.constraint.as_slice());
        if residual.is_nan() || residual > 1e-9 {
            return Err(check.invalid(
                "initial.q",
                format!("{q:?}"),
                &format!("violates the geometric constraint by {residual:.3e}"),
            ));
        }
    } else {
        let servo = s.servo();
        let slope: f64 = (0..n).map(|j| servo.selection[(0, j)] * direction[j]).sum();
        let at_reference = first_sigma(&servo, &base);
        if slope == 0.0 && (sigma - at_reference).abs() > 1e-12 {
            return Err(check.invalid(
                "initial.sigma",
                sigma,
                &format!(
                    "the task does not change under the model's rigid translation (a model file without `translation`, or a URDF robot, cannot translate): the reference configuration gives sigma(0) = {at_reference}"
                ),
            ));
        }
        if slope != 0.0 && slope.abs() < 1e-12 {
            return Err(check.invalid(
                "initial.sigma",
                sigma,
                "the task does not change under a rigid translation",
            ));
        }
    }
    if let Some(qd) = &qd {
        data.constraint_jacobian(&model, &q_check);
        let mut velocity = vec![0.0; s.sizes().m];
        crate::dense::mul_to(&data.constraint_jacobian, qd, &mut velocity);
        let residual = crate::dense::amax(&velocity);
        if residual.is_nan() || residual > 1e-9 {
            return Err(check.invalid(
                "initial.qd",
                format!("{qd:?}"),
                &format!("violates the velocity constraint by {residual:.3e}"),
            ));
        }
    }
    Ok(InitialSpec { sigma, q, qd })
}
