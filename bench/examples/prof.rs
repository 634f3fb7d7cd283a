//! Instruction-count harness for one benchmark case under callgrind: the
//! controller step alternating the two states `compute_report` times
//! ([`ControllerBench`]), or the plant period from the state a run reaches
//! (under the command applied there), each behind an `#[inline(never)]`
//! function so that callgrind attributes exactly the timed work to it.
//!
//! ```text
//! cargo build --release -p ctc-bench --example prof
//! valgrind --tool=callgrind --toggle-collect='*prof::target*' \
//!     --callgrind-out-file=/tmp/cg.be-crane target/release/examples/prof be/crane
//! callgrind_annotate /tmp/cg.be-crane | head -30
//! ```
//!
//! With `--toggle-collect` the program total is the targets' alone: divide
//! it by CALLS (default 1000). Cases: `be/chain`, `two-step/chain`,
//! `one-step/chain`, `be/crane`, `two-step/crane`, `one-step/crane`,
//! `plant/chain`, `plant/crane`, and `STEP/nchain-N`, `plant/nchain-N`
//! (STEP one of `be`, `two-step`, `one-step`; the collocated task), and
//! any other case of `compute_report` by its name (the machines: found by
//! running every machine cell first; `prof list` names them).
//! Without valgrind it prints the commands' first entries, as a check.

use std::hint::black_box;

use ctc_bench::{
    chain_scenario, crane_scenario, nchain_case, run_to, Case, ControllerBench, Family, NChainTask,
    State, WARM_PERIODS,
};
use ctc_controller::{AnyController, Controller};
use ctc_plant::Simulator;
use ctc_shared::model::chain::ChainTask;
use ctc_shared::model::crane::CraneTask;
use ctc_shared::scenario::{Method, Scenario};

#[inline(never)]
fn target_plant(plant: &mut Simulator, u: &[f64], calls: usize) {
    for _ in 0..calls {
        plant.advance(black_box(u));
    }
}

#[inline(never)]
fn target_step(controller: &mut AnyController, states: &[State; 2], calls: usize) -> f64 {
    let mut sum = 0.0;
    for i in 0..calls {
        let s = &states[i % 2];
        if let Ok(command) =
            black_box(controller.step(black_box(&s.q), black_box(&s.qd), black_box(s.t)))
        {
            sum += command.u[0];
        }
    }
    sum
}

fn method(key: &str) -> Option<Method> {
    match key {
        "be" | "plant" => Some(Method::BackwardEuler),
        "two-step" => Some(Method::TwoStepMlm),
        "one-step" => Some(Method::OneStepMlm),
        _ => None,
    }
}

fn case(name: &str) -> Option<Case> {
    let (key, model) = name.split_once('/')?;
    let method = method(key)?;
    let case = |family, scenario: Scenario| Case {
        name: name.to_string(),
        family,
        servo: scenario.servo(),
        scenario,
    };
    match model {
        "chain" => {
            let task = if method == Method::OneStepMlm {
                ChainTask::Collocated
            } else {
                ChainTask::NonCollocated1
            };
            Some(case(Family::Chain, chain_scenario(task, method).ok()?))
        }
        "crane" => {
            let task = if key == "be" || key == "plant" {
                CraneTask::PayloadPosition
            } else {
                CraneTask::CartPosition
            };
            Some(case(Family::Crane, crane_scenario(task, method).ok()?))
        }
        _ => {
            let masses = model.strip_prefix("nchain-")?.parse().ok()?;
            nchain_case(masses, method, NChainTask::Collocated).ok()
        }
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "be/crane".to_string());
    let calls: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(1000);
    if name == "list" {
        for c in ctc_bench::machine_cases().into_iter().flatten() {
            println!("{}", c.name);
        }
        for c in ctc_bench::machine_plant_cases().into_iter().flatten() {
            println!("{}", c.name);
        }
        return;
    }
    let found = case(&name).or_else(|| {
        let cases = if name.starts_with("plant/") {
            ctc_bench::machine_plant_cases()
        } else {
            ctc_bench::machine_cases()
        };
        cases.ok()?.into_iter().find(|c| c.name == name)
    });
    let Some(case) = found else {
        eprintln!("prof: unknown case `{name}`");
        std::process::exit(2);
    };
    if name.starts_with("plant/") {
        let (_, mut plant, reached) = run_to(&case, WARM_PERIODS);
        target_plant(&mut plant, &reached.u, calls);
        let (q, _) = plant.state();
        println!("{name}: {calls} periods, q[0] = {:.17e}", q[0]);
    } else {
        let mut bench = ControllerBench::new(&case);
        let sum = target_step(&mut bench.optimized, &bench.states, calls);
        println!("{name}: {calls} steps, sum of u[0] = {sum:.17e}");
    }
}
