//! Benchmark support code: the benchmark cases (scenario, method, model),
//! realistic inputs taken from an actual in-process run, and heap-allocating
//! baselines of every step ([`baseline`]).

pub mod baseline;
pub mod pingpong;

use std::path::PathBuf;

use ctc_controller::{AnyController, Controller, StepError};
use ctc_plant::{Measurement, Simulator};
use ctc_shared::model::chain::{ChainCoordinates, ChainTask};
use ctc_shared::model::crane::CraneTask;
use ctc_shared::scenario::{Method, Scenario, ScenarioError, Task};
use ctc_shared::system::L;
use ctc_shared::Vector;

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

/// Control periods run before the benchmarked state: 1.5 s, in the middle
/// of both desired motions (the chain's 2 s move, the crane's 4 s move), so
/// the trajectory's velocity and acceleration are non-zero and the crane's
/// payload swings.
pub const WARM_PERIODS: usize = 1500;

/// One benchmark case: a (method, model) pair and its scenario.
#[derive(Clone, Debug)]
pub struct Case {
    /// Criterion group name, e.g. `be/chain`.
    pub name: &'static str,
    pub scenario: Scenario,
}

/// The controller cases: BE and 2-step MLM on the chain (relative,
/// non-collocated type 1), 1-step MLM on the chain (relative, collocated:
/// non-collocated is singular for it), BE on the crane (payload-position, as
/// crane.toml), and both MLM methods on the crane with the cart-position
/// task (non-singular while the payload swings).
pub fn controller_cases() -> Result<Vec<Case>, ScenarioError> {
    Ok(vec![
        Case {
            name: "be/chain",
            scenario: chain_scenario(ChainTask::NonCollocated1, Method::BackwardEuler)?,
        },
        Case {
            name: "two-step/chain",
            scenario: chain_scenario(ChainTask::NonCollocated1, Method::TwoStepMlm)?,
        },
        Case {
            name: "one-step/chain",
            scenario: chain_scenario(ChainTask::Collocated, Method::OneStepMlm)?,
        },
        Case {
            name: "be/crane",
            scenario: crane_scenario(CraneTask::PayloadPosition, Method::BackwardEuler)?,
        },
        Case {
            name: "two-step/crane",
            scenario: crane_scenario(CraneTask::CartPosition, Method::TwoStepMlm)?,
        },
        Case {
            name: "one-step/crane",
            scenario: crane_scenario(CraneTask::CartPosition, Method::OneStepMlm)?,
        },
    ])
}

/// The plant cases: one control period of the chain (relative, the
/// canonical cell) and of the crane.
pub fn plant_cases() -> Result<Vec<Case>, ScenarioError> {
    Ok(vec![
        Case {
            name: "plant/chain",
            scenario: chain_scenario(ChainTask::NonCollocated1, Method::BackwardEuler)?,
        },
        Case {
            name: "plant/crane",
            scenario: crane_scenario(CraneTask::PayloadPosition, Method::BackwardEuler)?,
        },
    ])
}

/// State reached by an actual in-process run (plant and controller stepped
/// alternately, as `ctc::run` does) after `periods` control periods.
#[derive(Clone, Debug)]
pub struct Reached {
    pub measurement: Measurement,
    /// The last command applied.
    pub u: Vector<L>,
}

/// Runs `scenario` for `periods` periods; returns the warm controller, the
/// plant and the state reached. Panics if a step fails (a benchmark case
/// must be a non-singular one).
pub fn run_to(scenario: &Scenario, periods: usize) -> (AnyController, Simulator, Reached) {
    let mut plant = Simulator::new(scenario);
    let mut controller = AnyController::new(scenario);
    let mut u = Vector::<L>::zeros();
    for i in 0..periods {
        let m = plant.measure();
        u = controller
            .step(&m.q, &m.qd, m.t)
            .unwrap_or_else(|e| panic!("{}: step {i} failed: {e}", scenario.name))
            .u;
        plant.advance(&u);
    }
    let measurement = plant.measure();
    (controller, plant, Reached { measurement, u })
}

/// The baseline of the scenario's method, behind one step call.
#[derive(Clone, Debug)]
pub enum AnyBaseline {
    BackwardEuler(BaselineBackwardEuler),
    TwoStep(BaselineTwoStep),
    OneStep(BaselineOneStep),
}

impl AnyBaseline {
    pub fn new(scenario: &Scenario) -> Self {
        match scenario.controller.method {
            Method::BackwardEuler => Self::BackwardEuler(BaselineBackwardEuler::new(scenario)),
            Method::TwoStepMlm => Self::TwoStep(BaselineTwoStep::new(scenario)),
            Method::OneStepMlm => Self::OneStep(BaselineOneStep::new(scenario)),
        }
    }

    pub fn step(
        &mut self,
        q: &Vector<3>,
        qd: &Vector<3>,
        t: f64,
    ) -> Result<BaselineCommand, StepError> {
        match self {
            Self::BackwardEuler(b) => b.step(q, qd, t),
            Self::TwoStep(b) => b.step(q, qd, t),
            Self::OneStep(b) => b.step(q, qd, t),
        }
    }
}

