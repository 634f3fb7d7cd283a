//! A model file as written (TOML): every field optional, unknown fields
//! refused. `super::build` checks it and builds the natural-coordinate model.

use std::collections::BTreeMap;

use serde::Deserialize;

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawModelFile {
    pub name: Option<String>,
    pub description: Option<String>,
    /// m/s^2 along -y.
    pub gravity: Option<f64>,
    /// The rigid motion [dx, dy] of every free point that `initial.sigma` shifts along.
    pub translation: Option<Vec<f64>>,
    #[serde(default)]
    pub points: Vec<RawPoint>,
    #[serde(default)]
    pub bars: Vec<RawBar>,
    #[serde(default)]
    pub distances: Vec<RawDistance>,
    #[serde(default)]
    pub sliders: Vec<RawSlider>,
    #[serde(default)]
    pub linear_constraints: Vec<RawLinearConstraint>,
    #[serde(default)]
    pub springs: Vec<RawSpring>,
    #[serde(default)]
    pub dampers: Vec<RawDamper>,
    #[serde(default)]
    pub torsion_springs: Vec<RawTorsionSpring>,
    #[serde(default)]
    pub torsion_dampers: Vec<RawTorsionDamper>,
    #[serde(default)]
    pub actuators: Vec<RawActuator>,
    #[serde(default)]
    pub outputs: Vec<RawOutput>,
    #[serde(default)]
    pub tasks: Vec<RawTask>,
    pub coordinates: Option<RawCoordinates>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPoint {
    pub name: Option<String>,
    /// Position [x, y] in the reference configuration.
    pub at: Option<Vec<f64>>,
    /// The coordinates that move: ["x", "y"] (default), ["x"], ["y"] or [] (fixed to the ground).
    pub free: Option<Vec<String>>,
    /// A point mass (kg).
    pub mass: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBar {
    pub name: Option<String>,
    pub points: Option<Vec<String>>,
    pub mass: Option<f64>,
    /// Moment of inertia about the centre of mass (kg m^2).
    pub inertia: Option<f64>,
    /// Centre of mass along the bar from its first point, as a fraction of its length.
    pub center: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDistance {
    pub points: Option<Vec<String>>,
    pub length: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSlider {
    pub point: Option<String>,
    /// The guide line through these two points.
    pub line: Option<Vec<String>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLinearConstraint {
    pub combination: Option<BTreeMap<String, f64>>,
    pub value: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSpring {
    pub points: Option<Vec<String>>,
    pub coordinate: Option<String>,
    pub k: Option<f64>,
    /// Natural length between the points (m); 0 is the linear spring k (p_a - p_b).
    pub length: Option<f64>,
    /// Coordinate spring: the value at which it is relaxed.
    pub rest: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDamper {
    pub points: Option<Vec<String>>,
    pub coordinate: Option<String>,
    pub c: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTorsionSpring {
    pub bars: Option<Vec<String>>,
    pub k: Option<f64>,
    /// Relative angle (rad) at which it is relaxed.
    pub angle: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTorsionDamper {
    pub bars: Option<Vec<String>>,
    pub c: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawActuator {
    pub name: Option<String>,
    /// A force on this coordinate.
    pub force: Option<String>,
    /// A tension pulling these two points toward each other.
    pub along: Option<Vec<String>>,
    /// A torque on this bar (counter-clockwise positive).
    pub torque: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawOutput {
    pub name: Option<String>,
    pub coordinate: Option<String>,
    pub combination: Option<BTreeMap<String, f64>>,
    /// sigma = s q - weight z_d(t).
    pub weight: Option<f64>,
    /// sigma = s q - hold: the output stays at this value instead.
    pub hold: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTask {
    pub name: Option<String>,
    pub outputs: Option<Vec<String>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCoordinates {
    /// Names of the descriptor coordinates q.
    pub names: Option<Vec<String>>,
    /// q_file = t q + c: one row per natural coordinate.
    pub t: Option<Vec<Vec<f64>>>,
    pub c: Option<Vec<f64>>,
}
