//! What a plant written outside this project needs to take part in a
//! scenario's loop, derived from the checked scenario (`ctc
//! plant-description SCENARIO`, read by the Python package `ctc_plant`):
//! the loop identity it must announce, the timing and the safe commands,
//! the initial state, and for a URDF robot the file with its coordinates,
//! inputs, dampers and springs, the servo outputs and the desired values
//! at every sample. A foreign plant so never re-implements the URDF loader,
//! the trajectories or the identity: there is one of each, here.

use std::path::Path;

use ctc_shared::scenario::{ModelSpec, Scenario};
use ctc_shared::transport::{LoopIdentity, Role};

/// Why a scenario's plant cannot be described.
#[derive(Debug, thiserror::Error)]
pub enum PlantDescriptionError {
    #[error("{}: cannot read the URDF `{}`: {source}", scenario.display(), urdf.display())]
    ReadUrdf {
        scenario: std::path::PathBuf,
        urdf: std::path::PathBuf,
        source: std::io::Error,
    },
}

/// A scenario's loop as a plant sees it (serialised as TOML).
#[derive(Clone, Debug, serde::Serialize)]
pub struct PlantDescription {
    pub scenario: String,
    /// `lockstep` or `realtime` (the scenario's; a plant's `--mode` may change it).
    pub mode: String,
    pub h: f64,
    pub horizon: f64,
    /// States after the initial one: the run publishes `steps + 1`.
    pub steps: usize,
    /// RK4 sub-steps per period of the project's plant.
    pub substeps: u32,
    pub n: usize,
    pub m: usize,
    pub l: usize,
    pub late_command: String,
    pub safe_command: String,
    /// |u| above this is refused.
    pub actuator_limit: f64,
    /// The input that holds the rest configuration (the `gravity` command).
    pub gravity_command: Vec<f64>,
    pub initial_q: Vec<f64>,
    pub initial_qd: Vec<f64>,
    /// The service attributes a plant announces, `[key, value]` in order.
    pub identity: Vec<[String; 2]>,
    /// The servo outputs: sigma_i = row_i q + s_i(q) - desired[k][i] at sample k.
    pub outputs: Vec<OutputDescription>,
    /// w_i z_d,i(k h) for k = 0..=steps (one list per sample).
    pub desired: Vec<Vec<f64>>,
    /// The plant's robot, when the plant's model is a URDF.
    pub robot: Option<RobotDescription>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct OutputDescription {
    pub name: String,
    /// The linear part, n.
    pub row: Vec<f64>,
    /// s(q): this frame origin's coordinate along `direction` (world), if any.
    pub frame: Option<String>,
    pub direction: Option<[f64; 3]>,
}

/// The URDF robot the plant integrates (`[plant.model]` when it has one).
#[derive(Clone, Debug, serde::Serialize)]
pub struct RobotDescription {
    /// Where it was read from (`built-in:...` for a shipped one).
    pub urdf: String,
    pub urdf_text: String,
    /// The coordinates: the moving joints, in the order of q.
    pub joints: Vec<String>,
    /// The actuated joints, in the order of u (an effort each).
    pub actuated: Vec<String>,
    /// Each coordinate's linear damper (the URDF's and its spring's), N m s or N s.
    pub damping: Vec<f64>,
    pub springs: Vec<SpringDescription>,
    /// Loop-closure equations (m); a plant that cannot hold them must refuse.
    pub closure_equations: usize,
    /// Gravity in the world (m/s^2).
    pub gravity: [f64; 3],
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct SpringDescription {
    pub joint: String,
    pub stiffness: f64,
    pub rest: f64,
}

impl PlantDescription {
    pub fn of(scenario: &Scenario) -> Result<Self, PlantDescriptionError> {
        let sizes = scenario.sizes();
        let (initial_q, initial_qd) = scenario.initial_state();
        let servo = scenario.servo();
        let steps = scenario.steps();
        let l = servo.rows();
        let identity = LoopIdentity::of_plant(scenario)
            .attributes(Role::Plant)
            .into_iter()
            .map(|(k, v)| [k.to_string(), v])
            .collect();
        let frame_of = |row: usize| {
            let frames = servo.frames.as_ref()?;
            let (_, c) = frames.rows.iter().find(|(r, _)| *r == row)?;
            Some((frames.robot.frames[c.frame].name.clone(), c.direction))
        };
        let names = match &scenario.model {
            ModelSpec::Robot { model } => model.outputs.iter().map(|o| o.name.clone()).collect(),
            _ => (0..l).map(|i| format!("sigma{i}")).collect::<Vec<_>>(),
        };
        let outputs = (0..l)
            .map(|i| {
                let frame = frame_of(i);
                OutputDescription {
                    name: names.get(i).cloned().unwrap_or_default(),
                    row: servo.selection.row(i).iter().copied().collect(),
                    frame: frame.as_ref().map(|(name, _)| name.clone()),
                    direction: frame.map(|(_, d)| d),
                }
            })
            .collect();
        let desired = (0..=steps)
            .map(|k| {
                let t = k as f64 * scenario.h;
                (0..l)
                    .map(|i| servo.weights[i] * servo.desired[i].position(t))
                    .collect()
            })
            .collect();
        let robot = match &scenario.plant_model {
            ModelSpec::Robot { model } => Some(robot(scenario, model)?),
            _ => None,
        };
        let lp = &scenario.control_loop;
        Ok(PlantDescription {
            scenario: scenario.name.clone(),
            mode: lp.mode.key().to_string(),
            h: scenario.h,
            horizon: scenario.horizon,
            steps,
            substeps: scenario.plant_substeps,
            n: sizes.n,
            m: sizes.m,
            l: sizes.l,
            late_command: lp.late_command.key().to_string(),
            safe_command: lp.safe_command.key().to_string(),
            actuator_limit: lp.actuator_limit,
            gravity_command: scenario.gravity_compensation(),
            initial_q,
            initial_qd,
            identity,
            outputs,
            desired,
            robot,
        })
    }

    pub fn to_toml(&self) -> String {
        let body = toml::to_string(self).unwrap_or_else(|e| format!("# not encodable: {e}\n"));
        format!(
            "# The loop of scenario `{}` as a plant sees it (ctc plant-description).\n{body}",
            self.scenario
        )
    }
}

fn robot(
    scenario: &Scenario,
    model: &ctc_shared::model::urdf::RobotModel,
) -> Result<RobotDescription, PlantDescriptionError> {
    let equations = &model.equations;
    let robot = &equations.robot;
    let urdf_text = match crate::shipped::built_in(&model.path) {
        Some(shipped) => shipped.text.to_string(),
        None => std::fs::read_to_string(&model.path).map_err(|source| {
            PlantDescriptionError::ReadUrdf {
                scenario: scenario.file.clone(),
                urdf: model.path.clone(),
                source,
            }
        })?,
    };
    let mut damping: Vec<f64> = robot.bodies.iter().map(|b| b.damping).collect();
    let springs = equations
        .springs
        .iter()
        .map(|s| {
            damping[s.body] += s.damping;
            SpringDescription {
                joint: robot.bodies[s.body].joint.clone(),
                stiffness: s.stiffness,
                rest: s.rest,
            }
        })
        .collect();
    Ok(RobotDescription {
        urdf: display(&model.path),
        urdf_text,
        joints: model.coordinate_names(),
        actuated: model.input_names(),
        damping,
        springs,
        closure_equations: equations.closures.iter().map(|c| c.equations()).sum(),
        gravity: robot.gravity,
    })
}

fn display(path: &Path) -> String {
    path.display().to_string()
}
