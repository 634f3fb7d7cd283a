//! Benchmark support code: the benchmark cases (scenario, method, model),
//! realistic inputs taken from an actual in-process run, heap-allocating
//! baselines of every step ([`baseline`]) and the scaling figure ([`scaling`]).

pub mod baseline;
pub mod lcg;
pub mod netns;
pub mod pingpong;
pub mod pinocchio;
pub mod scaling;

use std::path::PathBuf;

use ctc_controller::{AnyController, Controller, StepError};
use ctc_plant::Simulator;
use ctc_shared::model::chain::{ChainCoordinates, ChainTask};
use ctc_shared::model::crane::CraneTask;
use ctc_shared::model::nchain::NChainParameters;
use ctc_shared::scenario::{Method, ModelSpec, Scenario, ScenarioError, Task};
use ctc_shared::Servo;

use baseline::{BaselineBackwardEuler, BaselineCommand, BaselineOneStep, BaselineTwoStep};

/// The repository's `scenarios/` folder.
pub fn scenarios_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios")
}

/// The benchmark chain of SPEC §3 (canonical scenario) with another cell.
pub fn chain_scenario(task: ChainTask, method: Method) -> Result<Scenario, ScenarioError> {
    let base = Scenario::load(scenarios_dir().join("canonical.toml"))?;
    Ok(base.with_cell(ChainCoordinates::Relative, task, method))
}

/// The crane scenario (scenarios/crane.toml) with the given task and method.
pub fn crane_scenario(task: CraneTask, method: Method) -> Result<Scenario, ScenarioError> {
    let mut s = Scenario::load(scenarios_dir().join("crane.toml"))?;
    s.task = Task::Crane(task);
    s.controller.method = method;
    Ok(s)
}

/// The N-mass chain of issue 9 with `masses` masses (scenarios/nchain.toml,
/// rod-top task), built directly so that N may exceed the loop capacity of
/// 32 (the controllers and the simulator have no size limit).
pub fn nchain_scenario(masses: usize, method: Method) -> Result<Scenario, ScenarioError> {
    let mut s = Scenario::load(scenarios_dir().join("nchain.toml"))?;
    let params = NChainParameters::canonical(masses);
    s.model = ModelSpec::NChain { params };
    s.plant_model = ModelSpec::NChain { params };
    s.task = Task::RodTop;
    s.controller.method = method;
    s.name = format!("nchain-{masses}");
    Ok(s)
}

/// The sizes of the N-mass chain in the scaling cases.
pub const NCHAIN_SIZES: [usize; 5] = [3, 6, 12, 24, 48];

/// Control periods run before the benchmarked state: 1.5 s, in the middle
/// of the desired motions (the chains' 2 s move, the crane's 4 s move), so
/// the trajectory's velocity and acceleration are non-zero and the crane's
/// payload swings.
pub const WARM_PERIODS: usize = 1500;

/// Which model family a case belongs to (for the scaling table).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    Chain,
    Crane,
    NChain,
    /// A machine of the library (`scenarios/machines/*.toml`, a model file).
    Machine,
}

/// One benchmark case: a (method, model) pair, its scenario and the servo
/// constraint the controller tracks.
#[derive(Clone, Debug)]
pub struct Case {
    /// Criterion group name, e.g. `be/chain`, `one-step/nchain-48`.
    pub name: String,
    pub family: Family,
    pub scenario: Scenario,
    /// The scenario's own servo, except for the 1-step MLM on the N-mass
    /// chain, which tracks the collocated task s = z1 (the rod-top task is
    /// singular for it).
    pub servo: Servo,
}

impl Case {
    /// How far the baseline's u may be from the optimized one's. 1e-9, but
    /// backward Euler on a frame output: the baseline takes those Jacobian
    /// rows by central differences (the optimized code by AD), so its
    /// Newton iterates differ and the two stop at different points inside
    /// the residual tolerance (2.2e-8 apart on the 3D crane, whose
    /// Jacobian's condition is about 1e10).
    pub fn u_tolerance(&self) -> f64 {
        if self.method() == Method::BackwardEuler && !self.servo.is_linear() {
            1e-6
        } else {
            1e-9
        }
    }

