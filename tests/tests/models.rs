//! The models of issue 9: every derivative `ModelData` takes by automatic
//! differentiation against central finite differences of the model's own
//! f64 equations, for every shipped model and a test-only nonlinear one;
//! the N-mass chain at N = 3 against the paper's chain; and a plant that
//! differs from the controller's model (it must show).

use ctc_bench::lcg::Lcg;
use ctc_shared::model::urdf::{Closure, ClosureKind, Robot, UrdfModel};
use ctc_shared::model::{Equations, ModelData, Real, Sizes, Structure};
use ctc_shared::scenario::{Letter, Method, ModelSpec, Scenario};
use ctc_shared::AnyModel;
use ctc_tests::document;
use nalgebra::DMatrix;

// ------------------------------------------------- the f64 equations, plainly

fn mass_of(model: &impl Equations, q: &[f64]) -> Vec<f64> {
    let n = model.sizes().n;
    let mut out = vec![0.0; n * n];
    model.mass(q, &mut out);
    out
}

fn coupling_of(model: &impl Equations, q: &[f64], qd: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; model.sizes().n];
    model.coupling(q, qd, &mut out);
    out
}

fn inverse_dynamics_of(model: &impl Equations, q: &[f64], qd: &[f64], a: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; model.sizes().n];
    model.inverse_dynamics(q, qd, a, &mut out);
    out
}

fn applied_of(model: &impl Equations, q: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; model.sizes().n];
    model.applied(q, &mut out);
    out
}

fn input_of(model: &impl Equations, q: &[f64]) -> Vec<f64> {
    let Sizes { n, l, .. } = model.sizes();
    let mut out = vec![0.0; n * l];
    model.input(q, &mut out);
    out
}

fn constraint_of(model: &impl Equations, q: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; model.sizes().m];
    model.constraint(q, &mut out);
    out
}

/// A column-major r x c matrix times a vector.
fn times(a: &[f64], rows: usize, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; rows];
    for (j, xj) in x.iter().enumerate() {
        for (i, yi) in y.iter_mut().enumerate() {
            *yi += a[j * rows + i] * xj;
        }
    }
    y
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn shifted(x: &[f64], direction: &[f64], step: f64) -> Vec<f64> {
    x.iter().zip(direction).map(|(x, d)| x + step * d).collect()
}

fn unit(n: usize, j: usize) -> Vec<f64> {
    let mut e = vec![0.0; n];
    e[j] = 1.0;
    e
}

// ---------------------------------------------------- finite differences
//
// Central differences have even error expansions, D(e) = f' + c2 e^2 +
// c4 e^4 + ..., so one Richardson step R = (4 D(e/2) - D(e)) / 3 leaves
// O(e^4). With e = 1e-2 on states of size ~1: the truncation is ~1e-8 |f^(5)|
// (first derivatives) or |f^(6)| (second), the rounding ~eps |f| / e =
// 2e-14 |f| (first) and ~eps |f| / e^2 = 2e-12 |f| (second). `TOLERANCE`
// below allows 1e-7 relative to 1 + max |FD|: ten times the worst of these
// for the smooth models here, and a million times below a 10 % error.

const STEP: f64 = 1e-2;
const TOLERANCE: f64 = 1e-7;

fn richardson(d: impl Fn(f64) -> f64) -> f64 {
    (4.0 * d(STEP / 2.0) - d(STEP)) / 3.0
}

/// d f / dx (rows: outputs, columns: x), f: R^k -> R^r.
fn jacobian_fd(f: &dyn Fn(&[f64]) -> Vec<f64>, x: &[f64]) -> DMatrix<f64> {
    let rows = f(x).len();
    let mut jac = DMatrix::zeros(rows, x.len());
    for j in 0..x.len() {
        let e = unit(x.len(), j);
        for i in 0..rows {
            jac[(i, j)] =
                richardson(|s| (f(&shifted(x, &e, s))[i] - f(&shifted(x, &e, -s))[i]) / (2.0 * s));
        }
    }
    jac
}

/// d^2/ds^2 f(x + s d) at s = 0.
fn second_along_fd(f: &dyn Fn(&[f64]) -> Vec<f64>, x: &[f64], d: &[f64]) -> Vec<f64> {
    let rows = f(x).len();
    (0..rows)
        .map(|i| {
            richardson(|s| {
                (f(&shifted(x, d, s))[i] - 2.0 * f(x)[i] + f(&shifted(x, d, -s))[i]) / (s * s)
            })
        })
        .collect()
}

