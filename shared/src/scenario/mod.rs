//! Scenarios: one control experiment, read from a TOML file and checked
//! field by field. `examples` in the repository's `scenarios/` folder.

mod error;
mod files;
mod raw;
mod robot;
mod table;
pub(crate) mod validate;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use crate::model::chain::{rest_configuration, ChainCoordinates, ChainParameters, ChainTask};
use crate::model::crane::{Crane, CraneParameters, CraneTask};
use crate::model::file::FileModel;
use crate::model::nchain::NChainParameters;
use crate::model::urdf::RobotModel;
use crate::model::{AnyModel, Equations, ModelData, Sizes};
use crate::servo::Servo;
use crate::trajectory::Trajectory;

pub use error::ScenarioError;
pub use files::{Disk, FileSource, FoundFile};
pub use table::{Cell, Letter, TableSpec};
pub use validate::MAX_STEPS;

/// The three controllers of the paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Method {
    BackwardEuler,
    TwoStepMlm,
    OneStepMlm,
}

impl Method {
    pub const ALL: [Method; 3] = [
        Method::BackwardEuler,
        Method::TwoStepMlm,
        Method::OneStepMlm,
    ];

    /// The name used in scenario files and on the command line.
    pub fn key(self) -> &'static str {
        match self {
            Method::BackwardEuler => "backward-euler",
            Method::TwoStepMlm => "two-step-mlm",
            Method::OneStepMlm => "one-step-mlm",
        }
    }

    /// The column heading of the paper's tables.
    pub fn label(self) -> &'static str {
        match self {
            Method::BackwardEuler => "BE",
            Method::TwoStepMlm => "2-step MLM",
            Method::OneStepMlm => "1-step MLM",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum ModelSpec {
    Chain {
        params: ChainParameters,
        coordinates: ChainCoordinates,
    },
    Crane {
        params: CraneParameters,
    },
    /// The N-mass chain (absolute coordinates).
    NChain {
        params: NChainParameters,
    },
    /// A model file (`[model] file = "models/x.toml"`).
    File {
        model: Arc<FileModel>,
    },
    /// A URDF robot (`[model] urdf = "models/urdf/x.urdf"` and `[model.robot]`).
    Robot {
        model: Arc<RobotModel>,
    },
}

impl ModelSpec {
    /// The equations of this model.
    pub fn equations(&self) -> AnyModel {
        match *self {
            ModelSpec::Chain {
                params,
                coordinates,
            } => AnyModel::Linear(coordinates.model(&params)),
            ModelSpec::Crane { params } => AnyModel::Crane(Crane { p: params }),
            ModelSpec::NChain { params } => AnyModel::Linear(params.model()),
            ModelSpec::File { ref model } => match &model.linear {
                Some(linear) => AnyModel::Linear(linear.clone()),
                None => AnyModel::Natural(model.equations.clone()),
            },
            ModelSpec::Robot { ref model } => AnyModel::Urdf(model.equations.clone()),
        }
    }

    /// The file the model was read from and the `[model]` key that names it
    /// (`file` for a model file, `urdf` for a robot); `None` for a built-in kind.
    pub fn source(&self) -> Option<(&'static str, &Path)> {
        match self {
            ModelSpec::File { model } => Some(("file", &model.path)),
            ModelSpec::Robot { model } => Some(("urdf", &model.path)),
            _ => None,
        }
    }

    /// Every parameter by its scenario key (`model.m1`, ...): what the loop's
    /// identity check compares and what a plant-side override may change.
    pub fn parameters(&self) -> Vec<(String, f64)> {
        let named = |list: &[(&str, f64)]| list.iter().map(|(k, v)| (k.to_string(), *v)).collect();
        match *self {
            ModelSpec::Chain { params: p, .. } => named(&[
                ("m1", p.m1),
                ("m2", p.m2),
                ("m3", p.m3),
                ("k", p.k),
                ("d", p.d),
                ("l23", p.l23),
                ("g", p.g),
            ]),
            ModelSpec::Crane { params: p } => {
                named(&[("mc", p.mc), ("mp", p.mp), ("length", p.length), ("g", p.g)])
            }
            ModelSpec::NChain { params: p } => named(&[
                ("masses", p.masses as f64),
                ("mass", p.mass),
                ("k", p.k),
                ("d", p.d),
                ("rod", p.rod),
                ("g", p.g),
            ]),
            ModelSpec::File { ref model } => model.parameters.clone(),
            ModelSpec::Robot { ref model } => model.parameters(),
        }
    }

    /// A 64-bit FNV-1a hash of the parameters (keys and exact bits).
    pub fn parameter_hash(&self) -> u64 {
        let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |bytes: &[u8]| {
            for b in bytes {
                hash ^= *b as u64;
                hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        for (key, value) in self.parameters() {
            eat(key.as_bytes());
            eat(&value.to_bits().to_le_bytes());
        }
        hash
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Task {
    Chain(ChainTask),
    Crane(CraneTask),
    /// The N-mass chain: s = z_(N-1), the upper end of the rod.
    RodTop,
    /// Task `i` of the scenario's model file.
    File(usize),
    /// The outputs of a URDF robot's `[model.robot]`.
    Robot,
}

impl Task {
    pub fn key(self) -> &'static str {
        match self {
            Task::Chain(ChainTask::Collocated) => "collocated",
            Task::Chain(ChainTask::NonCollocated1) => "non-collocated-1",
            Task::Chain(ChainTask::NonCollocated2) => "non-collocated-2",
            Task::Chain(ChainTask::General) => "general",
            Task::Crane(CraneTask::CartPosition) => "cart-position",
            Task::Crane(CraneTask::PayloadPosition) => "payload-position",
            Task::RodTop => "rod-top",
            Task::File(_) => "model-file task",
            Task::Robot => "outputs",
        }
    }
}

/// Newton-Raphson settings of backward Euler.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewtonSettings {
    /// Converged when the infinity norm of the residual is below this.
    pub tolerance: f64,
    pub max_iterations: u32,
    /// Above this estimated condition number the Newton step uses the SVD.
    pub svd_fallback_condition: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerSpec {
    pub method: Method,
    pub kp: f64,
    pub kd: f64,
    pub newton: NewtonSettings,
    /// 2-step MLM: singular values below rank_tolerance * sigma_max count as zero.
    pub rank_tolerance: f64,
    /// 1-step MLM: above this estimated condition number the system is singular.
    pub singular_condition: f64,
}

/// Where the initial state comes from.
#[derive(Clone, Debug, PartialEq)]
pub struct InitialSpec {
    /// sigma(0): the rest configuration is translated rigidly to reach it.
    pub sigma: f64,
    /// An explicit descriptor state instead (checked against the constraint).
    pub q: Option<Vec<f64>>,
    pub qd: Option<Vec<f64>>,
}

/// How the two processes pace the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoopMode {
    /// Publish state i, wait for the command answering i, advance: deterministic.
    Lockstep,
    /// A fixed period h with absolute deadlines.
    Realtime,
}

impl LoopMode {
    pub fn key(self) -> &'static str {
        match self {
            LoopMode::Lockstep => "lockstep",
            LoopMode::Realtime => "realtime",
        }
    }
}

impl std::str::FromStr for LoopMode {
    type Err = String;
    fn from_str(s: &str) -> Result<LoopMode, String> {
        [LoopMode::Lockstep, LoopMode::Realtime]
            .into_iter()
            .find(|m| m.key() == s)
            .ok_or_else(|| format!("`{s}` is not a loop mode (lockstep, realtime)"))
    }
}

/// What the plant applies when no usable command arrived in time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SafeCommand {
    HoldLast,
    Zero,
    /// The static force that holds the system at rest against gravity.
    Gravity,
}

impl SafeCommand {
    pub fn key(self) -> &'static str {
        match self {
            SafeCommand::HoldLast => "hold-last",
            SafeCommand::Zero => "zero",
            SafeCommand::Gravity => "gravity",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopSpec {
    pub mode: LoopMode,
    /// Applied when a command is late (realtime mode).
    pub late_command: SafeCommand,
    /// Applied when the controller is gone or a command is rejected.
    pub safe_command: SafeCommand,
    /// |u| above this is rejected by the plant.
    pub actuator_limit: f64,
}

/// A checked scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Where it was read from (for messages).
    pub file: PathBuf,
    pub name: String,
    /// The model the controller believes.
    pub model: ModelSpec,
    /// The model the simulated plant integrates: `model` with the
    /// `[plant.model]` overrides, if any.
    pub plant_model: ModelSpec,
    pub task: Task,
    pub trajectory: Trajectory,
    pub controller: ControllerSpec,
    /// Control period (s).
    pub h: f64,
    /// Length of the run (s).
    pub horizon: f64,
    pub initial: InitialSpec,
    /// RK4 sub-steps of the plant per control period.
    pub plant_substeps: u32,
    pub control_loop: LoopSpec,
}

/// The coordinate set a scenario's states are expressed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CoordinateSet {
    Absolute,
    Relative,
    Natural,
    /// A model file's (natural coordinates, or its `[coordinates]` change).
    File,
    /// A URDF robot's joint coordinates.
    Joints,
}

impl CoordinateSet {
    pub fn key(self) -> &'static str {
        match self {
            CoordinateSet::Absolute => "absolute",
            CoordinateSet::Relative => "relative",
            CoordinateSet::Natural => "natural",
            CoordinateSet::File => "file",
            CoordinateSet::Joints => "joints",
        }
    }
}

