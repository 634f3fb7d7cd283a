//! `[model] urdf = "models/urdf/x.urdf"` and its `[model.robot]` table:
//! the URDF found as model files are, read into a `Robot`, and what the
//! URDF does not say checked field by field (which joints are actuated,
//! springs on joints, loop closures, the reference configuration, the
//! task's outputs).
//! Every error names the scenario, the field and the value, and the URDF
//! where the value is one of its names.

use std::sync::Arc;

use super::raw::{RawClosure, RawModel, RawRobot, RawRobotOutput, RawSpring};
use super::validate::Check;
use super::{FileSource, ModelSpec, ScenarioError};
use crate::capacity::MAX_L;
use crate::model::urdf::{
    Closure, ClosureKind, JointSpring, Robot, RobotModel, UrdfError, UrdfModel,
};
use crate::model::{Equations, ModelData};
use crate::servo::{FrameCoordinate, Output};

type Result<T> = std::result::Result<T, ScenarioError>;

/// The `[model]` (or `[plant.model]`, by `prefix`) of a URDF robot.
pub(super) fn robot_model(
    check: &Check,
    m: &RawModel,
    prefix: &str,
    files: &dyn FileSource,
) -> Result<ModelSpec> {
    let field = |name: &str| format!("{prefix}.{name}");
    if let Some(kind) = m.kind.as_deref() {
        check.choice(kind, &field("kind"), &[("urdf", ())])?;
    }
    let given = check.required(m.urdf.as_deref(), &field("urdf"), "the path of a URDF file")?;
    let others = [
        (m.file.as_ref().map(|v| format!("\"{v}\"")), "file"),
        (
            m.coordinates.as_ref().map(|v| format!("\"{v}\"")),
            "coordinates",
        ),
        (number(m.m1), "m1"),
        (number(m.m2), "m2"),
        (number(m.m3), "m3"),
        (number(m.k), "k"),
        (number(m.d), "d"),
        (number(m.l23), "l23"),
        (m.masses.map(|v| v.to_string()), "masses"),
        (number(m.mass), "mass"),
        (number(m.rod), "rod"),
        (number(m.mc), "mc"),
        (number(m.mp), "mp"),
        (number(m.length), "length"),
        (number(m.g), "g"),
    ];
    for (value, name) in others {
        if let Some(v) = value {
            return Err(check.invalid(
                &field(name),
                v,
                "not a field of a URDF robot's [model]: the URDF gives the robot, \
                 [model.robot] what the URDF does not say",
            ));
        }
    }
    let found = files.model_file(&check.file, given)?.ok_or_else(|| {
        check.invalid(
            &field("urdf"),
            format!("\"{given}\""),
            &format!("no such file in {}", files.searched()),
        )
    })?;
    let urdf = found.path.display().to_string();
    let as_urdf = |field: String| urdf_error(check, field);
    let robot = Robot::from_urdf(&urdf, &found.text).map_err(as_urdf(field("urdf")))?;
    let table = m.robot.clone().unwrap_or_default();
    let robot_field = |name: &str| format!("{prefix}.robot.{name}");
    let robot = match &table.locked {
        None => robot,
        Some(names) => {
            for (i, name) in names.iter().enumerate() {
                if robot.joint(name).is_none() || names[..i].contains(name) {
                    return Err(check.invalid(
                        &robot_field("locked"),
                        format!("\"{name}\""),
                        &format!(
                            "not a moving joint of {urdf}, or named twice (its moving joints: {})",
                            joint_list(&robot)
                        ),
                    ));
                }
            }
            let names: Vec<&str> = names.iter().map(String::as_str).collect();
            Robot::from_urdf_locked(&urdf, &found.text, &names)
                .map_err(as_urdf(robot_field("locked")))?
        }
    };
    let model = inputs(check, robot, &table, &robot_field, &urdf)?;
    let springs = springs(check, &model.robot, &table, &robot_field, &urdf)?;
    let closures = closures(check, &model.robot, &table, &robot_field, &urdf)?;
    let model = model.with_springs(springs).with_closures(closures);
    let n = model.robot.dofs();
    let reference = match &table.reference {
        Some(values) => check.vector(values, &robot_field("reference"), n)?,
        None => vec![0.0; n],
    };
    closed_at_reference(check, &model, &reference, &table, &robot_field)?;
    // The task is the controller's: a plant's robot has no outputs.
    let outputs = if prefix == "model" {
        outputs(check, &model, &table, &robot_field, &urdf)?
    } else if table.outputs.is_some() {
        return Err(check.invalid(
            &robot_field("outputs"),
            "(given)",
            "the task's outputs are the controller's: give them under [model.robot] only",
        ));
    } else {
        Vec::new()
    };
    Ok(ModelSpec::Robot {
        model: Arc::new(RobotModel {
            path: found.path,
            equations: Arc::new(model),
            outputs,
            reference,
        }),
    })
}

