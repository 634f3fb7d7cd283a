//! Comparisons with reference implementations outside this project
//! (Pinocchio, MuJoCo): a Python script of tests/python/ answers a JSON
//! request on stdin with JSON on stdout, and the worst relative error of
//! each quantity is kept.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use ctc_bench::lcg::Lcg;
use ctc_shared::model::urdf::{JointKind, Robot};
use serde_json::{json, Value};

use crate::python;

/// `count` states (q, q') of `robot` from `seed`: angles in [-pi, pi],
/// prismatic joints in [-1, 1] m, velocities in [-2, 2].
pub fn random_states(robot: &Robot, seed: u64, count: usize) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut rng = Lcg(seed);
    (0..count)
        .map(|_| {
            let q = robot
                .bodies
                .iter()
                .map(|b| match b.kind {
                    JointKind::Revolute => std::f64::consts::PI * rng.uniform(),
                    JointKind::Prismatic => rng.uniform(),
                })
                .collect();
            let v = (0..robot.dofs()).map(|_| 2.0 * rng.uniform()).collect();
            (q, v)
        })
        .collect()
}

/// x (one value per moving joint, in body order) as {joint name: value}:
/// the references number their joints in their own order.
pub fn by_name(robot: &Robot, x: &[f64]) -> Value {
    robot
        .bodies
        .iter()
        .zip(x)
        .map(|(b, x)| (b.joint.clone(), json!(x)))
        .collect::<serde_json::Map<_, _>>()
        .into()
}

/// A URDF of models/urdf/.
pub fn urdf_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../models/urdf")
        .join(name)
}

/// The answer of tests/python/`script` to `request`, after checking that
/// the test Python imports `module` (installed as `package` by ./test.sh):
/// without it the test fails and says how to install it.
pub fn answer(module: &str, package: &str, script: &str, request: &Value) -> Value {
    let python = python();
    let check = Command::new(&python)
        .args(["-c", &format!("import {module}")])
        .output()
        .unwrap_or_else(|e| panic!("{} does not run ({e}): run ./test.sh", python.display()));
    assert!(
        check.status.success(),
        "{} lacks {module} ({package}): run ./test.sh, which installs it into target/venv\n{}",
        python.display(),
        String::from_utf8_lossy(&check.stderr)
    );
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("python")
        .join(script);
    let mut child = Command::new(&python)
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python starts");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(request.to_string().as_bytes())
        .expect("request written");
    let output = child.wait_with_output().expect("python ends");
    assert!(
        output.status.success(),
        "{} failed:\n{}",
        script.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout)
        .unwrap_or_else(|e| panic!("{} writes no JSON: {e}", script.display()))
}

/// The URDFs both references check: every file of models/urdf/.
pub const URDFS: [&str; 6] = [
    "double_pendulum.urdf",
    "ur5.urdf",
    "panda.urdf",
    "cart_pendulum.urdf",
    "four_bar.urdf",
    "gantry_crane.urdf",
];

/// `compare` on each of `URDFS` (seeded `seed + k`, the k-th file), its
/// worst errors printed with what else it says; fails listing the first
/// 20 comparisons beyond their tolerance.
pub fn over_urdfs(seed: u64, compare: impl Fn(&str, u64) -> (Comparison, String)) {
    let mut failures = Vec::new();
    for (k, file) in URDFS.into_iter().enumerate() {
        let (cmp, also) = compare(file, seed + k as u64);
        let worst: Vec<String> = cmp
            .worst
            .iter()
            .map(|(what, e)| format!("{what} {e:.1e}"))
            .collect();
        println!("{file}: worst relative errors: {}{also}", worst.join(", "));
        failures.extend(
            cmp.failures
                .iter()
                .map(|f| format!("{file}: {f} (tolerance {:e})", cmp.tolerance)),
        );
    }
    let shown: Vec<&String> = failures.iter().take(20).collect();
    assert!(
        failures.is_empty(),
        "{} comparisons beyond their tolerance:\n{shown:#?}",
        failures.len()
    );
}

pub fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("an array")
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

pub fn matrix(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().expect("rows").iter().map(numbers).collect()
}

/// The worst relative error of each quantity, and the failures beyond
/// `tolerance`.
pub struct Comparison {
    pub tolerance: f64,
    pub worst: std::collections::BTreeMap<String, f64>,
    pub failures: Vec<String>,
}

impl Comparison {
    pub fn new(tolerance: f64) -> Self {
        Comparison {
            tolerance,
            worst: Default::default(),
            failures: Vec::new(),
        }
    }

    /// `ours` against `theirs`, relative to the largest |entry| of theirs.
    pub fn check(&mut self, what: &str, state: usize, ours: &[f64], theirs: &[f64]) {
        assert_eq!(ours.len(), theirs.len(), "{what}: shapes");
        let scale = theirs.iter().fold(f64::MIN_POSITIVE, |a, x| a.max(x.abs()));
        let error = ours
            .iter()
            .zip(theirs)
            .fold(0.0_f64, |a, (x, y)| a.max((x - y).abs()));
        let relative = error / scale;
        let worst = self.worst.entry(what.to_string()).or_insert(0.0);
        *worst = worst.max(relative);
        if relative.is_nan() || relative > self.tolerance {
            self.failures.push(format!(
                "{what} at state {state}: max error {error:.3e}, {relative:.3e} of {scale:.3e}"
            ));
        }
    }
}
