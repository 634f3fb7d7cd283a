//! The reference loop: the thinnest periodic loop of the `ctc` loop's shape,
//! written with `std`, `libc` and iceoryx2 only. Nothing of this project is
//! on its timing path (not the transport, the waits, the clocks or the
//! deadline record; a unit test below checks the module's `use` lines), so
//! its misses are what the machine leaves a loop at that rate, priority,
//! wait and cores: the floor to hold `ctc run`'s misses against.
//!
//! Two threads of one process. The plant sleeps (absolute
//! `clock_nanosleep`) to each tick, publishes a 160 B state and waits for
//! the 80 B answer until tick + 0.8 h (the loop's deadline); a period
//! without the answer by then is a miss. The controller waits for the
//! state and answers it at once. Waits: `spin` (the plant sleeps to the
//! tick and polls; the controller polls, and under SCHED_FIFO rests a tenth
//! of a period right after each answer so that RT throttling never stops
//! it), `event` (both block on an iceoryx2 event, `ppoll` on its
//! descriptor), `hybrid` (the plant polls; the controller sleeps to the
//! tick minus a margin, then polls). Each thread is pinned, asks for a 1 ns
//! timer slack and, with a priority, SCHED_FIFO; with a priority the
//! process also locks its memory and holds `/dev/cpu_dma_latency` at 0, as
//! `ctc run --rt-priority` does. What the OS refuses is reported, not fatal.
//!
//! It lives here, beside the timer floor, because `ctc doctor` measures it
//! and `ctc-bench`'s `reference` binary (run by the deadline benchmark
//! beside each of its rows) depends on this crate: the arrows stay downward,
//! and the loops' crates do not carry a measurement of the machine.

use std::fmt::Debug;
use std::io::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Barrier};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

/// The deadline: this fraction of a period after the tick.
pub const DEADLINE_FRACTION: f64 = 0.8;

/// How the two threads wait.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReferenceWait {
    Spin,
    Event,
    Hybrid,
}

impl std::str::FromStr for ReferenceWait {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "spin" => Ok(Self::Spin),
            "event" => Ok(Self::Event),
            "hybrid" => Ok(Self::Hybrid),
            _ => Err(format!("`{s}`: the waits are spin, event and hybrid")),
        }
    }
}

/// What to run.
#[derive(Clone, Debug)]
pub struct ReferenceOptions {
    pub rate_hz: u32,
    pub seconds: f64,
    pub wait: ReferenceWait,
    /// Plant core, controller core (None: not pinned).
    pub cores: Option<[usize; 2]>,
    /// SCHED_FIFO priority of both threads, if any.
    pub rt_priority: Option<i32>,
    /// Hybrid: how long before the tick the controller wakes up (ns;
    /// negative: after it, a controller too late on purpose).
    pub margin_ns: i64,
}

/// What it measured.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReferenceRun {
    pub rate_hz: u32,
    pub wait: ReferenceWait,
    pub periods: u64,
    /// Periods without the answer by tick + 0.8 h.
    pub misses: u64,
    /// Of them, periods whose tick the plant woke up for after the deadline.
    pub woke_after_deadline: u64,
    pub longest_miss_run: u64,
    /// Answers that came after their deadline (seen in a later period):
    /// the controller was there but late.
    pub answered_late: u64,
    /// Round trip (publish to answer received) of the answered periods.
    pub round_trip_p50_us: f64,
    pub round_trip_p99_us: f64,
    /// The plant's wake-up after its tick.
    pub tick_p99_us: f64,
    pub tick_max_us: f64,
    /// SCHED_FIFO was asked for and granted to both threads.
    pub rt_scheduled: bool,
    /// What the OS refused (pinning, SCHED_FIFO, mlockall, the exit-latency request).
    pub refused: Vec<String>,
}

impl ReferenceRun {
    pub fn miss_percent(&self) -> f64 {
        100.0 * self.misses as f64 / self.periods.max(1) as f64
    }

