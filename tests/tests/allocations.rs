//! Nothing in the loop allocates: a counting global allocator (per thread,
//! so concurrent threads of the test harness do not disturb the count)
//! watches the controller and plant steps and the two process loops, for
//! every model (the chain in both coordinate sets, the crane, the N-mass
//! chain at N = 3, 6, 12, 24 and 32, the capacity) and every method.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use ctc_controller::serve::ControllerLoop;
use std::rc::Rc;

use ctc_controller::serve::Exit;
use ctc_controller::{AnyController, Command, Controller, StepError};
use ctc_plant::driver::{PlantDriver, SimulatedPlant};
use ctc_plant::serve::{PlantLoop, PlantOptions};
use ctc_plant::{Measurement, Simulator};
use ctc_shared::monitor::{Mirror, MonitorLink, MIRROR_INTERVAL_S};
use ctc_shared::rt::monotonic_ns;
use ctc_shared::sample::{CommandSample, CommandStatus, PlantStatus, StateSample};
use ctc_shared::scenario::{LoopMode, Method, Scenario};
use ctc_shared::transport::{Endpoint, LinkBuilder, LoopIdentity, Wait};
use ctc_tests::{document, scenario, unique};

struct CountingAllocator;

thread_local! {
    // Const-initialised and without Drop, so using them inside the
    // allocator never allocates itself.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    static DEALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        let _ = DEALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// (allocations, deallocations) made by this thread so far.
fn counts() -> (u64, u64) {
    (ALLOCATIONS.with(Cell::get), DEALLOCATIONS.with(Cell::get))
}

/// Allocations and deallocations this thread makes while running `f`.
fn count<R>(f: impl FnOnce() -> R) -> ((u64, u64), R) {
    let before = counts();
    let r = f();
    let after = counts();
    ((after.0 - before.0, after.1 - before.1), r)
}

const WARM_UP: usize = 200;

/// How long either side of a loop waits for the other: generous, since
/// what is counted here is allocations, not time, and the machine may be
/// shared with SCHED_FIFO processes and load generators of other tests
/// (a 5 s wait was seen to expire under that).
const PEER_TIMEOUT: Duration = Duration::from_secs(60);
const COUNTED: usize = 3000;

/// The sizes of the N-mass chain counted: from the paper's n = 3 to the capacity.
const NCHAIN_SIZES: [usize; 5] = [3, 6, 12, 24, 32];

const METHODS: [&str; 3] = ["backward-euler", "two-step-mlm", "one-step-mlm"];

/// The N-mass chain of `scenarios/nchain.toml` with N masses.
fn nchain(masses: usize, method: &str, extra: &[&str]) -> Scenario {
    let n = format!("model.masses={masses}");
    let m = format!("controller.method={method}");
    let mut assignments = vec![n.as_str(), m.as_str()];
    assignments.extend_from_slice(extra);
    let s = document("nchain.toml", &assignments).scenario().clone();
    assert_eq!(s.sizes().n, masses);
    s
}

/// A scenario's name in messages: model, coordinates, n, task, method.
fn describe(scenario: &Scenario) -> String {
    format!(
        "{} {} n={} {} {}",
        scenario.model_kind(),
        scenario.coordinate_set().key(),
        scenario.sizes().n,
        scenario.task_key(),
        scenario.controller.method.key()
    )
}

/// Every method on every model and coordinate set, including cases where
/// steps fail (singular 1-step MLM): the error path must not allocate either.
fn step_cases() -> Vec<Scenario> {
    let mut cases = Vec::new();
    for method in METHODS {
        for (coordinates, task) in [
            ("relative", "non-collocated-1"),
            ("absolute", "non-collocated-1"),
            ("absolute", "collocated"),
            ("relative", "general"),
        ] {
            let m = format!("controller.method={method}");
            let c = format!("model.coordinates={coordinates}");
            let t = format!("task.kind={task}");
            cases.push(document("canonical.toml", &[&m, &c, &t]).scenario().clone());
        }
        for task in ["cart-position", "payload-position"] {
            let m = format!("controller.method={method}");
            let t = format!("task.kind={task}");
            cases.push(document("crane.toml", &[&m, &t]).scenario().clone());
        }
        for masses in NCHAIN_SIZES {
            cases.push(nchain(masses, method, &[]));
        }
        // Every model file: the machines' scenarios with each task of their
        // model file, and the chains and the crane described by files.
        let m = format!("controller.method={method}");
        let mut machines = ctc::machines::load(&scenario("machines")).expect("machines load");
        machines.push(document("crane-file.toml", &[]).scenario().clone());
        for base in machines {
            for mut s in ctc::machines::tasks(&base) {
                s.controller.method = Method::ALL
                    .into_iter()
                    .find(|x| x.key() == method)
                    .expect("a method key");
                cases.push(s);
            }
        }
        for coordinates in ["absolute", "relative"] {
            let mut doc = document("canonical.toml", &[&m]);
            let file = scenario(&format!("../models/chain-{coordinates}.toml"));
            doc.set_model_file(&file)
                .expect("the chain's model file loads");
            cases.push(doc.scenario().clone());
        }
    }
    cases
}

#[test]
fn controller_and_plant_steps_do_not_allocate() {
    for scenario in step_cases() {
        let mut controller = AnyController::new(&scenario);
        let mut plant = Simulator::new(&scenario);
        let safe = scenario.gravity_compensation();
        let (mut controller_counts, mut plant_counts) = ((0, 0), (0, 0));
        let mut failed_steps = 0;
        for step in 0..WARM_UP + COUNTED {
            let m = plant.measure();
            let (c, result) = count(|| controller.step(&m.q, &m.qd, m.t));
            let command = match result {
                Ok(command) => Some(command),
                Err(_) => {
                    failed_steps += 1;
                    None
                }
            };
            let u: &[f64] = command.as_ref().map_or(&safe, |c| &c.u);
            let (p, ()) = count(|| plant.advance(u));
            if step >= WARM_UP {
                controller_counts = (controller_counts.0 + c.0, controller_counts.1 + c.1);
                plant_counts = (plant_counts.0 + p.0, plant_counts.1 + p.1);
            }
        }
        let name = describe(&scenario);
        println!(
            "{name}: {failed_steps} of {} steps failed",
            WARM_UP + COUNTED
        );
        assert_eq!(
            controller_counts,
            (0, 0),
            "{name}: controller (de)allocations over {COUNTED} steps ({failed_steps} failed)"
        );
        assert_eq!(
            plant_counts,
            (0, 0),
            "{name}: plant (de)allocations over {COUNTED} steps"
        );
    }
}

/// What one iceoryx2 publish costs on its own: its loan allocates a small
/// reference-counted chunk state inside iceoryx2 (0.10), freed on send.
fn transport_cost_per_send() -> (u64, u64) {
    let scenario = document("canonical.toml", &[]).scenario().clone();
    let name = unique("alloc-transport");
    let identity = LoopIdentity::of(&scenario);
    let plant = LinkBuilder::new(&name, identity.clone())
        .plant()
        .expect("plant link");
    let controller = LinkBuilder::new(&name, identity)
        .controller()
        .expect("controller link");
    const SENDS: u64 = 1000;
    for _ in 0..10 {
        plant
            .send(StateSample::EMPTY, |_| {})
            .expect("warm-up send");
        controller
            .send(CommandSample::EMPTY, |_| {})
            .expect("warm-up send");
    }
    let ((a, d), ()) = count(|| {
        for _ in 0..SENDS {
            controller.send(CommandSample::EMPTY, |_| {}).expect("send");
        }
    });
    assert_eq!(a % SENDS, 0, "iceoryx2 allocates a fixed amount per send");
    (a / SENDS, d / SENDS)
}

/// Cycles after warm-up, and the (allocations, deallocations) they made.
type SteadyState = (u64, (u64, u64));

/// Counts of this thread at the `WARM_UP`-th and at the latest call.
#[derive(Clone, Copy, Default)]
struct Window {
    calls: usize,
    at_warm_up: (u64, u64),
    latest: (u64, u64),
}

impl Window {
    fn mark(&mut self) {
        self.calls += 1;
        let now = counts();
        if self.calls == WARM_UP {
            self.at_warm_up = now;
        }
        self.latest = now;
    }
    /// Cycles and (de)allocations between the two marks (no cycles when
    /// the run ended before the warm-up did).
    fn steady_state(&self) -> SteadyState {
        if self.calls < WARM_UP {
            return (0, (0, 0));
        }
        (
            (self.calls - WARM_UP) as u64,
            (
                self.latest.0 - self.at_warm_up.0,
                self.latest.1 - self.at_warm_up.1,
            ),
        )
    }
}

/// The simulator as the plant loop's driver, marking each applied command.
struct MarkingPlant(SimulatedPlant, Rc<Cell<Window>>);

impl PlantDriver for MarkingPlant {
    fn read_state(&mut self) -> Measurement {
        self.0.read_state()
    }
    fn apply_command(&mut self, u: &[f64]) {
        mark(&self.1);
        self.0.apply_command(u);
    }
    fn constraint_drift(&self) -> f64 {
        self.0.constraint_drift()
    }
}

/// A controller marking each step it is asked for.
struct MarkingController(AnyController, Rc<Cell<Window>>);

impl Controller for MarkingController {
    fn step(&mut self, q: &[f64], qd: &[f64], t: f64) -> Result<Command, StepError> {
        mark(&self.1);
        self.0.step(q, qd, t)
    }
    fn reset(&mut self) {
        self.0.reset();
    }
}

fn mark(window: &Rc<Cell<Window>>) {
    let mut w = window.get();
    w.mark();
    window.set(w);
}

/// Runs the real plant and controller loops of `scenario` in two threads
/// of this process over iceoryx2, lockstep, and returns each side's
/// steady-state window (after `WARM_UP` cycles: connection set-up
/// allocates inside iceoryx2).
fn steady_state_of_loops(
    scenario: &Scenario,
    wait: Wait,
    mode: LoopMode,
) -> (SteadyState, SteadyState) {
    steady_state_of_watched_loops(scenario, wait, mode, None)
}

/// `steady_state_of_loops`, with the plant publishing to `mirror` (and a
/// monitor attached to it) when given.
fn steady_state_of_watched_loops(
    scenario: &Scenario,
    wait: Wait,
    mode: LoopMode,
    mirror: Option<(&str, &Mirror)>,
) -> (SteadyState, SteadyState) {
    let h = scenario.h;
    let name = mirror.map_or_else(|| unique("alloc-loop"), |(name, _)| name.to_string());
    let controller_scenario = scenario.clone();
    let controller_name = name.clone();
    let controller = std::thread::spawn(move || {
        let link = LinkBuilder::new(&controller_name, LoopIdentity::of(&controller_scenario))
            .wait(wait)
            .controller()
            .expect("controller link");
        assert!(link.wait_for_peer(PEER_TIMEOUT));
        let window = Rc::new(Cell::new(Window::default()));
        let controller =
            MarkingController(AnyController::new(&controller_scenario), window.clone());
        let mut control_loop =
            ControllerLoop::new(controller, controller_scenario.sizes(), &link, PEER_TIMEOUT)
                .period(h);
        let exit = control_loop.run();
        assert!(matches!(exit, Ok(Exit::Finished)), "{exit:?}");
        window.get().steady_state()
    });
    let link = LinkBuilder::new(&name, LoopIdentity::of_plant(scenario))
        .wait(wait)
        .plant()
        .expect("plant link");
    assert!(link.wait_for_peer(PEER_TIMEOUT));
    let options = PlantOptions {
        mode,
        command_timeout: PEER_TIMEOUT,
        record_trace: true,
    };
    let window = Rc::new(Cell::new(Window::default()));
    let driver = MarkingPlant(SimulatedPlant(Simulator::new(scenario)), window.clone());
    let mut plant_loop = PlantLoop::new(scenario, driver, &link, options);
    if let Some((_, mirror)) = mirror {
        plant_loop.mirror_to(mirror);
    }
    // The period log of a recording (`--mcap`) is kept in every case.
    plant_loop.keep_periods();
    // Realtime runs keep the deadline timeline, as `--timeline` does.
    if mode == LoopMode::Realtime {
        plant_loop.keep_timeline();
    }
    let report = plant_loop.run().expect("plant loop runs");
    match mode {
        LoopMode::Lockstep => assert_eq!(
            report.steps as usize,
            scenario.steps(),
            "{}: the lockstep run must reach its horizon ({})",
            describe(scenario),
            report.ending
        ),
        // A realtime run on a busy machine may miss enough deadlines to
        // leave the model's bounds and end early: the record must still
        // hold one timeline point per period run.
        LoopMode::Realtime => assert_eq!(
            plant_loop.deadlines().timeline().len() as u64,
            report.steps,
            "{report:?}"
        ),
    }
    assert_eq!(
        plant_loop.periods().periods().len() as u64,
        report.steps,
        "the period log holds every period"
    );
    (
        window.get().steady_state(),
        controller.join().expect("controller thread"),
    )
}

/// A plant loop watched by a monitor: its mirror samples (percentiles,
/// counters, q and u written in place) cost what their iceoryx2 publishes
/// cost, nothing more.
#[test]
fn a_watched_plant_loop_allocates_only_its_mirror_publishes() {
    let _serial = one_pair_at_a_time();
    let (per_send_alloc, per_send_dealloc) = transport_cost_per_send();
    let scenario = document(
        "canonical.toml",
        &["timing.horizon=4.0", "loop.mode=lockstep"],
    )
    .scenario()
    .clone();
    let name = unique("alloc-watched");
    let mirror = Mirror::create(&name, &scenario, LoopMode::Lockstep, "event").expect("mirror");
    // A monitor in its own thread, reading until told to stop.
    let (attached, is_attached) = std::sync::mpsc::channel();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let monitor_stop = stop.clone();
    let monitor_name = name.clone();
    let monitor = std::thread::spawn(move || {
        let link = MonitorLink::attach(&monitor_name).expect("monitor attaches");
        let _ = attached.send(());
        let mut samples = Vec::with_capacity(64);
        let mut received = 0;
        while !monitor_stop.load(std::sync::atomic::Ordering::Relaxed) {
            samples.clear();
            link.receive_all(&mut samples).expect("monitor reads");
            received += samples.len();
            std::thread::sleep(Duration::from_millis(1));
        }
        samples.clear();
        link.receive_all(&mut samples).expect("monitor reads");
        received + samples.len()
    });
    is_attached
        .recv_timeout(PEER_TIMEOUT)
        .expect("the monitor attached");
    assert!(mirror.watched());
    let (plant, _) = steady_state_of_watched_loops(
        &scenario,
        Wait::Event,
        LoopMode::Lockstep,
        Some((&name, &mirror)),
    );
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let received = monitor.join().expect("monitor thread");
    let (cycles, counted) = plant;
    assert!(cycles > 3000, "only {cycles} cycles after warm-up");
    // Mark k (the k-th applied command) is period k - 1; the mirror sample of
    // period s follows mark s + 1. Between the warm-up mark and the last
    // one: the samples of periods WARM_UP - 1 ..= WARM_UP + cycles - 2.
    let every = (MIRROR_INTERVAL_S / scenario.h).round() as u64;
    let first = WARM_UP as u64 - 1;
    let last = WARM_UP as u64 + cycles - 2;
    let mirrored = (first..=last).filter(|s| s % every == 0).count() as u64;
    assert!(mirrored >= 60, "{mirrored} mirror samples in the window");
    assert!(
        received as u64 >= mirrored,
        "the monitor received {received} samples, the window alone has {mirrored}"
    );
    let sends = cycles + mirrored;
    assert_eq!(
        counted,
        (sends * per_send_alloc, sends * per_send_dealloc),
        "{cycles} cycles and {mirrored} mirror samples"
    );
}

/// The controller loop alone, serving `CYCLES` copies of `scenario`'s
/// initial state sent from a bare plant link in lockstep. For the cases
/// where the plant loop cannot run to the horizon in lockstep, because it
/// (like the in-process runner) ends a lockstep run at the first failed
/// step. Every answer must carry the state's sequence number and be either
/// a command (l inputs) or a failure reply (a failure status, no force).
/// Returns the controller side's window and the last failure reply's
/// status with the number of failure replies.
fn steady_state_of_controller_loop(
    scenario: &Scenario,
    wait: Wait,
) -> (SteadyState, (Option<CommandStatus>, u64)) {
    const CYCLES: u64 = 4000;
    let name = unique("alloc-controller");
    let controller_scenario = scenario.clone();
    let controller_name = name.clone();
    let controller = std::thread::spawn(move || {
        let link = LinkBuilder::new(&controller_name, LoopIdentity::of(&controller_scenario))
            .wait(wait)
            .controller()
            .expect("controller link");
        assert!(link.wait_for_peer(PEER_TIMEOUT));
        let window = Rc::new(Cell::new(Window::default()));
        let controller =
            MarkingController(AnyController::new(&controller_scenario), window.clone());
        let mut control_loop =
            ControllerLoop::new(controller, controller_scenario.sizes(), &link, PEER_TIMEOUT);
        let exit = control_loop.run();
        assert!(matches!(exit, Ok(Exit::Finished)), "{exit:?}");
        let report = control_loop.report();
        assert_eq!((report.cycles, report.rejected_inputs), (CYCLES, 0));
        window.get().steady_state()
    });
    let link = LinkBuilder::new(&name, LoopIdentity::of_plant(scenario))
        .wait(wait)
        .plant()
        .expect("plant link");
    assert!(link.wait_for_peer(PEER_TIMEOUT));
    let (q, qd) = scenario.initial_state();
    let sizes = scenario.sizes();
    let mut failures = (None, 0);
    for seq in 0..CYCLES {
        link.send(StateSample::EMPTY, |s| {
            s.seq = seq;
            s.t = seq as f64 * scenario.h;
            s.sent_ns = monotonic_ns();
            s.n = sizes.n as u32;
            s.m = sizes.m as u32;
            s.l = sizes.l as u32;
            s.q[..sizes.n].copy_from_slice(&q);
            s.qd[..sizes.n].copy_from_slice(&qd);
        })
        .expect("state sent");
        let answer = link
            .receive_until(monotonic_ns() + PEER_TIMEOUT.as_nanos() as u64)
            .expect("the controller answers");
        assert_eq!(answer.seq, seq);
        match CommandStatus::from_code(answer.status) {
            Some(CommandStatus::Ok) => assert_eq!(answer.l as usize, sizes.l),
            Some(
                status @ (CommandStatus::Singular
                | CommandStatus::NotConverged
                | CommandStatus::SolverFailure),
            ) => {
                assert_eq!(
                    answer.l,
                    0,
                    "{}: a failure reply carries no force",
                    describe(scenario)
                );
                failures = (Some(status), failures.1 + 1);
            }
            other => panic!("{}: unexpected answer {other:?}", describe(scenario)),
        }
    }
    link.send(StateSample::EMPTY, |s| {
        s.seq = CYCLES;
        s.status = PlantStatus::Finished as u32;
    })
    .expect("finish sent");
    (controller.join().expect("controller thread"), failures)
}

/// How a loop case is counted.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Count {
    /// The plant and the controller loop, run to the horizon in lockstep.
    BothLoops,
    /// The controller loop against a bare plant link (the lockstep run would
    /// end at the first failed step).
    ControllerLoop,
}