/// The Hessian of a scalar g at x.
fn hessian_fd(g: &dyn Fn(&[f64]) -> f64, x: &[f64]) -> DMatrix<f64> {
    let n = x.len();
    DMatrix::from_fn(n, n, |i, j| {
        let (ei, ej) = (unit(n, i), unit(n, j));
        richardson(|s| {
            let at = |a: f64, b: f64| g(&shifted(&shifted(x, &ei, a), &ej, b));
            (at(s, s) - at(s, -s) - at(-s, s) + at(-s, -s)) / (4.0 * s * s)
        })
    })
}

// -------------------------------------------------------------- the check

/// Compares everything `ModelData` gives at `states` random states with
/// the f64 equations; returns the failures ("quantity: error vs scale").
fn check_model(model: &impl Equations, seed: u64, states: usize) -> Vec<String> {
    check_model_with_margin(model, seed, states).0
}

/// `check_model_with_margin` at states within `radius` of `center`.
fn check_model_with_margin(model: &impl Equations, seed: u64, states: usize) -> (Vec<String>, f64) {
    let n = model.sizes().n;
    check_model_around(model, &vec![0.0; n], 1.0, seed, states)
}

/// `check_model`, and the largest max |AD - FD| / scale of a derivative
/// (not of the values) over all states: the margin left below `TOLERANCE`.
/// The positions are drawn within `radius` of `center` (a machine with
/// bars and torques is singular where a bar's two points meet: a finite
/// difference there measures the singularity, not the derivative).
fn check_model_around(
    model: &impl Equations,
    center: &[f64],
    radius: f64,
    seed: u64,
    states: usize,
) -> (Vec<String>, f64) {
    let Sizes { n, m, l } = model.sizes();
    let mut rng = Lcg(seed);
    let mut data = ModelData::new(model);
    let mut failures = Vec::new();
    let mut worst = 0.0_f64;
    let mut compare = |what: &str, state: usize, ad: &[f64], fd: &[f64], tolerance: f64| {
        assert_eq!(ad.len(), fd.len(), "{what}: shapes");
        let error = ad
            .iter()
            .zip(fd)
            .fold(0.0_f64, |a, (x, y)| a.max((x - y).abs()));
        let scale = 1.0 + fd.iter().fold(0.0_f64, |a, y| a.max(y.abs()));
        if tolerance == TOLERANCE {
            worst = worst.max(error / scale);
        }
        // NaN fails too.
        if error.is_nan() || error > tolerance * scale {
            failures.push(format!(
                "{what} at state {state}: max |AD - FD| = {error:.3e}, scale {scale:.3e}"
            ));
        }
    };
    for state in 0..states {
        let q: Vec<f64> = rng
            .vector(n, radius)
            .iter()
            .zip(center)
            .map(|(d, c)| c + d)
            .collect();
        let qd = rng.vector(n, 1.0);
        let v = rng.vector(n, 1.0);
        let u = rng.vector(l, 1.0);
        let lambda = rng.vector(m, 1.0);
        data.dynamics(model, &q, &qd);
        data.newton_derivatives(model, &q, &qd, &v, &u, &lambda);

        // The values, and with them every `Structure` claim of a constant
        // term (evaluated once at construction): exact up to summation order.
        let exact = 1e-13;
        compare("M", state, data.mass.as_slice(), &mass_of(model, &q), exact);
        compare(
            "C",
            state,
            data.coupling.as_slice(),
            &coupling_of(model, &q, &qd),
            exact,
        );
        compare(
            "Q",
            state,
            data.applied.as_slice(),
            &applied_of(model, &q),
            exact,
        );
        compare(
            "H",
            state,
            data.input.as_slice(),
            &input_of(model, &q),
            exact,
        );
        compare(
            "phi",
            state,
            data.constraint.as_slice(),
            &constraint_of(model, &q),
            exact,
        );

        let phi = |x: &[f64]| constraint_of(model, x);
        let fd = jacobian_fd(&phi, &q);
        compare(
            "phi_q",
            state,
            data.constraint_jacobian.as_slice(),
            fd.as_slice(),
            TOLERANCE,
        );
        // gamma = (d/dt phi_q) q' = d^2/ds^2 phi(q + s q').
        let fd = second_along_fd(&phi, &q, &qd);
        compare(
            "gamma",
            state,
            data.constraint_bias.as_slice(),
            &fd,
            TOLERANCE,
        );

        let fd = jacobian_fd(&|x| coupling_of(model, x, &qd), &q);
        compare(
            "dC/dq",
            state,
            data.coupling_q.as_slice(),
            fd.as_slice(),
            TOLERANCE,
        );
        let fd = jacobian_fd(&|x| coupling_of(model, &q, x), &qd);
        compare(
            "dC/dq'",
            state,
            data.coupling_qd.as_slice(),
            fd.as_slice(),
            TOLERANCE,
        );
        let fd = jacobian_fd(&|x| applied_of(model, x), &q);
        compare(
            "dQ/dq",
            state,
            data.applied_q.as_slice(),
            fd.as_slice(),
            TOLERANCE,
        );
        let fd = jacobian_fd(&|x| times(&mass_of(model, x), n, &v), &q);
        compare(
            "d(M v)/dq",
            state,
            data.mass_action_q.as_slice(),
            fd.as_slice(),
            TOLERANCE,
        );
        let fd = jacobian_fd(&|x| times(&input_of(model, x), n, &u), &q);
        compare(
            "d(H u)/dq",
            state,
            data.input_action_q.as_slice(),
            fd.as_slice(),
            TOLERANCE,
        );
        // d(phi_q^T lambda)/dq: the Hessian of lambda . phi.
        let fd = hessian_fd(&|x| dot(&lambda, &constraint_of(model, x)), &q);
        compare(
            "d(phi_q^T lambda)/dq",
            state,
            data.constraint_force_q.as_slice(),
            fd.as_slice(),
            TOLERANCE,
        );

        // The inverse dynamics at a = v against M v + C - Q (for a URDF
        // robot: Newton-Euler with the acceleration against CRBA and
        // Newton-Euler without), and backward Euler's derivatives from it.
        let composed: Vec<f64> = times(&mass_of(model, &q), n, &v)
            .iter()
            .zip(coupling_of(model, &q, &qd))
            .zip(applied_of(model, &q))
            .map(|((mv, c), f)| mv + c - f)
            .collect();
        compare(
            "M a + C - Q",
            state,
            &inverse_dynamics_of(model, &q, &qd, &v),
            &composed,
            1e-12,
        );
        data.inverse_dynamics_derivatives(model, &q, &qd, &v, &u, &lambda);
        let fd = jacobian_fd(&|x| inverse_dynamics_of(model, x, &qd, &v), &q);
        compare(
            "d(M a + C - Q)/dq",
            state,
            data.dynamics_q.as_slice(),
            fd.as_slice(),
            TOLERANCE,
        );
        let fd = jacobian_fd(&|x| inverse_dynamics_of(model, &q, x, &v), &qd);
        compare(
            "d(M a + C - Q)/dq'",
            state,
            data.coupling_qd.as_slice(),
            fd.as_slice(),
            TOLERANCE,
        );
    }
    (failures, worst)
}

