//! A hostile peer over iceoryx2: a process that opens a loop's services with
//! the right sample types, straight through iceoryx2 (no identity check of
//! its own), and publishes garbage. Each service takes one publisher and one
//! subscriber, so beside a running pair it gets no port at all; where a
//! role is free (the plant started, its controller not yet or no longer) it
//! takes that role, and its garbage must be refused or counted, never
//! applied, and neither process may crash or hang.

use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use ctc::{LaunchBuilder, ScenarioDocument};
use ctc_controller::{AnyController, Controller};
use ctc_shared::periods::{Applied, Arrival};
use ctc_shared::rt::monotonic_ns;
use ctc_shared::sample::{CommandSample, CommandStatus, PlantStatus, StateSample, MAX_N};
use ctc_shared::scenario::LoopMode;
use ctc_shared::transport::{
    control_loop_service, service_names, ConnectError, Ipc, LinkBuilder, LoopIdentity,
};
use ctc_shared::Coordinates;
use ctc_tests::{binaries, document, finish_within, unique, TempFile};

/// One process pair at a time (realtime runs need the two cores).
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The hostile end: a publisher of `Tx`, a subscriber of `Rx` and a
/// notifier, on the loop's services as whoever created them configured them.
struct Hostile<
    Tx: ZeroCopySend + std::fmt::Debug + 'static,
    Rx: ZeroCopySend + std::fmt::Debug + 'static,
> {
    publisher: Publisher<Ipc, Tx, ()>,
    subscriber: Subscriber<Ipc, Rx, ()>,
    notifier: Notifier<Ipc>,
    _node: Node<Ipc>,
}

/// The error of the first port iceoryx2 refuses, by name.
type Refused = String;

fn node() -> Node<Ipc> {
    set_log_level(LogLevel::Fatal);
    NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .expect("a node")
}

