//! Process-level real-time set-up and time: core pinning, SCHED_FIFO with
//! mlockall, the monotonic clock, absolute sleeps, and a stop flag for
//! SIGINT/SIGTERM.

use std::sync::atomic::{AtomicBool, Ordering};

/// CLOCK_MONOTONIC in nanoseconds.
pub fn monotonic_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// CPU time of the calling thread (ns): wall time minus it over a stretch
/// of work is how long the thread was held off its CPU meanwhile (a system
/// call, about 0.3 us here).
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

#[inline(always)]
fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (no drift).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: plain syscall with a timespec we own.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR || stop_requested() {
            return;
        }
    }
}

/// Pins the calling thread to a core.
pub fn pin_to_core(core: usize) -> Result<(), String> {
    let cores = core_affinity::get_core_ids().ok_or("cannot list the cores")?;
    let id = cores
        .into_iter()
        .find(|c| c.id == core)
        .ok_or_else(|| format!("core {core} does not exist"))?;
    if core_affinity::set_for_current(id) {
        Ok(())
    } else {
        Err(format!("the OS refused to pin to core {core}"))
    }
}

/// Whether the calling thread may run on one core only (pinned).
pub fn pinned_to_one_core() -> bool {
    // SAFETY: a zeroed cpu_set_t filled by the kernel for the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0
            && libc::CPU_COUNT(&set) == 1
    }
}

/// Locks memory (mlockall) and switches to SCHED_FIFO at `priority`.
pub fn set_realtime(priority: i32) -> Result<(), String> {
    // SAFETY: plain syscall on the calling process.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        return Err(format!("mlockall: {}", std::io::Error::last_os_error()));
    }
    set_fifo(priority)
}

/// Switches the calling thread to SCHED_FIFO at `priority`.
pub fn set_fifo(priority: i32) -> Result<(), String> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler(0) applies to the calling thread on Linux.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        return Err(format!(
            "SCHED_FIFO priority {priority}: {}",
            std::io::Error::last_os_error()
        ));
    }
    Ok(())
}

/// The PM QoS request file: while a process holds it open with a value
/// written, no CPU enters an idle state slower to leave than that (us).
pub const CPU_LATENCY_FILE: &str = "/dev/cpu_dma_latency";

/// Keeps every CPU out of idle states whose exit latency exceeds `max_us`
/// for as long as the returned file stays open (the kernel drops the
/// request when it closes). With 0 an idle CPU polls instead of halting: a
/// halted vCPU waits for its host to run it again before it sees its timer
/// or a peer's wake-up (cyclictest makes the same request by default).
pub fn limit_cpu_exit_latency(max_us: i32) -> Result<std::fs::File, String> {
    use std::io::Write as _;
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .open(CPU_LATENCY_FILE)
        .map_err(|e| format!("{CPU_LATENCY_FILE}: {e}"))?;
    file.write_all(&max_us.to_ne_bytes())
        .map_err(|e| format!("{CPU_LATENCY_FILE}: writing {max_us}: {e}"))?;
    Ok(file)
}

/// The process's own exit-latency request, held until it exits.
static CPU_LATENCY: std::sync::OnceLock<std::fs::File> = std::sync::OnceLock::new();

/// Asks for a 1 ns timer slack on the calling thread (and the threads it
/// starts after): the default 50 us would be added to every absolute sleep
/// of a 1 kHz loop. Where the OS refuses, says so and goes on.
pub fn reduce_timer_slack(who: &str) {
    // SAFETY: plain prctl on the calling thread.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) } != 0 {
        eprintln!(
            "{who}: warning: timer slack not reduced: {}; continuing",
            std::io::Error::last_os_error()
        );
    }
}

/// Applies `--core` and `--rt-priority` to the calling thread, the loop's;
/// where the OS refuses, says so once and goes on. A thread inherits its
/// creator's affinity and policy, so this comes after the transport has
/// started its own threads (zenoh's runtime): they must not share the
/// loop's core at its priority.
pub fn apply_loop_thread_settings(who: &str, core: Option<usize>, rt_priority: Option<i32>) {
    if let Some(core) = core {
        if let Err(e) = pin_to_core(core) {
            eprintln!("{who}: warning: not pinned: {e}; continuing");
        }
    }
    if let Some(p) = rt_priority {
        if let Err(e) = set_realtime(p) {
            eprintln!("{who}: warning: no real-time scheduling: {e}; continuing");
        }
        // A real-time run keeps idle CPUs polling (see `limit_cpu_exit_latency`).
        match limit_cpu_exit_latency(0) {
            Ok(file) => {
                let _ = CPU_LATENCY.set(file);
            }
            Err(e) => eprintln!(
                "{who}: warning: idle CPUs may halt (no exit-latency request): {e}; continuing"
            ),
        }
    }
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

/// Installs SIGINT and SIGTERM handlers that set the stop flag.
pub fn install_stop_handler() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

/// True once SIGINT or SIGTERM arrived.
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}