/// Every model with every method, each with a task it runs on: the chain in
/// both coordinate sets (relative: the canonical non-collocated-1 cell for
/// backward Euler and the 2-step MLM, which are A there, collocated for the
/// 1-step MLM; absolute: collocated), the crane (cart task for every method;
/// payload task for backward Euler, whose Newton iterates for real, and for
/// the 2-step MLM, which completes with u = 0), and the N-mass chain. Its
/// only task is non-collocated, so of its runs only the 2-step MLM's (B,
/// completed) and backward Euler's at N = 3 (A) reach the horizon: the
/// 1-step MLM is singular at every step by structure, and backward Euler's
/// closed loop is unstable from N = 5 on (`ctc check`: spectral radius 1.53
/// per period at N = 6; the run stops after 10 periods at N = 6, at the
/// first at N = 12), so those two are counted on the controller loop alone.
/// The plant loop at every N is counted with the 2-step MLM.
fn loop_cases() -> Vec<(Scenario, Count)> {
    let lockstep = "loop.mode=lockstep";
    let horizon = "timing.horizon=4.0";
    let mut cases = Vec::new();
    for method in METHODS {
        let m = format!("controller.method={method}");
        let chain_task = if method == "one-step-mlm" {
            "task.kind=collocated"
        } else {
            "task.kind=non-collocated-1"
        };
        let both = |file: &str, assignments: &[&str]| {
            (
                document(file, assignments).scenario().clone(),
                Count::BothLoops,
            )
        };
        cases.push(both(
            "canonical.toml",
            &[
                lockstep,
                horizon,
                &m,
                chain_task,
                "model.coordinates=relative",
            ],
        ));
        cases.push(both(
            "canonical.toml",
            &[
                lockstep,
                horizon,
                &m,
                "task.kind=collocated",
                "model.coordinates=absolute",
            ],
        ));
        cases.push(both(
            "crane.toml",
            &[lockstep, horizon, &m, "task.kind=cart-position"],
        ));
        if method != "one-step-mlm" {
            cases.push(both(
                "crane.toml",
                &[lockstep, horizon, &m, "task.kind=payload-position"],
            ));
        }
        for masses in NCHAIN_SIZES {
            let full = method == "two-step-mlm" || (method == "backward-euler" && masses == 3);
            let count = if full {
                Count::BothLoops
            } else {
                Count::ControllerLoop
            };
            cases.push((nchain(masses, method, &[lockstep, horizon]), count));
        }
    }
    cases
}

