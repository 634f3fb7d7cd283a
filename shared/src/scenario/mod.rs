//! Scenarios: one control experiment, read from a TOML file and checked
//! field by field. `examples` in the repository's `scenarios/` folder.

mod error;
mod raw;
mod table;
mod validate;

use std::path::{Path, PathBuf};

use crate::benchmark::{rest_configuration, ChainCoordinates, ChainParameters, ChainTask};
use crate::crane::{Crane, CraneParameters, CraneTask};
use crate::linalg::Vector;
use crate::model::Model;
use crate::servo::{LinearServo, ServoConstraint};
use crate::system::{AnyModel, Servo, N};
use crate::trajectory::Trajectory;

pub use error::ScenarioError;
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

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ModelSpec {
    Chain {
        params: ChainParameters,
        coordinates: ChainCoordinates,
    },
    Crane {
        params: CraneParameters,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Task {
    Chain(ChainTask),
    Crane(CraneTask),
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
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitialSpec {
    /// sigma(0): the rest configuration is translated rigidly to reach it.
    pub sigma: f64,
    /// An explicit descriptor state instead (checked against the constraint).
    pub q: Option<Vector<N>>,
    pub qd: Option<Vector<N>>,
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
    pub model: ModelSpec,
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
}

impl CoordinateSet {
    pub fn key(self) -> &'static str {
        match self {
            CoordinateSet::Absolute => "absolute",
            CoordinateSet::Relative => "relative",
            CoordinateSet::Natural => "natural",
        }
    }
}

impl Scenario {
    /// Reads and checks a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// Checks a scenario given as TOML text; `file` names it in messages.
    pub fn from_toml(text: &str, file: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        validate::scenario(text, file.as_ref())
    }

    pub fn model_kind(&self) -> &'static str {
        match self.model {
            ModelSpec::Chain { .. } => "chain",
            ModelSpec::Crane { .. } => "crane",
        }
    }

    pub fn coordinate_set(&self) -> CoordinateSet {
        match self.model {
            ModelSpec::Chain {
                coordinates: ChainCoordinates::Absolute,
                ..
            } => CoordinateSet::Absolute,
            ModelSpec::Chain {
                coordinates: ChainCoordinates::Relative,
                ..
            } => CoordinateSet::Relative,
            ModelSpec::Crane { .. } => CoordinateSet::Natural,
        }
    }

    /// Number of control periods in the horizon.
    pub fn steps(&self) -> usize {
        (self.horizon / self.h).round() as usize
    }

    /// The controller's model M, C, Q, H, phi in the scenario's coordinates.
    pub fn model(&self) -> AnyModel {
        match self.model {
            ModelSpec::Chain {
                params,
                coordinates,
            } => AnyModel::Linear(coordinates.model(&params)),
            ModelSpec::Crane { params } => AnyModel::Crane(Crane { p: params }),
        }
    }

    /// The servo constraint of the task.
    pub fn servo(&self) -> Servo {
        let (selection, weight) = match (self.task, self.model) {
            (Task::Chain(task), ModelSpec::Chain { coordinates, .. }) => {
                task.servo_row(coordinates)
            }
            (Task::Crane(task), _) => task.servo_row(),
            // Validation only builds matching pairs.
            (Task::Chain(task), ModelSpec::Crane { .. }) => {
                task.servo_row(ChainCoordinates::Absolute)
            }
        };
        LinearServo {
            selection,
            weights: Vector::<1>::new(weight),
            desired: self.trajectory,
        }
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

    /// The initial descriptor state (q, q').
    pub fn initial_state(&self) -> (Vector<N>, Vector<N>) {
        let qd = self.initial.qd.unwrap_or_else(Vector::zeros);
        if let Some(q) = self.initial.q {
            return (q, qd);
        }
        let (base, direction) = self.rest_and_translation();
        let servo = self.servo();
        let slope = (servo.jacobian(&base, 0.0) * direction)[0];
        let shift = (self.initial.sigma - servo.sigma(&base, 0.0)[0]) / slope;
        (base + direction * shift, qd)
    }

    /// Rest configuration in descriptor coordinates and the direction of a rigid translation.
    pub(crate) fn rest_and_translation(&self) -> (Vector<N>, Vector<N>) {
        match self.model {
            ModelSpec::Chain {
                params,
                coordinates,
            } => {
                let base = coordinates.from_absolute(&rest_configuration(&params));
                let direction = match coordinates {
                    ChainCoordinates::Absolute => Vector::<3>::new(1.0, 1.0, 1.0),
                    ChainCoordinates::Relative => Vector::<3>::new(1.0, 0.0, 0.0),
                };
                (base, direction)
            }
            ModelSpec::Crane { params } => (
                Crane { p: params }.rest_configuration(),
                Vector::<3>::new(1.0, 1.0, 0.0),
            ),
        }
    }

    /// The input that holds the rest configuration against gravity:
    /// H u balances Q - C - phi_q^T lambda in the least-squares sense.
    pub fn gravity_compensation(&self) -> Vector<1> {
        let model = self.model();
        let (q, _) = self.rest_and_translation();
        let (h, phi_q) = (model.input_matrix(&q), model.constraint_jacobian(&q));
        // Solve [H  -phi_q^T] [u; lambda] = C - Q at rest.
        let a =
            nalgebra::SMatrix::<f64, 3, 2>::from_columns(&[h.column(0).into(), -phi_q.transpose()]);
        let rhs = model.coupling_forces(&q, &Vector::zeros()) - model.applied_forces(&q);
        let x = (a.transpose() * a)
            .lu()
            .solve(&(a.transpose() * rhs))
            .unwrap_or_else(nalgebra::Vector2::zeros);
        Vector::<1>::new(x[0])
    }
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