/// Everything a controller benchmark needs: the warm optimized controller,
/// a baseline with the same warm start, and the input state.
pub struct ControllerBench {
    pub name: &'static str,
    pub optimized: AnyController,
    pub baseline: AnyBaseline,
    pub q: Vector<3>,
    pub qd: Vector<3>,
    pub t: f64,
}

impl ControllerBench {
    /// Runs the case for [`WARM_PERIODS`] periods with the optimized
    /// controller driving the plant and the baseline stepped on the same
    /// measured states, so that both carry the same warm-start history
    /// (backward Euler's u and lambda); then takes one step on the reached
    /// state with both, as every timed call after it does.
    pub fn new(case: &Case) -> Self {
        let scenario = &case.scenario;
        let mut plant = Simulator::new(scenario);
        let mut optimized = AnyController::new(scenario);
        let mut baseline = AnyBaseline::new(scenario);
        for i in 0..=WARM_PERIODS {
            let m = plant.measure();
            let u = optimized
                .step(&m.q, &m.qd, m.t)
                .unwrap_or_else(|e| panic!("{}: optimized step {i} failed: {e}", case.name))
                .u;
            baseline
                .step(&m.q, &m.qd, m.t)
                .unwrap_or_else(|e| panic!("{}: baseline step {i} failed: {e}", case.name));
            if i < WARM_PERIODS {
                plant.advance(&u);
            }
        }
        let Measurement { q, qd, t } = plant.measure();
        Self {
            name: case.name,
            optimized,
            baseline,
            q,
            qd,
            t,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use baseline::BaselinePlant;

    fn relative_error(a: f64, b: f64) -> f64 {
        (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
    }

    /// Along an actual run, the baseline, stepped on the same measured states
    /// (so that backward Euler carries the same warm start), gives the same u
    /// as the optimized controller at every step.
    #[test]
    fn baselines_give_the_same_u_as_the_controllers() {
        for case in controller_cases().expect("the repository's scenarios load") {
            let mut plant = Simulator::new(&case.scenario);
            let mut controller = AnyController::new(&case.scenario);
            let mut baseline = AnyBaseline::new(&case.scenario);
            let mut worst = 0.0_f64;
            let mut svd_steps = 0;
            for i in 0..WARM_PERIODS + 200 {
                let m = plant.measure();
                let opt = controller.step(&m.q, &m.qd, m.t).expect("optimized step");
                let base = baseline.step(&m.q, &m.qd, m.t).expect("baseline step");
                assert_eq!(base.u.len(), opt.u.len(), "{}", case.name);
                let error = opt
                    .u
                    .iter()
                    .zip(base.u.iter())
                    .map(|(o, x)| relative_error(*o, *x))
                    .fold(0.0, f64::max);
                assert!(
                    error < 1e-9,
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

    /// One plant period of the baseline plant matches `Simulator::advance`.
    #[test]
    fn baseline_plant_matches_the_simulator() {
        for case in plant_cases().expect("the repository's scenarios load") {
            let (_, mut plant, reached) = run_to(&case.scenario, 300);
            let (x, v) = plant.physical_state();
            let mut base = BaselinePlant::new(&case.scenario, &x, &v);
            for k in 0..50 {
                let u = reached.u * (1.0 + 0.01 * k as f64);
                plant.advance(&u);
                base.advance(&u);
                let (x, v) = plant.physical_state();
                for i in 0..3 {
                    assert!(
                        (x[i] - base.x[i]).abs() < 1e-12 * (1.0 + x[i].abs()),
                        "{}",
                        case.name
                    );
                    assert!(
                        (v[i] - base.v[i]).abs() < 1e-11 * (1.0 + v[i].abs()),
                        "{}",
                        case.name
                    );
                }
            }
        }
    }

    /// The benchmark inputs are valid, and the two implementations compute
    /// the same command on exactly the states the benchmarks time: every
    /// case steps Ok on its reached state, repeatedly (as the timed calls
    /// do), with every entry of u and the Newton iteration count equal.
    #[test]
    fn baselines_give_the_same_u_on_the_benchmarked_states() {
        for case in controller_cases().expect("the repository's scenarios load") {
            let mut b = ControllerBench::new(&case);
            for call in 0..3 {
                let opt = b.optimized.step(&b.q, &b.qd, b.t).expect("optimized step");
                let base = b.baseline.step(&b.q, &b.qd, b.t).expect("baseline step");
                assert_eq!(base.u.len(), opt.u.len(), "{}", case.name);
                for (i, (o, x)) in opt.u.iter().zip(base.u.iter()).enumerate() {
                    let error = relative_error(*o, *x);
                    assert!(
                        error < 1e-9,
                        "{} call {call}: u[{i}] = {o} (optimized) vs {x} (baseline), relative {error:.1e}",
                        case.name
                    );
                }
                assert_eq!(opt.diagnostics.iterations, base.iterations, "{}", case.name);
                assert_eq!(opt.diagnostics.used_svd, base.used_svd, "{}", case.name);
            }
        }
    }
}
