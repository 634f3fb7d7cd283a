//! Faults injected into the real processes: killed peers, stale resources,
//! garbage samples, solver trouble, sequence errors and signals. Where a
//! fault needs a misbehaving peer, this test process is that peer, over the
//! same iceoryx2 services.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use ctc::ScenarioDocument;
use ctc_controller::{AnyController, Controller};
use ctc_plant::serve::PlantReport;
use ctc_shared::rt::monotonic_ns;
use ctc_shared::sample::{CommandSample, CommandStatus, PlantStatus, StateSample, MAX_L, MAX_N};
use ctc_shared::transport::{ControllerLink, Endpoint, LinkBuilder, LoopIdentity, Wait};
use ctc_shared::{Coordinates, Inputs};
use ctc_tests::{binaries, document, finish_within, unique, TempFile};

/// One fault test at a time: several kill processes with SIGKILL, whose
/// dead nodes the next iceoryx2 participants clean up, and the realtime
/// ones need the machine's two cores for their deadlines.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A scenario written to a temp file, for processes started by hand.
struct Loop {
    name: String,
    doc: ScenarioDocument,
    file: TempFile,
    report: TempFile,
    csv: TempFile,
}

impl Loop {
    fn new(tag: &str, assignments: &[&str]) -> Self {
        let doc = document("canonical.toml", assignments);
        let file = TempFile::new(tag, "toml");
        doc.write(&file.0).expect("temp dir is writable");
        Loop {
            name: unique(tag),
            doc,
            file,
            report: TempFile::new(tag, "report.toml"),
            csv: TempFile::new(tag, "csv"),
        }
    }

    fn plant(&self, extra: &[&str]) -> Child {
        Command::new(binaries().plant)
            .arg(&self.file.0)
            .args(["--loop-name", &self.name])
            .arg("--report")
            .arg(&self.report.0)
            .arg("--csv")
            .arg(&self.csv.0)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("plant starts")
    }

    fn controller(&self, extra: &[&str]) -> Child {
        Command::new(binaries().controller)
            .arg(&self.file.0)
            .args(["--loop-name", &self.name])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("controller starts")
    }

    fn plant_report(&self) -> PlantReport {
        let text = std::fs::read_to_string(&self.report.0).expect("the plant wrote its report");
        toml::from_str(&text).expect("plant report parses")
    }

    /// u of every row that carries a command (the last row is the final state).
    fn applied_forces(&self) -> Vec<(f64, f64)> {
        let text = std::fs::read_to_string(&self.csv.0).expect("the plant wrote its CSV");
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().expect("CSV header").split(',').collect();
        let column = |name: &str| {
            header
                .iter()
                .position(|c| *c == name)
                .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
        };
        let (t, u0) = (column("t"), column("u0"));
        let rows: Vec<(f64, f64)> = lines
            .map(|line| {
                let cols: Vec<&str> = line.split(',').collect();
                (cols[t].parse().expect("t"), cols[u0].parse().expect("u0"))
            })
            .collect();
        rows[..rows.len() - 1].to_vec()
    }

    fn gravity(&self) -> f64 {
        self.doc.scenario().gravity_compensation()[0]
    }

    fn controller_link(&self) -> ControllerLink {
        let link = LinkBuilder::new(&self.name, LoopIdentity::of(self.doc.scenario()))
            .controller()
            .expect("fake controller connects");
        assert!(link.wait_for_peer(Duration::from_secs(10)), "no plant");
        link
    }
}

