//! What the machine takes from a running loop, measured the way the loop
//! meets it: how often a thread spinning on a core is held off it (two
//! consecutive clock reads more than `GAP_NS` apart) and whether its thread
//! CPU clock ran on meanwhile (the loop's wall-against-CPU test cannot see
//! those); and how long an event wake-up from one core to another takes
//! (a thread blocked in ppoll on an eventfd that the other writes), which
//! is why a hybrid wait spins rather than blocks when it can.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use ctc_shared::latency::Latency;
use ctc_shared::offcpu::GAP_NS;
use ctc_shared::rt::{monotonic_ns, pin_to_core, set_fifo, sleep_until_ns, thread_cpu_ns};

use super::FloorOptions;

/// A spinning thread rests this long after each `SPIN_STRETCH_NS`, staying
/// under the RT throttling limit (89 % busy) as the loop's guard does.
const SPIN_STRETCH_NS: u64 = 100_000_000;
const SPIN_REST_NS: u64 = 12_000_000;

/// The stalls of a thread spinning on one core.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Stalls {
    pub core: usize,
    pub rt_scheduled: bool,
    /// Time spent spinning (s), the stalls in it and their total share.
    pub spun_s: f64,
    pub stalls: u64,
    pub per_second: f64,
    pub lost_percent: f64,
    pub longest_us: f64,
    /// Stalls through which the thread's CPU clock ran on (at least 90 % of
    /// the stall): time the guest charged to the thread.
    pub charged_percent: f64,
    pub refused: Option<String>,
}

/// Event wake-ups from one core to another.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WakeUps {
    pub from_core: usize,
    pub to_core: usize,
    pub rt_scheduled: bool,
    pub samples: u64,
    pub avg_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// Wake-ups later than 1 ms.
    pub over_1ms: u64,
}

/// Pins the calling thread to `core` and, if asked, makes it SCHED_FIFO;
/// returns whether SCHED_FIFO was granted and why not (a measuring thread
/// of the doctor's).
pub(super) fn prepare(
    core: usize,
    rt_priority: Option<i32>,
) -> Result<(bool, Option<String>), String> {
    pin_to_core(core)?;
    match rt_priority.map(set_fifo) {
        None => Ok((false, None)),
        Some(Ok(())) => Ok((true, None)),
        Some(Err(why)) => Ok((false, Some(why))),
    }
}

/// One spinning thread per core, all at once, for `options.duration`.
/// Under SCHED_FIFO a measurement keeps idle CPUs polling while it lasts,
/// as the loop's `--rt-priority` does (None: not asked for, or refused; the
/// doctor's "CPU idle states" finding says which).
pub(crate) fn hold_polling_idle(options: &FloorOptions) -> Option<std::fs::File> {
    options
        .rt_priority
        .and_then(|_| ctc_shared::rt::limit_cpu_exit_latency(0).ok())
}

pub fn measure_stalls(cores: &[usize], options: FloorOptions) -> Result<Vec<Stalls>, String> {
    if cores.is_empty() {
        return Err("no core to measure on".into());
    }
    let _polling = hold_polling_idle(&options);
    let duration_ns = options.duration.as_nanos() as u64;
    let threads: Vec<_> = cores
        .iter()
        .map(|&core| {
            std::thread::Builder::new()
                .name(format!("stalls-{core}"))
                .spawn(move || spin_thread(core, options.rt_priority, duration_ns))
                .map_err(|e| format!("cannot start the thread for core {core}: {e}"))
        })
        .collect();
    let mut all = Vec::with_capacity(cores.len());
    for (thread, &core) in threads.into_iter().zip(cores) {
        all.push(
            thread?
                .join()
                .map_err(|_| format!("the spinning thread of core {core} panicked"))??,
        );
    }
    Ok(all)
}

