//! The kernel's evidence of a thread waiting for a CPU: the time it spent
//! runnable on a run queue but not running (the second field of
//! `/proc/thread-self/schedstat`, in ns since the thread started). A
//! deadline missed while this grew is one the machine held up on the
//! kernel's own word, not on the loop's clocks (issue 23); a blocking
//! driver or a sleep does not make it grow, since a sleeping thread is not
//! runnable. Read with one `pread` into a stack buffer: no allocation.

use std::fs::File;
use std::os::unix::fs::FileExt;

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
}
