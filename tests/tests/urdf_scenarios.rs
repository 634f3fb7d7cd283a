//! Scenarios of URDF robots (`[model] urdf` and `[model.robot]`): what the
//! URDF does not say is checked field by field, and every error names the
//! scenario, the field and the value (and the URDF where the value is one of
//! its names).

use std::path::PathBuf;

use ctc_shared::model::Equations;
use ctc_shared::scenario::{ModelSpec, Scenario};

fn urdf(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../models/urdf")
        .join(name)
        .display()
        .to_string()
}

/// A scenario of the URDF `file` with `robot` as its [model.robot] body:
/// outputs following a quintic from 0 to `to` in 1 s, the 2-step MLM.
fn robot_scenario(name: &str, file: &str, robot: &str, to: f64) -> String {
    format!(
        r#"
name = "{name}"
[model]
urdf = "{}"
[model.robot]
{robot}
[task]
kind = "outputs"
[trajectory]
kind = "quintic"
from = 0.0
to = {to:?}
duration = 1.0
[controller]
method = "two-step-mlm"
kp = 4.0
kd = 4.0
[timing]
h = 0.001
horizon = 1.0
"#,
        urdf(file)
    )
}

/// A double pendulum scenario with `robot` as its [model.robot] body and
/// `extra` appended.
fn pendulum(robot: &str, extra: &str) -> String {
    robot_scenario("pendulum", "double_pendulum.urdf", robot, 0.5) + extra + "\n"
}

fn load(text: &str) -> Result<Scenario, String> {
    Scenario::from_toml(text, "/tmp/robot-test.toml").map_err(|e| e.to_string())
}

fn refused(text: &str, needles: &[&str]) {
    let e = load(text).expect_err("must be refused");
    for n in needles {
        assert!(e.contains(n), "`{n}` not in: {e}");
    }
    assert!(
        e.contains("/tmp/robot-test.toml"),
        "the scenario is not named: {e}"
    );
}

const TWO_OUTPUTS: &str = r#"
[[model.robot.outputs]]
joint = "shoulder"
[[model.robot.outputs]]
joint = "elbow"
weight = -1.0
"#;

#[test]
fn a_urdf_scenario_loads_with_its_inputs_springs_and_outputs() {
    let text = pendulum(
        &format!(
            "actuated = [\"shoulder\", \"elbow\"]\nreference = [0.1, -0.2]\n\
             [[model.robot.springs]]\njoint = \"elbow\"\nstiffness = 40.0\nrest = 0.05\ndamping = 0.2\n{TWO_OUTPUTS}"
        ),
        // sigma(0) of the first output at the reference: 0.1 - z_d(0).
        "[initial]\nsigma = 0.1",
    );
    let s = load(&text).unwrap_or_else(|e| panic!("{e}"));
    let ModelSpec::Robot { model } = &s.model else {
        panic!("not a robot")
    };
    assert_eq!(model.coordinate_names(), ["shoulder", "elbow"]);
    assert_eq!(model.input_names(), ["shoulder", "elbow"]);
    assert_eq!(s.sizes().n, 2);
    assert_eq!(s.sizes().l, 2);
    assert_eq!(s.initial_state().0, [0.1, -0.2]);
    // The spring acts: at rest with q = reference and q' = 0 the elbow's
    // generalised force is 40 (q - rest) + 0.2 q'.
    let equations = s.model();
    let mut c = [0.0; 2];
    equations.coupling(&[0.1, -0.2], &[0.0, 1.0], &mut c);
    let mut no_spring = [0.0; 2];
    let ModelSpec::Robot { model: plain } = &load(&pendulum(TWO_OUTPUTS, "")).expect("loads").model
    else {
        panic!("not a robot")
    };
    plain
        .equations
        .coupling(&[0.1, -0.2], &[0.0, 1.0], &mut no_spring);
    let added: f64 = c[1] - no_spring[1];
    assert!(
        (added - (40.0 * (-0.2 - 0.05) + 0.2)).abs() < 1e-12,
        "{added}"
    );
    assert_eq!(c[0], no_spring[0]);
    // The servo rows: the joint's value, weighted.
    let servo = s.servo();
    assert_eq!(servo.selection.as_slice(), [1.0, 0.0, 0.0, 1.0]);
    assert_eq!(servo.weights, [1.0, -1.0]);
    // The spring and the inputs are in the loop identity's parameters.
    let keys: Vec<String> = s.model.parameters().into_iter().map(|(k, _)| k).collect();
    assert!(
        keys.iter().any(|k| k == "elbow.spring.stiffness"),
        "{keys:?}"
    );
    assert!(keys.iter().any(|k| k == "input1.joint"), "{keys:?}");
    assert_ne!(
        s.model.parameter_hash(),
        load(&pendulum(TWO_OUTPUTS, ""))
            .expect("loads")
            .model
            .parameter_hash()
    );
}

