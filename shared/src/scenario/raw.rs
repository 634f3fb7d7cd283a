//! The scenario file as written: every field optional, unknown fields refused.
//! `super::validate` turns it into a checked `Scenario`.

use serde::Deserialize;

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    pub name: Option<String>,
    pub model: Option<RawModel>,
    pub task: Option<RawTask>,
    pub trajectory: Option<RawTrajectory>,
    pub controller: Option<RawController>,
    pub timing: Option<RawTiming>,
    pub initial: Option<RawInitial>,
    pub plant: Option<RawPlant>,
    #[serde(rename = "loop")]
    pub control_loop: Option<RawLoop>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
#[derive(Clone)]
pub struct RawModel {
    pub kind: Option<String>,
    /// A model file, relative to the scenario's folder or one above it.
    pub file: Option<String>,
    /// A URDF file, found as model files are.
    pub urdf: Option<String>,
    /// What a URDF does not say (`[model.robot]`).
    pub robot: Option<RawRobot>,
    pub coordinates: Option<String>,
    // chain
    pub m1: Option<f64>,
    pub m2: Option<f64>,
    pub m3: Option<f64>,
    pub k: Option<f64>,
    pub d: Option<f64>,
    pub l23: Option<f64>,
    // nchain
    pub masses: Option<i64>,
    pub mass: Option<f64>,
    pub rod: Option<f64>,
    // crane
    pub mc: Option<f64>,
    pub mp: Option<f64>,
    pub length: Option<f64>,
    // both
    pub g: Option<f64>,
}

/// `[model.robot]`: what the scenario adds to a URDF.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRobot {
    /// Moving joints held at zero (merged as fixed joints).
    pub locked: Option<Vec<String>>,
    /// The actuated joints, in input order.
    pub actuated: Option<Vec<String>>,
    /// The configuration at t = 0, one value per moving joint.
    pub reference: Option<Vec<f64>>,
    pub springs: Option<Vec<RawSpring>>,
    pub closures: Option<Vec<RawClosure>>,
    pub outputs: Option<Vec<RawRobotOutput>>,
}

/// `[[model.robot.closures]]`: two frames held together.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawClosure {
    pub frames: Option<Vec<String>>,
    pub along: Option<Vec<String>>,
    pub distance: Option<f64>,
}

/// `[[model.robot.springs]]`: a spring and damper on one joint.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSpring {
    pub joint: Option<String>,
    pub stiffness: Option<f64>,
    pub rest: Option<f64>,
    pub damping: Option<f64>,
}

/// `[[model.robot.outputs]]`: one servo output.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRobotOutput {
    pub name: Option<String>,
    /// A joint's value.
    pub joint: Option<String>,
    /// A frame origin's coordinate in the world (with `coordinate` or `along`).
    pub frame: Option<String>,
    pub coordinate: Option<String>,
    pub along: Option<Vec<f64>>,
    pub weight: Option<f64>,
    pub hold: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTask {
    pub kind: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTrajectory {
    pub kind: Option<String>,
    pub from: Option<f64>,
    pub to: Option<f64>,
    pub start: Option<f64>,
    pub duration: Option<f64>,
    pub offset: Option<f64>,
    pub amplitude: Option<f64>,
    pub frequency: Option<f64>,
    pub value: Option<f64>,
    pub order: Option<i64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawController {
    pub method: Option<String>,
    pub kp: Option<f64>,
    pub kd: Option<f64>,
    pub newton_tolerance: Option<f64>,
    pub newton_max_iterations: Option<i64>,
    pub svd_fallback_condition: Option<f64>,
    pub rank_tolerance: Option<f64>,
    pub singular_condition: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTiming {
    pub h: Option<f64>,
    pub horizon: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawInitial {
    pub sigma: Option<f64>,
    pub q: Option<Vec<f64>>,
    pub qd: Option<Vec<f64>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlant {
    pub substeps: Option<i64>,
    /// Parameters the simulated plant has instead of the model's.
    pub model: Option<RawModel>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLoop {
    pub mode: Option<String>,
    pub late_command: Option<String>,
    pub safe_command: Option<String>,
    pub actuator_limit: Option<f64>,
}