    /// Another loop's `misses` over this one's: 1 when neither missed,
    /// None when only the other did.
    pub fn ratio_of(&self, misses: u64) -> Option<f64> {
        match (misses, self.misses) {
            (0, 0) => Some(1.0),
            (_, 0) => None,
            (m, r) => Some(m as f64 / r as f64),
        }
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
struct State {
    seq: u64,
    tick_ns: u64,
    sent_ns: u64,
    payload: [f64; 17],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
struct Answer {
    seq: u64,
    payload: [f64; 9],
}

const _: () = assert!(std::mem::size_of::<State>() == 160 && std::mem::size_of::<Answer>() == 80);

fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn timespec(ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as libc::c_long,
    }
}

fn sleep_until(ns: u64) {
    let ts = timespec(ns);
    // SAFETY: plain syscall with a timespec we own; EINTR ends the sleep early, which the loops tolerate.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
}

/// Blocks until `listener` has a notification or `timeout_ns` passed, then consumes them.
fn wait_event(listener: &Listener<ipc::Service>, timeout_ns: u64) {
    // SAFETY: the descriptor stays owned by the listener, which outlives this call.
    let fd = unsafe { listener.file_descriptor().native_handle() };
    let mut poll = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = timespec(timeout_ns);
    // SAFETY: one pollfd and a timespec we own.
    unsafe { libc::ppoll(&mut poll, 1, &ts, std::ptr::null()) };
    let _ = listener.try_wait(|_| {});
}

/// Pins the calling thread, sets its timer slack and scheduling; returns whether SCHED_FIFO was granted.
fn prepare_thread(core: Option<usize>, rt: Option<i32>, refused: &mut Vec<String>) -> bool {
    // SAFETY: plain prctl on the calling thread.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
    if let Some(core) = core.filter(|c| *c >= libc::CPU_SETSIZE as usize) {
        refused.push(format!("pinning to core {core}: no such core"));
    }
    if let Some(core) = core.filter(|c| *c < libc::CPU_SETSIZE as usize) {
        // SAFETY: a zeroed cpu_set_t with one bit set, applied to the calling thread.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(core, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc != 0 {
            refused.push(format!(
                "pinning to core {core}: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    let Some(priority) = rt else { return false };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler(0) applies to the calling thread on Linux.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        refused.push(format!(
            "SCHED_FIFO {priority}: {}",
            std::io::Error::last_os_error()
        ));
        return false;
    }
    true
}

type Ports<Tx, Rx> = (
    Node<ipc::Service>,
    Publisher<ipc::Service, Tx, ()>,
    Subscriber<ipc::Service, Rx, ()>,
    Notifier<ipc::Service>,
    Listener<ipc::Service>,
);

fn service_name(base: &str, what: &str) -> Result<ServiceName, String> {
    ServiceName::new(&format!("{base}/{what}")).map_err(|e| format!("service name: {e:?}"))
}

/// One end's node and ports: it publishes `tx` and notifies `tx`'s event, listens to `rx`'s.
fn ports<Tx: ZeroCopySend + Debug + Copy + 'static, Rx: ZeroCopySend + Debug + Copy + 'static>(
    base: &str,
    tx: &str,
    rx: &str,
) -> Result<Ports<Tx, Rx>, String> {
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| format!("iceoryx2 node: {e:?}"))?;
    let pubsub = |what: &str| service_name(base, what);
    let tx_service = node
        .service_builder(&pubsub(tx)?)
        .publish_subscribe::<Tx>()
        .subscriber_max_buffer_size(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| format!("iceoryx2 service {tx}: {e:?}"))?;
    let rx_service = node
        .service_builder(&pubsub(rx)?)
        .publish_subscribe::<Rx>()
        .subscriber_max_buffer_size(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| format!("iceoryx2 service {rx}: {e:?}"))?;
    let event = |what: &str| {
        node.service_builder(&pubsub(&format!("{what}-event"))?)
            .event()
            .open_or_create()
            .map_err(|e| format!("iceoryx2 event {what}: {e:?}"))
    };
    let tx_event = event(tx)?;
    let rx_event = event(rx)?;
    let publisher = tx_service
        .publisher_builder()
        .create()
        .map_err(|e| format!("iceoryx2 publisher: {e:?}"))?;
    let subscriber = rx_service
        .subscriber_builder()
        .create()
        .map_err(|e| format!("iceoryx2 subscriber: {e:?}"))?;
    let notifier = tx_event
        .notifier_builder()
        .create()
        .map_err(|e| format!("iceoryx2 notifier: {e:?}"))?;
    let listener = rx_event
        .listener_builder()
        .create()
        .map_err(|e| format!("iceoryx2 listener: {e:?}"))?;
    Ok((node, publisher, subscriber, notifier, listener))
}

fn send<T: ZeroCopySend + Debug + Copy + 'static>(
    publisher: &Publisher<ipc::Service, T, ()>,
    notifier: &Notifier<ipc::Service>,
    value: T,
    event: bool,
) -> Result<(), String> {
    let sample = publisher
        .loan_uninit()
        .map_err(|e| format!("iceoryx2 loan: {e:?}"))?;
    sample
        .write_payload(value)
        .send()
        .map_err(|e| format!("iceoryx2 send: {e:?}"))?;
    if event {
        notifier
            .notify()
            .map_err(|e| format!("iceoryx2 notify: {e:?}"))?;
    }
    Ok(())
}

