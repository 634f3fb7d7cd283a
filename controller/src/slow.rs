//! Realtime cycles the controller answered more than a tenth of a period
//! after their state was published (ten times a normal cycle at 1 kHz): when it began waiting, what it expected,
//! when the state reached it and how, and when its answer went out. The
//! plant's deadline record says which periods missed; these say where in
//! the controller the time went (beside its time off the CPU). Storage is
//! reserved at construction: recording never allocates.

/// Slow cycles itemised; later ones are only counted.
pub const MAX_SLOW_ITEMISED: usize = 10_000;

/// One slow cycle, CLOCK_MONOTONIC ns (the plant's clock on one machine).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SlowCycle {
    pub seq: u64,
    /// The plant published the state.
    pub published_ns: u64,
    /// The controller began waiting for it (after its previous answer).
    pub wait_from_ns: u64,
    /// When the controller expected it (cycles are kept only once it has a schedule).
    pub expected_ns: u64,
    /// The state reached the controller.
    pub received_ns: u64,
    /// Through an event wait (else a spin or the first poll).
    pub via_event: bool,
    /// The answer was published.
    pub answered_ns: u64,
}

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SlowCycles {
    pub itemised: Vec<SlowCycle>,
    pub not_itemised: u64,
}

impl SlowCycles {
    pub fn new() -> Self {
        SlowCycles {
            itemised: Vec::with_capacity(MAX_SLOW_ITEMISED),
            not_itemised: 0,
        }
    }

    /// Keeps `cycle` when it was answered more than `limit_ns` after its
    /// state's publication.
    #[inline]
    pub fn observe(&mut self, cycle: SlowCycle, limit_ns: u64) {
        if cycle.answered_ns.saturating_sub(cycle.published_ns) <= limit_ns {
            return;
        }
        if self.itemised.len() < self.itemised.capacity() {
            self.itemised.push(cycle);
        } else {
            self.not_itemised += 1;
        }
    }

    pub fn count(&self) -> u64 {
        self.itemised.len() as u64 + self.not_itemised
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cycle(seq: u64, answered_after_us: u64) -> SlowCycle {
        SlowCycle {
            seq,
            published_ns: 1_000_000,
            wait_from_ns: 900_000,
            expected_ns: 1_000_000,
            received_ns: 1_000_000 + answered_after_us * 1000 - 2_000,
            via_event: false,
            answered_ns: 1_000_000 + answered_after_us * 1000,
        }
    }

    #[test]
    fn only_cycles_answered_after_the_limit_are_kept_and_the_rest_counted() {
        let mut slow = SlowCycles::new();
        slow.observe(cycle(1, 10), 500_000);
        slow.observe(cycle(2, 500), 500_000);
        slow.observe(cycle(3, 501), 500_000);
        assert_eq!(slow.itemised, vec![cycle(3, 501)]);
        for k in 0..MAX_SLOW_ITEMISED as u64 + 2 {
            slow.observe(cycle(10 + k, 900), 500_000);
        }
        assert_eq!(slow.itemised.len(), MAX_SLOW_ITEMISED);
        assert_eq!(slow.not_itemised, 3);
        assert_eq!(slow.count(), MAX_SLOW_ITEMISED as u64 + 3);
    }
}
