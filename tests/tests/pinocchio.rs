//! The URDF dynamics against Pinocchio 4.1 (the `pin` wheel,
//! tests/python/pinocchio_reference.py) on the URDFs of models/urdf/, at
//! 100 random states each: M(q), the nonlinear effects C(q, q') q' + g(q),
//! g(q) alone, the `Equations` (C - Q = the nonlinear effects + the URDF
//! dampers, read by both sides), and every frame's placement and 6 x n
//! LOCAL_WORLD_ALIGNED Jacobian, to 1e-10 relative to the largest entry of
//! each quantity. The joints are matched by name (Pinocchio numbers them in
//! its own order), the frames by name and type.
//!
//! Needs `pin==4.1.0` in the Python of `ctc_tests::python()`: `./test.sh`
//! installs it into target/venv; without it the test fails and says so.

use ctc_bench::lcg::Lcg;
use ctc_shared::model::urdf::{
    bias, crba, forward_kinematics, frame_jacobian, frame_placement, gravity, FrameKind, Robot,
    UrdfModel, Workspace,
};
use ctc_shared::model::Equations;
use ctc_tests::reference::{self, matrix, numbers, urdf_path, Comparison};
use serde_json::{json, Value};

const STATES: usize = 100;
const TOLERANCE: f64 = 1e-10;

/// Pinocchio's answer to `request`.
fn pinocchio(request: &Value) -> Value {
    reference::answer("pinocchio", "pin==4.1.0", "pinocchio_reference.py", request)
}

fn compare_with_pinocchio(file: &str, seed: u64) -> Comparison {
    let path = urdf_path(file);
    let text = std::fs::read_to_string(&path).expect("the URDF reads");
    let robot = Robot::from_urdf(file, &text).unwrap_or_else(|e| panic!("{e}"));
    let n = robot.dofs();
    let states = reference::random_states(&robot, seed, STATES);
    let by_name = |x: &[f64]| reference::by_name(&robot, x);
    let request = json!({
        "urdf": path,
        "states": states.iter().map(|(q, v)| json!({"q": by_name(q), "v": by_name(v)})).collect::<Vec<_>>(),
    });
    let reference = pinocchio(&request);

    // Pinocchio's velocity index a is our body perm[a].
    let perm: Vec<usize> = reference["joints"]
        .as_array()
        .expect("joints")
        .iter()
        .map(|name| {
            let name = name.as_str().expect("a joint name");
            robot
                .joint(name)
                .unwrap_or_else(|| panic!("{file}: Pinocchio's joint `{name}` is not ours"))
        })
        .collect();
    assert_eq!(perm.len(), n, "{file}: the number of joints");
    let mut cmp = Comparison::new(TOLERANCE);
    let damping: Vec<f64> = (0..n)
        .map(|i| {
            reference["damping"][&robot.bodies[i].joint]
                .as_f64()
                .expect("damping")
        })
        .collect();
    cmp.check(
        "damping",
        0,
        &robot.bodies.iter().map(|b| b.damping).collect::<Vec<_>>(),
        &damping,
    );

    // The frames: the same names and types on both sides.
    let mut theirs: Vec<(String, FrameKind)> = reference["frames"]
        .as_array()
        .expect("frames")
        .iter()
        .map(|f| {
            let kind = match f["type"].as_str().expect("a type") {
                "BODY" => FrameKind::Link,
                "JOINT" | "FIXED_JOINT" => FrameKind::Joint,
                other => panic!("{file}: a Pinocchio frame of type {other}"),
            };
            (f["name"].as_str().expect("a name").to_string(), kind)
        })
        .collect();
    let mut ours: Vec<(String, FrameKind)> = robot
        .frames
        .iter()
        .map(|f| (f.name.clone(), f.kind))
        .collect();
    theirs.sort_by(|a, b| a.0.cmp(&b.0));
    ours.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(ours, theirs, "{file}: the frames");

    let model = UrdfModel::new(robot.clone(), &[]).expect("a model without inputs");
    let mut ws = Workspace::<f64, 16>::new();
    let mut mass = vec![0.0; n * n];
    let (mut nle, mut g) = (vec![0.0; n], vec![0.0; n]);
    for (s, ((q, v), theirs)) in states
        .iter()
        .zip(reference["states"].as_array().expect("states"))
        .enumerate()
    {
        // Ours permuted into Pinocchio's order.
        let vector = |x: &[f64]| perm.iter().map(|&i| x[i]).collect::<Vec<_>>();
        crba(&robot, &mut ws, q, &mut mass);
        let their_mass = matrix(&theirs["mass"]);
        let ours_mass: Vec<f64> = (0..n)
            .flat_map(|a| (0..n).map(move |b| (a, b)))
            .map(|(a, b)| mass[perm[b] * n + perm[a]])
            .collect();
        cmp.check("M", s, &ours_mass, &their_mass.concat());
        bias(&robot, &mut ws, q, v, &mut nle);
        let their_nle = numbers(&theirs["nle"]);
        cmp.check("C q' + g", s, &vector(&nle), &their_nle);
        gravity(&robot, &mut ws, q, &mut g);
        cmp.check("g", s, &vector(&g), &numbers(&theirs["gravity"]));

        // The Equations: C(q, q') - Q(q) = nle + D q'.
        let (mut c, mut applied) = (vec![0.0; n], vec![0.0; n]);
        model.coupling(q, v, &mut c);
        model.applied(q, &mut applied);
        let lhs: Vec<f64> = c.iter().zip(&applied).map(|(c, a)| c - a).collect();
        let expected: Vec<f64> = (0..n)
            .map(|a| their_nle[a] + damping[perm[a]] * v[perm[a]])
            .collect();
        cmp.check("C - Q", s, &vector(&lhs), &expected);
        let mut m_eq = vec![0.0; n * n];
        model.mass(q, &mut m_eq);
        cmp.check("Equations M", s, &m_eq, &mass);

        forward_kinematics(&robot, &mut ws, q);
        for frame in &robot.frames {
            let kind = match frame.kind {
                FrameKind::Link => "BODY",
                FrameKind::Joint if frame_is_fixed(&robot, &frame.name) => "FIXED_JOINT",
                FrameKind::Joint => "JOINT",
            };
            let key = format!("{}/{kind}", frame.name);
            let their = &theirs["frames"][&key];
            assert!(!their.is_null(), "{file}: Pinocchio has no frame {key}");
            let placement = frame_placement(&ws, frame);
            let rotation: Vec<f64> = placement.rot.0.concat();
            cmp.check(
                "frame rotation",
                s,
                &rotation,
                &matrix(&their["rotation"]).concat(),
            );
            cmp.check(
                "frame translation",
                s,
                &placement.pos,
                &numbers(&their["translation"]),
            );
            let mut jacobian = vec![0.0; 6 * n];
            frame_jacobian(&robot, &ws, frame, &mut jacobian);
            let ours: Vec<f64> = (0..6)
                .flat_map(|r| perm.iter().map(move |&b| (r, b)))
                .map(|(r, b)| jacobian[6 * b + r])
                .collect();
            cmp.check(
                "frame Jacobian",
                s,
                &ours,
                &matrix(&their["jacobian"]).concat(),
            );
        }
    }
    cmp
}

