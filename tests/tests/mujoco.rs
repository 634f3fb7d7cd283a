//! The URDF dynamics against MuJoCo 4.2 (the `mujoco` wheel,
//! tests/python/mujoco_reference.py), loading each URDF of models/urdf/
//! with MuJoCo's own importer, at 100 random states each: the joint-space
//! mass matrix, the bias forces C(q, q') q' + g(q) and the joint dampers'
//! forces, to 1e-10 relative to the largest entry of each. This is the
//! model a MuJoCo plant would integrate; what MuJoCo adds on its own is
//! checked too: no armature; a friction loss equal to the URDF's
//! `<dynamics friction>` (which this project's model leaves out); and the
//! joint limits MuJoCo's importer turns on (enforced in its steps, not in
//! M or the bias) are listed. A plant built on it must switch both off.
//!
//! Needs `mujoco==4.2.0` in the Python of `ctc_tests::python()`: `./test.sh`
//! installs it into target/venv; without it the test fails and says so.

use ctc_shared::model::urdf::{bias, crba, parse, Robot, Workspace};
use ctc_tests::reference::{self, matrix, numbers, urdf_path, Comparison};
use serde_json::{json, Value};

const STATES: usize = 100;
const TOLERANCE: f64 = 1e-10;

/// MuJoCo's answer to `request`.
fn mujoco(request: &Value) -> Value {
    reference::answer("mujoco", "mujoco==4.2.0", "mujoco_reference.py", request)
}

/// Compares one URDF; returns the comparison and the joints MuJoCo
/// imported as limited.
fn compare_with_mujoco(file: &str, seed: u64) -> (Comparison, Vec<String>) {
    let path = urdf_path(file);
    let text = std::fs::read_to_string(&path).expect("the URDF reads");
    let robot = Robot::from_urdf(file, &text).unwrap_or_else(|e| panic!("{e}"));
    let description = parse(file, &text).unwrap_or_else(|e| panic!("{e}"));
    let n = robot.dofs();
    let states = reference::random_states(&robot, seed, STATES);
    let request = json!({
        "urdf": path,
        "states": states
            .iter()
            .map(|(q, v)| json!({"q": reference::by_name(&robot, q), "v": reference::by_name(&robot, v)}))
            .collect::<Vec<_>>(),
    });
    let theirs = mujoco(&request);
    assert_eq!(
        numbers(&theirs["gravity"]),
        robot.gravity.to_vec(),
        "{file}: gravity"
    );
    // MuJoCo's dof a is our body perm[a].
    let names: Vec<String> = theirs["joints"]
        .as_array()
        .expect("joints")
        .iter()
        .map(|j| j.as_str().expect("a name").to_string())
        .collect();
    let perm: Vec<usize> = names
        .iter()
        .map(|name| {
            robot
                .joint(name)
                .unwrap_or_else(|| panic!("{file}: MuJoCo's joint `{name}` is not ours"))
        })
        .collect();
    assert_eq!(perm.len(), n, "{file}: the number of joints");
    let mut cmp = Comparison::new(TOLERANCE);
    let dof = |name: &str, field: &str| theirs["dofs"][name][field].clone();
    let mut limited = Vec::new();
    for (a, name) in names.iter().enumerate() {
        let body = &robot.bodies[perm[a]];
        cmp.check(
            "damping",
            0,
            &[body.damping],
            &[dof(name, "damping").as_f64().expect("damping")],
        );
        // Nothing MuJoCo adds on its own: no armature; its friction loss
        // is the URDF's <dynamics friction>, which our model leaves out
        // (`Robot::notes`) and a MuJoCo plant must switch off.
        cmp.check(
            "armature",
            0,
            &[0.0],
            &[dof(name, "armature").as_f64().expect("armature")],
        );
        let friction = description
            .joints
            .iter()
            .find(|j| j.name == *name)
            .map_or(0.0, |j| j.friction);
        cmp.check(
            "frictionloss = URDF friction",
            0,
            &[friction],
            &[dof(name, "frictionloss").as_f64().expect("frictionloss")],
        );
        if dof(name, "limited").as_bool().expect("limited") {
            limited.push(name.clone());
        }
    }
    let mut ws = Workspace::<f64, 16>::new();
    let (mut mass, mut nle) = (vec![0.0; n * n], vec![0.0; n]);
    for (s, ((q, v), state)) in states
        .iter()
        .zip(theirs["states"].as_array().expect("states"))
        .enumerate()
    {
        let vector = |x: &[f64]| perm.iter().map(|&i| x[i]).collect::<Vec<_>>();
        crba(&robot, &mut ws, q, &mut mass);
        let ours_mass: Vec<f64> = (0..n)
            .flat_map(|a| (0..n).map(move |b| (a, b)))
            .map(|(a, b)| mass[perm[b] * n + perm[a]])
            .collect();
        cmp.check("M", s, &ours_mass, &matrix(&state["mass"]).concat());
        bias(&robot, &mut ws, q, v, &mut nle);
        cmp.check("C q' + g", s, &vector(&nle), &numbers(&state["bias"]));
        let dampers: Vec<f64> = robot
            .bodies
            .iter()
            .zip(v)
            .map(|(b, v)| -b.damping * v)
            .collect();
        cmp.check("dampers", s, &vector(&dampers), &numbers(&state["passive"]));
    }
    (cmp, limited)
}

#[test]
fn urdf_dynamics_match_mujoco() {
    reference::over_urdfs(300, |file, seed| {
        let (cmp, limited) = compare_with_mujoco(file, seed);
        let limited = if limited.is_empty() {
            "none".to_string()
        } else {
            limited.join(", ")
        };
        (cmp, format!("; limited by MuJoCo's import: {limited}"))
    });
}