/// A URDF error with the scenario's field in front.
fn urdf_error(check: &Check, field: String) -> impl FnOnce(UrdfError) -> ScenarioError {
    let file = check.file.clone();
    move |source| ScenarioError::Urdf {
        file,
        field,
        source: Box::new(source),
    }
}

fn number(value: Option<f64>) -> Option<String> {
    value.map(|v| format!("{v:?}"))
}

/// The moving joints of the URDF, for messages.
fn joint_list(robot: &Robot) -> String {
    let names: Vec<&str> = robot.bodies.iter().map(|b| b.joint.as_str()).collect();
    names.join(", ")
}

/// The body of the moving joint `name`; an error naming `field`, the value
/// and the URDF's moving joints when it has none of that name.
fn moving_joint(
    check: &Check,
    robot: &Robot,
    name: &str,
    field: &str,
    urdf: &str,
) -> Result<usize> {
    robot.joint(name).ok_or_else(|| {
        check.invalid(
            field,
            format!("\"{name}\""),
            &format!(
                "not a moving joint of {urdf} (its moving joints: {})",
                joint_list(robot)
            ),
        )
    })
}

/// `actuated`: the joints named, in that order; without it, the joints
/// `<ros2_control>` commands by effort, or, without `<ros2_control>`, every
/// joint.
fn inputs(
    check: &Check,
    robot: Robot,
    table: &RawRobot,
    field: &dyn Fn(&str) -> String,
    urdf: &str,
) -> Result<UrdfModel> {
    let Some(names) = &table.actuated else {
        let ros2_control = robot.effort_joints.is_some();
        let model =
            UrdfModel::with_default_inputs(robot).map_err(urdf_error(check, field("actuated")))?;
        if model.actuated.is_empty() {
            return Err(check.missing(
                &field("actuated"),
                &format!(
                    "{urdf} has {}: name the actuated joints",
                    if ros2_control {
                        "no joint with an effort command interface under <ros2_control>"
                    } else {
                        "no moving joint"
                    }
                ),
            ));
        }
        return Ok(model);
    };
    if names.is_empty() || names.len() > MAX_L {
        return Err(check.invalid(
            &field("actuated"),
            format!("{names:?}"),
            &format!("must name between 1 and {MAX_L} joints"),
        ));
    }
    for (i, name) in names.iter().enumerate() {
        moving_joint(check, &robot, name, &field("actuated"), urdf)?;
        if names[..i].contains(name) {
            return Err(check.invalid(&field("actuated"), format!("\"{name}\""), "named twice"));
        }
    }
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    UrdfModel::new(robot, &names).map_err(urdf_error(check, field("actuated")))
}

/// `[[model.robot.springs]]`: at most one per joint.
fn springs(
    check: &Check,
    robot: &Robot,
    table: &RawRobot,
    field: &dyn Fn(&str) -> String,
    urdf: &str,
) -> Result<Vec<JointSpring>> {
    let mut springs: Vec<JointSpring> = Vec::new();
    for (
        i,
        RawSpring {
            joint,
            stiffness,
            rest,
            damping,
        },
    ) in table.springs.iter().flatten().enumerate()
    {
        let at = |name: &str| field(&format!("springs[{i}].{name}"));
        let joint = check.required(
            joint.as_deref(),
            &at("joint"),
            "the joint the spring acts on",
        )?;
        let body = moving_joint(check, robot, joint, &at("joint"), urdf)?;
        if springs.iter().any(|s| s.body == body) {
            return Err(check.invalid(
                &at("joint"),
                format!("\"{joint}\""),
                "has a spring already: one [[model.robot.springs]] per joint",
            ));
        }
        springs.push(JointSpring {
            body,
            stiffness: check.non_negative(
                check.required(
                    *stiffness,
                    &at("stiffness"),
                    "N m/rad (N/m on a prismatic joint)",
                )?,
                &at("stiffness"),
            )?,
            rest: check.finite(rest.unwrap_or(0.0), &at("rest"))?,
            damping: check.non_negative(damping.unwrap_or(0.0), &at("damping"))?,
        });
    }
    Ok(springs)
}