// ------------------------------------------------ a test-only nonlinear model

/// A planar two-link arm in joint angles q = [theta1, theta2]: point masses
/// m1, m2 at the ends of links l1, l2, gravity along -y, joint damping b,
/// the tip held on a circle (m = 1), inputs a torque at the first joint and
/// a horizontal force at the tip (l = 2, H(q) = [e1, J_tip(q)^T e_x]).
/// M(q), H(q) and phi(q) all depend on q, C(q, q') is quadratic in q':
/// every non-constant path of `ModelData`.
#[derive(Clone, Copy)]
struct TwoLinkArm {
    m1: f64,
    m2: f64,
    l1: f64,
    l2: f64,
    b: f64,
    g: f64,
    /// Centre and radius of the tip's circle.
    centre: (f64, f64),
    radius: f64,
}

const ARM: TwoLinkArm = TwoLinkArm {
    m1: 1.5,
    m2: 0.7,
    l1: 1.0,
    l2: 0.8,
    b: 0.3,
    g: 9.81,
    centre: (0.4, -0.3),
    radius: 1.1,
};

impl Equations for TwoLinkArm {
    fn sizes(&self) -> Sizes {
        Sizes { n: 2, m: 1, l: 2 }
    }
    fn structure(&self) -> Structure {
        Structure::default()
    }
    fn mass<T: Real>(&self, q: &[T], out: &mut [T]) {
        let c2 = q[1].cos();
        let (m1, m2, l1, l2) = (self.m1, self.m2, self.l1, self.l2);
        out[0] = c2 * (2.0 * m2 * l1 * l2) + (m1 + m2) * l1 * l1 + m2 * l2 * l2;
        out[1] = c2 * (m2 * l1 * l2) + m2 * l2 * l2;
        out[2] = out[1];
        out[3] = T::from(m2 * l2 * l2);
    }
    fn coupling<T: Real>(&self, q: &[T], qd: &[T], out: &mut [T]) {
        let h = q[1].sin() * (self.m2 * self.l1 * self.l2);
        out[0] = -h * (qd[0] * qd[1] * 2.0 + qd[1] * qd[1]) + qd[0] * self.b;
        out[1] = h * qd[0] * qd[0] + qd[1] * self.b;
    }
    fn applied<T: Real>(&self, q: &[T], out: &mut [T]) {
        let c1 = q[0].cos();
        let c12 = (q[0] + q[1]).cos();
        out[0] =
            -(c1 * ((self.m1 + self.m2) * self.g * self.l1) + c12 * (self.m2 * self.g * self.l2));
        out[1] = -(c12 * (self.m2 * self.g * self.l2));
    }
    fn input<T: Real>(&self, q: &[T], out: &mut [T]) {
        let s1 = q[0].sin();
        let s12 = (q[0] + q[1]).sin();
        out[0] = T::from(1.0);
        out[2] = -(s1 * self.l1 + s12 * self.l2);
        out[3] = -(s12 * self.l2);
    }
    fn constraint<T: Real>(&self, q: &[T], out: &mut [T]) {
        let x = q[0].cos() * self.l1 + (q[0] + q[1]).cos() * self.l2 - self.centre.0;
        let y = q[0].sin() * self.l1 + (q[0] + q[1]).sin() * self.l2 - self.centre.1;
        out[0] = x * x + y * y - self.radius * self.radius;
    }
}

