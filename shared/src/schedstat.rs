//! The kernel's evidence of a thread waiting for a CPU: the time it spent
//! runnable on a run queue but not running (the second field of
//! `/proc/thread-self/schedstat`, in ns since the thread started). A
//! deadline missed while this grew is one the machine held up on the
//! kernel's own word, not on the loop's clocks (issue 23); a blocking
//! driver or a sleep does not make it grow, since a sleeping thread is not
//! runnable. Read with one `pread` into a stack buffer: no allocation.

use std::fs::File;
use std::os::unix::fs::FileExt;

/// A run-queue wait longer than this is the kernel's evidence that the
/// machine held the thread up (the off-CPU gaps' threshold).
pub const EVIDENCE_NS: u64 = crate::offcpu::GAP_NS;

/// Run-queue waits itemised in a log; later ones are only counted.
pub const MAX_RUN_QUEUE_WAITS: usize = 10_000;

/// The file, opened by the thread it measures (`thread-self` resolves then).
pub const SCHEDSTAT: &str = "/proc/thread-self/schedstat";

/// The calling thread's run-queue wait, read on demand.
#[derive(Debug, Default)]
pub struct RunQueue {
    file: Option<File>,
}

impl RunQueue {
    /// For the calling thread; unavailable (every read `None`) where the
    /// kernel has no schedstat.
    pub fn of_this_thread() -> Self {
        RunQueue {
            file: File::open(SCHEDSTAT).ok(),
        }
    }

    pub fn available(&self) -> bool {
        self.file.is_some()
    }

    /// ns the thread has waited on a run queue since it started.
    #[inline]
    pub fn waited_ns(&self) -> Option<u64> {
        let file = self.file.as_ref()?;
        let mut buf = [0u8; 96];
        let n = file.read_at(&mut buf, 0).ok()?;
        let text = std::str::from_utf8(&buf[..n]).ok()?;
        text.split_ascii_whitespace().nth(1)?.parse().ok()
    }
}

/// A stretch between two reads in which the thread waited on a run queue
/// for more than `EVIDENCE_NS` (CLOCK_MONOTONIC ns; the plant's clock on
/// one machine).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RunQueueWait {
    pub from_ns: u64,
    pub to_ns: u64,
    pub waited_ns: u64,
}

/// A loop thread's run-queue waits over `EVIDENCE_NS`, in time order: what
/// the kernel says held it up, for the other process to judge its misses by.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunQueueLog {
    /// The kernel gave the figure (else the log says nothing).
    pub read: bool,
    pub waits: Vec<RunQueueWait>,
    pub not_itemised: u64,
}

impl RunQueueLog {
    /// The run-queue wait of the stretches overlapping `[from_ns, to_ns]`,
    /// each counted whole (ns); None when the log cannot tell (not read,
    /// or past its itemised waits while more were only counted).
    pub fn waited_within(&self, from_ns: u64, to_ns: u64) -> Option<u64> {
        if !self.read {
            return None;
        }
        let past_the_list = self.waits.last().is_none_or(|w| from_ns > w.to_ns);
        if self.not_itemised > 0 && past_the_list {
            return None;
        }
        let first = self.waits.partition_point(|w| w.to_ns < from_ns);
        Some(
            self.waits[first..]
                .iter()
                .take_while(|w| w.from_ns <= to_ns)
                .map(|w| w.waited_ns)
                .sum(),
        )
    }
}

/// Reads a thread's run-queue wait at the points a loop marks and logs the
/// stretches between two marks in which it grew by more than `EVIDENCE_NS`.
/// Storage is reserved at construction: marking never allocates.
#[derive(Debug, Default)]
pub struct RunQueueMeter {
    queue: RunQueue,
    /// The last mark: (CLOCK_MONOTONIC ns, run-queue ns).
    last: Option<(u64, u64)>,
    log: RunQueueLog,
}

impl RunQueueMeter {
    /// For the calling thread (open it on the thread it measures).
    pub fn of_this_thread() -> Self {
        let queue = RunQueue::of_this_thread();
        RunQueueMeter {
            log: RunQueueLog {
                read: queue.available(),
                waits: Vec::with_capacity(MAX_RUN_QUEUE_WAITS),
                not_itemised: 0,
            },
            queue,
            last: None,
        }
    }

    /// A read at `now_ns`: the stretch since the last mark is logged if the
    /// thread waited on a run queue for more than `EVIDENCE_NS` in it.
    #[inline]
    pub fn mark(&mut self, now_ns: u64) {
        let Some(waited) = self.queue.waited_ns() else {
            return;
        };
        if let Some((from_ns, before)) = self.last {
            let grew = waited.saturating_sub(before);
            if grew > EVIDENCE_NS {
                if self.log.waits.len() < self.log.waits.capacity() {
                    self.log.waits.push(RunQueueWait {
                        from_ns,
                        to_ns: now_ns,
                        waited_ns: grew,
                    });
                } else {
                    self.log.not_itemised += 1;
                }
            }
        }
        self.last = Some((now_ns, waited));
    }

