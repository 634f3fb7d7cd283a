//! Misses are the machine's only on the kernel's evidence (issue 23): a
//! controller step made slow on purpose misses its deadline, and the loop's
//! own clocks see the controller "off its CPU" (its step's wall time ran
//! past its CPU time), but its thread never waited for a CPU, so the
//! misses are the loop's.

use std::time::Duration;

use ctc_controller::serve::Exit;
use ctc_controller::{AnyController, Command, Controller, StepError};
use ctc_plant::driver::SimulatedPlant;
use ctc_plant::Simulator;
use ctc_shared::scenario::Scenario;
use ctc_tests::{document, realtime_pair};

/// Every `SLOW_EVERY`-th period's step sleeps `SLOW_BY` (the deadline is
/// 0.8 of the 1 ms period).
const SLOW_EVERY: u64 = 50;
const SLOW_BY: Duration = Duration::from_millis(3);

/// The controller, sleeping inside some steps: the test-only hook.
struct SlowController {
    inner: AnyController,
    h: f64,
}

impl SlowController {
    fn slow(seq: u64) -> bool {
        seq % SLOW_EVERY == SLOW_EVERY / 2
    }
}

impl Controller for SlowController {
    fn step(&mut self, q: &[f64], qd: &[f64], t: f64) -> Result<Command, StepError> {
        if Self::slow((t / self.h).round() as u64) {
            std::thread::sleep(SLOW_BY);
        }
        self.inner.step(q, qd, t)
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
}

#[test]
fn a_slow_controller_step_misses_and_the_misses_are_the_loops() {
    let scenario = document(
        "canonical.toml",
        &["loop.mode=realtime", "timing.horizon=0.6"],
    )
    .scenario()
    .clone();
    let slow = |scenario: &Scenario| SlowController {
        inner: AnyController::new(scenario),
        h: scenario.h,
    };
    let driver = SimulatedPlant(Simulator::new(&scenario));
    let (report, exit, controller_report) = realtime_pair(&scenario, "attribution", slow, driver);
    assert!(matches!(exit, Ok(Exit::Finished)), "{exit:?}");

    let d = report.deadlines.expect("realtime records the deadlines");
    assert_eq!(d.misses_not_itemised, 0, "{d:?}");
    let slow_periods = (0..scenario.steps() as u64)
        .filter(|&seq| SlowController::slow(seq))
        .count();
    // Each slow step answers 3 ms after its state: past its deadline.
    let slow_misses: Vec<_> = d
        .misses_itemised
        .iter()
        .filter(|m| SlowController::slow(m.seq))
        .collect();
    assert_eq!(slow_misses.len(), slow_periods, "{d:?}");
    // The controller slept; it did not wait for a CPU: no more than a few
    // of them (a machine that also held a thread up then) are put on the
    // machine. Under the loop's own rules (the controller's step ran 3 ms
    // of wall time on microseconds of CPU: "held off its CPU across the
    // deadline") every one of them is a controller stall, and this fails.
    assert!(controller_report.run_queue.read, "{controller_report:?}");
    let on_the_machine = slow_misses
        .iter()
        .filter(|m| d.on_the_machine(m, &controller_report.run_queue))
        .count();
    assert!(
        2 * on_the_machine <= slow_misses.len(),
        "{on_the_machine} of the {} slow steps' misses on the machine: {:?}",
        slow_misses.len(),
        controller_report.run_queue
    );
}