fn percentile_us(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64 / 1000.0
}

/// Runs the reference loop for `options.seconds` and reports its misses.
pub fn run_reference(options: &ReferenceOptions) -> Result<ReferenceRun, String> {
    if options.rate_hz == 0 {
        return Err("the rate must be positive".into());
    }
    if !(options.seconds.is_finite() && options.seconds > 0.0) {
        return Err(format!(
            "{} s: the length must be positive",
            options.seconds
        ));
    }
    set_log_level(LogLevel::Error);
    let h = 1_000_000_000 / options.rate_hz as u64;
    let periods = (options.seconds * options.rate_hz as f64).round().max(1.0) as u64;
    let mut refused = Vec::new();
    let _latency_request = if let Some(_p) = options.rt_priority {
        // SAFETY: plain syscall on this process.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            refused.push(format!("mlockall: {}", std::io::Error::last_os_error()));
        }
        match std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
            .and_then(|mut f| f.write_all(&0i32.to_ne_bytes()).map(|()| f))
        {
            Ok(f) => Some(f),
            Err(e) => {
                refused.push(format!("/dev/cpu_dma_latency: {e}"));
                None
            }
        }
    } else {
        None
    };
    let base = format!(
        "ctc-reference-{}-{}",
        std::process::id(),
        now_ns() % 1_000_000_000_000
    );
    let ready = Arc::new(Barrier::new(2));
    let failed = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    let opts = options.clone();
    let controller = {
        let (ready, failed, done, base) =
            (ready.clone(), failed.clone(), done.clone(), base.clone());
        std::thread::Builder::new()
            .name("reference-controller".into())
            .spawn(move || controller_thread(&opts, h, &base, &ready, &failed, &done))
            .map_err(|e| format!("cannot start the controller thread: {e}"))?
    };
    let plant = plant_thread(options, h, periods, &base, &ready, &failed, &done);
    done.store(true, Ordering::Relaxed);
    let controller = controller
        .join()
        .map_err(|_| "the reference controller thread panicked".to_string())?;
    let (mut run, plant_refused) = plant?;
    let (controller_fifo, controller_refused) = controller?;
    refused.extend(plant_refused);
    refused.extend(controller_refused);
    run.rt_scheduled &= controller_fifo;
    run.refused = refused;
    Ok(run)
}