/// A model's equations under another `Structure` claim.
struct Claiming<M>(M, Structure);

impl<M: Equations> Equations for Claiming<M> {
    fn sizes(&self) -> Sizes {
        self.0.sizes()
    }
    fn structure(&self) -> Structure {
        self.1
    }
    fn mass<T: Real>(&self, q: &[T], out: &mut [T]) {
        self.0.mass(q, out)
    }
    fn coupling<T: Real>(&self, q: &[T], qd: &[T], out: &mut [T]) {
        self.0.coupling(q, qd, out)
    }
    fn applied<T: Real>(&self, q: &[T], out: &mut [T]) {
        self.0.applied(q, out)
    }
    fn input<T: Real>(&self, q: &[T], out: &mut [T]) {
        self.0.input(q, out)
    }
    fn constraint<T: Real>(&self, q: &[T], out: &mut [T]) {
        self.0.constraint(q, out)
    }
}

// ------------------------------------------------- derivatives, every model

/// Every shipped model as a scenario builds it: the chain in both
/// coordinate sets, the crane, the N-mass chain at N = 3 and 7.
fn shipped_models() -> Vec<(&'static str, AnyModel)> {
    let model = |file: &str, assignments: &[&str]| document(file, assignments).scenario().model();
    vec![
        (
            "chain absolute",
            model("canonical.toml", &["model.coordinates=absolute"]),
        ),
        (
            "chain relative",
            model("canonical.toml", &["model.coordinates=relative"]),
        ),
        ("crane", model("crane.toml", &[])),
        ("nchain N=3", model("nchain.toml", &["model.masses=3"])),
        ("nchain N=7", model("nchain.toml", &["model.masses=7"])),
    ]
}