fn signal(child: &Child, name: &str) {
    let status = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(status.success());
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The first n coordinates and velocities of a state sample.
fn state_vectors(state: &StateSample) -> (&[f64], &[f64]) {
    let n = state.n as usize;
    (&state.q[..n], &state.qd[..n])
}

/// One command of a fake controller: the seq it answers, u0, and the
/// number of inputs it claims (the model has one).
type Answer = (u64, f64, u32);

/// Serves states as a controller that answers with `answer(state)`; each
/// entry of the returned list is sent after a short pause, in order.
fn fake_controller(
    link: &ControllerLink,
    mut answer: impl FnMut(&StateSample) -> Vec<Answer>,
) -> u64 {
    let mut served = 0;
    while let Some(state) = link.receive_until(monotonic_ns() + 5_000_000_000) {
        if state.status == PlantStatus::Finished as u32 {
            break;
        }
        for (i, (seq, u, l)) in answer(&state).into_iter().enumerate() {
            if i > 0 {
                std::thread::sleep(Duration::from_micros(300));
            }
            link.send(CommandSample::EMPTY, |c| {
                c.seq = seq;
                c.l = l;
                c.status = CommandStatus::Ok as u32;
                // u0 = u, any further claimed inputs just as large.
                c.u = Inputs::repeat(l.min(MAX_L as u32) as usize, u).padded();
            })
            .expect("fake controller sends");
        }
        served += 1;
    }
    served
}

#[test]
fn killed_controller_gets_safe_command_and_a_new_one_takes_over() {
    let _serial = serial();
    let lp = Loop::new("outage", &["timing.horizon=6.0", "loop.mode=realtime"]);
    let plant = lp.plant(&[]);
    let first = lp.controller(&[]);
    std::thread::sleep(Duration::from_millis(1500));
    let mut first = first;
    first.kill().expect("SIGKILL the controller");
    let _ = first.wait();
    std::thread::sleep(Duration::from_millis(1000));
    let second = lp.controller(&[]);
    let plant = finish_within(plant, Duration::from_secs(20), "plant");
    let second = finish_within(second, Duration::from_secs(5), "second controller");
    assert!(plant.status.success(), "{}", stderr(&plant));
    assert!(second.status.success(), "{}", stderr(&second));
    assert!(
        stderr(&plant).contains("taken as gone"),
        "{}",
        stderr(&plant)
    );

    let report = lp.plant_report();
    assert_eq!(
        report.steps, 6000,
        "the plant kept its period through the outage"
    );
    // The kill is the longest outage (a loaded machine may add short ones).
    let outage = report
        .outages
        .iter()
        .max_by_key(|o| o.periods)
        .expect("the outage is reported");
    // Killed about 1.5 s after the plant's start (which includes connecting).
    assert!(outage.start_t > 0.5 && outage.start_t < 2.6, "{outage:?}");
    let end = outage
        .end_t
        .expect("the second controller ended the outage");
    assert!(end - outage.start_t > 0.5, "{outage:?}");
    assert!(outage.periods >= 500, "{outage:?}");
    assert_eq!(outage.safe_command, "gravity");
    // The outage is the run's longest run of consecutive misses, counted
    // apart by the deadline record; every missed period had a stand-in and
    // nothing else did (the killed controller failed no step).
    let deadlines = report.deadlines.as_ref().expect("realtime deadline record");
    assert_eq!(deadlines.longest_miss_run, outage.periods, "{deadlines:?}");
    assert_eq!(deadlines.misses, report.deadline_misses);
    assert_eq!(
        report.safe_applied,
        report.deadline_misses + report.rejected_commands + report.failed_commands,
        "{report:?}"
    );

    // During the outage, after the first periods of the late-command policy,
    // the plant applied exactly the static gravity-compensating force.
    let h = lp.doc.scenario().h;
    let from = outage.start_t + (ctc_plant::serve::OUTAGE_AFTER_MISSES as f64 + 0.5) * h;
    let during: Vec<f64> = lp
        .applied_forces()
        .into_iter()
        .filter(|(t, _)| *t > from && *t < end - 0.5 * h)
        .map(|(_, u)| u)
        .collect();
    assert!(during.len() > 400);
    assert!(during.iter().all(|u| *u == lp.gravity()), "{during:?}");
    // The new controller drives sigma back towards zero: about 3.5 s of
    // (1 + 2t) e^{-2t} decay from the outage's error (< 0.2 m) leaves < 2e-3 m.
    assert!(report.final_sigma.abs() < 5e-3, "{report:?}");
}

#[test]
fn killed_plant_makes_the_controller_exit_with_a_message() {
    let _serial = serial();
    let lp = Loop::new("plant-dies", &["timing.horizon=20.0", "loop.mode=realtime"]);
    let mut plant = lp.plant(&[]);
    let controller = lp.controller(&["--state-timeout", "0.5"]);
    std::thread::sleep(Duration::from_millis(1000));
    plant.kill().expect("SIGKILL the plant");
    let _ = plant.wait();
    let killed = Instant::now();
    let out = finish_within(controller, Duration::from_secs(5), "controller");
    assert!(killed.elapsed() < Duration::from_secs(3));
    assert_eq!(out.status.code(), Some(5), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("the plant is gone"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn processes_killed_with_sigkill_leave_nothing_that_blocks_the_next_start() {
    let _serial = serial();
    let lp = Loop::new("stale", &["timing.horizon=20.0", "loop.mode=realtime"]);
    let mut plant = lp.plant(&[]);
    let mut controller = lp.controller(&[]);
    std::thread::sleep(Duration::from_millis(800));
    plant.kill().expect("SIGKILL");
    controller.kill().expect("SIGKILL");
    let _ = plant.wait();
    let _ = controller.wait();
    // Same loop name, same services: iceoryx2 removes the dead nodes' ports.
    let run = ctc::LaunchBuilder::new(
        binaries(),
        document("canonical.toml", &["timing.horizon=1.0"]),
    )
    .loop_name(&lp.name)
    .mode(ctc_shared::scenario::LoopMode::Lockstep)
    .run()
    .unwrap_or_else(|e| panic!("restart on the same loop: {e}"));
    assert_eq!(run.plant.steps, 1000);
}

#[test]
fn controller_rejects_bad_states_and_sends_no_force() {
    let _serial = serial();
    let lp = Loop::new("bad-states", &[]);
    let controller = lp.controller(&[]);
    let link = LinkBuilder::new(&lp.name, LoopIdentity::of(lp.doc.scenario()))
        .wait(Wait::Event)
        .plant()
        .expect("fake plant connects");
    assert!(link.wait_for_peer(Duration::from_secs(10)));
    let (q0, qd0) = lp.doc.scenario().initial_state();
    let good = |s: &mut StateSample| {
        s.n = 3;
        s.q = Coordinates::from_slice(&q0)
            .expect("3 coordinates")
            .padded();
        s.qd = Coordinates::from_slice(&qd0)
            .expect("3 velocities")
            .padded();
    };
    type Corrupt = fn(&mut StateSample);
    let cases: [(&str, Corrupt, CommandStatus); 8] = [
        ("good state", |_| {}, CommandStatus::Ok),
        (
            "NaN in q",
            |s| s.q[1] = f64::NAN,
            CommandStatus::RejectedInput,
        ),
        (
            "infinite q'",
            |s| s.qd[2] = f64::INFINITY,
            CommandStatus::RejectedInput,
        ),
        (
            "q beyond the model's bounds",
            |s| s.q[0] = 1e300,
            CommandStatus::RejectedInput,
        ),
        ("NaN time", |s| s.t = f64::NAN, CommandStatus::RejectedInput),
        ("wrong n", |s| s.n = 5, CommandStatus::RejectedInput),
        (
            "n beyond the sample's capacity",
            |s| s.n = MAX_N as u32 + 1,
            CommandStatus::RejectedInput,
        ),
        ("good state again", |_| {}, CommandStatus::Ok),
    ];
    for (seq, (what, corrupt, expected)) in cases.iter().enumerate() {
        link.send(StateSample::EMPTY, |s| {
            s.seq = seq as u64;
            good(s);
            corrupt(s);
        })
        .expect("fake plant sends");
        let command = link
            .receive_until(monotonic_ns() + 5_000_000_000)
            .unwrap_or_else(|| panic!("{what}: no answer"));
        assert_eq!(command.seq, seq as u64, "{what}");
        assert_eq!(
            CommandStatus::from_code(command.status),
            Some(*expected),
            "{what}"
        );
        if *expected == CommandStatus::Ok {
            assert_eq!(command.l, 1);
            assert!(command.u[0].is_finite());
        } else {
            assert_eq!(command.l, 0, "{what}: a rejected state carries no force");
            assert!(command.u.iter().all(|u| *u == 0.0), "{what}");
        }
    }
    link.send(StateSample::EMPTY, |s| {
        s.status = PlantStatus::Finished as u32
    })
    .expect("fake plant sends");
    let out = finish_within(controller, Duration::from_secs(5), "controller");
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(String::from_utf8_lossy(&out.stdout).contains("6 rejected inputs"));
}

#[test]
fn plant_rejects_bad_commands_and_applies_the_safe_one() {
    let _serial = serial();
    let lp = Loop::new(
        "bad-commands",
        &[
            "timing.horizon=1.0",
            "loop.mode=lockstep",
            "loop.actuator_limit=100.0",
        ],
    );
    let plant = lp.plant(&[]);
    let link = lp.controller_link();
    let mut controller = AnyController::new(lp.doc.scenario());
    let mut injected = 0;
    fake_controller(&link, |state| {
        assert_eq!(state.n, 3, "plant sends 3 coordinates");
        let (q, qd) = state_vectors(state);
        let u = controller
            .step(q, qd, state.t)
            .expect("canonical BE steps")
            .u[0];
        // A finite force within the limit, but for two inputs (the model has
        // one), and one claiming more inputs than a sample holds.
        let bad = match state.seq % 50 {
            10 => Some((f64::NAN, 1)),
            20 => Some((1e4, 1)),
            30 => Some((f64::NEG_INFINITY, 1)),
            40 => Some((u, 2)),
            45 => Some((u, MAX_L as u32 + 1)),
            _ => None,
        };
        injected += bad.is_some() as u64;
        let (u, l) = bad.unwrap_or((u, 1));
        vec![(state.seq, u, l)]
    });
    let out = finish_within(plant, Duration::from_secs(10), "plant");
    assert!(out.status.success(), "{}", stderr(&out));
    let report = lp.plant_report();
    assert_eq!(injected, 100);
    assert_eq!(report.rejected_commands, 100);
    assert_eq!(report.safe_applied, 100);
    assert_eq!(report.steps, 1000);
    let forces = lp.applied_forces();
    assert!(forces
        .iter()
        .all(|(_, u)| u.is_finite() && u.abs() <= 100.0));
    for (i, (_, u)) in forces.iter().enumerate() {
        if [10, 20, 30, 40, 45].contains(&(i % 50)) {
            assert_eq!(
                *u,
                lp.gravity(),
                "row {i}: the safe command replaced the bad one"
            );
        }
    }
}

#[test]
fn lockstep_never_applies_a_duplicated_or_out_of_order_command() {
    let _serial = serial();
    let lp = Loop::new("sequence", &["timing.horizon=0.5", "loop.mode=lockstep"]);
    let plant = lp.plant(&[]);
    let link = lp.controller_link();
    let marker = |seq: u64| 1e-3 * seq as f64;
    fake_controller(&link, |state| {
        let s = state.seq;
        let mut answers = Vec::new();
        if s > 0 {
            answers.push((s - 1, -999.0, 1)); // a duplicate of the previous answer
        }
        answers.push((s + 1, -777.0, 1)); // one ahead
        answers.push((s, marker(s), 1));
        answers
    });
    let out = finish_within(plant, Duration::from_secs(20), "plant");
    assert!(out.status.success(), "{}", stderr(&out));
    let report = lp.plant_report();
    assert_eq!(report.steps, 500);
    assert!(report.out_of_sequence_commands >= 499, "{report:?}");
    // Every period applied the answer to its own state, once.
    for (i, (_, u)) in lp.applied_forces().iter().enumerate() {
        assert_eq!(*u, marker(i as u64), "row {i}");
    }
}

#[test]
fn realtime_counts_commands_for_old_states_as_stale() {
    let _serial = serial();
    let lp = Loop::new(
        "stale-commands",
        &["timing.horizon=1.0", "loop.mode=realtime"],
    );
    let plant = lp.plant(&[]);
    let link = lp.controller_link();
    let mut controller = AnyController::new(lp.doc.scenario());
    // Every 5th state is answered only with a command for a state three
    // periods old, marked by its force: it must be counted, never applied.
    const STALE_MARKER: f64 = -999.0;
    let mut sent_stale = 0;
    fake_controller(&link, |state| {
        assert_eq!(state.n, 3, "3 coordinates");
        let (q, qd) = state_vectors(state);
        let u = controller
            .step(q, qd, state.t)
            .expect("canonical BE steps")
            .u[0];
        if state.seq % 5 == 0 && state.seq >= 3 {
            sent_stale += 1;
            vec![(state.seq - 3, STALE_MARKER, 1)]
        } else {
            vec![(state.seq, u, 1)]
        }
    });
    let out = finish_within(plant, Duration::from_secs(20), "plant");
    assert!(out.status.success(), "{}", stderr(&out));
    let report = lp.plant_report();
    assert!(
        sent_stale > 150,
        "sent {sent_stale} stale answers: {report:?}"
    );
    // Each stale answer the plant sees is counted (one drained unseen
    // behind a newer command on a loaded machine is not); the periods they
    // stood in for all missed their deadline.
    assert!(report.stale_commands >= 1, "{report:?}");
    assert_eq!(
        report.round_trip.count + report.deadline_misses,
        1000,
        "{report:?}"
    );
    assert!(report.deadline_misses >= sent_stale, "{report:?}");
    assert!(
        lp.applied_forces().iter().all(|(_, u)| *u != STALE_MARKER),
        "a stale command was applied"
    );
}

#[test]
fn solver_trouble_mid_run_gives_a_status_and_the_fallback_never_nan() {
    let _serial = serial();
    // A singular 1-step MLM system (absolute coordinates, non-collocated) and
    // a Newton iteration cap that cannot be met, both in realtime.
    for (tag, assignments) in [
        (
            "singular",
            vec![
                "model.coordinates=absolute",
                "controller.method=one-step-mlm",
            ],
        ),
        (
            "not-converged",
            vec![
                "controller.newton_max_iterations=1",
                "controller.newton_tolerance=1e-300",
            ],
        ),
    ] {
        let mut all = vec!["timing.horizon=1.5", "loop.mode=realtime"];
        all.extend(assignments);
        let lp = Loop::new(tag, &all);
        let plant = lp.plant(&[]);
        let controller = lp.controller(&[]);
        let out = finish_within(plant, Duration::from_secs(15), "plant");
        let c = finish_within(controller, Duration::from_secs(5), "controller");
        assert!(out.status.success(), "{tag}: {}", stderr(&out));
        assert!(c.status.success(), "{tag}: {}", stderr(&c));
        let report = lp.plant_report();
        assert!(report.failed_commands > 100, "{tag}: {report:?}");
        assert!(
            report.safe_applied >= report.failed_commands,
            "{tag}: {report:?}"
        );
        assert!(
            lp.applied_forces().iter().all(|(_, u)| u.is_finite()),
            "{tag}: a NaN reached the plant"
        );
        if tag == "singular" {
            assert_eq!(report.letter, "C", "{report:?}");
        }
    }
}

fn assert_written(path: &Path, what: &str) {
    let len = std::fs::metadata(path)
        .unwrap_or_else(|e| panic!("{what} {}: {e}", path.display()))
        .len();
    assert!(len > 0, "{what} is empty");
}

#[test]
fn sigterm_or_sigint_to_either_process_ends_both_with_records_written() {
    let _serial = serial();
    for (target, sig) in [
        ("plant", "TERM"),
        ("controller", "INT"),
        ("controller", "TERM"),
    ] {
        let lp = Loop::new("signal", &["timing.horizon=60.0", "loop.mode=realtime"]);
        let hgrm = TempFile::new("signal-hgrm", "d");
        std::fs::create_dir_all(&hgrm.0).expect("temp dir is writable");
        let hgrm_arg = hgrm.0.to_string_lossy().into_owned();
        let controller_report = TempFile::new("signal-controller", "toml");
        let controller_report_arg = controller_report.0.to_string_lossy().into_owned();
        let plant = lp.plant(&["--hgrm-dir", &hgrm_arg]);
        let controller =
            lp.controller(&["--hgrm-dir", &hgrm_arg, "--report", &controller_report_arg]);
        std::thread::sleep(Duration::from_millis(1500));
        signal(
            if target == "plant" {
                &plant
            } else {
                &controller
            },
            sig,
        );
        let signalled = Instant::now();
        let plant = finish_within(plant, Duration::from_secs(5), "plant");
        let controller = finish_within(controller, Duration::from_secs(5), "controller");
        let what = format!("SIG{sig} to the {target}");
        assert!(signalled.elapsed() < Duration::from_secs(4), "{what}");
        assert!(plant.status.success(), "{what}: {}", stderr(&plant));
        assert!(
            controller.status.success(),
            "{what}: {}",
            stderr(&controller)
        );
        let report = lp.plant_report();
        assert!(
            report.steps > 500 && report.steps < 60_000,
            "{what}: {report:?}"
        );
        assert_written(&lp.csv.0, "CSV");
        assert_written(&controller_report.0, "controller report");
        for file in [
            "plant_round_trip.hgrm",
            "plant_tick_jitter.hgrm",
            "controller_compute.hgrm",
            "controller_wake_up.hgrm",
        ] {
            assert_written(&hgrm.0.join(file), file);
        }
        assert!(String::from_utf8_lossy(&plant.stdout).contains("plant round trip"));
        if target == "controller" {
            assert!(
                stderr(&plant).contains("controller shut down"),
                "{}",
                stderr(&plant)
            );
        }
    }
}

#[test]
fn controller_rejects_states_whose_sequence_repeats_or_goes_back() {
    let _serial = serial();
    let lp = Loop::new("state-sequence", &[]);
    let controller = lp.controller(&[]);
    let link = LinkBuilder::new(&lp.name, LoopIdentity::of(lp.doc.scenario()))
        .wait(Wait::Event)
        .plant()
        .expect("fake plant connects");
    assert!(link.wait_for_peer(Duration::from_secs(10)));
    let (q0, qd0) = lp.doc.scenario().initial_state();
    // Skipping ahead is fine (realtime keeps the newest state); seq 0 starts
    // a run again (a restarted plant).
    let cases = [
        (0, CommandStatus::Ok),
        (1, CommandStatus::Ok),
        (2, CommandStatus::Ok),
        (2, CommandStatus::RejectedInput),
        (1, CommandStatus::RejectedInput),
        (5, CommandStatus::Ok),
        (0, CommandStatus::Ok),
        (1, CommandStatus::Ok),
    ];
    for (i, (seq, expected)) in cases.into_iter().enumerate() {
        link.send(StateSample::EMPTY, |s| {
            s.seq = seq;
            s.n = 3;
            s.q = Coordinates::from_slice(&q0)
                .expect("3 coordinates")
                .padded();
            s.qd = Coordinates::from_slice(&qd0)
                .expect("3 velocities")
                .padded();
        })
        .expect("fake plant sends");
        let command = link
            .receive_until(monotonic_ns() + 5_000_000_000)
            .unwrap_or_else(|| panic!("state {i} (seq {seq}): no answer"));
        assert_eq!(command.seq, seq, "state {i}");
        assert_eq!(
            CommandStatus::from_code(command.status),
            Some(expected),
            "state {i} (seq {seq})"
        );
        if expected != CommandStatus::Ok {
            assert_eq!(command.l, 0, "state {i}: no force");
            assert!(command.u.iter().all(|u| *u == 0.0), "state {i}");
        }
    }
    link.send(StateSample::EMPTY, |s| {
        s.status = PlantStatus::Finished as u32
    })
    .expect("fake plant sends");
    let out = finish_within(controller, Duration::from_secs(5), "controller");
    assert!(out.status.success(), "{}", stderr(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("8 cycles, 0 rejected inputs, 2 out-of-sequence states, 0 failed steps"),
        "{stdout}"
    );
}