    fn from_scenario(name: String, family: Family, scenario: Scenario) -> Self {
        let servo = scenario.servo();
        Case {
            name,
            family,
            scenario,
            servo,
        }
    }

    /// n of the model.
    pub fn n(&self) -> usize {
        self.scenario.sizes().n
    }

    pub fn method(&self) -> Method {
        self.scenario.controller.method
    }

    /// The optimized controller of the case (as `AnyController::new`, with
    /// the case's servo).
    pub fn controller(&self) -> AnyController {
        AnyController::with_servo(&self.scenario, self.servo.clone())
    }

    /// The baseline of the case's method.
    pub fn baseline(&self) -> AnyBaseline {
        let (s, servo) = (&self.scenario, self.servo.clone());
        match s.controller.method {
            Method::BackwardEuler => {
                AnyBaseline::BackwardEuler(BaselineBackwardEuler::new(s, servo))
            }
            Method::TwoStepMlm => AnyBaseline::TwoStep(BaselineTwoStep::new(s, servo)),
            Method::OneStepMlm => AnyBaseline::OneStep(BaselineOneStep::new(s, servo)),
        }
    }
}

/// Short key of a method in case names.
pub fn method_key(method: Method) -> &'static str {
    match method {
        Method::BackwardEuler => "be",
        Method::TwoStepMlm => "two-step",
        Method::OneStepMlm => "one-step",
    }
}

/// The servo task of an N-mass chain case.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NChainTask {
    /// The scenario's task s = z_(N-1), the upper end of the rod.
    RodTop,
    /// s = z1 (selection row e_1), where the input acts.
    Collocated,
}

/// The N-mass chain case of `method` with `masses` masses on `task`. The
/// collocated case starts at rest in static equilibrium translated rigidly
/// to sigma(0) = 0.05 m, as the rod-top scenario does for its own task.
/// Names: `be/nchain-12` (collocated), `two-step/nchain-12/rod-top`.
pub fn nchain_case(masses: usize, method: Method, task: NChainTask) -> Result<Case, ScenarioError> {
    let mut scenario = nchain_scenario(masses, method)?;
    if task == NChainTask::RodTop {
        let name = format!("{}/nchain-{masses}/rod-top", method_key(method));
        return Ok(Case::from_scenario(name, Family::NChain, scenario));
    }
    let name = format!("{}/nchain-{masses}", method_key(method));
    let params = NChainParameters::canonical(masses);
    let mut row = vec![0.0; masses];
    row[0] = 1.0;
    let servo = Servo::single(&row, 1.0, scenario.trajectory);
    let shift = scenario.initial.sigma;
    let q: Vec<f64> = params
        .rest_configuration()
        .iter()
        .map(|z| z + shift)
        .collect();
    scenario.initial.q = Some(q);
    scenario.initial.qd = Some(vec![0.0; masses]);
    scenario.name = format!("nchain-{masses}-collocated");
    Ok(Case {
        name,
        family: Family::NChain,
        scenario,
        servo,
    })
}

/// The controller cases: BE and 2-step MLM on the chain (relative,
/// non-collocated type 1), 1-step MLM on the chain (relative, collocated:
/// non-collocated is singular for it), BE on the crane (payload-position, as
/// crane.toml), both MLM methods on the crane with the cart-position task
/// (non-singular while the payload swings); then the N-mass chain: every
/// method for every N of [`NCHAIN_SIZES`] on the collocated task s = z1
/// (the rod-top task is singular for the 1-step MLM, and backward Euler
/// fails on it from N = 5), the 2-step MLM also on the rod-top task, and
/// backward Euler on the rod-top task for N = 3.
pub fn controller_cases() -> Result<Vec<Case>, ScenarioError> {
    let chain = |name: &str, task, method| -> Result<Case, ScenarioError> {
        Ok(Case::from_scenario(
            name.to_string(),
            Family::Chain,
            chain_scenario(task, method)?,
        ))
    };
    let crane = |name: &str, task, method| -> Result<Case, ScenarioError> {
        Ok(Case::from_scenario(
            name.to_string(),
            Family::Crane,
            crane_scenario(task, method)?,
        ))
    };
    let mut cases = vec![
        chain("be/chain", ChainTask::NonCollocated1, Method::BackwardEuler)?,
        chain(
            "two-step/chain",
            ChainTask::NonCollocated1,
            Method::TwoStepMlm,
        )?,
        chain("one-step/chain", ChainTask::Collocated, Method::OneStepMlm)?,
        crane(
            "be/crane",
            CraneTask::PayloadPosition,
            Method::BackwardEuler,
        )?,
        crane(
            "two-step/crane",
            CraneTask::CartPosition,
            Method::TwoStepMlm,
        )?,
        crane(
            "one-step/crane",
            CraneTask::CartPosition,
            Method::OneStepMlm,
        )?,
    ];
    // Backward Euler on the rod-top task: only N = 3 (the paper's chain in
    // absolute coordinates, non-collocated type 1); from N = 5 on its Newton
    // iteration stalls at a residual above the tolerance within 50 steps.
    cases.push(nchain_case(3, Method::BackwardEuler, NChainTask::RodTop)?);
    for masses in NCHAIN_SIZES {
        for method in Method::ALL {
            cases.push(nchain_case(masses, method, NChainTask::Collocated)?);
        }
        cases.push(nchain_case(masses, Method::TwoStepMlm, NChainTask::RodTop)?);
    }
    cases.extend(machine_cases()?);
    Ok(cases)
}