fn spin_thread(core: usize, rt_priority: Option<i32>, duration_ns: u64) -> Result<Stalls, String> {
    let (rt_scheduled, refused) = prepare(core, rt_priority)?;
    let end = monotonic_ns() + duration_ns;
    let (mut stalls, mut charged, mut lost_ns, mut longest_ns, mut spun_ns) = (0u64, 0u64, 0, 0, 0);
    let mut now = monotonic_ns();
    while now < end {
        let stretch_end = (now + SPIN_STRETCH_NS).min(end);
        let stretch_start = now;
        let (mut last_wall, mut last_cpu) = (monotonic_ns(), thread_cpu_ns());
        while last_wall < stretch_end {
            let wall = monotonic_ns();
            let cpu = thread_cpu_ns();
            let gap = wall - last_wall;
            if gap > GAP_NS {
                stalls += 1;
                lost_ns += gap;
                longest_ns = longest_ns.max(gap);
                if cpu.saturating_sub(last_cpu) * 10 >= gap * 9 {
                    charged += 1;
                }
            }
            (last_wall, last_cpu) = (wall, cpu);
        }
        spun_ns += last_wall - stretch_start;
        if last_wall < end {
            sleep_until_ns(last_wall + SPIN_REST_NS);
        }
        now = monotonic_ns();
    }
    let spun_s = spun_ns as f64 / 1e9;
    Ok(Stalls {
        core,
        rt_scheduled,
        spun_s,
        stalls,
        per_second: if spun_s > 0.0 {
            stalls as f64 / spun_s
        } else {
            0.0
        },
        lost_percent: if spun_ns > 0 {
            100.0 * lost_ns as f64 / spun_ns as f64
        } else {
            0.0
        },
        longest_us: longest_ns as f64 / 1000.0,
        charged_percent: if stalls > 0 {
            100.0 * charged as f64 / stalls as f64
        } else {
            0.0
        },
        refused,
    })
}

/// `cores[0]` writes an eventfd every `options.interval` (an absolute
/// sleep, then a time stamp); a thread on `cores[1]` blocked in ppoll on
/// it records how long after the stamp it ran.
pub fn measure_wake_ups(cores: &[usize], options: FloorOptions) -> Result<WakeUps, String> {
    let (&from_core, &to_core) = match cores {
        [a, b, ..] => (a, b),
        _ => return Err("needs two cores (one wakes the other)".into()),
    };
    let _polling = hold_polling_idle(&options);
    // SAFETY: plain syscall; the descriptor is closed below.
    let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK) };
    if fd < 0 {
        return Err(format!("eventfd: {}", std::io::Error::last_os_error()));
    }
    let stamp = Arc::new(AtomicU64::new(0));
    let done = Arc::new(AtomicBool::new(false));
    let waiter = {
        let (stamp, done) = (stamp.clone(), done.clone());
        let rt_priority = options.rt_priority;
        std::thread::Builder::new()
            .name(format!("wake-{to_core}"))
            .spawn(move || wait_thread(fd, to_core, rt_priority, &stamp, &done))
            .map_err(|e| format!("cannot start the waiting thread: {e}"))?
    };
    let sent = std::thread::Builder::new()
        .name(format!("wake-{from_core}"))
        .spawn({
            let (stamp, done) = (stamp.clone(), done.clone());
            let interval = options.interval.as_nanos() as u64;
            let duration = options.duration.as_nanos() as u64;
            let rt_priority = options.rt_priority;
            move || -> Result<(), String> {
                prepare(from_core, rt_priority)?;
                let start = monotonic_ns() + 20_000_000;
                let mut next = start;
                while next < start + duration {
                    sleep_until_ns(next);
                    stamp.store(monotonic_ns(), Ordering::Release);
                    let one: u64 = 1;
                    // SAFETY: writes 8 bytes from a local to the eventfd.
                    unsafe { libc::write(fd, (&one as *const u64).cast(), 8) };
                    next += interval.max(1);
                }
                done.store(true, Ordering::Release);
                Ok(())
            }
        })
        .map_err(|e| format!("cannot start the waking thread: {e}"))?
        .join();
    done.store(true, Ordering::Release);
    let waited = waiter.join();
    // SAFETY: the descriptor is ours and no thread uses it any more.
    unsafe { libc::close(fd) };
    sent.map_err(|_| "the waking thread panicked".to_string())??;
    let (latency, rt_scheduled, over_1ms) =
        waited.map_err(|_| "the waiting thread panicked".to_string())??;
    let s = latency.summary();
    Ok(WakeUps {
        from_core,
        to_core,
        rt_scheduled,
        samples: s.count,
        avg_us: latency.mean_ns() / 1000.0,
        p99_us: s.p99_us,
        p999_us: s.p999_us,
        max_us: s.max_us,
        over_1ms,
    })
}