    pub fn log(&self) -> &RunQueueLog {
        &self.log
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn spin(d: Duration) {
        let end = Instant::now() + d;
        while Instant::now() < end {
            std::hint::spin_loop();
        }
    }

    #[test]
    fn a_thread_sharing_its_core_with_a_busy_one_waits_on_the_run_queue_and_a_sleeping_one_does_not(
    ) {
        // (run-queue wait, CPU time) of a thread on core 0 over 200 ms,
        // spinning beside `rivals` spinning threads, or asleep.
        let measured = |rivals: usize| {
            std::thread::spawn(move || {
                crate::rt::pin_to_core(0).expect("core 0");
                let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
                let others: Vec<_> = (0..rivals)
                    .map(|_| {
                        let stop = stop.clone();
                        std::thread::spawn(move || {
                            crate::rt::pin_to_core(0).expect("core 0");
                            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                                std::hint::spin_loop();
                            }
                        })
                    })
                    .collect();
                let q = RunQueue::of_this_thread();
                let (before, cpu_before) = (
                    q.waited_ns().expect("schedstat is there"),
                    crate::rt::thread_cpu_ns(),
                );
                if rivals > 0 {
                    spin(Duration::from_millis(200));
                } else {
                    std::thread::sleep(Duration::from_millis(200));
                }
                let (after, cpu_after) = (
                    q.waited_ns().expect("schedstat is there"),
                    crate::rt::thread_cpu_ns(),
                );
                stop.store(true, std::sync::atomic::Ordering::Relaxed);
                for o in others {
                    o.join().expect("rival");
                }
                (after - before, cpu_after - cpu_before)
            })
            .join()
            .expect("measured thread")
        };
        // Four busy threads on one core: each waits about three quarters of
        // the time, and runs one quarter: the wait is not the CPU time.
        let (contended, cpu) = measured(3);
        assert!(contended > 20_000_000, "{contended} ns on the run queue");
        assert!(
            contended > 2 * cpu,
            "{contended} ns on the run queue, {cpu} ns on the CPU"
        );
        // Asleep, the thread is not runnable: it waits only to be woken once.
        let (asleep, _) = measured(0);
        assert!(asleep < 20_000_000, "{asleep} ns on the run queue");
    }

    #[test]
    fn a_log_sums_the_waits_overlapping_a_window_and_says_when_it_cannot_tell() {
        let wait = |from_ns, to_ns, waited_ns| RunQueueWait {
            from_ns,
            to_ns,
            waited_ns,
        };
        let mut log = RunQueueLog {
            read: true,
            waits: vec![wait(100, 200, 30_000), wait(500, 600, 40_000)],
            not_itemised: 0,
        };
        assert_eq!(log.waited_within(150, 160), Some(30_000));
        assert_eq!(log.waited_within(50, 100), Some(30_000));
        assert_eq!(log.waited_within(200, 500), Some(70_000));
        assert_eq!(log.waited_within(201, 499), Some(0));
        assert_eq!(log.waited_within(601, 900), Some(0));
        assert_eq!(log.waited_within(0, 99), Some(0));
        log.not_itemised = 3;
        assert_eq!(
            log.waited_within(601, 900),
            None,
            "past the list, more were counted"
        );
        assert_eq!(log.waited_within(201, 499), Some(0));
        log.read = false;
        assert_eq!(log.waited_within(150, 160), None);
    }

    #[test]
    fn the_meter_logs_the_stretch_a_busy_rival_held_the_thread_up_and_not_a_sleep() {
        let log = std::thread::spawn(|| {
            crate::rt::pin_to_core(0).expect("core 0");
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let mut meter = RunQueueMeter::of_this_thread();
            let now = crate::rt::monotonic_ns;
            meter.mark(now());
            std::thread::sleep(Duration::from_millis(50));
            let slept_to = now();
            meter.mark(slept_to);
            let rival = {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    crate::rt::pin_to_core(0).expect("core 0");
                    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                        std::hint::spin_loop();
                    }
                })
            };
            spin(Duration::from_millis(100));
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            rival.join().expect("rival");
            let contended_to = now();
            meter.mark(contended_to);
            (meter.log().clone(), slept_to, contended_to)
        })
        .join()
        .expect("measured thread");
        let (log, slept_to, contended_to) = log;
        assert!(log.read);
        // The spin beside the rival is logged as the stretch between its
        // two marks. The sleep is not runnable: at most its wake-up waited
        // (microseconds; more on a loaded machine, never the 50 ms).
        let contended = log.waits.last().expect("the contended stretch is logged");
        assert_eq!(
            (contended.from_ns, contended.to_ns),
            (slept_to, contended_to)
        );
        assert!(contended.waited_ns > 20_000_000, "{log:?}");
        assert!(log.waits.len() <= 2, "{log:?}");
        if log.waits.len() == 2 {
            assert!(log.waits[0].waited_ns < 20_000_000, "{log:?}");
        }
        assert_eq!(
            log.waited_within(contended_to + 1, contended_to + 2),
            Some(0)
        );
    }
}