/// `[[model.robot.closures]]`: two frames of the URDF (links or joints)
/// held together, along the world axes of `along` (default all three) or
/// at a `distance`.
fn closures(
    check: &Check,
    robot: &Robot,
    table: &RawRobot,
    field: &dyn Fn(&str) -> String,
    urdf: &str,
) -> Result<Vec<Closure>> {
    let mut closures = Vec::new();
    for (
        i,
        RawClosure {
            frames,
            along,
            distance,
        },
    ) in table.closures.iter().flatten().enumerate()
    {
        let at = |name: &str| field(&format!("closures[{i}].{name}"));
        let names = check.required(
            frames.as_deref(),
            &at("frames"),
            "the two frames (links or joints of the URDF) the closure holds together",
        )?;
        let [a, b] = names else {
            return Err(check.invalid(&at("frames"), format!("{names:?}"), "must name two frames"));
        };
        let mut index = [0; 2];
        for (slot, name) in index.iter_mut().zip([a, b]) {
            *slot = frame_index(check, robot, name, &at("frames"), urdf)?;
        }
        if index[0] == index[1] || robot.frames[index[0]].body == robot.frames[index[1]].body {
            return Err(check.invalid(
                &at("frames"),
                format!("{names:?}"),
                "the two frames are fixed to the same body: nothing would close",
            ));
        }
        let kind = match (along, distance) {
            (Some(_), Some(d)) => {
                return Err(check.invalid(
                    &at("distance"),
                    d,
                    "give either `along` (the origins coincide) or `distance`, not both",
                ))
            }
            (None, Some(d)) => ClosureKind::Distance {
                length: check.positive(*d, &at("distance"))?,
            },
            (along, None) => {
                let mut axes = [false; 3];
                let given = along
                    .clone()
                    .unwrap_or_else(|| vec!["x".into(), "y".into(), "z".into()]);
                for axis in &given {
                    let k = check.choice(axis, &at("along"), &[("x", 0), ("y", 1), ("z", 2)])?;
                    if axes[k] {
                        return Err(check.invalid(
                            &at("along"),
                            format!("\"{axis}\""),
                            "named twice",
                        ));
                    }
                    axes[k] = true;
                }
                if given.is_empty() {
                    return Err(check.invalid(
                        &at("along"),
                        "[]",
                        "must name at least one of x, y, z",
                    ));
                }
                ClosureKind::Point { axes }
            }
        };
        closures.push(Closure {
            frames: index,
            kind,
        });
    }
    Ok(closures)
}

/// The run starts at the reference configuration: it must close every loop.
fn closed_at_reference(
    check: &Check,
    model: &UrdfModel,
    reference: &[f64],
    table: &RawRobot,
    field: &dyn Fn(&str) -> String,
) -> Result<()> {
    if model.closures.is_empty() {
        return Ok(());
    }
    let mut data = ModelData::new(model);
    data.constraint(model, reference);
    let residual = crate::dense::amax(data.constraint.as_slice());
    if residual.is_nan() || residual > 1e-9 || model.sizes().m > model.robot.dofs() {
        let (name, value) = match &table.reference {
            Some(_) => (field("reference"), format!("{reference:?}")),
            None => (
                field("closures"),
                format!("q = {reference:?} (no reference given)"),
            ),
        };
        let why = if model.sizes().m > model.robot.dofs() {
            format!(
                "{} closure equations on {} joints",
                model.sizes().m,
                model.robot.dofs()
            )
        } else {
            format!("the reference configuration misses the closures by {residual:.3e} m")
        };
        return Err(check.invalid(&name, value, &why));
    }
    Ok(())
}

/// The index of the frame (a link or a joint of the URDF) named `name`.
fn frame_index(check: &Check, robot: &Robot, name: &str, field: &str, urdf: &str) -> Result<usize> {
    robot
        .frames
        .iter()
        .position(|f| f.name == name)
        .ok_or_else(|| {
            let known: Vec<&str> = robot.frames.iter().map(|f| f.name.as_str()).collect();
            check.invalid(
                field,
                format!("\"{name}\""),
                &format!("not a frame of {urdf} (its frames: {})", known.join(", ")),
            )
        })
}