impl Scenario {
    /// Reads and checks a scenario file (its model files from disk).
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        Self::load_with(path, &Disk)
    }

    /// Reads and checks a scenario file; `files` finds the model files it names.
    pub fn load_with(
        path: impl AsRef<Path>,
        files: &dyn FileSource,
    ) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_with(&text, path, files)
    }

    /// Checks a scenario given as TOML text; `file` names it in messages
    /// (and the model files it names are looked up from its folder on disk).
    pub fn from_toml(text: &str, file: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        Self::from_toml_with(text, file, &Disk)
    }

    /// Checks a scenario given as TOML text; `file` names it in messages
    /// and `files` finds the model files it names.
    pub fn from_toml_with(
        text: &str,
        file: impl AsRef<Path>,
        files: &dyn FileSource,
    ) -> Result<Scenario, ScenarioError> {
        validate::scenario(text, file.as_ref(), files)
    }

    pub fn model_kind(&self) -> &'static str {
        match self.model {
            ModelSpec::Chain { .. } => "chain",
            ModelSpec::Crane { .. } => "crane",
            ModelSpec::NChain { .. } => "nchain",
            ModelSpec::File { .. } => "file",
            ModelSpec::Robot { .. } => "urdf",
        }
    }

    /// The task's name: its key, or its name in the model file.
    pub fn task_key(&self) -> String {
        match (&self.model, self.task) {
            (ModelSpec::File { model }, Task::File(i)) => model
                .tasks
                .get(i)
                .map_or_else(|| "?".to_string(), |t| t.name.clone()),
            _ => self.task.key().to_string(),
        }
    }

    pub fn coordinate_set(&self) -> CoordinateSet {
        match self.model {
            ModelSpec::Chain {
                coordinates: ChainCoordinates::Absolute,
                ..
            }
            | ModelSpec::NChain { .. } => CoordinateSet::Absolute,
            ModelSpec::Chain {
                coordinates: ChainCoordinates::Relative,
                ..
            } => CoordinateSet::Relative,
            ModelSpec::Crane { .. } => CoordinateSet::Natural,
            ModelSpec::File { .. } => CoordinateSet::File,
            ModelSpec::Robot { .. } => CoordinateSet::Joints,
        }
    }

    /// n, m, l of the model.
    pub fn sizes(&self) -> Sizes {
        self.model().sizes()
    }

    /// True when the plant simulates other parameters than the controller believes.
    pub fn has_plant_overrides(&self) -> bool {
        match (&self.model, &self.plant_model) {
            // A plant's robot has no outputs (the task is the controller's):
            // only its equations can differ.
            (ModelSpec::Robot { model: a }, ModelSpec::Robot { model: b }) => {
                a.equations != b.equations
            }
            (a, b) => a != b,
        }
    }

    /// Number of control periods in the horizon.
    pub fn steps(&self) -> usize {
        (self.horizon / self.h).round() as usize
    }

    /// The controller's model M, C, Q, H, phi in the scenario's coordinates.
    pub fn model(&self) -> AnyModel {
        self.model.equations()
    }

    /// The model the simulated plant integrates.
    pub fn plant_equations(&self) -> AnyModel {
        self.plant_model.equations()
    }

    /// The servo constraint of the task.
    pub fn servo(&self) -> Servo {
        if let (Task::File(i), ModelSpec::File { model }) = (self.task, &self.model) {
            return model.servo(i, self.trajectory);
        }
        if let ModelSpec::Robot { model } = &self.model {
            return model.servo(self.trajectory);
        }
        let (row, weight) = match (self.task, &self.model) {
            (Task::Chain(task), ModelSpec::Chain { coordinates, .. }) => {
                let (row, w) = task.servo_row(*coordinates);
                (row.to_vec(), w)
            }
            (Task::Crane(task), _) => {
                let (row, w) = task.servo_row();
                (row.to_vec(), w)
            }
            (_, ModelSpec::NChain { params }) => (params.task_row(), 1.0),
            (Task::File(_) | Task::Robot, _) => (vec![1.0; self.sizes().n], 1.0),
            // Validation only builds matching pairs.
            (Task::Chain(task), _) => {
                let (row, w) = task.servo_row(ChainCoordinates::Absolute);
                (row.to_vec(), w)
            }
            (Task::RodTop, _) => (vec![0.0, 1.0, 0.0], 1.0),
        };
        Servo::single(&row, weight, self.trajectory)
    }

    /// The same scenario with another cell of the paper's tables.
    pub fn with_cell(
        &self,
        coordinates: ChainCoordinates,
        task: ChainTask,
        method: Method,
    ) -> Self {
        let mut s = self.clone();
        if let ModelSpec::Chain { params, .. } = self.model {
            s.model = ModelSpec::Chain {
                params,
                coordinates,
            };
        }
        if let ModelSpec::Chain { params, .. } = self.plant_model {
            s.plant_model = ModelSpec::Chain {
                params,
                coordinates,
            };
        }
        s.task = Task::Chain(task);
        s.controller.method = method;
        s.name = format!(
            "{}-{}-{}",
            coordinates_key(coordinates),
            task_key(task),
            method.key()
        );
        s
    }

    /// The unit of sigma, for messages: `rad` when every output is a
    /// revolute joint's angle, `m` when every one is a length (a prismatic
    /// joint, a frame's coordinate, the chain's and the crane's positions),
    /// empty when a robot's outputs mix the two.
    pub fn sigma_unit(&self) -> &'static str {
        let ModelSpec::Robot { model } = &self.model else {
            return "m";
        };
        let bodies = &model.equations.robot.bodies;
        let angle = |o: &crate::servo::Output| {
            o.frame.is_none()
                && o.row.iter().enumerate().any(|(j, v)| {
                    *v != 0.0
                        && bodies
                            .get(j)
                            .is_some_and(|b| b.kind == crate::model::urdf::JointKind::Revolute)
                })
        };
        let angles = model.outputs.iter().filter(|o| angle(o)).count();
        match angles {
            0 => "m",
            n if n == model.outputs.len() => "rad",
            _ => "",
        }
    }

    /// The initial descriptor state (q, q').
    pub fn initial_state(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.sizes().n;
        let qd = self.initial.qd.clone().unwrap_or_else(|| vec![0.0; n]);
        if let Some(q) = &self.initial.q {
            return (q.clone(), qd);
        }
        let (base, direction) = self.rest_and_translation();
        let servo = self.servo();
        let slope: f64 = (0..n).map(|j| servo.selection[(0, j)] * direction[j]).sum();
        // A model that cannot translate starts at its reference (validation
        // requires sigma(0) to be the reference's then).
        let shift = if slope == 0.0 {
            0.0
        } else {
            (self.initial.sigma - first_sigma(&servo, &base)) / slope
        };
        let q = base
            .iter()
            .zip(&direction)
            .map(|(b, d)| b + d * shift)
            .collect();
        (q, qd)
    }

    /// Rest configuration in descriptor coordinates and the direction of a rigid translation.
    pub(crate) fn rest_and_translation(&self) -> (Vec<f64>, Vec<f64>) {
        match self.model {
            ModelSpec::File { ref model } => (model.reference.clone(), model.translation.clone()),
            ModelSpec::Robot { ref model } => {
                (model.reference.clone(), vec![0.0; model.reference.len()])
            }
            ModelSpec::Chain {
                params,
                coordinates,
            } => {
                let base = coordinates.from_absolute(&rest_configuration(&params));
                let direction = match coordinates {
                    ChainCoordinates::Absolute => vec![1.0, 1.0, 1.0],
                    ChainCoordinates::Relative => vec![1.0, 0.0, 0.0],
                };
                (base.as_slice().to_vec(), direction)
            }
            ModelSpec::Crane { params } => (
                Crane { p: params }.rest_configuration().to_vec(),
                vec![1.0, 1.0, 0.0],
            ),
            ModelSpec::NChain { params } => (params.rest_configuration(), vec![1.0; params.masses]),
        }
    }

    /// The input that holds the rest configuration against gravity:
    /// H u balances Q - C - phi_q^T lambda in the least-squares sense.
    pub fn gravity_compensation(&self) -> Vec<f64> {
        let model = self.model();
        let Sizes { n, m, l } = model.sizes();
        let (q, _) = self.rest_and_translation();
        let mut data = ModelData::new(&model);
        data.dynamics(&model, &q, &vec![0.0; n]);
        // Solve [H  -phi_q^T] [u; lambda] = C - Q at rest.
        let mut a = DMatrix::<f64>::zeros(n, l + m);
        a.columns_mut(0, l).copy_from(&data.input);
        a.columns_mut(l, m)
            .copy_from(&(-data.constraint_jacobian.transpose()));
        let rhs: DVector<f64> = &data.coupling - &data.applied;
        let x = (a.transpose() * &a)
            .lu()
            .solve(&(a.transpose() * rhs))
            .unwrap_or_else(|| DVector::zeros(l + m));
        x.rows(0, l).iter().copied().collect()
    }
}

/// sigma of the servo constraint's first row at q, t = 0 (the row the
/// initial translation sets).
pub(crate) fn first_sigma(servo: &Servo, q: &[f64]) -> f64 {
    let mut sigma = vec![0.0; servo.rows()];
    servo.sigma(q, 0.0, &mut sigma);
    sigma[0]
}

pub(crate) fn coordinates_key(c: ChainCoordinates) -> &'static str {
    match c {
        ChainCoordinates::Absolute => "absolute",
        ChainCoordinates::Relative => "relative",
    }
}

pub(crate) fn task_key(t: ChainTask) -> &'static str {
    Task::Chain(t).key()
}

#[cfg(test)]
mod tests;