/// Control periods a machine cell must step without error to be a
/// benchmark case: the benchmarked state ([`WARM_PERIODS`] + 1) and the
/// 200 periods after it that the step-by-step baseline test compares.
pub const MACHINE_PERIODS: usize = WARM_PERIODS + 200;

/// Every machine of the library (`scenarios/machines/*.toml`), every task
/// of its model file and every method whose controller steps without error
/// along the in-process run for [`MACHINE_PERIODS`] periods (the cells
/// whose run gives A or B by then; a C cell, singular at t = 0, has no step
/// to time). Names: `be/machine/double-pendulum-crane/payload-position`.
pub fn machine_cases() -> Result<Vec<Case>, ScenarioError> {
    let mut cases = Vec::new();
    for machine in ctc::machines::load(&scenarios_dir().join("machines"))? {
        let stem = machine.file.file_stem().map_or_else(
            || machine.name.clone(),
            |s| s.to_string_lossy().into_owned(),
        );
        for task in ctc::machines::tasks(&machine) {
            for method in Method::ALL {
                let mut s = task.clone();
                s.controller.method = method;
                let name = format!("{}/machine/{stem}/{}", method_key(method), s.task_key());
                let case = Case::from_scenario(name, Family::Machine, s);
                if steps_without_error(&case, MACHINE_PERIODS) {
                    cases.push(case);
                }
            }
        }
    }
    Ok(cases)
}

/// The machines' plant periods: one per machine, driven by the first
/// method of its first task that steps without error ([`machine_cases`]).
/// Names: `plant/machine/four-bar`.
pub fn machine_plant_cases() -> Result<Vec<Case>, ScenarioError> {
    let mut seen: Vec<String> = Vec::new();
    let mut cases = Vec::new();
    for mut case in machine_cases()? {
        let stem = case.name.split('/').nth(2).unwrap_or_default().to_string();
        if seen.contains(&stem) {
            continue;
        }
        case.name = format!("plant/machine/{stem}");
        seen.push(stem);
        cases.push(case);
    }
    Ok(cases)
}

/// True when the case's controller steps Ok (finite u) on the in-process
/// run for `periods` periods.
fn steps_without_error(case: &Case, periods: usize) -> bool {
    let mut plant = Simulator::new(&case.scenario);
    let mut controller = case.controller();
    for _ in 0..periods {
        let (q, qd, t) = state_of(&plant);
        match controller.step(&q, &qd, t) {
            Ok(command) if command.u.iter().all(|u| u.is_finite()) => plant.advance(&command.u),
            _ => return false,
        }
    }
    true
}

/// The plant cases: one control period of the chain (relative, the
/// canonical cell), of the crane, and of the N-mass chain for every N of
/// [`NCHAIN_SIZES`] (driven by backward Euler on the collocated task).
pub fn plant_cases() -> Result<Vec<Case>, ScenarioError> {
    let mut cases = vec![
        Case::from_scenario(
            "plant/chain".to_string(),
            Family::Chain,
            chain_scenario(ChainTask::NonCollocated1, Method::BackwardEuler)?,
        ),
        Case::from_scenario(
            "plant/crane".to_string(),
            Family::Crane,
            crane_scenario(CraneTask::PayloadPosition, Method::BackwardEuler)?,
        ),
    ];
    for masses in NCHAIN_SIZES {
        let mut case = nchain_case(masses, Method::BackwardEuler, NChainTask::Collocated)?;
        case.name = format!("plant/nchain-{masses}");
        cases.push(case);
    }
    cases.extend(machine_plant_cases()?);
    Ok(cases)
}