/// A frame output's direction in world axes: `coordinate = "x" | "y" | "z"`,
/// or `along = [dx, dy, dz]` (normalised), with its label for the output's name.
fn output_direction(
    check: &Check,
    coordinate: &Option<String>,
    along: &Option<Vec<f64>>,
    at: &dyn Fn(&str) -> String,
) -> Result<(String, [f64; 3])> {
    match (coordinate, along) {
        (Some(c), None) => {
            let axis = ["x", "y", "z"].iter().position(|a| a == c).ok_or_else(|| {
                check.invalid(&at("coordinate"), format!("\"{c}\""), "must be \"x\", \"y\" or \"z\" (world axes)")
            })?;
            let mut direction = [0.0; 3];
            direction[axis] = 1.0;
            Ok((c.clone(), direction))
        }
        (None, Some(v)) => {
            let [x, y, z] = v.as_slice() else {
                return Err(check.invalid(&at("along"), format!("{v:?}"), "must be three numbers (a direction in world axes)"));
            };
            let norm = (x * x + y * y + z * z).sqrt();
            if !norm.is_finite() || norm == 0.0 {
                return Err(check.invalid(&at("along"), format!("{v:?}"), "must be a finite, nonzero direction"));
            }
            Ok(("along".to_string(), [x / norm, y / norm, z / norm]))
        }
        (Some(_), Some(v)) => Err(check.invalid(
            &at("along"),
            format!("{v:?}"),
            "give `coordinate` or `along`, not both",
        )),
        (None, None) => Err(check.missing(
            &at("coordinate"),
            "the world axis (\"x\", \"y\" or \"z\") of the frame's origin that is the output, or `along = [dx, dy, dz]`",
        )),
    }
}

/// `[[model.robot.outputs]]`: one per input, each a joint's value or a
/// frame origin's coordinate in the world.
fn outputs(
    check: &Check,
    model: &UrdfModel,
    table: &RawRobot,
    field: &dyn Fn(&str) -> String,
    urdf: &str,
) -> Result<Vec<Output>> {
    let robot = &model.robot;
    let l = model.actuated.len();
    let raw = table.outputs.as_deref().unwrap_or_default();
    if raw.len() != l {
        return Err(check.invalid(
            &field("outputs"),
            format!("{} outputs", raw.len()),
            &format!(
                "the robot has {l} actuated joints: give one [[model.robot.outputs]] per input"
            ),
        ));
    }
    let mut outputs: Vec<Output> = Vec::with_capacity(l);
    for (i, o) in raw.iter().enumerate() {
        let at = |name: &str| field(&format!("outputs[{i}].{name}"));
        let RawRobotOutput {
            name,
            joint,
            frame,
            coordinate,
            along,
            weight,
            hold,
        } = o;
        let (default_name, row, frame) = match (joint, frame) {
            (Some(_), Some(frame)) => {
                return Err(check.invalid(
                    &at("frame"),
                    format!("\"{frame}\""),
                    "an output is a joint's value or a frame's coordinate: give `joint` or `frame`, not both",
                ))
            }
            (Some(joint), None) => {
                check.unused(coordinate, &at("coordinate"), "a joint output")?;
                check.unused(along, &at("along"), "a joint output")?;
                let body = moving_joint(check, robot, joint, &at("joint"), urdf)?;
                let mut row = vec![0.0; robot.dofs()];
                row[body] = 1.0;
                (joint.to_string(), row, None)
            }
            (None, Some(frame)) => {
                let index = frame_index(check, robot, frame, &at("frame"), urdf)?;
                let (label, direction) = output_direction(check, coordinate, along, &at)?;
                let coordinate = FrameCoordinate {
                    frame: index,
                    direction,
                };
                (format!("{frame}.{label}"), vec![0.0; robot.dofs()], Some(coordinate))
            }
            (None, None) => {
                return Err(check.missing(
                    &at("joint"),
                    "the joint whose value is the output, or `frame` (with `coordinate` or `along`) for a frame origin's coordinate",
                ))
            }
        };
        let name = name.clone().unwrap_or(default_name);
        if outputs.iter().any(|o| o.name == name) {
            return Err(check.invalid(
                &at("name"),
                format!("\"{name}\""),
                "two outputs have this name",
            ));
        }
        let weight = check.finite(weight.unwrap_or(1.0), &at("weight"))?;
        if weight == 0.0 {
            return Err(check.invalid(&at("weight"), weight, "must not be zero"));
        }
        let hold = hold.map(|v| check.finite(v, &at("hold"))).transpose()?;
        outputs.push(Output {
            frame,
            name,
            row,
            weight,
            hold,
        });
    }
    Ok(outputs)
}