fn plant_thread(
    o: &ReferenceOptions,
    h: u64,
    periods: u64,
    base: &str,
    ready: &Barrier,
    failed: &AtomicBool,
    done: &AtomicBool,
) -> Result<(ReferenceRun, Vec<String>), String> {
    let mut refused = Vec::new();
    let fifo = prepare_thread(o.cores.map(|c| c[0]), o.rt_priority, &mut refused);
    let ports = ports::<State, Answer>(base, "state", "answer");
    failed.fetch_or(ports.is_err(), Ordering::Relaxed);
    ready.wait(); // the plant's services exist
    ready.wait(); // the controller's ports exist
    let (_node, publisher, subscriber, notifier, listener) = ports?;
    if failed.load(Ordering::Relaxed) {
        done.store(true, Ordering::Relaxed);
        return Err("the reference controller could not connect".into());
    }
    let event = o.wait == ReferenceWait::Event;
    let deadline_after = (h as f64 * DEADLINE_FRACTION) as u64;
    let mut round_trips = Vec::with_capacity(periods as usize);
    let mut ticks = Vec::with_capacity(periods as usize);
    let (mut misses, mut woke_late, mut run, mut longest) = (0u64, 0u64, 0u64, 0u64);
    let mut answered_late = 0u64;
    let mut state = State {
        seq: 0,
        tick_ns: 0,
        sent_ns: 0,
        payload: [0.0; 17],
    };
    let start = now_ns() + 50_000_000;
    for seq in 0..periods {
        let tick = start + seq * h;
        let deadline = tick + deadline_after;
        sleep_until(tick);
        let sent = now_ns();
        ticks.push(sent.saturating_sub(tick));
        state.seq = seq;
        state.tick_ns = tick;
        state.sent_ns = sent;
        send(&publisher, &notifier, state, event)?;
        let mut answered = false;
        loop {
            let mut got = false;
            while let Some(sample) = subscriber
                .receive()
                .map_err(|e| format!("iceoryx2 receive: {e:?}"))?
            {
                let answered = sample.payload().seq;
                got |= answered == seq;
                answered_late += u64::from(answered < seq);
            }
            let now = now_ns();
            if got {
                answered = now <= deadline;
                round_trips.push(now - sent);
                break;
            }
            if now >= deadline {
                break;
            }
            if event {
                wait_event(&listener, deadline - now);
            } else {
                std::hint::spin_loop();
            }
        }
        if answered {
            run = 0;
        } else {
            misses += 1;
            woke_late += u64::from(sent > deadline);
            run += 1;
            longest = longest.max(run);
        }
    }
    done.store(true, Ordering::Relaxed);
    round_trips.sort_unstable();
    ticks.sort_unstable();
    Ok((
        ReferenceRun {
            rate_hz: o.rate_hz,
            wait: o.wait,
            periods,
            misses,
            woke_after_deadline: woke_late,
            longest_miss_run: longest,
            answered_late,
            round_trip_p50_us: percentile_us(&round_trips, 0.5),
            round_trip_p99_us: percentile_us(&round_trips, 0.99),
            tick_p99_us: percentile_us(&ticks, 0.99),
            tick_max_us: percentile_us(&ticks, 1.0),
            rt_scheduled: fifo,
            refused: Vec::new(),
        },
        refused,
    ))
}

fn controller_thread(
    o: &ReferenceOptions,
    h: u64,
    base: &str,
    ready: &Barrier,
    failed: &AtomicBool,
    done: &AtomicBool,
) -> Result<(bool, Vec<String>), String> {
    let mut refused = Vec::new();
    let fifo = prepare_thread(o.cores.map(|c| c[1]), o.rt_priority, &mut refused);
    ready.wait(); // the plant's services exist
    let ports = if failed.load(Ordering::Relaxed) {
        Err("the reference plant could not connect".to_string())
    } else {
        ports::<Answer, State>(base, "answer", "state")
    };
    failed.fetch_or(ports.is_err(), Ordering::Relaxed);
    ready.wait(); // the controller's ports exist
    let (_node, publisher, subscriber, notifier, listener) = ports?;
    let event = o.wait == ReferenceWait::Event;
    let rest = (fifo && o.wait == ReferenceWait::Spin).then_some(h / 10);
    let mut answer = Answer {
        seq: 0,
        payload: [0.0; 9],
    };
    // The controller learns the plant's phase from the first state's tick.
    let mut phase: Option<u64> = None;
    let mut next = 0u64;
    while !done.load(Ordering::Relaxed) {
        if let (ReferenceWait::Hybrid, Some(first_tick)) = (o.wait, phase) {
            let tick = (first_tick + next * h) as i64;
            sleep_until(tick.saturating_sub(o.margin_ns).max(0) as u64);
        }
        // Poll (or block on the event) until a state at least as new as `next` is in.
        let state = loop {
            let mut newest = None;
            while let Some(sample) = subscriber
                .receive()
                .map_err(|e| format!("iceoryx2 receive: {e:?}"))?
            {
                newest = Some(*sample.payload());
            }
            match newest {
                Some(s) if s.seq >= next => break Some(s),
                _ if done.load(Ordering::Relaxed) => break None,
                _ if event => wait_event(&listener, 10_000_000),
                _ => std::hint::spin_loop(),
            }
        };
        let Some(state) = state else { break };
        answer.seq = state.seq;
        send(&publisher, &notifier, answer, event)?;
        phase.get_or_insert(state.tick_ns - state.seq * h);
        next = state.seq + 1;
        if let Some(rest) = rest {
            sleep_until(now_ns() + rest);
        }
    }
    Ok((fifo, refused))
}

