//! The in-process reference runner: plant and controller stepped alternately
//! in one thread, no IPC. The two-process loop must reproduce it bit for bit.

use ctc_controller::serve::reply;
use ctc_controller::{AnyController, Controller, StepError};
use ctc_plant::{Judged, PeriodJudge, Simulator};
use ctc_shared::classify::Ending;
use ctc_shared::periods::{Applied, Arrival, Period, PeriodLog, Received};
use ctc_shared::rt::monotonic_ns;
use ctc_shared::scenario::{Letter, Scenario};
use ctc_shared::trace::Trace;

#[derive(Clone, Debug)]
pub struct RunReport {
    pub letter: Letter,
    pub ending: Ending,
    /// Control periods completed.
    pub steps: usize,
    pub final_sigma: f64,
    pub tail_max_sigma: f64,
    /// Largest plant constraint drift seen.
    pub max_drift: f64,
    /// Largest Newton iteration count of a step.
    pub max_iterations: u32,
    pub trace: Trace,
    /// Every period's command (as the controller process would have
    /// published it, with its step time) and what was applied: what a
    /// recording (`ctc simulate --mcap`) writes.
    pub periods: PeriodLog,
}

/// Runs a scenario to its horizon (or to the first failed step).
pub fn run(scenario: &Scenario) -> RunReport {
    let mut plant = Simulator::new(scenario);
    let mut controller = AnyController::new(scenario);
    let mut judge = PeriodJudge::new(scenario);
    let steps = scenario.steps();
    let sizes = scenario.sizes();
    let mut trace = Trace::with_capacity(steps + 1, sizes.n, sizes.l);
    let mut periods = PeriodLog::with_capacity(steps + 1);
    let mut max_iterations = 0;
    let mut ending = Ending::Completed;
    let mut completed = 0;

    for i in 0..=steps {
        let m = plant.measure();
        let Judged { mut row, diverged } = judge.judge(&m, plant.constraint_drift());
        if diverged {
            trace.push(&row);
            ending = Ending::Failed { t: m.t };
            break;
        }
        if i == steps {
            trace.push(&row);
            break;
        }
        let start = monotonic_ns();
        let result = controller.step(&m.q, &m.qd, m.t);
        let compute_ns = monotonic_ns().saturating_sub(start);
        periods.command(Received {
            period: i as u64,
            t: m.t,
            arrival: Arrival::InTime,
            command: reply(i as u64, compute_ns, &result),
        });
        let mut period = Period {
            seq: i as u64,
            t: m.t,
            tick_lateness_ns: None,
            round_trip_ns: None,
            compute_ns: Some(compute_ns),
            deadline_missed: false,
            machine_stall: false,
            applied: Applied::Nothing,
        };
        match result {
            Ok(command) => {
                period.applied = Applied::Command;
                periods.period(period);
                row.u = command.u;
                row.iterations = command.diagnostics.iterations;
                row.residual = command.diagnostics.residual;
                row.condition = command.diagnostics.condition;
                max_iterations = max_iterations.max(command.diagnostics.iterations);
                trace.push(&row);
                plant.advance(&command.u);
                completed += 1;
            }
            Err(error) => {
                periods.period(period);
                trace.push(&row);
                ending = match error {
                    StepError::Singular { condition } => Ending::Singular { t: m.t, condition },
                    _ => Ending::Failed { t: m.t },
                };
                break;
            }
        }
    }
    let final_sigma = trace.last().map_or(f64::NAN, |r| r.sigma);
    RunReport {
        letter: judge.letter(ending),
        ending,
        steps: completed,
        final_sigma,
        tail_max_sigma: judge.tail_max_sigma(),
        max_drift: judge.max_drift(),
        max_iterations,
        trace,
        periods,
    }
}

/// How a run ended, in a few words.
pub fn describe(r: &RunReport) -> String {
    match r.ending {
        Ending::Completed => format!("tail max |sigma| {:.2e}", r.tail_max_sigma),
        Ending::Singular { t, condition } => format!("singular at t = {t} (cond {condition:.1e})"),
        Ending::Failed { t } => format!("failed at t = {t}"),
    }
}