/// The state an actual in-process run reaches, and the last command applied.
#[derive(Clone, Debug)]
pub struct Reached {
    pub t: f64,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub u: Vec<f64>,
}

/// The simulator's state as owned vectors (`Simulator::measure` holds at
/// most the loop capacity of 32 coordinates; the benchmark goes beyond).
pub fn state_of(plant: &Simulator) -> (Vec<f64>, Vec<f64>, f64) {
    let (q, qd) = plant.state();
    (q.to_vec(), qd.to_vec(), plant.time())
}

/// Runs the case (plant and controller stepped alternately, as `ctc::run`
/// does) for `periods` periods; returns the warm controller, the plant and
/// the state reached. Panics if a step fails (a benchmark case must be a
/// non-singular one).
pub fn run_to(case: &Case, periods: usize) -> (AnyController, Simulator, Reached) {
    let mut plant = Simulator::new(&case.scenario);
    let mut controller = case.controller();
    let mut u = vec![0.0; case.scenario.sizes().l];
    for i in 0..periods {
        let (q, qd, t) = state_of(&plant);
        let command = controller
            .step(&q, &qd, t)
            .unwrap_or_else(|e| panic!("{}: step {i} failed: {e}", case.name));
        u.copy_from_slice(&command.u);
        plant.advance(&u);
    }
    let (q, qd, t) = state_of(&plant);
    (controller, plant, Reached { t, q, qd, u })
}

/// The baseline of the case's method, behind one step call.
pub enum AnyBaseline {
    BackwardEuler(BaselineBackwardEuler),
    TwoStep(BaselineTwoStep),
    OneStep(BaselineOneStep),
}

impl AnyBaseline {
    pub fn step(&mut self, q: &[f64], qd: &[f64], t: f64) -> Result<BaselineCommand, StepError> {
        match self {
            Self::BackwardEuler(b) => b.step(q, qd, t),
            Self::TwoStep(b) => b.step(q, qd, t),
            Self::OneStep(b) => b.step(q, qd, t),
        }
    }
}

/// One measured state (q, q', t).
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub t: f64,
}

/// Everything a controller benchmark needs: the warm optimized controller,
/// a baseline with the same warm start, and two input states.
///
/// The timed calls alternate between the states of two consecutive periods
/// (`states[i % 2]`), as a running loop sees a new state at every call:
/// stepping on one state over and over would let the workspaces' reuse of
/// an unchanged matrix (`ctc_shared::dense::Lu`, `Svd`) flatter the models
/// whose matrices change with the state (the crane). For the linear models
/// the matrices are constant in a real run as well.
pub struct ControllerBench {
    pub name: String,
    pub optimized: AnyController,
    pub baseline: AnyBaseline,
    pub states: [State; 2],
}

impl ControllerBench {
    /// Runs the case for [`WARM_PERIODS`] + 1 periods with the optimized
    /// controller driving the plant and the baseline stepped on the same
    /// states, so that both carry the same warm-start history (backward
    /// Euler's u and lambda); the states of the last two periods are the
    /// benchmark's inputs.
    pub fn new(case: &Case) -> Self {
        let mut plant = Simulator::new(&case.scenario);
        let mut optimized = case.controller();
        let mut baseline = case.baseline();
        let mut u = vec![0.0; case.scenario.sizes().l];
        let mut states = Vec::with_capacity(2);
        for i in 0..=WARM_PERIODS + 1 {
            let (q, qd, t) = state_of(&plant);
            let command = optimized
                .step(&q, &qd, t)
                .unwrap_or_else(|e| panic!("{}: optimized step {i} failed: {e}", case.name));
            baseline
                .step(&q, &qd, t)
                .unwrap_or_else(|e| panic!("{}: baseline step {i} failed: {e}", case.name));
            if i >= WARM_PERIODS {
                states.push(State { q, qd, t });
            }
            u.copy_from_slice(&command.u);
            plant.advance(&u);
        }
        let b = states.pop().expect("two states");
        let a = states.pop().expect("two states");
        Self {
            name: case.name.clone(),
            optimized,
            baseline,
            states: [a, b],
        }
    }
}