/// A service of the loop, opened without asking for its attributes (the
/// loop's identity): what any process of the same user can do.
fn open<T: ZeroCopySend + std::fmt::Debug + 'static>(
    node: &Node<Ipc>,
    name: &str,
) -> iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()> {
    let name = ServiceName::new(name).expect("service name");
    let end = Instant::now() + Duration::from_secs(10);
    loop {
        match control_loop_service::<T>(node, &name).open() {
            Ok(service) => return service,
            Err(e) if Instant::now() > end => panic!("{name}: {e:?}"),
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
}

fn open_event(
    node: &Node<Ipc>,
    name: &str,
) -> iceoryx2::service::port_factory::event::PortFactory<Ipc> {
    let name = ServiceName::new(name).expect("service name");
    let end = Instant::now() + Duration::from_secs(10);
    loop {
        match node.service_builder(&name).event().open() {
            Ok(service) => return service,
            Err(e) if Instant::now() > end => panic!("{name}: {e:?}"),
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
}

impl<
        Tx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
        Rx: ZeroCopySend + std::fmt::Debug + Copy + 'static,
    > Hostile<Tx, Rx>
{
    /// Publishes on `tx`, subscribes to `rx`, notifies on `tx_event`.
    fn attach(tx: &str, rx: &str, tx_event: &str) -> Result<Self, Refused> {
        let node = node();
        let publisher = open::<Tx>(&node, tx)
            .publisher_builder()
            .create()
            .map_err(|e| format!("publisher on {tx}: {e:?}"))?;
        let subscriber = open::<Rx>(&node, rx)
            .subscriber_builder()
            .create()
            .map_err(|e| format!("subscriber on {rx}: {e:?}"))?;
        let notifier = open_event(&node, tx_event)
            .notifier_builder()
            .create()
            .map_err(|e| format!("notifier on {tx_event}: {e:?}"))?;
        Ok(Hostile {
            publisher,
            subscriber,
            notifier,
            _node: node,
        })
    }

    fn send(&self, value: Tx) {
        let sample = self.publisher.loan_uninit().expect("loan");
        sample.write_payload(value).send().expect("send");
        let _ = self.notifier.notify();
    }

    /// The newest sample, waiting (spinning) at most `timeout`.
    fn receive(&self, timeout: Duration) -> Option<Rx> {
        let end = Instant::now() + timeout;
        loop {
            let mut newest = None;
            while let Ok(Some(sample)) = self.subscriber.receive() {
                newest = Some(*sample.payload());
            }
            if newest.is_some() || Instant::now() > end {
                return newest;
            }
            std::thread::yield_now();
        }
    }
}

/// The hostile process as the loop's controller.
fn as_controller(loop_name: &str) -> Result<Hostile<CommandSample, StateSample>, Refused> {
    let [state, command, _, command_ev] = service_names(loop_name);
    Hostile::attach(&command, &state, &command_ev)
}

/// The hostile process as the loop's plant.
fn as_plant(loop_name: &str) -> Result<Hostile<StateSample, CommandSample>, Refused> {
    let [state, command, state_ev, _] = service_names(loop_name);
    Hostile::attach(&state, &command, &state_ev)
}

#[test]
fn beside_a_running_loop_a_hostile_process_gets_no_port() {
    let _serial = serial();
    let name = unique("hostile-beside");
    let doc = document("canonical.toml", &["timing.horizon=3.0"]);
    let run = {
        let (name, doc) = (name.clone(), doc.clone());
        std::thread::spawn(move || {
            LaunchBuilder::new(binaries(), doc)
                .loop_name(name)
                .mode(LoopMode::Realtime)
                .run()
        })
    };
    // Both ends attached: one publisher and one subscriber on each data service.
    let node = node();
    let [state, command, state_ev, command_ev] = service_names(&name);
    let state_service = open::<StateSample>(&node, &state);
    let command_service = open::<CommandSample>(&node, &command);
    let (state_events, command_events) =
        (open_event(&node, &state_ev), open_event(&node, &command_ev));
    let end = Instant::now() + Duration::from_secs(10);
    // And one notifier and one listener on each event service: the ends
    // create those after their data ports, and a hostile port taken in
    // between would be a race of this test, not a hole in the loop.
    let attached = || {
        let (s, c) = (
            state_service.dynamic_config(),
            command_service.dynamic_config(),
        );
        let (se, ce) = (
            state_events.dynamic_config(),
            command_events.dynamic_config(),
        );
        s.number_of_publishers() > 0
            && s.number_of_subscribers() > 0
            && c.number_of_publishers() > 0
            && c.number_of_subscribers() > 0
            && se.number_of_notifiers() > 0
            && se.number_of_listeners() > 0
            && ce.number_of_notifiers() > 0
            && ce.number_of_listeners() > 0
    };
    while !attached() {
        assert!(Instant::now() < end, "the loop did not start");
        std::thread::sleep(Duration::from_millis(5));
    }
    let refused = [
        ("a controller", as_controller(&name).err()),
        ("a plant", as_plant(&name).err()),
        (
            "a second subscriber to the states",
            state_service
                .subscriber_builder()
                .create()
                .err()
                .map(|e| format!("{e:?}")),
        ),
        (
            "a second subscriber to the commands",
            command_service
                .subscriber_builder()
                .create()
                .err()
                .map(|e| format!("{e:?}")),
        ),
        (
            "a listener on the state events",
            open_event(&node, &state_ev)
                .listener_builder()
                .create()
                .err()
                .map(|e| format!("{e:?}")),
        ),
        (
            "a notifier on the command events",
            open_event(&node, &command_ev)
                .notifier_builder()
                .create()
                .err()
                .map(|e| format!("{e:?}")),
        ),
    ];
    for (what, error) in &refused {
        let error = error
            .as_deref()
            .unwrap_or_else(|| panic!("{what} got a port"));
        assert!(error.contains("ExceedsMax"), "{what}: {error}");
    }
    // Through the library, with the loop's identity: refused by name.
    let scenario = doc.scenario();
    match LinkBuilder::new(&name, LoopIdentity::of(scenario)).controller() {
        Err(ConnectError::AlreadyConnected { .. }) => {}
        other => panic!("a second controller: {:?}", other.err()),
    }
    let run = run
        .join()
        .expect("the launcher")
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(run.plant.steps, 3000, "{}", run.plant.ending);
    assert_eq!(
        (
            run.plant.rejected_commands,
            run.plant.failed_commands,
            run.plant.out_of_sequence_commands,
            run.controller.rejected_inputs,
            run.controller.out_of_sequence_states
        ),
        (0, 0, 0, 0, 0),
        "nothing of the hostile process reached the loop"
    );
}

/// A scenario file and the plant's records.
struct Files {
    doc: ScenarioDocument,
    scenario: TempFile,
    mcap: TempFile,
    report: TempFile,
}

impl Files {
    fn new(tag: &str, assignments: &[&str]) -> Self {
        let doc = document("canonical.toml", assignments);
        let scenario = TempFile::new(tag, "toml");
        doc.write(&scenario.0).expect("temp dir");
        Files {
            doc,
            scenario,
            mcap: TempFile::new(tag, "mcap"),
            report: TempFile::new(tag, "report.toml"),
        }
    }
}

const LIMIT: f64 = 100.0;

/// What the hostile controller sends for state `seq`: commands in order,
/// and whether the last one is a valid answer (the plant may apply it).
fn garbage(seq: u64, valid: CommandSample, realtime: bool) -> Vec<CommandSample> {
    let bad = |change: &dyn Fn(&mut CommandSample)| {
        let mut c = valid;
        change(&mut c);
        c
    };
    let case = seq % 16;
    match case {
        1 => vec![bad(&|c| c.u[0] = f64::NAN)],
        2 => vec![bad(&|c| c.u[0] = f64::INFINITY)],
        3 => vec![bad(&|c| c.u[0] = -1e300)],
        4 => vec![bad(&|c| c.l = 0)],
        5 => vec![bad(&|c| c.l = 2)],
        6 => vec![bad(&|c| c.l = u32::MAX)],
        // Answers to other states, then (lockstep) the right one.
        7 => vec![bad(&|c| c.seq = seq + 1), valid],
        8 => vec![bad(&|c| c.seq = u64::MAX), valid],
        9 => vec![bad(&|c| c.seq = seq - 1), valid],
        // Diagnostics garbage and garbage beyond l around a valid u: applied, as u[..l] is valid.
        10 => vec![bad(&|c| {
            c.compute_ns = u64::MAX;
            c.iterations = u32::MAX;
            c.rank = u32::MAX;
            c.residual = f64::NAN;
            c.condition = f64::NEG_INFINITY;
            c.u[1..].fill(f64::NAN);
        })],
        // A status no controller sends, and a failure status with a force
        // (realtime; in lockstep a failed step ends the run).
        11 if realtime => vec![bad(&|c| c.status = 1000)],
        12 if realtime => vec![bad(&|c| c.status = CommandStatus::RejectedInput as u32)],
        _ => vec![valid],
    }
}

/// Whether the plant may apply `c` as it is (its u is what the model takes).
fn applicable(c: &CommandSample, l: usize) -> bool {
    c.status == CommandStatus::Ok as u32
        && c.l as usize == l
        && c.u[..l].iter().all(|u| u.is_finite() && u.abs() <= LIMIT)
}

/// The real plant against a hostile controller that answers every state
/// (with the real controller's force where it does not send garbage).
fn hostile_controller_run(mode: LoopMode, horizon: f64) {
    let _serial = serial();
    let tag = format!("hostile-{}", mode.key());
    let files = Files::new(
        &tag,
        &[
            &format!("timing.horizon={horizon}"),
            &format!("loop.mode={}", mode.key()),
            &format!("loop.actuator_limit={LIMIT}"),
        ],
    );
    let name = unique(&tag);
    let plant = Command::new(binaries().plant)
        .arg(&files.scenario.0)
        .args(["--loop-name", &name])
        .arg("--mcap")
        .arg(&files.mcap.0)
        .arg("--report")
        .arg(&files.report.0)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("plant starts");
    let hostile =
        as_controller(&name).unwrap_or_else(|e| panic!("the controller's role is free: {e}"));
    let scenario = files.doc.scenario();
    let l = scenario.sizes().l;
    let mut controller = AnyController::new(scenario);
    let realtime = mode == LoopMode::Realtime;
    // The valid forces sent, by the state they claim to answer: the only
    // ones the plant may apply to that state.
    let mut valid_sent: BTreeMap<u64, Vec<CommandSample>> = BTreeMap::new();
    while let Some(state) = hostile.receive(Duration::from_secs(5)) {
        if state.status == PlantStatus::Finished as u32 {
            break;
        }
        let n = state.n as usize;
        let step = controller.step(&state.q[..n], &state.qd[..n], state.t);
        let mut valid = CommandSample::EMPTY;
        valid.seq = state.seq;
        valid.status = CommandStatus::Ok as u32;
        let Ok(command) = step else { continue };
        valid.l = command.u.len() as u32;
        valid.u = command.u.padded();
        for (i, c) in garbage(state.seq, valid, realtime).into_iter().enumerate() {
            if i > 0 {
                // Buffer of one: the plant reads the first before the next.
                std::thread::sleep(Duration::from_micros(200));
            }
            // Lockstep: a valid force for another state than this one must
            // never be applied. Realtime: one for the next state arrives in
            // time for it when this answer is late, and is then its answer
            // (a force claiming a state is all the plant can judge).
            if applicable(&c, l) && (realtime || c.seq == state.seq) {
                valid_sent.entry(c.seq).or_default().push(c);
            }
            hostile.send(c);
        }
    }
    let out = finish_within(plant, Duration::from_secs(30), "plant");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let report: ctc_plant::serve::PlantReport =
        toml::from_str(&std::fs::read_to_string(&files.report.0).expect("report")).expect("parses");
    let steps = (horizon * 1000.0).round() as u64;
    assert_eq!(report.steps, steps, "{}", report.ending);

    // What the plant received and applied, period by period (its recording).
    let recording = ctc_record::read(&files.mcap.0).unwrap_or_else(|e| panic!("{e}"));
    let mut in_time = BTreeMap::new();
    let (mut rejected, mut failed, mut out_of_sequence) = (0, 0, 0);
    for r in &recording.commands {
        match r.arrival {
            Arrival::InTime => {
                in_time.insert(r.period, r.command);
                if r.command.status != CommandStatus::Ok as u32 {
                    failed += 1;
                } else if !applicable(&r.command, l) {
                    rejected += 1;
                }
            }
            Arrival::OutOfSequence => out_of_sequence += 1,
            Arrival::Late | Arrival::Stale => {}
        }
    }
    let gravity = scenario.gravity_compensation();
    let mut applied_garbage_refused = 0;
    for a in &recording.applied {
        assert!(
            a.u.iter().all(|u| u.is_finite() && u.abs() <= LIMIT),
            "period {}: {:?} applied",
            a.seq,
            a.u
        );
        match (a.source, in_time.get(&a.seq)) {
            (Applied::Command, Some(c)) => {
                let sent = valid_sent.get(&a.seq).map_or(&[][..], Vec::as_slice);
                assert!(
                    sent.iter()
                        .any(|s| &s.u[..l] == a.u.as_slice() && &c.u[..l] == a.u.as_slice()),
                    "period {}: applied {:?}, received {c:?}; valid forces sent for it: {sent:?}",
                    a.seq,
                    a.u
                );
                assert!(applicable(c, l));
            }
            (Applied::Command, None) => panic!("period {}: applied without a command", a.seq),
            (source, Some(c)) => {
                assert!(
                    !applicable(c, l),
                    "period {}: {c:?} refused as {source:?}",
                    a.seq
                );
                assert_eq!(source, Applied::Safe(scenario.control_loop.safe_command));
                assert_eq!(a.u.as_slice(), &gravity[..], "period {}", a.seq);
                applied_garbage_refused += 1;
            }
            (_, None) => assert!(realtime, "lockstep: period {} had no command", a.seq),
        }
    }
    assert_eq!(
        (report.rejected_commands, report.failed_commands),
        (rejected, failed),
        "the report counts each refused command"
    );
    assert_eq!(applied_garbage_refused, rejected + failed);
    assert!(rejected > steps / 16, "{rejected} rejected");
    if realtime {
        assert!(failed > 0, "no failure status reached the plant in time");
        assert_eq!(report.out_of_sequence_commands, 0);
    } else {
        assert_eq!(failed, 0);
        assert_eq!(report.out_of_sequence_commands, out_of_sequence);
        assert!(out_of_sequence > steps / 16, "{out_of_sequence}");
    }
    println!(
        "{}: {} periods, {rejected} commands rejected, {failed} failed, {out_of_sequence} out \
         of sequence, late {}, stale {}, deadline misses {}, safe applied {}",
        mode.key(),
        report.steps,
        report.late_commands,
        report.stale_commands,
        report.deadline_misses,
        report.safe_applied
    );
}

#[test]
fn a_hostile_controller_in_lockstep_gets_no_garbage_applied() {
    hostile_controller_run(LoopMode::Lockstep, 1.0);
}

#[test]
fn a_hostile_controller_in_realtime_gets_no_garbage_applied() {
    hostile_controller_run(LoopMode::Realtime, 2.0);
}

#[test]
fn a_shutdown_from_a_hostile_controller_stops_the_plant_cleanly() {
    let _serial = serial();
    let files = Files::new("hostile-shutdown", &["loop.mode=lockstep"]);
    let name = unique("hostile-shutdown");
    let plant = Command::new(binaries().plant)
        .arg(&files.scenario.0)
        .args(["--loop-name", &name])
        .arg("--mcap")
        .arg(&files.mcap.0)
        .arg("--report")
        .arg(&files.report.0)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("plant starts");
    let hostile =
        as_controller(&name).unwrap_or_else(|e| panic!("the controller's role is free: {e}"));
    let mut controller = AnyController::new(files.doc.scenario());
    for _ in 0..50 {
        let state = hostile.receive(Duration::from_secs(5)).expect("a state");
        let n = state.n as usize;
        let u = controller
            .step(&state.q[..n], &state.qd[..n], state.t)
            .expect("canonical steps")
            .u;
        let mut c = CommandSample::EMPTY;
        c.seq = state.seq;
        c.l = u.len() as u32;
        c.u = u.padded();
        hostile.send(c);
    }
    let _ = hostile.receive(Duration::from_secs(5)).expect("state 50");
    let mut shutdown = CommandSample::EMPTY;
    shutdown.seq = u64::MAX;
    shutdown.status = CommandStatus::Shutdown as u32;
    hostile.send(shutdown);
    let out = finish_within(plant, Duration::from_secs(10), "plant");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stderr.contains("the controller shut down"),
        "{stderr}"
    );
    let report: ctc_plant::serve::PlantReport =
        toml::from_str(&std::fs::read_to_string(&files.report.0).expect("report")).expect("parses");
    assert_eq!(report.steps, 50, "{}", report.ending);
    // Its records are written and whole: 51 states, the last one answered by nothing.
    let recording = ctc_record::read(&files.mcap.0).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(recording.states.len(), 51);
    assert_eq!(
        recording.applied.last().map(|a| (a.seq, a.source)),
        Some((50, Applied::Nothing))
    );
}

#[test]
fn a_hostile_plant_gets_no_force_for_garbage_states() {
    let _serial = serial();
    let files = Files::new("hostile-plant", &[]);
    let name = unique("hostile-plant");
    let controller = Command::new(binaries().controller)
        .arg(&files.scenario.0)
        .args(["--loop-name", &name])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("controller starts");
    let hostile = as_plant(&name).unwrap_or_else(|e| panic!("the plant's role is free: {e}"));
    let scenario = files.doc.scenario();
    let (q0, qd0) = scenario.initial_state();
    let n = q0.len();
    let good = |seq: u64| {
        let mut s = StateSample::EMPTY;
        s.seq = seq;
        s.n = n as u32;
        s.q = Coordinates::from_slice(&q0).expect("n fits").padded();
        s.qd = Coordinates::from_slice(&qd0).expect("n fits").padded();
        s.sent_ns = monotonic_ns();
        s
    };
    type Change = fn(&mut StateSample);
    use CommandStatus as S;
    let cases: [(&str, u64, Change, CommandStatus); 18] = [
        ("good", 0, |_| {}, S::Ok),
        ("NaN q", 1, |s| s.q[0] = f64::NAN, S::RejectedInput),
        (
            "infinite q'",
            2,
            |s| s.qd[1] = f64::NEG_INFINITY,
            S::RejectedInput,
        ),
        ("huge q", 3, |s| s.q[2] = 1e300, S::RejectedInput),
        ("NaN t", 4, |s| s.t = f64::NAN, S::RejectedInput),
        ("infinite t", 5, |s| s.t = f64::INFINITY, S::RejectedInput),
        ("n = 0", 6, |s| s.n = 0, S::RejectedInput),
        ("another n", 7, |s| s.n += 1, S::RejectedInput),
        ("n = u32::MAX", 8, |s| s.n = u32::MAX, S::RejectedInput),
        (
            "n beyond the sample",
            9,
            |s| s.n = MAX_N as u32 + 1,
            S::RejectedInput,
        ),
        // What the controller does not read: the model's m and l, the
        // send time, an unknown status (only `finished` ends a run).
        (
            "m, l and sent_ns garbage",
            10,
            |s| {
                s.m = u32::MAX;
                s.l = u32::MAX;
                s.sent_ns = u64::MAX;
            },
            S::Ok,
        ),
        ("sent_ns 0", 11, |s| s.sent_ns = 0, S::Ok),
        ("unknown status", 12, |s| s.status = 77, S::Ok),
        (
            "garbage beyond n",
            13,
            |s| {
                let n = s.n as usize;
                s.q[n..].fill(f64::NAN);
            },
            S::Ok,
        ),
        ("seq u64::MAX", u64::MAX, |_| {}, S::Ok),
        ("seq back after it", 14, |_| {}, S::RejectedInput),
        ("seq 0: a plant started again", 0, |_| {}, S::Ok),
        ("good after it", 1, |_| {}, S::Ok),
    ];
    for (what, seq, change, expected) in cases {
        let mut state = good(seq);
        change(&mut state);
        hostile.send(state);
        let answer = hostile
            .receive(Duration::from_secs(5))
            .unwrap_or_else(|| panic!("{what}: no answer (the controller hung or crashed)"));
        assert_eq!(answer.seq, seq, "{what}");
        assert_eq!(
            CommandStatus::from_code(answer.status),
            Some(expected),
            "{what}"
        );
        if expected == S::Ok {
            assert_eq!(answer.l as usize, scenario.sizes().l, "{what}");
            assert!(
                answer.u[..answer.l as usize].iter().all(|u| u.is_finite()),
                "{what}"
            );
        } else {
            assert_eq!(answer.l, 0, "{what}: no force");
            assert!(answer.u.iter().all(|u| *u == 0.0), "{what}: no force");
        }
    }
    let mut finished = StateSample::EMPTY;
    finished.status = PlantStatus::Finished as u32;
    hostile.send(finished);
    let out = finish_within(controller, Duration::from_secs(10), "controller");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("18 cycles, 9 rejected inputs, 1 out-of-sequence states, 0 failed steps"),
        "{stdout}"
    );
}
