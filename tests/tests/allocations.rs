//! Nothing in the loop allocates: a counting global allocator (per thread,
//! so concurrent threads of the test harness do not disturb the count)
//! watches the controller and plant steps and the two process loops.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use ctc_controller::serve::ControllerLoop;
use std::rc::Rc;

use ctc_controller::{AnyController, Command, Controller, StepError};
use ctc_plant::driver::{PlantDriver, SimulatedPlant};
use ctc_plant::serve::{PlantLoop, PlantOptions};
use ctc_plant::{Measurement, Simulator};
use ctc_shared::sample::{CommandSample, StateSample};
use ctc_shared::scenario::{LoopMode, Scenario};
use ctc_shared::system::{L, N};
use ctc_shared::transport::{LinkBuilder, LoopIdentity, Wait};
use ctc_shared::Vector;
use ctc_tests::{document, unique};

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
const COUNTED: usize = 3000;

/// Every method on both models and coordinate sets, including cases where
/// steps fail (singular 1-step MLM): the error path must not allocate either.
fn step_cases() -> Vec<Scenario> {
    let mut cases = Vec::new();
    for method in ["backward-euler", "two-step-mlm", "one-step-mlm"] {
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
            let u: Vector<1> = match result {
                Ok(command) => command.u,
                Err(_) => {
                    failed_steps += 1;
                    safe
                }
            };
            let (p, ()) = count(|| plant.advance(&u));
            if step >= WARM_UP {
                controller_counts = (controller_counts.0 + c.0, controller_counts.1 + c.1);
                plant_counts = (plant_counts.0 + p.0, plant_counts.1 + p.1);
            }
        }
        let name = format!(
            "{} {} {} {}",
            scenario.model_kind(),
            scenario.coordinate_set().key(),
            scenario.task.key(),
            scenario.controller.method.key()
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
    /// Cycles and (de)allocations between the two marks.
    fn steady_state(&self) -> SteadyState {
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
    fn apply_command(&mut self, u: &Vector<1>) {
        mark(&self.1);
        self.0.apply_command(u);
    }
}

/// A controller marking each step it is asked for.
struct MarkingController(AnyController, Rc<Cell<Window>>);

impl Controller<N, L> for MarkingController {
    fn step(&mut self, q: &Vector<N>, qd: &Vector<N>, t: f64) -> Result<Command<L>, StepError> {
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

/// Runs the real plant and controller loops in two threads of this process
/// over iceoryx2 in `mode`, and returns each side's steady-state window
/// (after `WARM_UP` cycles: connection set-up allocates inside iceoryx2).
/// Realtime runs keep the deadline timeline, as `--timeline` does.
fn steady_state_of_loops(wait: Wait, mode: LoopMode) -> (SteadyState, SteadyState) {
    let (horizon, mode_key) = match mode {
        LoopMode::Lockstep => ("timing.horizon=4.0", "loop.mode=lockstep"),
        LoopMode::Realtime => ("timing.horizon=2.0", "loop.mode=realtime"),
    };
    let scenario = document("canonical.toml", &[horizon, mode_key])
        .scenario()
        .clone();
    let h = scenario.h;
    let name = unique("alloc-loop");
    let controller_scenario = scenario.clone();
    let controller_name = name.clone();
    let controller = std::thread::spawn(move || {
        let link = LinkBuilder::new(&controller_name, LoopIdentity::of(&controller_scenario))
            .wait(wait)
            .controller()
            .expect("controller link");
        assert!(link.wait_for_peer(Duration::from_secs(10)));
        let window = Rc::new(Cell::new(Window::default()));
        let controller =
            MarkingController(AnyController::new(&controller_scenario), window.clone());
        let mut control_loop =
            ControllerLoop::new(controller, &link, Duration::from_secs(5)).period(h);
        assert!(control_loop.run().is_ok());
        window.get().steady_state()
    });
    let link = LinkBuilder::new(&name, LoopIdentity::of(&scenario))
        .wait(wait)
        .plant()
        .expect("plant link");
    assert!(link.wait_for_peer(Duration::from_secs(10)));
    let options = PlantOptions {
        mode,
        command_timeout: Duration::from_secs(5),
        record_trace: true,
    };
    let window = Rc::new(Cell::new(Window::default()));
    let driver = MarkingPlant(SimulatedPlant(Simulator::new(&scenario)), window.clone());
    let mut plant_loop = PlantLoop::new(&scenario, driver, &link, options);
    if mode == LoopMode::Realtime {
        plant_loop.keep_timeline();
    }
    let report = plant_loop.run().expect("plant loop runs");
    match mode {
        LoopMode::Lockstep => assert_eq!(report.steps as usize, scenario.steps()),
        // A realtime run on a busy machine may miss enough deadlines to
        // leave the model's bounds and end early: the record must still
        // hold one timeline point per period run.
        LoopMode::Realtime => assert_eq!(
            plant_loop.deadlines().timeline().len() as u64,
            report.steps,
            "{report:?}"
        ),
    }
    (
        window.get().steady_state(),
        controller.join().expect("controller thread"),
    )
}

/// After warm-up, a cycle of either loop (receive, step, publish; the
/// plant's integration and bookkeeping) allocates exactly what one bare
/// iceoryx2 publish allocates, measured in the same run: the loops add nothing.
#[test]
fn process_loops_allocate_nothing_beyond_the_transport() {
    assert_loops_allocate_only_the_transport(LoopMode::Lockstep, 3000);
}

/// The same for the realtime loops: the plant's tick (hybrid sleep and
/// spin), its deadline bookkeeping and timeline, the controller's paced
/// waits, the spin guard, the event fallbacks and the late/safe-command
/// paths a busy machine may take.
#[test]
fn realtime_process_loops_allocate_nothing_beyond_the_transport() {
    // On a busy machine the controller may serve only the newest of several
    // states (the plant's periods all run): any sizeable window will do.
    assert_loops_allocate_only_the_transport(LoopMode::Realtime, 200);
}

fn assert_loops_allocate_only_the_transport(mode: LoopMode, least_cycles: u64) {
    // One pair of loops at a time: spinning lockstep loops beside a
    // realtime pair would make the realtime one miss most of its deadlines.
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let (per_send_alloc, per_send_dealloc) = transport_cost_per_send();
    for wait in Wait::ALL {
        let (plant, controller) = steady_state_of_loops(wait, mode);
        for (side, (cycles, counted)) in [("plant", plant), ("controller", controller)] {
            assert!(
                cycles > least_cycles,
                "{side} ({mode:?}, {wait:?}): only {cycles} cycles after warm-up"
            );
            assert_eq!(
                counted,
                (cycles * per_send_alloc, cycles * per_send_dealloc),
                "{side} loop ({mode:?}, {wait:?}): (de)allocations over {cycles} cycles, \
                 bare iceoryx2 publish costs ({per_send_alloc}, {per_send_dealloc})"
            );
        }
    }
}