/// Every model file of `models/` (chains, cranes, the library of
/// machines), as the scenario loader builds it.
fn model_files() -> Vec<(String, AnyModel, Vec<f64>)> {
    let folder = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models");
    let mut files: Vec<_> = std::fs::read_dir(&folder)
        .expect("models/ exists")
        .map(|e| e.expect("a directory entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 8, "{files:?}");
    files
        .into_iter()
        .map(|path| {
            let file =
                ctc_shared::model::file::FileModel::load(&path).unwrap_or_else(|e| panic!("{e}"));
            (
                file.name.clone(),
                AnyModel::Natural(file.equations.clone()),
                file.reference.clone(),
            )
        })
        .collect()
}

#[test]
fn every_derivative_of_every_model_file_matches_finite_differences() {
    let mut failures = Vec::new();
    for (seed, (name, model, reference)) in model_files().into_iter().enumerate() {
        let Sizes { n, m, l } = model.sizes();
        // Within 3 cm of the reference configuration: no bar shorter than 5 cm there.
        let (found, worst) =
            check_model_around(&model, &reference, 0.03, 2000 + seed as u64, STATES);
        println!(
            "{name}: worst derivative error {worst:.2e} of the scale (tolerance {TOLERANCE:e})"
        );
        for f in found {
            failures.push(format!("{name} (n={n}, m={m}, l={l}): {f}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

const STATES: usize = 20;

#[test]
fn every_derivative_of_every_shipped_model_matches_finite_differences() {
    let mut failures = Vec::new();
    for (seed, (name, model)) in shipped_models().into_iter().enumerate() {
        let Sizes { n, m, l } = model.sizes();
        let (found, worst) = check_model_with_margin(&model, 1000 + seed as u64, STATES);
        println!(
            "{name}: worst derivative error {worst:.2e} of the scale (tolerance {TOLERANCE:e})"
        );
        for f in found {
            failures.push(format!("{name} (n={n}, m={m}, l={l}): {f}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The URDF robots of models/urdf/ as `Equations` (M by CRBA, C and Q by
/// Newton-Euler, the URDF dampers): with the inputs their `<ros2_control>`
/// gives, else every joint, and the Panda's seven arm joints (its two
/// fingers passive).
fn urdf_models() -> Vec<(&'static str, UrdfModel)> {
    let load = |file: &str| {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../models/urdf")
            .join(file);
        let text = std::fs::read_to_string(&path).expect("the URDF reads");
        Robot::from_urdf(file, &text).unwrap_or_else(|e| panic!("{e}"))
    };
    let default =
        |file| UrdfModel::with_default_inputs(load(file)).unwrap_or_else(|e| panic!("{e}"));
    let arm: Vec<String> = (1..=7).map(|i| format!("panda_joint{i}")).collect();
    let arm: Vec<&str> = arm.iter().map(String::as_str).collect();
    // The four-bar with its loop closed at C in the x-z plane (m = 2), and by
    // a distance (m = 1): phi(q) from forward kinematics.
    let four_bar = |kind| {
        let robot = load("four_bar.urdf");
        let frame = |name| {
            robot
                .frames
                .iter()
                .position(|f: &ctc_shared::model::urdf::Frame| f.name == name)
                .expect("the frame is in the URDF")
        };
        let frames = [frame("coupler_tip"), frame("rocker_tip")];
        UrdfModel::new(robot, &["crank_joint"])
            .unwrap_or_else(|e| panic!("{e}"))
            .with_closures(vec![Closure { frames, kind }])
    };
    vec![
        ("double_pendulum.urdf", default("double_pendulum.urdf")),
        (
            "four_bar.urdf closed in x-z",
            four_bar(ClosureKind::Point {
                axes: [true, false, true],
            }),
        ),
        (
            "four_bar.urdf closed by a distance",
            four_bar(ClosureKind::Distance { length: 0.3 }),
        ),
        ("ur5.urdf", default("ur5.urdf")),
        ("cart_pendulum.urdf", default("cart_pendulum.urdf")),
        (
            "panda.urdf",
            UrdfModel::new(load("panda.urdf"), &arm).unwrap_or_else(|e| panic!("{e}")),
        ),
    ]
}

#[test]
fn every_derivative_of_every_urdf_model_matches_finite_differences() {
    let mut failures = Vec::new();
    for (seed, (name, model)) in urdf_models().into_iter().enumerate() {
        let Sizes { n, m, l } = model.sizes();
        let (found, worst) = check_model_with_margin(&model, 3000 + seed as u64, STATES);
        println!(
            "{name}: worst derivative error {worst:.2e} of the scale (tolerance {TOLERANCE:e})"
        );
        for f in found {
            failures.push(format!("{name} (n={n}, m={m}, l={l}): {f}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn every_derivative_of_a_nonlinear_arm_matches_finite_differences() {
    let (failures, worst) = check_model_with_margin(&ARM, 7, STATES);
    println!("arm: worst derivative error {worst:.2e} of the scale (tolerance {TOLERANCE:e})");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // The arm exercises what the shipped models leave constant: M, H, phi_q
    // and every second-order term vary with the state.
    let mut data = ModelData::new(&ARM);
    let mut rng = Lcg(11);
    let (q, qd, v, u, lambda) = (
        rng.vector(2, 1.0),
        rng.vector(2, 1.0),
        rng.vector(2, 1.0),
        rng.vector(2, 1.0),
        rng.vector(1, 1.0),
    );
    data.dynamics(&ARM, &q, &qd);
    data.newton_derivatives(&ARM, &q, &qd, &v, &u, &lambda);
    for (what, x) in [
        ("d(M v)/dq", data.mass_action_q.amax()),
        ("d(H u)/dq", data.input_action_q.amax()),
        ("d(phi_q^T lambda)/dq", data.constraint_force_q.amax()),
        ("dC/dq", data.coupling_q.amax()),
        ("dQ/dq", data.applied_q.amax()),
        ("gamma", data.constraint_bias.amax()),
    ] {
        assert!(x > 1e-3, "{what} vanishes at a random state: {x:e}");
    }
}

/// The check can fail: a false `Structure` claim (a term declared constant
/// is evaluated once, at q = 0, and its derivative taken as zero) shows.
#[test]
fn finite_differences_catch_a_false_structure_claim() {
    let shows = |failures: &[String], what: &str| failures.iter().any(|f| f.starts_with(what));
    // The crane's cable constraint claimed affine: phi_q frozen at q = 0,
    // gamma and the Hessian dropped.
    let crane = shipped_models().remove(2).1;
    assert!(check_model(&crane, 3, STATES).is_empty());
    let lie = Structure {
        affine_constraints: true,
        ..crane.structure()
    };
    let failures = check_model(&Claiming(crane, lie), 3, STATES);
    for what in ["phi_q", "gamma", "d(phi_q^T lambda)/dq"] {
        assert!(shows(&failures, what), "{what} not caught: {failures:?}");
    }
    // The arm's mass and input matrices claimed constant, its forces
    // linear, its (trigonometric) constraint quadratic: phi_q, gamma and
    // the Hessian from the Hessian at q = 0.
    let lie = Structure {
        constant_mass: true,
        constant_input: true,
        affine_constraints: false,
        quadratic_constraints: true,
        linear_forces: true,
        recursive_inverse_dynamics: false,
    };
    let failures = check_model(&Claiming(ARM, lie), 3, STATES);
    for what in [
        "M at",
        "H at",
        "d(M v)/dq",
        "d(H u)/dq",
        "dC/dq",
        "dQ/dq",
        "phi_q",
        "gamma",
        "d(phi_q^T lambda)/dq",
    ] {
        assert!(shows(&failures, what), "{what} not caught: {failures:?}");
    }
}

// ---------------------------------------- the N-mass chain at N = 3 is the paper's

#[test]
fn nchain_with_three_masses_gives_the_canonical_absolute_sigma() {
    for method in Method::ALL {
        let m = format!("controller.method={}", method.key());
        let canonical = document(
            "canonical.toml",
            &[
                "model.coordinates=absolute",
                "task.kind=non-collocated-1",
                &m,
            ],
        )
        .scenario()
        .clone();
        let nchain = document("nchain.toml", &["model.masses=3", &m])
            .scenario()
            .clone();
        // The same experiment: task, trajectory, gains, timing, start, plant.
        assert_eq!(nchain.servo(), canonical.servo(), "{method:?}");
        assert_eq!(nchain.controller, canonical.controller, "{method:?}");
        assert_eq!(
            (nchain.h, nchain.horizon, nchain.plant_substeps),
            (canonical.h, canonical.horizon, canonical.plant_substeps)
        );
        assert_eq!(
            nchain.initial_state(),
            canonical.initial_state(),
            "{method:?}"
        );

        let (a, b) = (ctc::run(&canonical), ctc::run(&nchain));
        assert_eq!(
            (a.letter, a.ending, a.steps),
            (b.letter, b.ending, b.steps),
            "{method:?}"
        );
        assert_eq!(a.trace.times(), b.trace.times(), "{method:?}");
        let worst = a
            .trace
            .sigmas()
            .iter()
            .zip(b.trace.sigmas())
            .fold(0.0_f64, |w, (x, y)| w.max((x - y).abs()));
        assert!(
            worst <= 1e-12,
            "{method:?}: max |sigma difference| {worst:e}"
        );
        // The paper's letters for this cell (Table 1, absolute, non-collocated 1).
        let expected = match method {
            Method::BackwardEuler => Letter::A,
            Method::TwoStepMlm => Letter::B,
            Method::OneStepMlm => Letter::C,
        };
        assert_eq!(b.letter, expected, "{method:?}");
        println!(
            "{method:?}: {} rows, letter {:?}, max |sigma_nchain - sigma_canonical| = {worst:e}",
            b.trace.len(),
            b.letter
        );
    }
}

// ------------------------------------------------------------ model mismatch

/// Issue 9, item 3: the controller believes m1 = 3 kg, the plant has 1 kg.
/// Computed torque with the wrong mass commands the wrong force: at rest
/// the controller balances the weight it believes in (5 kg in all instead
/// of 3), and its servo law pays for the difference with m1^ K_P |sigma|,
/// so sigma settles at (m1^ - m1) g / (K_P m1^) = 2 g / 12 = 1.635 m: a B
/// (completed, |sigma| far above 1e-3), not an A. With the plant matching
/// the model every method gives the A of Tables 1 and 2.
#[test]
fn a_plant_that_differs_from_the_controller_model_shows_in_the_letter() {
    for coordinates in ["absolute", "relative"] {
        for method in Method::ALL {
            let c = format!("model.coordinates={coordinates}");
            let m = format!("controller.method={}", method.key());
            let base = [c.as_str(), m.as_str(), "task.kind=collocated"];
            let matched: Scenario = document("canonical.toml", &base).scenario().clone();
            let mut with_mismatch = base.to_vec();
            with_mismatch.extend(["model.m1=3.0", "plant.model.m1=1.0"]);
            let mismatched = document("canonical.toml", &with_mismatch)
                .scenario()
                .clone();
            assert!(mismatched.has_plant_overrides() && !matched.has_plant_overrides());
            let chain = |spec: ModelSpec| match spec {
                ModelSpec::Chain { params, .. } => params,
                _ => unreachable!("the chain"),
            };
            let m1 = |spec: ModelSpec| chain(spec).m1;
            assert_eq!(
                (
                    m1(mismatched.model.clone()),
                    m1(mismatched.plant_model.clone())
                ),
                (3.0, 1.0)
            );

            let good = ctc::run(&matched);
            assert_eq!(
                good.letter,
                Letter::A,
                "{coordinates} {method:?} matched: {:?}",
                good.ending
            );
            let bad = ctc::run(&mismatched);
            assert_ne!(
                bad.letter,
                Letter::A,
                "{coordinates} {method:?}: the wrong m1 went unnoticed (tail |sigma| {:e})",
                bad.tail_max_sigma
            );
            // The offset is the one the wrong weight explains (1.63-1.64 m
            // measured over the tail, the last 3 s: settled within 0.5 %).
            let (believed, real) = (
                m1(mismatched.model.clone()),
                m1(mismatched.plant_model.clone()),
            );
            let g = chain(mismatched.plant_model).g;
            let offset = (believed - real) * g / (mismatched.controller.kp * believed);
            assert!(
                (bad.tail_max_sigma - offset).abs() <= 0.05 * offset,
                "{coordinates} {method:?}: tail |sigma| {:.4} m, expected about {offset:.4} m",
                bad.tail_max_sigma
            );
            println!(
                "{coordinates} {method:?}: matched tail |sigma| {:.2e}, mismatched {:?} ({:?}, tail |sigma| {:.2e})",
                good.tail_max_sigma, bad.letter, bad.ending, bad.tail_max_sigma
            );
        }
    }
}