/// A joint frame not of a moving joint.
fn frame_is_fixed(robot: &Robot, name: &str) -> bool {
    robot.joint(name).is_none()
}

#[test]
fn urdf_dynamics_and_kinematics_match_pinocchio() {
    reference::over_urdfs(100, |file, seed| {
        (compare_with_pinocchio(file, seed), String::new())
    });
}

/// Not a test of speed: prints the median time of M(q) (CRBA) and of the
/// bias C q' + g (RNEA) for the 7-DoF arm (the Panda with its fingers, n = 9,
/// and without them, n = 7 with the fingers welded) and the UR5, f64, a
/// workspace kept by the caller. Run with
/// `cargo test --workspace --profile quick --features zenoh --test pinocchio -- --ignored --nocapture`.
#[test]
#[ignore]
fn print_the_median_times_of_mass_and_bias() {
    use std::hint::black_box;
    use std::time::Instant;
    let welded = std::fs::read_to_string(urdf_path("panda.urdf"))
        .expect("reads")
        .replace("type=\"prismatic\"", "type=\"fixed\"");
    for (name, text) in [
        (
            "panda (n = 9)",
            std::fs::read_to_string(urdf_path("panda.urdf")).expect("reads"),
        ),
        ("panda, fingers welded (n = 7)", welded),
        (
            "ur5 (n = 6)",
            std::fs::read_to_string(urdf_path("ur5.urdf")).expect("reads"),
        ),
    ] {
        let robot = Robot::from_urdf(name, &text).unwrap_or_else(|e| panic!("{e}"));
        let n = robot.dofs();
        let mut rng = Lcg(5);
        let q: Vec<f64> = (0..n).map(|_| rng.uniform()).collect();
        let v: Vec<f64> = (0..n).map(|_| rng.uniform()).collect();
        let mut ws = Workspace::<f64, 16>::new();
        let mut mass = vec![0.0; n * n];
        let mut tau = vec![0.0; n];
        let model = UrdfModel::new(robot.clone(), &[]).expect("model");
        let median = |f: &mut dyn FnMut()| {
            const BATCH: u32 = 2000;
            let mut times: Vec<f64> = (0..101)
                .map(|_| {
                    let start = Instant::now();
                    for _ in 0..BATCH {
                        f();
                    }
                    start.elapsed().as_nanos() as f64 / f64::from(BATCH)
                })
                .collect();
            times.sort_by(f64::total_cmp);
            times[50]
        };
        let crba_ns = median(&mut || crba(&robot, &mut ws, black_box(&q), black_box(&mut mass)));
        let bias_ns = median(&mut || {
            bias(
                &robot,
                &mut ws,
                black_box(&q),
                black_box(&v),
                black_box(&mut tau),
            )
        });
        let eq_mass_ns = median(&mut || {
            mass.iter_mut().for_each(|x| *x = 0.0);
            model.mass(black_box(&q), black_box(&mut mass))
        });
        let mut applied = vec![0.0; n];
        let eq_forces_ns = median(&mut || {
            tau.iter_mut().for_each(|x| *x = 0.0);
            applied.iter_mut().for_each(|x| *x = 0.0);
            model.coupling(black_box(&q), black_box(&v), black_box(&mut tau));
            model.applied(black_box(&q), black_box(&mut applied));
        });
        println!(
            "{name}: crba {crba_ns:.0} ns, bias (rnea) {bias_ns:.0} ns; as Equations (a stack \
             workspace each call): mass {eq_mass_ns:.0} ns, coupling + applied {eq_forces_ns:.0} ns"
        );
    }
}
