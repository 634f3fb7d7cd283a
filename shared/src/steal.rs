//! The CPUs' steal time: how long the hypervisor ran something else on a
//! vCPU that had work (the eighth column of each `cpuN` line of
//! `/proc/stat`). A vCPU the host holds is on no run queue of the guest,
//! so `schedstat` cannot see such a stall; this can, for a whole run
//! only: `/proc/stat` counts in clock ticks (USER_HZ, 10 ms here), far
//! coarser than a period. Read before and after a run, never in the loop.

use std::collections::BTreeMap;

pub const PROC_STAT: &str = "/proc/stat";

/// Steal time per CPU, in clock ticks, parsed from `/proc/stat`'s text.
pub fn parse_steal_ticks(text: &str) -> BTreeMap<usize, u64> {
    text.lines()
        .filter_map(|line| {
            let mut fields = line.split_ascii_whitespace();
            let cpu = fields.next()?.strip_prefix("cpu")?.parse::<usize>().ok()?;
            // user nice system idle iowait irq softirq steal
            let steal = fields.nth(7)?.parse::<u64>().ok()?;
            Some((cpu, steal))
        })
        .collect()
}

/// The steal time of each CPU at one moment.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct StealSnapshot {
    ticks: BTreeMap<usize, u64>,
}

impl StealSnapshot {
    /// Now; empty where `/proc/stat` cannot be read.
    pub fn now() -> Self {
        StealSnapshot {
            ticks: std::fs::read_to_string(PROC_STAT)
                .map(|t| parse_steal_ticks(&t))
                .unwrap_or_default(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }

    /// Steal since `earlier` on `cpu`, in ms (None: the CPU is not in both).
    pub fn ms_since(&self, earlier: &StealSnapshot, cpu: usize) -> Option<f64> {
        let (now, then) = (self.ticks.get(&cpu)?, earlier.ticks.get(&cpu)?);
        Some(now.saturating_sub(*then) as f64 * 1000.0 / clock_ticks_per_second())
    }
}

fn clock_ticks_per_second() -> f64 {
    // SAFETY: sysconf reads a constant of the system.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if hz > 0 {
        hz as f64
    } else {
        100.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steal_is_the_eighth_column_of_each_cpu_line() {
        let text = "cpu  4595708 457 450332 1825686 19371 0 9100 104400 0 0\n\
                    cpu0 2204120 232 217653 1021900 5562 0 2139 51953 0 0\n\
                    cpu1 2391588 225 232678 803786 13808 0 6961 52447 0 0\n\
                    intr 1 2 3\n\
                    cpu2 1 2 3\n";
        let steal = parse_steal_ticks(text);
        assert_eq!(
            steal.into_iter().collect::<Vec<_>>(),
            [(0, 51953), (1, 52447)]
        );
    }

    #[test]
    fn this_machine_gives_a_steal_figure_for_cpu_0_and_none_for_a_cpu_it_lacks() {
        let before = StealSnapshot::now();
        assert!(before.ticks.contains_key(&0), "{PROC_STAT}: {before:?}");
        let after = StealSnapshot::now();
        assert!(after.ms_since(&before, 0).is_some());
        assert_eq!(after.ms_since(&before, 100_000), None);
    }
}
