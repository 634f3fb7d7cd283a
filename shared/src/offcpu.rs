//! When a loop process was held off its CPU against its will: a timed
//! sleep that woke more than `GAP_NS` after the moment it had work (the
//! plant's tick, the state the controller expects), or two
//! consecutive polls of a spin more than `GAP_NS` apart. On a pinned core
//! under SCHED_FIFO nothing of this process runs in such a gap; it is the
//! machine (the hypervisor descheduling the vCPU, an interrupt storm).
//!
//! The plant knows its deadlines, the controller its gaps: the launcher
//! (both processes on one machine, one CLOCK_MONOTONIC) counts a miss as a
//! controller stall when the controller was off its CPU across the
//! deadline, the controller's counterpart of the plant waking after it.
//! Work is measured too: a stretch of work between two waits (the
//! controller's step and publish, its bookkeeping up to the next wait; the
//! plant's wake-up to its publish, its integration up to the next tick)
//! whose wall time exceeds its thread CPU time by more than `GAP_NS` was
//! preempted or stalled somewhere inside it; the whole stretch is
//! recorded, since where inside it is not known.
//! Voluntary waits (the throttling guard's rests, an event wait until its
//! sample is published) are not gaps; waking from an event wait later than
//! a quarter period after the sample's publication is (event wake-ups take
//! tens of microseconds by design; a healthy machine never takes that long). Storage is reserved at construction: recording never allocates.

/// Gaps shorter than this are not recorded (a poll takes well under 1 us;
/// timer interrupts and the like stay below it).
pub const GAP_NS: u64 = 20_000;
/// Gaps itemised; later ones are only counted.
pub const MAX_GAPS_ITEMISED: usize = 32_768;

/// One interval off the CPU, CLOCK_MONOTONIC ns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Gap {
    pub from_ns: u64,
    pub to_ns: u64,
}

/// What a report says about the process's gaps.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OffCpuSummary {
    pub gaps: u64,
    pub total_ms: f64,
    pub longest_us: f64,
    /// The first `MAX_GAPS_ITEMISED`, in time order, and how many more there were.
    pub itemised: Vec<Gap>,
    pub not_itemised: u64,
}

pub struct OffCpu {
    gaps: u64,
    total_ns: u64,
    longest_ns: u64,
    itemised: Vec<Gap>,
    not_itemised: u64,
    latest: Option<Gap>,
}

impl Default for OffCpu {
    fn default() -> Self {
        Self::new()
    }
}

impl OffCpu {
    pub fn new() -> Self {
        OffCpu {
            gaps: 0,
            total_ns: 0,
            longest_ns: 0,
            itemised: Vec::with_capacity(MAX_GAPS_ITEMISED),
            not_itemised: 0,
            latest: None,
        }
    }

    /// The process did not run from `from_ns` to `to_ns` although it meant
    /// to; kept when longer than `GAP_NS`.
    #[inline]
    pub fn held_off(&mut self, from_ns: u64, to_ns: u64) {
        self.held_off_longer_than(from_ns, to_ns, GAP_NS);
    }

    /// The same, kept when longer than `threshold_ns` (at least `GAP_NS`).
    #[inline]
    pub fn held_off_longer_than(&mut self, from_ns: u64, to_ns: u64, threshold_ns: u64) {
        let length = to_ns.saturating_sub(from_ns);
        if length > threshold_ns.max(GAP_NS) {
            self.record(Gap { from_ns, to_ns }, length);
        }
    }

    /// Work from `from_ns` to `to_ns` that ran for `cpu_ns` of it: kept
    /// (the whole stretch, counted as its time off the CPU) when the rest is
    /// longer than `GAP_NS`.
    #[inline]
    pub fn worked(&mut self, from_ns: u64, to_ns: u64, cpu_ns: u64) {
        let off = to_ns.saturating_sub(from_ns).saturating_sub(cpu_ns);
        if off > GAP_NS {
            self.record(Gap { from_ns, to_ns }, off);
        }
    }

    /// Keeps `gap`, `off_ns` of which were off the CPU.
    #[inline]
    fn record(&mut self, gap: Gap, off_ns: u64) {
        self.latest = Some(gap);
        self.gaps += 1;
        self.total_ns += off_ns;
        self.longest_ns = self.longest_ns.max(off_ns);
        if self.itemised.len() < self.itemised.capacity() {
            self.itemised.push(gap);
        } else {
            self.not_itemised += 1;
        }
    }