impl std::fmt::Display for ReferenceRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} missed of {} ({:.4} %; {} woke after the deadline, longest run {}, {} answered late), round trip p50 {:.2} us p99 {:.1} us, tick p99 {:.1} us max {:.1} us{}",
            self.misses,
            self.periods,
            self.miss_percent(),
            self.woke_after_deadline,
            self.longest_miss_run,
            self.answered_late,
            self.round_trip_p50_us,
            self.round_trip_p99_us,
            self.tick_p99_us,
            self.tick_max_us,
            if self.rt_scheduled { ", SCHED_FIFO" } else { "" }
        )?;
        if !self.refused.is_empty() {
            write!(f, " (refused: {})", self.refused.join("; "))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Nothing of the project on the reference's timing path: the module
    /// uses std, libc, iceoryx2 and serde (for its report) only.
    #[test]
    fn the_reference_uses_no_project_code() {
        let source = include_str!("reference.rs");
        let code = source.split("#[cfg(test)]").next().unwrap_or_default();
        for line in code.lines().map(str::trim) {
            if let Some(path) = line.strip_prefix("use ") {
                let root = path.split("::").next().unwrap_or_default();
                assert!(
                    ["std", "iceoryx2"].contains(&root),
                    "the reference loop uses `{line}`"
                );
            }
            for project in [
                "crate::",
                "super::",
                "ctc_shared",
                "ctc_plant",
                "ctc_controller",
            ] {
                assert!(!line.contains(project), "the reference loop uses `{line}`");
            }
        }
    }

    /// Every period is either answered or counted missed, the controller
    /// answers (in time, or late when the machine is loaded: under a full
    /// test build CI has seen all 300 periods missed, the plant itself
    /// waking 12 ms late), and a controller that cannot keep up (a 1 kHz
    /// loop whose controller sleeps until 0.9 h after each tick) misses.
    #[test]
    fn the_reference_counts_its_periods_and_misses() {
        let mut o = ReferenceOptions {
            rate_hz: 1000,
            seconds: 0.3,
            wait: ReferenceWait::Event,
            cores: None,
            rt_priority: None,
            margin_ns: 100_000,
        };
        for wait in [
            ReferenceWait::Event,
            ReferenceWait::Spin,
            ReferenceWait::Hybrid,
        ] {
            o.wait = wait;
            let r = run_reference(&o).expect("the reference runs");
            assert_eq!(r.periods, 300, "{r}");
            assert!(
                r.misses < r.periods || r.answered_late > 0,
                "{wait:?}: the controller answered nothing: {r}"
            );
            assert!(!r.rt_scheduled);
        }
        // A negative margin: the hybrid controller sleeps until 0.9 h after
        // each tick, past its deadline, and every period it answers is late.
        o.wait = ReferenceWait::Hybrid;
        o.margin_ns = -900_000;
        let r = run_reference(&o).expect("the reference runs");
        assert!(r.misses > r.periods / 2, "late controller: {r}");
        assert!(run_reference(&ReferenceOptions {
            rate_hz: 0,
            ..o.clone()
        })
        .is_err());
        assert!(run_reference(&ReferenceOptions { seconds: -1.0, ..o }).is_err());
    }
}