/// Largest relative difference between two commands.
pub fn relative_difference(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / x.abs().max(y.abs()).max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use baseline::BaselinePlant;

    /// The small cases (n <= 12) for the step-by-step comparison; the
    /// benchmarked-state test covers every case.
    fn small_cases() -> Vec<Case> {
        controller_cases()
            .expect("the repository's scenarios load")
            .into_iter()
            .filter(|c| c.n() <= 12)
            .collect()
    }

    /// Along an actual run, the baseline, stepped on the same states (so
    /// that backward Euler carries the same warm start), gives the same u as
    /// the optimized controller at every step.
    #[test]
    fn baselines_give_the_same_u_as_the_controllers() {
        for case in small_cases() {
            let mut plant = Simulator::new(&case.scenario);
            let mut controller = case.controller();
            let mut baseline = case.baseline();
            let mut worst = 0.0_f64;
            let mut svd_steps = 0;
            for i in 0..WARM_PERIODS + 200 {
                let (q, qd, t) = state_of(&plant);
                let opt = controller.step(&q, &qd, t).expect("optimized step");
                let base = baseline.step(&q, &qd, t).expect("baseline step");
                assert_eq!(base.u.len(), opt.u.len(), "{}", case.name);
                let error = relative_difference(&opt.u, base.u.as_slice());
                // At rest on the servo constraint (step 0) u can be zero:
                // one implementation gives 0, the other 1e-30 (the chain)
                // or 4e-16 N m (the four-bar from URDF, its forces of order
                // 1), a relative difference of 1 that is rounding of zero.
                let absolute = opt
                    .u
                    .iter()
                    .zip(base.u.iter())
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(
                    error < case.u_tolerance() || absolute < 1e-12,
                    "{} step {i}: u = {:?} (optimized) vs {:?} (baseline)",
                    case.name,
                    opt.u.as_slice(),
                    base.u.as_slice()
                );
                assert_eq!(opt.diagnostics.iterations, base.iterations, "{}", case.name);
                assert_eq!(
                    opt.diagnostics.used_svd, base.used_svd,
                    "{} step {i}: one took the SVD path, the other not",
                    case.name
                );
                svd_steps += usize::from(base.used_svd);
                worst = worst.max(error);
                plant.advance(&opt.u);
            }
            eprintln!(
                "{}: worst relative u difference {worst:.2e}, {svd_steps} SVD steps",
                case.name
            );
        }
    }

    /// Plant periods of the baseline plant match `Simulator::advance`.
    #[test]
    fn baseline_plant_matches_the_simulator() {
        for case in plant_cases().expect("the repository's scenarios load") {
            let (_, mut plant, reached) = run_to(&case, 300);
            let (q, qd, _) = state_of(&plant);
            let mut base = BaselinePlant::new(&case.scenario, &q, &qd);
            for k in 0..50 {
                let u: Vec<f64> = reached
                    .u
                    .iter()
                    .map(|u| u * (1.0 + 0.01 * k as f64))
                    .collect();
                plant.advance(&u);
                base.advance(&u);
                let (q, qd) = plant.state();
                for i in 0..q.len() {
                    assert!(
                        (q[i] - base.q[i]).abs() < 1e-11 * (1.0 + q[i].abs()),
                        "{} q[{i}]: {} vs {}",
                        case.name,
                        q[i],
                        base.q[i]
                    );
                    assert!(
                        (qd[i] - base.qd[i]).abs() < 1e-10 * (1.0 + qd[i].abs()),
                        "{} qd[{i}]: {} vs {}",
                        case.name,
                        qd[i],
                        base.qd[i]
                    );
                }
            }
        }
    }

    /// The benchmark inputs are valid, and the two implementations compute
    /// the same command on exactly the states the benchmarks time: every
    /// case steps Ok on its reached state, repeatedly (as the timed calls
    /// do), with u, the Newton iteration count and the LU/SVD path equal.
    #[test]
    fn baselines_give_the_same_u_on_the_benchmarked_states() {
        for case in controller_cases().expect("the repository's scenarios load") {
            let mut b = ControllerBench::new(&case);
            for call in 0..4 {
                let State { q, qd, t } = &b.states[call % 2];
                let opt = b.optimized.step(q, qd, *t).expect("optimized step");
                let base = b.baseline.step(q, qd, *t).expect("baseline step");
                assert_eq!(base.u.len(), opt.u.len(), "{}", case.name);
                let error = relative_difference(&opt.u, base.u.as_slice());
                assert!(
                    error < case.u_tolerance(),
                    "{} call {call}: u = {:?} (optimized) vs {:?} (baseline), relative {error:.1e}",
                    case.name,
                    opt.u.as_slice(),
                    base.u.as_slice()
                );
                assert_eq!(opt.diagnostics.iterations, base.iterations, "{}", case.name);
                assert_eq!(opt.diagnostics.used_svd, base.used_svd, "{}", case.name);
            }
        }
    }

    /// Every machine of the library has its step among the cases, each task
    /// with at least one method, and its plant period; the C cells (the
    /// 1-step MLM on a non-collocated task, singular at t = 0) are not.
    #[test]
    fn every_machine_has_benchmark_cases() {
        let machines = ctc::machines::load(&scenarios_dir().join("machines")).expect("machines");
        let cases = machine_cases().expect("machine cases");
        let plants = machine_plant_cases().expect("machine plant cases");
        for m in &machines {
            let stem = m.file.file_stem().expect("stem").to_string_lossy();
            for task in ctc::machines::tasks(m) {
                let key = task.task_key();
                let of_task: Vec<&str> = cases
                    .iter()
                    .filter(|c| c.name.ends_with(&format!("/machine/{stem}/{key}")))
                    .map(|c| c.name.as_str())
                    .collect();
                assert!(!of_task.is_empty(), "{stem} {key}: no benchmark case");
                eprintln!("{stem} {key}: {of_task:?}");
            }
            assert!(
                plants
                    .iter()
                    .any(|c| c.name == format!("plant/machine/{stem}")),
                "{stem}: no plant case"
            );
        }
        assert!(!cases
            .iter()
            .any(|c| c.name == "one-step/machine/double-pendulum-crane/payload-position"));
        assert!(cases
            .iter()
            .any(|c| c.name == "one-step/machine/double-pendulum-crane/cart-position"));
        let controllers = controller_cases().expect("cases");
        assert!(cases
            .iter()
            .all(|c| controllers.iter().any(|k| k.name == c.name)));
    }

    /// The rod-top task is singular for the 1-step MLM (which is why its
    /// N-mass chain cases track the collocated task).
    #[test]
    fn rod_top_is_singular_for_the_one_step_mlm() {
        for masses in [3, 6] {
            let scenario =
                nchain_scenario(masses, Method::OneStepMlm).expect("nchain scenario loads");
            let mut c = AnyController::new(&scenario);
            let (q, qd) = scenario.initial_state();
            assert!(
                matches!(c.step(&q, &qd, 0.0), Err(StepError::Singular { .. })),
                "N = {masses}"
            );
        }
    }

    #[test]
    fn fitted_exponent_of_a_power_law() {
        let points: Vec<(f64, f64)> = [3.0, 6.0, 12.0, 24.0]
            .iter()
            .map(|n: &f64| (*n, 2.0 * n.powf(2.5)))
            .collect();
        let e = scaling::fitted_exponent(&points).expect("enough points");
        assert!((e - 2.5).abs() < 1e-12, "{e}");
        assert!(scaling::fitted_exponent(&points[..1]).is_none());
    }

    #[test]
    fn scaling_csv_reads_back() {
        let rows = vec![scaling::Timed {
            case: "be/nchain-3".to_string(),
            series: "BE",
            n: 3,
            optimized_ns: 512.5,
            baseline_ns: 2048.0,
            iterations: Some(1),
            u_difference: Some(1e-16),
        }];
        let back = scaling::parse_csv(&scaling::csv(&rows)).expect("own output");
        assert_eq!(back, rows);
        assert!(scaling::parse_csv("header\nx,unknown,3,1,2\n").is_err());
    }
}