    /// Whether the latest gap (itemised or not) held the process off at
    /// `t_ns`: for a moment just past, as a deadline the process waited for.
    pub fn latest_covers(&self, t_ns: u64) -> bool {
        self.latest
            .is_some_and(|g| g.from_ns < t_ns && g.to_ns >= t_ns)
    }

    pub fn summary(&self) -> OffCpuSummary {
        OffCpuSummary {
            gaps: self.gaps,
            total_ms: self.total_ns as f64 / 1e6,
            longest_us: self.longest_ns as f64 / 1000.0,
            itemised: self.itemised.clone(),
            not_itemised: self.not_itemised,
        }
    }
}

impl OffCpuSummary {
    /// Whether the process was off its CPU at `t_ns` (a gap began before it
    /// and ended at or after it). Only the itemised gaps are known.
    pub fn covers(&self, t_ns: u64) -> bool {
        self.held_off_within(t_ns, t_ns)
    }

    /// Whether a gap began before `to_ns` and ended at or after `from_ns`:
    /// the process was off its CPU at some moment of `from_ns..=to_ns`.
    pub fn held_off_within(&self, from_ns: u64, to_ns: u64) -> bool {
        // Gaps are recorded in time order and do not overlap.
        let after = self.itemised.partition_point(|g| g.from_ns < to_ns);
        after > 0 && self.itemised[after - 1].to_ns >= from_ns
    }
}

impl std::fmt::Display for OffCpuSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "held off the CPU {} times for more than {} us ({:.1} ms, the longest {:.0} us)",
            self.gaps,
            GAP_NS / 1000,
            self.total_ms,
            self.longest_us
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_gaps_are_ignored_and_covers_finds_the_gap_around_a_moment() {
        let mut off = OffCpu::new();
        off.held_off(1_000, 1_000 + GAP_NS); // not longer than the threshold
        off.held_off(100_000, 200_000);
        off.held_off(500_000, 530_000);
        let s = off.summary();
        assert_eq!(s.gaps, 2);
        assert_eq!(s.longest_us, 100.0);
        assert!((s.total_ms - 0.13).abs() < 1e-12);
        assert!(!s.covers(10_000));
        assert!(
            !s.covers(100_000),
            "a gap starting at the moment did not hold it off"
        );
        assert!(s.covers(150_000));
        assert!(s.covers(200_000));
        assert!(!s.covers(300_000));
        assert!(s.covers(520_000));
        assert!(!s.covers(600_000));
        // Back at 530 us: held off within 525..=540 us, not within 531..=540.
        assert!(s.held_off_within(525_000, 540_000));
        assert!(!s.held_off_within(531_000, 540_000));
        assert!(
            !s.held_off_within(40_000, 100_000),
            "the gap began at 100 us"
        );
    }

    #[test]
    fn work_that_ran_less_than_its_wall_time_is_a_gap_of_the_missing_time() {
        let mut off = OffCpu::new();
        off.worked(0, 15_000, 1_000); // 14 us missing: below the threshold
        off.worked(100_000, 130_000, 29_000); // ran nearly all of it
        off.worked(200_000, 2_400_000, 3_000); // 2.197 ms missing
        let s = off.summary();
        assert_eq!(s.gaps, 1);
        assert_eq!(
            s.itemised,
            vec![Gap {
                from_ns: 200_000,
                to_ns: 2_400_000
            }]
        );
        assert!((s.longest_us - 2197.0).abs() < 1e-9);
        assert!(s.covers(1_000_000));
        assert!(!s.covers(120_000));
        assert!(off.latest_covers(2_400_000) && !off.latest_covers(2_400_001));
        assert!(!off.latest_covers(200_000), "a gap starting at the moment");
    }

    #[test]
    fn gaps_past_the_capacity_are_counted() {
        let mut off = OffCpu::new();
        for k in 0..MAX_GAPS_ITEMISED as u64 + 5 {
            off.held_off(k * 100_000, k * 100_000 + 50_000);
        }
        let s = off.summary();
        assert_eq!(s.itemised.len(), MAX_GAPS_ITEMISED);
        assert_eq!(s.not_itemised, 5);
        assert_eq!(s.gaps, MAX_GAPS_ITEMISED as u64 + 5);
    }
}