#[test]
fn an_actuated_joint_that_is_not_in_the_urdf_is_refused() {
    refused(
        &pendulum(
            &format!("actuated = [\"shoulder\", \"wrist\"]\n{TWO_OUTPUTS}"),
            "",
        ),
        &[
            "model.robot.actuated",
            "\"wrist\"",
            "double_pendulum.urdf",
            "shoulder, elbow",
        ],
    );
}

#[test]
fn a_spring_on_an_unknown_joint_or_negative_is_refused() {
    refused(
        &pendulum(
            &format!("[[model.robot.springs]]\njoint = \"knee\"\nstiffness = 1.0\n{TWO_OUTPUTS}"),
            "",
        ),
        &[
            "model.robot.springs[0].joint",
            "\"knee\"",
            "double_pendulum.urdf",
        ],
    );
    refused(
        &pendulum(
            &format!("[[model.robot.springs]]\njoint = \"elbow\"\nstiffness = -1.0\n{TWO_OUTPUTS}"),
            "",
        ),
        &["model.robot.springs[0].stiffness", "-1", "negative"],
    );
}

#[test]
fn outputs_must_be_one_per_input_and_name_joints() {
    refused(
        &pendulum("[[model.robot.outputs]]\njoint = \"elbow\"\n", ""),
        &["model.robot.outputs", "1 outputs", "2 actuated joints"],
    );
    refused(
        &pendulum(
            "[[model.robot.outputs]]\njoint = \"elbow\"\n[[model.robot.outputs]]\njoint = \"hip\"\n",
            "",
        ),
        &["model.robot.outputs[1].joint", "\"hip\"", "double_pendulum.urdf"],
    );
    refused(
        &pendulum(
            "[[model.robot.outputs]]\njoint = \"shoulder\"\nweight = 0.0\n[[model.robot.outputs]]\njoint = \"elbow\"\n",
            "",
        ),
        &["model.robot.outputs[0].weight", "zero"],
    );
}

#[test]
fn a_locked_joint_must_be_a_moving_joint_and_leaves_the_coordinates() {
    refused(
        &pendulum(&format!("locked = [\"ankle\"]\n{TWO_OUTPUTS}"), ""),
        &["model.robot.locked", "\"ankle\"", "double_pendulum.urdf"],
    );
    let s = load(&pendulum(
        "locked = [\"elbow\"]\n[[model.robot.outputs]]\njoint = \"shoulder\"\n",
        "",
    ))
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.sizes().n, 1);
    assert_eq!(s.sizes().l, 1);
}

#[test]
fn model_fields_of_other_kinds_and_a_robot_table_elsewhere_are_refused() {
    refused(
        &pendulum(TWO_OUTPUTS, "").replace("[model.robot]", "m1 = 2.0\n[model.robot]"),
        &["model.m1", "not a field of a URDF robot"],
    );
    let chain = std::fs::read_to_string(ctc_tests::scenario("canonical.toml")).expect("shipped");
    let with_robot = chain.replace("[model]", "[model.robot]\nactuated = [\"a\"]\n[model]");
    let e = Scenario::from_toml(&with_robot, "/tmp/robot-test.toml").expect_err("refused");
    assert!(e.to_string().contains("model.robot"), "{e}");
    refused(
        &pendulum(TWO_OUTPUTS, "").replace("double_pendulum.urdf", "no_such_robot.urdf"),
        &["model.urdf", "no_such_robot.urdf", "no such file"],
    );
}

