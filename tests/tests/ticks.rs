//! The plant's tick records: after a stall the plant runs the periods it
//! owes back to back, each tick already late. The tick jitter counts them
//! (the loop's truth); the tick wake-ups count only the ticks the plant
//! waited for, as cyclictest counts its wake-ups, so that one can be held
//! against `ctc doctor`'s timer floor.

use std::time::Duration;

use ctc_controller::serve::Exit;
use ctc_controller::AnyController;
use ctc_plant::driver::{PlantDriver, SimulatedPlant};
use ctc_plant::{Measurement, Simulator};
use ctc_tests::{document, realtime_pair};

/// The driver stalls this long once (a plant held off its CPU).
const STALL: Duration = Duration::from_millis(30);
const STALL_AT_PERIOD: u64 = 100;

/// The simulator, stalling once in one period's integration.
struct StallingPlant {
    plant: SimulatedPlant,
    periods: u64,
}

impl PlantDriver for StallingPlant {
    fn read_state(&mut self) -> Measurement {
        self.plant.read_state()
    }
    fn apply_command(&mut self, u: &[f64]) {
        self.periods += 1;
        if self.periods == STALL_AT_PERIOD {
            std::thread::sleep(STALL);
        }
        self.plant.apply_command(u);
    }
}

#[test]
fn catch_up_ticks_after_a_stall_are_jitter_but_not_wake_ups() {
    let scenario = document(
        "canonical.toml",
        &["loop.mode=realtime", "timing.horizon=0.4"],
    )
    .scenario()
    .clone();
    let driver = StallingPlant {
        plant: SimulatedPlant(Simulator::new(&scenario)),
        periods: 0,
    };
    let (report, exit, controller_report) =
        realtime_pair(&scenario, "ticks", AnyController::new, driver);
    assert!(matches!(exit, Ok(Exit::Finished)), "{exit:?}");

    let jitter = report
        .tick_jitter
        .expect("realtime records the tick jitter");
    let wake_up = report
        .tick_wake_up
        .expect("realtime records the tick wake-ups");
    let periods = scenario.steps() as u64;
    // One tick per period and the final measurement, whatever the machine did.
    assert_eq!(jitter.count, periods + 1, "{jitter:?}");
    // The stall made the next tick at least the stall, less a period, late.
    let h_us = scenario.h * 1e6;
    assert!(
        jitter.max_us >= STALL.as_secs_f64() * 1e6 - h_us,
        "{jitter:?}"
    );
    // The periods the stall owed (30 at 1 kHz, less one) were run without
    // waiting: not wake-ups. The machine's own stalls may add more.
    let owed = (STALL.as_secs_f64() / scenario.h) as u64 - 1;
    assert!(wake_up.count >= 1, "{wake_up:?}");
    assert!(
        wake_up.count <= jitter.count - owed,
        "wake-ups {} of {} ticks, {owed} owed: {wake_up:?}",
        wake_up.count,
        jitter.count
    );
    // The owed periods woke past their deadlines. Most miss them; a few
    // may still be answered (the woken controller thread can preempt the
    // plant right after its publish, and the answer is there at the first
    // look: seen in CI, where 100..105 were answered and 106..129 missed).
    // Every owed period that missed is named the plant's own overrun, and
    // the loop's rules call each a machine stall.
    let d = report.deadlines.expect("realtime records the deadlines");
    assert_eq!(d.misses_not_itemised, 0, "{d:?}");
    let owed_window = STALL_AT_PERIOD..=STALL_AT_PERIOD + owed;
    let owed_misses: Vec<_> = d
        .misses_itemised
        .iter()
        .filter(|m| owed_window.contains(&m.seq))
        .collect();
    assert!(owed_misses.len() as u64 >= owed / 2, "{owed} owed: {d:?}");
    assert!(
        d.plant_overrun_misses >= owed_misses.len() as u64 && d.plant_overrun_misses <= d.misses,
        "{} owed periods missed: {d:?}",
        owed_misses.len()
    );
    assert!(owed_misses.iter().all(|m| m.machine_stall), "{d:?}");
    // The kernel does not call them so: a sleeping driver is not waiting
    // for a CPU, and the controller had its state only after the deadline,
    // so neither thread's run-queue wait puts more than a few of them on
    // the machine: they are the loop's. (Under the loop's own rules, which
    // make them machine stalls, this fails.)
    assert!(d.run_queue_read, "schedstat was read: {d:?}");
    assert!(controller_report.run_queue.read, "{controller_report:?}");
    let owed_with_evidence = owed_misses
        .iter()
        .filter(|m| d.on_the_machine(m, &controller_report.run_queue))
        .count();
    assert!(
        2 * owed_with_evidence <= owed_misses.len(),
        "{owed_with_evidence} of the {} owed misses on the machine: {:?}",
        owed_misses.len(),
        controller_report.run_queue
    );
}
