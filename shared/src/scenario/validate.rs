//! From the raw TOML to a checked `Scenario`: every rule names its field.

/// Most control periods one run may have: the records of every period are
/// reserved before the loop starts (about 100 bytes each).
pub const MAX_STEPS: usize = 10_000_000;

use std::path::{Path, PathBuf};

use super::raw::*;
use super::*;

/// Builds errors that name the file.
struct Check {
    file: PathBuf,
}

type Result<T> = std::result::Result<T, ScenarioError>;

impl Check {
    fn invalid(&self, field: &str, value: impl std::fmt::Display, reason: &str) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.clone(),
            field: field.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        }
    }

    fn missing(&self, field: &str, reason: &str) -> ScenarioError {
        ScenarioError::Missing {
            file: self.file.clone(),
            field: field.to_string(),
            reason: reason.to_string(),
        }
    }

    fn required<T>(&self, value: Option<T>, field: &str, what: &str) -> Result<T> {
        value.ok_or_else(|| self.missing(field, what))
    }

    fn finite(&self, value: f64, field: &str) -> Result<f64> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.invalid(field, value, "must be a finite number"))
        }
    }

    fn positive(&self, value: f64, field: &str) -> Result<f64> {
        if self.finite(value, field)? > 0.0 {
            Ok(value)
        } else {
            Err(self.invalid(field, value, "must be positive"))
        }
    }

    fn non_negative(&self, value: f64, field: &str) -> Result<f64> {
        if self.finite(value, field)? >= 0.0 {
            Ok(value)
        } else {
            Err(self.invalid(field, value, "must not be negative"))
        }
    }

    fn required_positive(&self, value: Option<f64>, field: &str, what: &str) -> Result<f64> {
        self.positive(self.required(value, field, what)?, field)
    }

    /// A field that the selected kind does not use is an error, not silently ignored.
    fn unused<T: std::fmt::Debug>(&self, value: &Option<T>, field: &str, kind: &str) -> Result<()> {
        match value {
            Some(v) => {
                Err(self.invalid(field, format!("{v:?}"), &format!("not a field of {kind}")))
            }
            None => Ok(()),
        }
    }

    fn choice<T: Copy>(&self, value: &str, field: &str, options: &[(&str, T)]) -> Result<T> {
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

    fn vector(&self, values: &[f64], field: &str) -> Result<Vector<N>> {
        if values.len() != N {
            return Err(self.invalid(
                field,
                format!("{values:?}"),
                &format!(
                    "has {} entries, the model has n = {N} coordinates",
                    values.len()
                ),
            ));
        }
        for v in values {
            self.finite(*v, field)?;
        }
        Ok(Vector::<N>::from_column_slice(values))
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

pub(super) fn scenario(text: &str, file: &Path) -> Result<Scenario> {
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
    let model = model(
        &check,
        &check.required(raw.model, "model", "the [model] table")?,
    )?;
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
    let plant_substeps = match raw.plant.and_then(|p| p.substeps) {
        None => 4,
        Some(s) if (1..=10_000).contains(&s) => s as u32,
        Some(s) => return Err(check.invalid("plant.substeps", s, "must be between 1 and 10000")),
    };
    let control_loop = control_loop(&check, &raw.control_loop.unwrap_or_default())?;

    let mut scenario = Scenario {
        file: file.to_path_buf(),
        name,
        model,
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
            format!("initial q = {:?}, q' = {:?}", q0.as_slice(), qd0.as_slice()),
            "these parameters give a non-finite initial state",
        ));
    }
    let gravity = s.gravity_compensation();
    if !gravity.iter().all(|x| x.is_finite()) {
        return Err(check.invalid(
            "model",
            format!("{:?}", gravity.as_slice()),
            "these parameters give a non-finite gravity-compensating force",
        ));
    }
    const SAMPLES: usize = 1000;
    let mut times: Vec<f64> = (0..=SAMPLES)
        .map(|k| s.horizon * k as f64 / SAMPLES as f64)
        .collect();
    if let Trajectory::Quintic {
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

fn model(check: &Check, m: &RawModel) -> Result<ModelSpec> {
    let kind = check.required(m.kind.as_deref(), "model.kind", "\"chain\" or \"crane\"")?;
    match check.choice(kind, "model.kind", &[("chain", 0), ("crane", 1)])? {
        0 => {
            for (v, f) in [
                (&m.mc, "model.mc"),
                (&m.mp, "model.mp"),
                (&m.length, "model.length"),
            ] {
                check.unused(v, f, "the chain model")?;
            }
            let coordinates = check.required(
                m.coordinates.as_deref(),
                "model.coordinates",
                "\"absolute\" or \"relative\"",
            )?;
            let coordinates = check.choice(
                coordinates,
                "model.coordinates",
                &[
                    ("absolute", ChainCoordinates::Absolute),
                    ("relative", ChainCoordinates::Relative),
                ],
            )?;
            let c = ChainParameters::CANONICAL;
            let or = |v: Option<f64>, d: f64| v.unwrap_or(d);
            let params = ChainParameters {
                m1: check.positive(or(m.m1, c.m1), "model.m1")?,
                m2: check.positive(or(m.m2, c.m2), "model.m2")?,
                m3: check.positive(or(m.m3, c.m3), "model.m3")?,
                k: check.positive(or(m.k, c.k), "model.k")?,
                d: check.non_negative(or(m.d, c.d), "model.d")?,
                l23: check.positive(or(m.l23, c.l23), "model.l23")?,
                g: check.non_negative(or(m.g, c.g), "model.g")?,
            };
            Ok(ModelSpec::Chain {
                params,
                coordinates,
            })
        }
        _ => {
            for (v, f) in [
                (&m.m1, "model.m1"),
                (&m.m2, "model.m2"),
                (&m.m3, "model.m3"),
                (&m.k, "model.k"),
                (&m.d, "model.d"),
                (&m.l23, "model.l23"),
            ] {
                check.unused(v, f, "the crane model")?;
            }
            if let Some(c) = m.coordinates.as_deref() {
                check.choice(c, "model.coordinates", &[("natural", ())])?;
            }
            let params = CraneParameters {
                mc: check.required_positive(m.mc, "model.mc", "the cart mass in kg")?,
                mp: check.required_positive(m.mp, "model.mp", "the payload mass in kg")?,
                length: check.required_positive(
                    m.length,
                    "model.length",
                    "the cable length in m",
                )?,
                g: check.non_negative(m.g.unwrap_or(9.81), "model.g")?,
            };
            Ok(ModelSpec::Crane { params })
        }
    }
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
    }
}

fn trajectory(check: &Check, t: &RawTrajectory) -> Result<Trajectory> {
    let kind = check.required(
        t.kind.as_deref(),
        "trajectory.kind",
        "quintic, sine or constant",
    )?;
    let kind = check.choice(
        kind,
        "trajectory.kind",
        &[("quintic", 0), ("sine", 1), ("constant", 2)],
    )?;
    let fields = [
        (&t.from, "trajectory.from", kind == 0),
        (&t.to, "trajectory.to", kind == 0),
        (&t.start, "trajectory.start", kind == 0),
        (&t.duration, "trajectory.duration", kind == 0),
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
        _ => Trajectory::Constant {
            value: check.required(t.value, "trajectory.value", "metres")?,
        },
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
    let sigma = check.finite(i.sigma.unwrap_or(0.0), "initial.sigma")?;
    let q =
        i.q.as_deref()
            .map(|v| check.vector(v, "initial.q"))
            .transpose()?;
    let qd =
        i.qd.as_deref()
            .map(|v| check.vector(v, "initial.qd"))
            .transpose()?;
    if q.is_some() && i.sigma.is_some() {
        return Err(check.invalid(
            "initial.sigma",
            sigma,
            "give either initial.sigma or initial.q, not both",
        ));
    }
    let model = s.model();
    let (base, direction) = s.rest_and_translation();
    let q_check = q.unwrap_or(base);
    if let Some(q) = q {
        let residual = model.constraint(&q).amax();
        if residual.is_nan() || residual > 1e-9 {
            return Err(check.invalid(
                "initial.q",
                format!("{:?}", q.as_slice()),
                &format!("violates the geometric constraint by {residual:.3e}"),
            ));
        }
    } else {
        let slope = (s.servo().jacobian(&base, 0.0) * direction)[0];
        if slope.abs() < 1e-12 {
            return Err(check.invalid(
                "initial.sigma",
                sigma,
                "the task does not change under a rigid translation",
            ));
        }
    }
    if let Some(qd) = qd {
        let residual = (model.constraint_jacobian(&q_check) * qd).amax();
        if residual.is_nan() || residual > 1e-9 {
            return Err(check.invalid(
                "initial.qd",
                format!("{:?}", qd.as_slice()),
                &format!("violates the velocity constraint by {residual:.3e}"),
            ));
        }
    }
    Ok(InitialSpec { sigma, q, qd })
}