#[test]
fn a_plant_robot_of_another_size_is_refused_and_one_with_a_spring_is_a_mismatch() {
    refused(
        &pendulum(
            TWO_OUTPUTS,
            &format!("[plant.model]\nurdf = \"{}\"", urdf("ur5.urdf")),
        ),
        &["plant.model.urdf", "size"],
    );
    refused(
        &pendulum(
            TWO_OUTPUTS,
            "[plant.model.robot]\n[[plant.model.robot.outputs]]\njoint = \"elbow\"\n",
        ),
        &["plant.model.robot.outputs", "controller's"],
    );
    let text = pendulum(
        TWO_OUTPUTS,
        "[plant.model.robot]\n[[plant.model.robot.springs]]\njoint = \"elbow\"\nstiffness = 5.0\n",
    );
    let s = load(&text).unwrap_or_else(|e| panic!("{e}"));
    assert!(s.has_plant_overrides());
    // The same URDF again, no other table: the plant is the controller's robot.
    let same = pendulum(
        TWO_OUTPUTS,
        &format!("[plant.model]\nurdf = \"{}\"", urdf("double_pendulum.urdf")),
    );
    let same = load(&same).unwrap_or_else(|e| panic!("{e}"));
    assert!(!same.has_plant_overrides());
    assert_eq!(
        same.model.parameter_hash(),
        same.plant_model.parameter_hash()
    );
    assert_ne!(s.model.parameter_hash(), s.plant_model.parameter_hash());
}

