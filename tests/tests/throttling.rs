//! No configuration trips Linux RT throttling: under SCHED_FIFO (granted to
//! root, as in CI) a realtime run with hybrid waits, and one with pure
//! spin waits (whose guard sleeps to stay below the limit), show no
//! controller outage. Throttled, they would: the kernel stops a SCHED_FIFO
//! process that never sleeps for the rest of every throttling period (50 ms
//! of every second by default), an outage of about 50 periods at 1 kHz once
//! a second, in every run. A host that stalls the machine now and then can
//! make one outage too, at random; so a run with an outage is repeated once,
//! and only two in a row fail.
//!
//! Where SCHED_FIFO is not granted, the test says so and checks that the
//! processes warn and report that throttling does not apply; but not under
//! `CI=true`: CI runs as root, where a refused SCHED_FIFO means the test
//! would pass without checking what it is for, so there it fails.

use std::process::Command;

use ctc::{LaunchBuilder, LoopRun};
use ctc_plant::serve::OUTAGE_AFTER_MISSES;
use ctc_shared::scenario::LoopMode;
use ctc_shared::throttling::RtThrottling;
use ctc_shared::transport::Wait;
use ctc_tests::{binaries, document, unique, TempFile};

const PRIORITY: i32 = 80;

fn fifo_run(wait: Wait) -> LoopRun {
    let doc = document(
        "canonical.toml",
        &["timing.horizon=3.0", "loop.mode=realtime"],
    );
    let mut launch = LaunchBuilder::new(binaries(), doc)
        .loop_name(unique("throttling"))
        .mode(LoopMode::Realtime)
        .plant_wait(wait)
        .controller_wait(wait)
        .rt_priority(PRIORITY);
    if std::thread::available_parallelism().is_ok_and(|n| n.get() >= 2) {
        launch = launch.cores(0, 1);
    }
    launch.run().unwrap_or_else(|e| panic!("{wait}: {e}"))
}

/// `CI=true` in the environment, as `.ci/run` sets it.
fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

fn granted(run: &LoopRun) -> bool {
    run.plant.waiting.rt_scheduled && run.controller.waiting.rt_scheduled
}

/// The plant's stderr when it asks for SCHED_FIFO (it gives up connecting at once).
fn plant_warning() -> String {
    let file = TempFile::new("throttling-refused", "toml");
    document("canonical.toml", &[])
        .write(&file.0)
        .expect("temp dir is writable");
    let out = Command::new(binaries().plant)
        .arg(&file.0)
        .args(["--loop-name", &unique("throttling-refused")])
        .args(["--rt-priority", &PRIORITY.to_string()])
        .args(["--connect-timeout", "0.2"])
        .output()
        .expect("plant runs");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn fifo_runs_with_hybrid_or_spin_waits_are_never_throttled() {
    let throttling = RtThrottling::read();
    for wait in [Wait::Hybrid, Wait::Spin] {
        let mut run = fifo_run(wait);
        if !granted(&run) {
            assert!(
                !in_ci(),
                "CI=true: SCHED_FIFO {PRIORITY} was refused ({wait} waits: plant {}, controller {}); \
                 CI runs as root, where this test must check the throttling, not skip it",
                run.plant.waiting.throttling,
                run.controller.waiting.throttling
            );
            eprintln!(
                "throttling test: SCHED_FIFO {PRIORITY} is not granted here; checking the warning instead"
            );
            let stderr = plant_warning();
            assert!(
                stderr.contains("no real-time scheduling"),
                "the plant does not say that SCHED_FIFO was refused: {stderr}"
            );
            for w in [&run.plant.waiting, &run.controller.waiting] {
                assert!(w.throttling.contains("does not apply"), "{w:?}");
            }
            return;
        }
        if !run.plant.outages.is_empty() {
            eprintln!(
                "throttling test ({wait}): an outage in the first run ({:?}); repeating once",
                run.plant.outages
            );
            run = fifo_run(wait);
        }
        let p = &run.plant;
        let d = p.deadlines.as_ref().expect("realtime deadline record");
        assert!(
            p.outages.is_empty() && d.longest_miss_run < OUTAGE_AFTER_MISSES,
            "{wait} waits under SCHED_FIFO: outages in two runs in a row: {:?}; {d}",
            p.outages
        );
        for w in [&p.waiting, &run.controller.waiting] {
            assert_eq!(w.wait, wait.key());
            if throttling.limits() {
                assert!(
                    w.throttling
                        .contains("RT throttling: SCHED_FIFO tasks may use"),
                    "{w:?}"
                );
            }
        }
        if wait == Wait::Spin && throttling.limits() {
            // The controller spins for its states: the guard must have slept.
            assert!(
                run.controller.waiting.guard_sleeps > 0,
                "{:?}",
                run.controller.waiting
            );
        }
    }
}
