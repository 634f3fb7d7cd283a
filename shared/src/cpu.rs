//! CPU use of the process: CPU time (CLOCK_PROCESS_CPUTIME_ID) over wall
//! time (CLOCK_MONOTONIC), and context switches (getrusage).

use crate::rt::monotonic_ns;

fn process_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// (voluntary, involuntary) context switches of the process so far.
fn context_switches() -> (u64, u64) {
    // SAFETY: getrusage fills the zeroed struct we own.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: as above.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) } != 0 {
        return (0, 0);
    }
    (usage.ru_nvcsw as u64, usage.ru_nivcsw as u64)
}

/// Started at the beginning of a run; `read` gives the use since then.
#[derive(Clone, Copy, Debug)]
pub struct CpuMeter {
    wall_ns: u64,
    cpu_ns: u64,
    switches: (u64, u64),
}

/// CPU use over a stretch of wall time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CpuUse {
    pub cpu_seconds: f64,
    pub wall_seconds: f64,
    pub voluntary_switches: u64,
    pub involuntary_switches: u64,
}

impl CpuUse {
    /// CPU time over wall time in percent (100 = one core busy all the time).
    pub fn percent(&self) -> f64 {
        if self.wall_seconds > 0.0 {
            100.0 * self.cpu_seconds / self.wall_seconds
        } else {
            0.0
        }
    }
}

impl CpuMeter {
    pub fn start() -> Self {
        CpuMeter {
            wall_ns: monotonic_ns(),
            cpu_ns: process_cpu_ns(),
            switches: context_switches(),
        }
    }

    pub fn read(&self) -> CpuUse {
        let (v, i) = context_switches();
        CpuUse {
            cpu_seconds: process_cpu_ns().saturating_sub(self.cpu_ns) as f64 / 1e9,
            wall_seconds: monotonic_ns().saturating_sub(self.wall_ns) as f64 / 1e9,
            voluntary_switches: v.saturating_sub(self.switches.0),
            involuntary_switches: i.saturating_sub(self.switches.1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn busy_and_sleeping_stretches_read_as_such() {
        let meter = CpuMeter::start();
        let end = monotonic_ns() + 50_000_000;
        while monotonic_ns() < end {
            std::hint::spin_loop();
        }
        let busy = meter.read();
        assert!(busy.cpu_seconds > 0.0, "{busy:?}");
        let meter = CpuMeter::start();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let idle = meter.read();
        assert!(idle.percent() < busy.percent(), "{idle:?} vs {busy:?}");
        assert!(idle.voluntary_switches >= 1, "{idle:?}");
    }
}