/// The URDF's own errors reach the user with the scenario's field in front.
#[test]
fn a_broken_urdf_names_the_scenario_field_and_the_urdf() {
    let dir = std::env::temp_dir().join(format!("ctc-urdf-scenario-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let broken = dir.join("broken.urdf");
    std::fs::write(
        &broken,
        r#"<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="c"/><axis xyz="0 0 1"/></joint></robot>"#,
    )
    .expect("writes");
    let text = pendulum(TWO_OUTPUTS, "")
        .replace(&urdf("double_pendulum.urdf"), &broken.display().to_string());
    refused(&text, &["model.urdf", "broken.urdf", "joint `j`", "`c`"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The four-bar of models/urdf/four_bar.urdf, its crank actuated and the
/// rocker's angle the output, with `closure` as its closures and `extra`.
fn four_bar(closure: &str, extra: &str) -> String {
    let robot = format!(
        r#"actuated = ["crank_joint"]
{extra}
{closure}
[[model.robot.outputs]]
joint = "rocker_joint"
weight = 0.2"#
    );
    robot_scenario("four-bar", "four_bar.urdf", &robot, 1.0)
}

const CLOSED_IN_XZ: &str = r#"
[[model.robot.closures]]
frames = ["coupler_tip", "rocker_tip"]
along = ["x", "z"]
"#;

/// Rotation about y by `a` of (x, z), as a revolute joint about y turns it.
fn about_y(a: f64, [x, z]: [f64; 2]) -> [f64; 2] {
    [x * a.cos() + z * a.sin(), -x * a.sin() + z * a.cos()]
}

#[test]
fn a_closure_is_the_two_frames_apart_in_the_world_by_the_linkage_geometry() {
    let s = load(&four_bar(CLOSED_IN_XZ, "")).expect("the four-bar loads");
    assert_eq!(s.sizes().n, 3);
    assert_eq!(s.sizes().m, 2);
    assert_eq!(s.sizes().l, 1);
    let ModelSpec::Robot { model } = &s.model else {
        panic!("not a robot")
    };
    let eq = &model.equations;
    assert!(!eq.structure().affine_constraints);
    // The joints in the tree's order: by name here.
    let names = model.coordinate_names();
    let index = |joint: &str| names.iter().position(|n| n == joint).expect("a joint");
    let slots = [
        index("crank_joint"),
        index("coupler_joint"),
        index("rocker_joint"),
    ];
    // The tips by hand: B = R(q1) (0, 0.5), C = B + R(q1 + q2) (1.25, 0.5)
    // on the crank's branch, C = D + R(q3) (0, 1) on the rocker's.
    for q in [[0.0, 0.0, 0.0], [0.3, -0.5, 0.2], [-1.1, 2.0, 0.7]] {
        let b = about_y(q[0], [0.0, 0.5]);
        let bc = about_y(q[0] + q[1], [1.25, 0.5]);
        let dc = about_y(q[2], [0.0, 1.0]);
        let expected = [b[0] + bc[0] - (1.25 + dc[0]), b[1] + bc[1] - dc[1]];
        let mut in_tree_order = [0.0; 3];
        for (slot, v) in slots.iter().zip(q) {
            in_tree_order[*slot] = v;
        }
        let mut phi = [0.0; 2];
        eq.constraint(&in_tree_order, &mut phi);
        for k in 0..2 {
            assert!(
                (phi[k] - expected[k]).abs() < 1e-14,
                "q = {q:?}: phi = {phi:?}, by hand {expected:?}"
            );
        }
    }
    // A distance closure of 0.3 m: (|d|^2 - L^2) / (2 L).
    let distance = load(&four_bar(
        "[[model.robot.closures]]\nframes = [\"coupler_tip\", \"rocker_tip\"]\ndistance = 0.3",
        // The reference must close the loop: any q with the tips 0.3 m apart.
        "reference = [0.0, 0.0, 0.3]",
    ));
    let e =
        distance.expect_err("one joint turned alone by 0.3 rad does not put the tips 0.3 m apart");
    assert!(
        e.contains("model.robot.reference") && e.contains("misses the closures by"),
        "{e}"
    );
}

#[test]
fn a_closure_that_names_an_unknown_frame_or_holds_nothing_is_refused() {
    let closure = |body: &str| format!("[[model.robot.closures]]\n{body}");
    refused(
        &four_bar(&closure("frames = [\"coupler_tip\", \"rocker_end\"]"), ""),
        &[
            "model.robot.closures[0].frames",
            "\"rocker_end\"",
            "four_bar.urdf",
            "rocker_tip",
        ],
    );
    refused(
        &four_bar(&closure("frames = [\"coupler_tip\"]"), ""),
        &["model.robot.closures[0].frames", "must name two frames"],
    );
    // The coupler's link frame and its tip are fixed to one body.
    refused(
        &four_bar(&closure("frames = [\"coupler\", \"coupler_tip\"]"), ""),
        &["model.robot.closures[0].frames", "same body"],
    );
    refused(
        &four_bar(&closure("along = [\"x\"]"), ""),
        &["model.robot.closures[0].frames", "missing"],
    );
    let pair = "frames = [\"coupler_tip\", \"rocker_tip\"]\n";
    refused(
        &four_bar(&closure(&format!("{pair}along = [\"x\", \"w\"]")), ""),
        &["model.robot.closures[0].along", "\"w\""],
    );
    refused(
        &four_bar(&closure(&format!("{pair}along = [\"x\", \"x\"]")), ""),
        &["model.robot.closures[0].along", "named twice"],
    );
    refused(
        &four_bar(&closure(&format!("{pair}along = []")), ""),
        &["model.robot.closures[0].along", "at least one"],
    );
    refused(
        &four_bar(
            &closure(&format!("{pair}along = [\"x\"]\ndistance = 1.0")),
            "",
        ),
        &["model.robot.closures[0].distance", "not both"],
    );
    refused(
        &four_bar(&closure(&format!("{pair}distance = -1.0")), ""),
        &["model.robot.closures[0].distance", "-1"],
    );
    // Held in x, y and z twice over: 6 equations on 3 joints.
    refused(
        &four_bar(&format!("{}{}", closure(pair), closure(pair)), ""),
        &["model.robot.closures", "6 closure equations on 3 joints"],
    );
    // A reference off the loop: the crank turned alone.
    refused(
        &four_bar(CLOSED_IN_XZ, "reference = [0.2, 0.0, 0.0]"),
        &[
            "model.robot.reference",
            "[0.2, 0.0, 0.0]",
            "misses the closures",
        ],
    );
}

/// A double pendulum whose first output is the frame output `first`, the
/// second the elbow's angle.
fn frame_output(first: &str) -> String {
    pendulum(
        &format!("[[model.robot.outputs]]\n{first}\n[[model.robot.outputs]]\njoint = \"elbow\"\n"),
        "",
    )
}

#[test]
fn a_frame_output_names_a_frame_of_the_urdf_and_one_direction() {
    refused(
        &frame_output("frame = \"hand\"\ncoordinate = \"z\""),
        &[
            "model.robot.outputs[0].frame",
            "\"hand\"",
            "double_pendulum.urdf",
            "tip",
        ],
    );
    refused(
        &frame_output("frame = \"tip\"\ncoordinate = \"w\""),
        &[
            "model.robot.outputs[0].coordinate",
            "\"w\"",
            "\"x\", \"y\" or \"z\"",
        ],
    );
    refused(
        &frame_output("frame = \"tip\""),
        &["model.robot.outputs[0].coordinate", "along"],
    );
    refused(
        &frame_output("frame = \"tip\"\nalong = [0.0, 0.0, 0.0]"),
        &["model.robot.outputs[0].along", "nonzero"],
    );
    refused(
        &frame_output("frame = \"tip\"\nalong = [1.0, 0.0]"),
        &["model.robot.outputs[0].along", "three numbers"],
    );
    refused(
        &frame_output("frame = \"tip\"\ncoordinate = \"x\"\nalong = [1.0, 0.0, 0.0]"),
        &["model.robot.outputs[0].along", "not both"],
    );
    refused(
        &frame_output("frame = \"tip\"\njoint = \"shoulder\"\ncoordinate = \"x\""),
        &["model.robot.outputs[0].frame", "not both"],
    );
    refused(
        &frame_output("joint = \"shoulder\"\ncoordinate = \"x\""),
        &["model.robot.outputs[0].coordinate"],
    );
    refused(
        &frame_output("weight = 1.0"),
        &["model.robot.outputs[0].joint", "frame"],
    );
}

/// sigma of a frame output is the frame's coordinate from forward
/// kinematics, and sigma_q and (d/dt sigma_q) q' are its derivatives (by
/// central differences, to the differences' error).
#[test]
fn a_frame_output_is_the_frames_coordinate_with_its_derivatives() {
    // The tip of the double pendulum: shoulder at z = 2, links of 1 and 0.8,
    // both turning about y; its height 2 - cos a - 0.8 cos(a + b).
    let text = pendulum(
        "actuated = [\"shoulder\", \"elbow\"]\n[[model.robot.outputs]]\nframe = \"tip\"\ncoordinate = \"z\"\n\
         [[model.robot.outputs]]\nframe = \"tip\"\nalong = [3.0, 0.0, 4.0]\nweight = 0.8\n",
        "",
    )
    .replace("from = 0.0", "from = 0.2")
    .replace("to = 0.5", "to = 0.3");
    let scenario = load(&text).expect("loads");
    let servo = scenario.servo();
    assert!(!servo.is_linear());
    let height = |q: &[f64]| 2.0 - q[0].cos() - 0.8 * (q[0] + q[1]).cos();
    // About +y, (0, 0, -1) turns to (-sin a, 0, -cos a).
    let across = |q: &[f64]| -q[0].sin() - 0.8 * (q[0] + q[1]).sin();
    let sigma_at = |q: &[f64]| {
        let mut s = [0.0; 2];
        servo.sigma(q, 0.0, &mut s);
        s
    };
    let mut worst = 0.0_f64;
    for (q, qd) in [([0.3, -0.8], [1.1, 0.4]), ([-1.2, 2.0], [-0.5, 2.5])] {
        let s = sigma_at(&q);
        assert!((s[0] - (height(&q) - 0.2)).abs() < 1e-14, "{s:?}");
        // x along the direction, the trajectory times 0.8.
        let expected = (3.0 * across(&q) + 4.0 * height(&q)) / 5.0 - 0.8 * 0.2;
        assert!((s[1] - expected).abs() < 1e-14, "{} vs {expected}", s[1]);
        let (mut jacobian, mut bias) = ([0.0; 4], [0.0; 2]);
        servo.jacobian_and_bias(&q, &qd, &mut jacobian, &mut bias);
        let e = 1e-5;
        for c in 0..2 {
            let (mut plus, mut minus) = (q, q);
            plus[c] += e;
            minus[c] -= e;
            let (sp, sm) = (sigma_at(&plus), sigma_at(&minus));
            for r in 0..2 {
                worst = worst.max((jacobian[c * 2 + r] - (sp[r] - sm[r]) / (2.0 * e)).abs());
            }
        }
        let along = |r: f64| sigma_at(&[q[0] + r * qd[0], q[1] + r * qd[1]]);
        let (p, z, m) = (along(e), along(0.0), along(-e));
        for r in 0..2 {
            worst = worst.max((bias[r] - (p[r] - 2.0 * z[r] + m[r]) / (e * e)).abs() * 1e-3);
        }
        assert!(bias[0].abs() > 0.1, "the bias vanished: {bias:?}");
    }
    assert!(worst < 1e-8, "derivatives off by {worst:e}");
}

/// A frame whose coordinate is a joint's value plus a constant (the cart's
/// origin along its rail) is the same task as the joint's output: all
/// three controllers give the same u along a run, to rounding.
#[test]
fn a_frame_on_a_prismatic_joint_gives_the_joint_outputs_commands() {
    use ctc_controller::{AnyController, Controller};
    // The rail: at (0.1, -0.2, 0.5), yawed by 0.3 rad; the cart slides along its x.
    let (c, s) = (0.3_f64.cos(), 0.3_f64.sin());
    let offset = 0.1 * c - 0.2 * s;
    let joint = "[[model.robot.outputs]]\njoint = \"cart_joint\"\n".to_string();
    let frame = format!("[[model.robot.outputs]]\nframe = \"cart\"\nalong = [{c:?}, {s:?}, 0.0]\n");
    for method in ["backward-euler", "two-step-mlm", "one-step-mlm"] {
        let scenario = |robot: &str, from: f64| {
            let text = robot_scenario("cart", "cart_pendulum.urdf", robot, from + 0.3)
                .replace("from = 0.0", &format!("from = {from:?}"))
                .replace("two-step-mlm", method);
            load(&text).expect("loads")
        };
        let (a, b) = (scenario(&joint, 0.0), scenario(&frame, offset));
        assert!(a.servo().is_linear() && !b.servo().is_linear());
        let (mut ca, mut cb) = (AnyController::new(&a), AnyController::new(&b));
        let mut plant = ctc_plant::Simulator::new(&a);
        let mut worst = 0.0_f64;
        for _ in 0..300 {
            let m = plant.measure();
            let (q, qd, t) = (m.q.to_vec(), m.qd.to_vec(), m.t);
            let ua = ca.step(&q, &qd, t).expect("joint output");
            let ub = cb.step(&q, &qd, t).expect("frame output");
            worst = worst.max((ua.u[0] - ub.u[0]).abs() / (1.0 + ua.u[0].abs()));
            plant.advance(&ua.u);
        }
        assert!(worst < 1e-9, "{method}: u differs by {worst:e}");
    }
}