fn wait_thread(
    fd: i32,
    core: usize,
    rt_priority: Option<i32>,
    stamp: &AtomicU64,
    done: &AtomicBool,
) -> Result<(Latency, bool, u64), String> {
    let (rt_scheduled, _) = prepare(core, rt_priority)?;
    let mut latency = Latency::new("event wake-up");
    let mut over_1ms = 0;
    while !done.load(Ordering::Acquire) {
        let mut poll = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // Bounded, so that the end is seen when no event comes.
        let timeout = libc::timespec {
            tv_sec: 0,
            tv_nsec: 100_000_000,
        };
        // SAFETY: one pollfd we own, a timeout we own, no signal mask.
        let ready = unsafe { libc::ppoll(&mut poll, 1, &timeout, std::ptr::null()) };
        if ready > 0 {
            let mut count: u64 = 0;
            // SAFETY: reads 8 bytes from the eventfd into a local.
            unsafe { libc::read(fd, (&mut count as *mut u64).cast(), 8) };
            let late = monotonic_ns().saturating_sub(stamp.load(Ordering::Acquire));
            latency.record(late);
            over_1ms += (late > 1_000_000) as u64;
        }
    }
    Ok((latency, rt_scheduled, over_1ms))
}

impl std::fmt::Display for Stalls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "core {}{}: {} stalls over {} us in {:.1} s ({:.0}/s, {:.2} % of the time, the longest {:.0} us); \
             the thread's CPU clock ran on through {:.0} % of them",
            self.core,
            if self.rt_scheduled { " SCHED_FIFO" } else { "" },
            self.stalls,
            GAP_NS / 1000,
            self.spun_s,
            self.per_second,
            self.lost_percent,
            self.longest_us,
            self.charged_percent
        )?;
        if let Some(r) = &self.refused {
            write!(f, "  (refused: {r})")?;
        }
        Ok(())
    }
}

impl std::fmt::Display for WakeUps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "core {} -> core {}{}: avg {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1} us, {} over 1 ms  ({} wake-ups)",
            self.from_core,
            self.to_core,
            if self.rt_scheduled { " SCHED_FIFO" } else { "" },
            self.avg_us,
            self.p99_us,
            self.p999_us,
            self.max_us,
            self.over_1ms,
            self.samples
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn options(ms: u64) -> FloorOptions {
        FloorOptions {
            interval: Duration::from_micros(500),
            duration: Duration::from_millis(ms),
            rt_priority: None,
        }
    }

    #[test]
    fn a_spinning_thread_counts_its_stalls_on_each_core() {
        let all = measure_stalls(&[0], options(150)).expect("core 0 exists");
        assert_eq!(all.len(), 1);
        let s = &all[0];
        // 100 ms stretch, 12 ms rest, 38 ms stretch.
        assert!(s.spun_s > 0.12 && s.spun_s <= 0.15, "{s}");
        // The stalls' total is at least each stall's threshold and at least
        // the longest one, and no more than the time spun.
        let lost_s = s.lost_percent / 100.0 * s.spun_s;
        assert!(
            lost_s >= s.stalls as f64 * GAP_NS as f64 / 1e9 - 1e-9,
            "{s}"
        );
        assert!(lost_s >= s.longest_us / 1e6 - 1e-9, "{s}");
        assert!(lost_s < s.spun_s, "{s}");
        assert_eq!(s.stalls == 0, s.longest_us == 0.0, "{s}");
        assert!(measure_stalls(&[4096], options(10))
            .unwrap_err()
            .contains("4096"));
    }

    #[test]
    fn event_wake_ups_are_measured_from_one_core_to_another() {
        let cores = [
            0,
            1.min(std::thread::available_parallelism().map_or(1, |n| n.get()) - 1),
        ];
        let w = measure_wake_ups(&cores, options(100)).expect("cores exist");
        // At most one wake-up per 500 us interval (late ones coalesce).
        assert!(w.samples > 10 && w.samples <= 201, "{w}");
        assert!(w.avg_us > 0.0 && w.avg_us <= w.max_us, "{w}");
        assert!(measure_wake_ups(&[0], options(10))
            .unwrap_err()
            .contains("two cores"));
    }
}
