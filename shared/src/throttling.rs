//! Linux RT throttling: `/proc/sys/kernel/sched_rt_runtime_us` of every
//! `sched_rt_period_us` is what SCHED_FIFO/SCHED_RR tasks may use of a core;
//! a real-time task that never sleeps is stopped for the rest of each
//! period (by default 50 ms of every second). Read at start by both
//! processes, which say what it means for their waits.

use crate::wait::Wait;

pub const RUNTIME_FILE: &str = "/proc/sys/kernel/sched_rt_runtime_us";
pub const PERIOD_FILE: &str = "/proc/sys/kernel/sched_rt_period_us";

/// The throttling setting (None where it could not be read).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RtThrottling {
    /// -1: no limit.
    pub runtime_us: Option<i64>,
    pub period_us: Option<i64>,
}

fn read_number(path: &str) -> Option<i64> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// True when the calling thread runs under SCHED_FIFO or SCHED_RR.
pub fn rt_scheduled() -> bool {
    // SAFETY: plain query of the calling thread's policy.
    let policy = unsafe { libc::sched_getscheduler(0) };
    policy == libc::SCHED_FIFO || policy == libc::SCHED_RR
}

impl RtThrottling {
    pub fn read() -> Self {
        RtThrottling {
            runtime_us: read_number(RUNTIME_FILE),
            period_us: read_number(PERIOD_FILE),
        }
    }

    /// The fraction of each period real-time tasks may run (None: no limit or unknown).
    pub fn limit(&self) -> Option<f64> {
        match (self.runtime_us, self.period_us) {
            (Some(r), Some(p)) if r >= 0 && p > 0 && r < p => Some(r as f64 / p as f64),
            _ => None,
        }
    }

    /// True when a limit below 100 % is set.
    pub fn limits(&self) -> bool {
        self.limit().is_some()
    }

    /// True when the setting could not be read: assume the kernel default (95 %).
    pub fn unknown(&self) -> bool {
        self.runtime_us.is_none() || self.period_us.is_none()
    }

    /// The busy fraction a spinning real-time process keeps to: 5 points
    /// below the limit, at most 90 %, at least 50 %.
    pub fn safe_busy_fraction(&self) -> f64 {
        let limit = if self.unknown() {
            0.95
        } else {
            self.limit().unwrap_or(1.0)
        };
        (limit - 0.05).clamp(0.5, 0.9)
    }

    /// One paragraph: the setting and what it means for `wait` (real-time scheduled or not).
    pub fn explain(&self, wait: Wait, rt_scheduled: bool) -> String {
        let setting = match (self.runtime_us, self.period_us) {
            (Some(r), Some(p)) => format!("sched_rt_runtime_us = {r} of sched_rt_period_us = {p}"),
            _ => format!("{RUNTIME_FILE} unreadable (assuming the kernel default, 95 %)"),
        };
        if !rt_scheduled {
            return format!(
                "RT throttling ({setting}) does not apply: not running under SCHED_FIFO"
            );
        }
        let Some(limit) = self.limit().or(self.unknown().then_some(0.95)) else {
            return format!(
                "RT throttling is off ({setting}): a SCHED_FIFO process that never sleeps can \
                 starve everything else on its core; {}",
                match wait {
                    Wait::Spin => "spin waits here never sleep (no guard without a limit)",
                    Wait::Hybrid => "hybrid waits sleep every period",
                    Wait::Event => "event waits block every period",
                }
            );
        };
        let percent = 100.0 * limit;
        let busy = 100.0 * self.safe_busy_fraction();
        let what = match wait {
            Wait::Hybrid => format!(
                "hybrid waits sleep every period, far below it; only where a wait has to spin \
                 for longer (lockstep, a silent peer) the guard sleeps to keep it under {busy:.0} %"
            ),
            Wait::Spin => format!(
                "pure spinning would reach it and be stopped for the rest of each throttling \
                 period; spin waits therefore sleep briefly (a guard sleep after at most half a \
                 period of spinning) to stay under {busy:.0} % busy"
            ),
            Wait::Event => "event waits block every period, far below it".to_string(),
        };
        format!(
            "RT throttling: SCHED_FIFO tasks may use {percent:.0} % of a core ({setting}); {what}"
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setting(runtime: i64, period: i64) -> RtThrottling {
        RtThrottling {
            runtime_us: Some(runtime),
            period_us: Some(period),
        }
    }

    #[test]
    fn limits_and_busy_fractions() {
        assert_eq!(setting(950_000, 1_000_000).limit(), Some(0.95));
        assert!((setting(950_000, 1_000_000).safe_busy_fraction() - 0.9).abs() < 1e-12);
        assert!((setting(600_000, 1_000_000).safe_busy_fraction() - 0.55).abs() < 1e-12);
        assert_eq!(setting(-1, 1_000_000).limit(), None);
        assert_eq!(setting(1_000_000, 1_000_000).limit(), None);
        let unknown = RtThrottling {
            runtime_us: None,
            period_us: None,
        };
        assert!((unknown.safe_busy_fraction() - 0.9).abs() < 1e-12);
    }

    #[test]
    fn explanations_name_the_setting_and_the_wait() {
        let s = setting(950_000, 1_000_000);
        assert!(s.explain(Wait::Spin, false).contains("does not apply"));
        let spin = s.explain(Wait::Spin, true);
        assert!(
            spin.contains("95 %") && spin.contains("spin waits"),
            "{spin}"
        );
        assert!(s.explain(Wait::Hybrid, true).contains("sleep every period"));
        assert!(setting(-1, 1_000_000)
            .explain(Wait::Spin, true)
            .contains("off"));
    }
}