/// After warm-up, a cycle of either loop (receive, step, publish; the
/// plant's integration and bookkeeping) allocates exactly what one bare
/// iceoryx2 publish allocates, measured in the same run: the loops add
/// nothing, for every model, size and method.
/// One pair of loops at a time: spinning lockstep loops beside a realtime
/// pair would make the realtime one miss most of its deadlines.
fn one_pair_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

#[test]
fn process_loops_allocate_nothing_beyond_the_transport() {
    let _serial = one_pair_at_a_time();
    let (per_send_alloc, per_send_dealloc) = transport_cost_per_send();
    let mut failures = Vec::new();
    for wait in Wait::ALL {
        for (scenario, how) in loop_cases() {
            let name = describe(&scenario);
            let sides = match how {
                Count::BothLoops => {
                    let (plant, controller) =
                        steady_state_of_loops(&scenario, wait, LoopMode::Lockstep);
                    vec![("plant", plant), ("controller", controller)]
                }
                Count::ControllerLoop => {
                    let (controller, (status, failed)) =
                        steady_state_of_controller_loop(&scenario, wait);
                    println!(
                        "{name} ({wait:?}): controller loop alone, {failed} failure replies ({status:?})"
                    );
                    vec![("controller (alone)", controller)]
                }
            };
            for (side, (cycles, counted)) in sides {
                assert!(
                    cycles > 3000,
                    "{name}, {side}: only {cycles} cycles after warm-up"
                );
                let expected = (cycles * per_send_alloc, cycles * per_send_dealloc);
                if counted != expected {
                    failures.push(format!(
                        "{name}, {side} loop ({wait:?}): {counted:?} (de)allocations over {cycles} cycles, \
                         expected {expected:?} (bare iceoryx2 publish costs ({per_send_alloc}, {per_send_dealloc}))"
                    ));
                }
            }
        }
    }
    println!("bare iceoryx2 publish: ({per_send_alloc}, {per_send_dealloc}) (de)allocations");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The same for the realtime loops, with each of the three waits: the
/// plant's tick (hybrid sleep and spin), its deadline bookkeeping and
/// timeline, the controller's paced waits, the spin guard, the event
/// fallbacks and the late/safe-command paths a busy machine may take; on
/// the chain, the crane and the N-mass chain.
#[test]
fn realtime_process_loops_allocate_nothing_beyond_the_transport() {
    let _serial = one_pair_at_a_time();
    let (per_send_alloc, per_send_dealloc) = transport_cost_per_send();
    let realtime = ["timing.horizon=2.0", "loop.mode=realtime"];
    let cases = [
        document("canonical.toml", &realtime),
        document("crane.toml", &realtime),
        // The 2-step MLM: backward Euler's rod-top loop at N = 4 is barely
        // stable (B), and deadline misses on a busy machine can end its run
        // before the warm-up; the 2-step MLM's stays bounded.
        document(
            "nchain.toml",
            &[
                realtime[0],
                realtime[1],
                "model.masses=4",
                "controller.method=two-step-mlm",
            ],
        ),
    ];
    let mut failures = Vec::new();
    for wait in Wait::ALL {
        for doc in &cases {
            let scenario = doc.scenario();
            let name = describe(scenario);
            let (plant, controller) = steady_state_of_loops(scenario, wait, LoopMode::Realtime);
            for (side, (cycles, counted)) in [("plant", plant), ("controller", controller)] {
                // On a busy machine the controller may serve only the newest of
                // several states (the plant's periods all run): any sizeable window will do.
                assert!(
                    cycles > 200,
                    "{name}, {side} (realtime, {wait:?}): only {cycles} cycles after warm-up"
                );
                let expected = (cycles * per_send_alloc, cycles * per_send_dealloc);
                if counted != expected {
                    failures.push(format!(
                        "{name}, {side} loop (realtime, {wait:?}): {counted:?} (de)allocations over \
                         {cycles} cycles, expected {expected:?}"
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
