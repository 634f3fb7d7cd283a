//! How a loop process waits: for its own tick (the plant) and for the
//! peer's next sample (both).
//!
//! - `Spin` busy-polls; `Event` sleeps on the iceoryx2 event;
//! - `Hybrid` (the default) sleeps with an absolute `clock_nanosleep` until
//!   shortly before the moment it expects (the plant's tick, the next state
//!   for the controller), then spins to it; a sample that does not come is
//!   awaited on the event. "Shortly" is the `Margin`: a running high
//!   percentile of how late this process's own sleeps woke up.
//!
//! Under SCHED_FIFO/SCHED_RR with Linux RT throttling enabled, a spin that
//! never sleeps would be stopped by the kernel for the rest of every
//! throttling period (50 ms of every second by default). The `SpinGuard`
//! makes every spinning wait sleep often enough to stay below that limit.
//!
//! Nothing here allocates after construction.

use crate::cpu::{CpuMeter, CpuUse};
use crate::latency::{Latency, LatencySummary};
use crate::offcpu::{Gap, OffCpu, OffCpuSummary};
use crate::rt::{monotonic_ns, pinned_to_one_core, sleep_until_ns, stop_requested};
use crate::throttling::{self, RtThrottling};
use crate::transport::Endpoint;
use std::fmt::Debug;

/// How a process waits for the peer's next sample (and the plant for its tick).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wait {
    /// Busy-poll the subscriber (for pinned cores).
    Spin,
    /// Sleep on the iceoryx2 event until the peer notifies.
    Event,
    /// Sleep until shortly before the expected moment, spin to it, fall back to the event.
    Hybrid,
}

impl Wait {
    pub const ALL: [Wait; 3] = [Wait::Hybrid, Wait::Spin, Wait::Event];

    pub fn key(self) -> &'static str {
        match self {
            Wait::Spin => "spin",
            Wait::Event => "event",
            Wait::Hybrid => "hybrid",
        }
    }

    /// True when the link needs a listener (an event to fall back on).
    pub fn uses_events(self) -> bool {
        matches!(self, Wait::Event | Wait::Hybrid)
    }
}

impl std::str::FromStr for Wait {
    type Err = String;
    fn from_str(s: &str) -> Result<Wait, String> {
        Wait::ALL
            .into_iter()
            .find(|w| w.key() == s)
            .ok_or_else(|| format!("`{s}` is not a way of waiting (hybrid, spin, event)"))
    }
}

impl std::fmt::Display for Wait {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}

/// Sleep overshoots kept for the running percentile.
const WINDOW: usize = 4096;
/// 1 us buckets; longer overshoots count in the last one.
const BUCKETS: usize = 1024;
const BUCKET_NS: u64 = 1000;
/// The margin covers this quantile of the recent overshoots...
const QUANTILE: f64 = 0.99;
/// ...times this factor, plus `MARGIN_PAD_NS`.
const MARGIN_FACTOR: f64 = 1.25;
const MARGIN_PAD_NS: u64 = 3_000;
/// Never less than this.
pub const MIN_MARGIN_NS: u64 = 5_000;
/// Never more than this fraction of the period under SCHED_FIFO/RR...
pub const MAX_MARGIN_FRACTION: f64 = 0.25;
/// ...and this one under normal scheduling, where wake-ups late by more are
/// scheduling delays no margin covers, and the spinning would only cost
/// the process its fair share of a busy core.
pub const MAX_MARGIN_FRACTION_NORMAL: f64 = 0.1;
/// ...nor than this.
pub const MAX_MARGIN_NS: u64 = 500_000;
/// Until enough overshoots are known.
const INITIAL_MARGIN_NS: u64 = 100_000;
/// Overshoots before the first update, and between updates.
const FIRST_UPDATE: usize = 64;
const UPDATE_EVERY: usize = 32;

/// How early a hybrid wait wakes up: a running high percentile of the
/// process's own sleep overshoots, clamped to [`MIN_MARGIN_NS`, `max_ns`].
pub struct Margin {
    ring: Box<[u32]>,
    buckets: Box<[u32]>,
    filled: usize,
    next: usize,
    since_update: usize,
    margin_ns: u64,
    max_ns: u64,
    widest_ns: u64,
}

impl Margin {
    /// `max_ns`: the largest margin allowed (a fraction of the period).
    pub fn new(max_ns: u64) -> Self {
        let max_ns = max_ns.max(MIN_MARGIN_NS);
        let margin_ns = INITIAL_MARGIN_NS.clamp(MIN_MARGIN_NS, max_ns);
        Margin {
            ring: vec![0; WINDOW].into_boxed_slice(),
            buckets: vec![0; BUCKETS].into_boxed_slice(),
            filled: 0,
            next: 0,
            since_update: 0,
            margin_ns,
            max_ns,
            widest_ns: margin_ns,
        }
    }

    pub fn get(&self) -> u64 {
        self.margin_ns
    }

    /// The widest margin used so far.
    pub fn widest(&self) -> u64 {
        self.widest_ns
    }

    fn bucket(ns: u32) -> usize {
        ((ns as u64 / BUCKET_NS) as usize).min(BUCKETS - 1)
    }

    /// One more overshoot (how late a sleep woke up).
    pub fn observe(&mut self, overshoot_ns: u64) {
        let v = overshoot_ns.min(u32::MAX as u64) as u32;
        if self.filled == WINDOW {
            let old = self.ring[self.next];
            self.buckets[Self::bucket(old)] -= 1;
        } else {
            self.filled += 1;
        }
        self.ring[self.next] = v;
        self.buckets[Self::bucket(v)] += 1;
        self.next = (self.next + 1) % WINDOW;
        self.since_update += 1;
        if self.filled >= FIRST_UPDATE && self.since_update >= UPDATE_EVERY {
            self.since_update = 0;
            self.update();
        }
    }

    /// The `QUANTILE` of the window (upper edge of its bucket), scaled and clamped.
    fn update(&mut self) {
        let allowed_above = ((1.0 - QUANTILE) * self.filled as f64) as u32;
        let mut above = 0u32;
        let mut edge_ns = BUCKET_NS;
        for (i, count) in self.buckets.iter().enumerate().rev() {
            above += count;
            if above > allowed_above {
                edge_ns = (i as u64 + 1) * BUCKET_NS;
                break;
            }
        }
        let m = (edge_ns as f64 * MARGIN_FACTOR) as u64 + MARGIN_PAD_NS;
        self.margin_ns = m.clamp(MIN_MARGIN_NS, self.max_ns);
        self.widest_ns = self.widest_ns.max(self.margin_ns);
    }
}

/// Keeps a spinning process under SCHED_FIFO below the RT throttling limit:
/// each stretch of running owes `busy * (1 - f) / f` of rest (f the allowed
/// busy fraction), each sleep pays its length off that debt, and once a
/// slice's worth is owed (`slice_ns` of running without sleeping) the
/// process rests for what it owes.
pub struct SpinGuard {
    active: bool,
    busy_fraction: f64,
    slice_ns: u64,
    /// When the process last woke (the current stretch of running began).
    running_since: u64,
    /// Rest owed for the stretches before it (ns).
    debt_ns: u64,
    sleeps: u64,
    slept_ns: u64,
}

impl SpinGuard {
    /// Active when `throttling` limits this process (real-time scheduled and a limit set).
    pub fn new(throttling: &RtThrottling, rt_scheduled: bool, slice_ns: u64) -> Self {
        SpinGuard {
            active: rt_scheduled && (throttling.limits() || throttling.unknown()),
            busy_fraction: throttling.safe_busy_fraction(),
            slice_ns: slice_ns.max(10_000),
            running_since: monotonic_ns(),
            debt_ns: 0,
            sleeps: 0,
            slept_ns: 0,
        }
    }

    pub fn active(&self) -> bool {
        self.active
    }

    fn owed_rest(&self, busy_ns: u64) -> u64 {
        (busy_ns as f64 * (1.0 - self.busy_fraction) / self.busy_fraction) as u64
    }

    /// What the process owes at `now`.
    fn owed_at(&self, now: u64) -> u64 {
        self.debt_ns + self.owed_rest(now.saturating_sub(self.running_since))
    }

    /// The process slept from `from` to `to`: the sleep pays off what it
    /// owed (a short sleep only part of it; the rest stays owed, and only
    /// the running between sleeps adds to it).
    #[inline]
    pub fn rested(&mut self, from: u64, to: u64) {
        self.debt_ns = self.owed_at(from).saturating_sub(to.saturating_sub(from));
        self.running_since = to;
    }

    /// Called while spinning: sleeps when the slice is used up; returns the
    /// rest's planned end and the wake-up when it did.
    #[inline]
    pub fn check(&mut self, now: u64) -> Option<(u64, u64)> {
        self.rest_if_busy_for(now, self.slice_ns)
    }

    /// Called where a pause costs nothing (a cycle was just served and the
    /// next sample is most of a period away): rests already after a quarter
    /// slice, so that the mid-wait `check` rarely has to.
    #[inline]
    pub fn between_cycles(&mut self, now: u64) -> Option<(u64, u64)> {
        self.rest_if_busy_for(now, self.slice_ns / 4)
    }

    #[inline]
    fn rest_if_busy_for(&mut self, now: u64, threshold_ns: u64) -> Option<(u64, u64)> {
        if !self.active {
            return None;
        }
        let owed = self.owed_at(now);
        if owed < self.owed_rest(threshold_ns) {
            return None;
        }
        let rest = owed.max(1_000);
        sleep_until_ns(now + rest);
        let woke = monotonic_ns();
        self.sleeps += 1;
        self.slept_ns += woke - now;
        self.debt_ns = 0;
        self.running_since = woke;
        Some((now + rest, woke))
    }
}

/// When the controller expects the next state: the plant ticks at
/// `phase + seq * h` and publishes right after its tick, so the earliest
/// `sent_ns - seq * h` over a run of periodic states estimates the phase.
/// The estimate is trusted after two periodic arrivals in a row (a state
/// may skip ahead, as long as its publication keeps to the period) and kept
/// through a plant catching up after a stall (late states back to back
/// keep its schedule); a state published more than half a period before
/// its slot (lockstep, a new schedule) or out of order resets it.
#[derive(Clone, Copy, Debug)]
pub struct Arrivals {
    period_ns: u64,
    phase: Option<u64>,
    last: Option<(u64, u64)>,
    streak: u32,
}

/// Periodic arrivals in a row before the phase is trusted.
const TRUSTED_STREAK: u32 = 2;

impl Arrivals {
    pub fn new(period_ns: u64) -> Self {
        Arrivals {
            period_ns,
            phase: None,
            last: None,
            streak: 0,
        }
    }

    /// A state `seq` published at `sent_ns` arrived.
    pub fn observe(&mut self, seq: u64, sent_ns: u64) {
        let candidate = seq
            .checked_mul(self.period_ns)
            .and_then(|offset| sent_ns.checked_sub(offset));
        let in_order = self.last.is_none_or(|(last_seq, _)| seq > last_seq);
        // (seq and sent_ns come from the peer: saturating, never overflowing.)
        let early = matches!((self.phase, candidate), (Some(p), Some(c)) if c.saturating_add(self.period_ns / 2) < p)
            || (self.phase.is_some() && candidate.is_none());
        if !in_order || early {
            self.streak = 0;
            self.phase = None;
        }
        // A state may skip ahead (the newest wins while the controller is
        // off in an event wait or a stall): it is periodic if it came at
        // least half a period per sequence number after the last one. Only
        // states one after the other would let a controller that keeps
        // missing states at the start of a fast run never learn the schedule.
        let periodic = self.last.is_some_and(|(last_seq, last_sent)| {
            seq > last_seq
                && sent_ns.saturating_sub(last_sent)
                    >= (seq - last_seq).saturating_mul(self.period_ns / 2)
        });
        if periodic {
            self.streak = self.streak.saturating_add(1);
        } else if self.streak < TRUSTED_STREAK {
            self.streak = 0;
        }
        self.phase = match (self.phase, candidate) {
            (Some(p), Some(c)) => Some(p.min(c)),
            (None, c) => c,
            (p, None) => p,
        };
        self.last = Some((seq, sent_ns));
    }

    /// When the next state should be published, once the states come periodically.
    pub fn expected_next(&self) -> Option<u64> {
        let (seq, _) = self.last?;
        if self.streak < TRUSTED_STREAK {
            return None;
        }
        Some(
            self.phase?
                .saturating_add(seq.saturating_add(1).saturating_mul(self.period_ns)),
        )
    }
}

/// How a process waited over a run (part of both reports).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WaitSummary {
    pub wait: String,
    /// CPU time over wall time since the loop started (100 = one core busy).
    pub cpu_percent: f64,
    pub cpu_seconds: f64,
    pub wall_seconds: f64,
    pub voluntary_switches: u64,
    pub involuntary_switches: u64,
    /// Running under SCHED_FIFO or SCHED_RR.
    pub rt_scheduled: bool,
    /// What the RT throttling setting means for these waits.
    pub throttling: String,
    /// Sleeps made by the spin guard to stay below the RT throttling limit, and their total.
    pub guard_sleeps: u64,
    pub guard_sleep_ms: f64,
    /// Hybrid: the margin at the end and the widest used (us).
    pub margin_us: f64,
    pub widest_margin_us: f64,
    /// Hybrid: waits that ran past the expected moment and fell back to the event.
    pub event_fallbacks: u64,
    /// How late the process's own timed sleeps woke up.
    pub sleep_overshoot: LatencySummary,
    /// When the process was held off its CPU (late wake-ups, gaps between polls).
    #[serde(default)]
    pub off_cpu: OffCpuSummary,
    /// The first `MAX_EVENT_WAITS_ITEMISED` event waits that returned an
    /// expected sample (from the wait's start to the return; realtime), and how many more:
    /// a peer's publication inside one notified this process, so a
    /// deadline it slept through was the machine not running it.
    #[serde(default)]
    pub event_waits: Vec<Gap>,
    #[serde(default)]
    pub event_waits_not_itemised: u64,
}

/// One process's waiting strategy with its margin, guard and records.
pub struct Waiter {
    wait: Wait,
    period_ns: Option<u64>,
    margin: Margin,
    guard: SpinGuard,
    rt_scheduled: bool,
    throttling: RtThrottling,
    overshoot: Latency,
    event_fallbacks: u64,
    off_cpu: OffCpu,
    /// The last `receive` returned from an event wait begun then.
    event_wait_from: Option<u64>,
    event_waits: Vec<Gap>,
    event_waits_not_itemised: u64,
    /// How long a hybrid wait spins past the expected moment.
    late_spin_ns: u64,
    cpu: CpuMeter,
}

// No sched_yield in the spin phases: under EEVDF every yield pushes the
// task's virtual deadline a slice further, and a process yielding every few
// microseconds beside CPU-bound work starved (0.5 % CPU, 97 % of its
// deadlines missed, while event waits kept up). A plant and a controller
// sharing one core instead hold each other off for at most a margin
// (h/10 under normal scheduling) and a spin before the event fallback.

/// Without an expected moment, a hybrid wait spins this long (or the
/// margin, if longer) before it blocks on the event.
pub const SPIN_BEFORE_EVENT_NS: u64 = 50_000;
/// Event waits itemised in the report; later ones are only counted.
pub const MAX_EVENT_WAITS_ITEMISED: usize = 10_000;
/// With an expected moment, a pinned SCHED_FIFO/RR hybrid wait spins past
/// it for this long (at least a period) before it blocks on the event: an
/// event wait on an idle vCPU wakes up late (the vCPU halts; hundreds of
/// microseconds after a burst of states on this VM), and a peer held off
/// its CPU for milliseconds answers or publishes as soon as it runs again.
/// 20 ms bridges the stalls seen here (the longest 7 to 15 ms in a
/// minute; an event wake-up across vCPUs took 106 us on average and up to
/// 4.5 ms, and once 18 ms after a stall) and costs only the periods the
/// peer is late. Other hybrid waits spin past it for half of
/// `SPIN_BEFORE_EVENT_NS` or the margin.
pub const LATE_SPIN_NS: u64 = 20_000_000;
/// The busy stretch after which the guard of a hybrid (or event) wait
/// rests: 100 ms, then about 11 ms of rest at the 90 % a guard allows (the
/// kernel's budget is 950 ms of every second). A hybrid wait sleeps every
/// period and spins at most `LATE_SPIN_NS` past an expected sample, so in
/// a realtime run it never owes that much; a 10 ms slice made it rest
/// right after a stall of the vCPU (counted as running), when the peer
/// came back.
pub const HYBRID_GUARD_SLICE_NS: u64 = 100_000_000;

impl Waiter {
    /// `period_ns`: the control period, when known (None: the guard slices
    /// at 1 ms and hybrid waits never sleep ahead).
    pub fn new(wait: Wait, period_ns: Option<u64>) -> Self {
        let throttling = RtThrottling::read();
        let rt_scheduled = throttling::rt_scheduled();
        let fraction = if rt_scheduled {
            MAX_MARGIN_FRACTION
        } else {
            MAX_MARGIN_FRACTION_NORMAL
        };
        let max_margin = period_ns.map_or(MAX_MARGIN_NS, |p| {
            ((p as f64 * fraction) as u64).min(MAX_MARGIN_NS)
        });
        // A pure spin rests every half period (or 1 ms); a hybrid wait
        // sleeps every period and spins at most its margin and the late
        // spin at a stretch, so its guard only acts on a spin that went on
        // for `HYBRID_GUARD_SLICE_NS`: resting after half a period (as it
        // once did) cost the deadline of a state arriving late.
        let slice = match wait {
            Wait::Spin => period_ns.map_or(1_000_000, |p| (p / 2).min(1_000_000)),
            Wait::Hybrid | Wait::Event => HYBRID_GUARD_SLICE_NS,
        };
        Waiter {
            wait,
            period_ns,
            margin: Margin::new(max_margin),
            guard: SpinGuard::new(&throttling, rt_scheduled, slice),
            rt_scheduled,
            throttling,
            overshoot: Latency::new("sleep overshoot"),
            event_fallbacks: 0,
            off_cpu: OffCpu::new(),
            event_wait_from: None,
            event_waits: Vec::with_capacity(MAX_EVENT_WAITS_ITEMISED),
            event_waits_not_itemised: 0,
            late_spin_ns: match period_ns {
                // Only on a core of its own under SCHED_FIFO/RR: a longer
                // spin beside the peer, or under normal scheduling beside
                // other work, would hold off what it waits for.
                Some(h) if rt_scheduled && pinned_to_one_core() => h.max(LATE_SPIN_NS),
                _ => SPIN_BEFORE_EVENT_NS / 2,
            },
            cpu: CpuMeter::start(),
        }
    }

    /// The waiter of `link`'s end: its wait, and for samples delivered by
    /// threads of this process (zenoh's receive runtime,
    /// `Endpoint::delivered_by_own_threads`) the short late spin whatever
    /// the scheduling. A pinned SCHED_FIFO loop thread spinning
    /// `LATE_SPIN_NS` would hold those threads off the CPU they need to
    /// deliver what it waits for: with both loops pinned on a 2-core
    /// machine, 4 994 of 5 000 periods missed over zenoh.
    pub fn for_endpoint<L: Endpoint>(link: &L, period_ns: Option<u64>) -> Self {
        let mut waiter = Waiter::new(link.wait(), period_ns);
        if link.delivered_by_own_threads() {
            waiter.late_spin_ns = waiter.late_spin_ns.min(SPIN_BEFORE_EVENT_NS / 2);
        }
        waiter
    }

    pub fn wait(&self) -> Wait {
        self.wait
    }

    pub fn period_ns(&self) -> Option<u64> {
        self.period_ns
    }

    /// Starts the CPU-use measurement again (at the start of a run).
    pub fn restart_cpu_meter(&mut self) {
        self.cpu = CpuMeter::start();
    }

    /// What the throttling setting means for this process's waits (printed at start).
    pub fn throttling_note(&self) -> String {
        self.throttling.explain(self.wait, self.rt_scheduled)
    }

    /// Sleeps until `deadline_ns` with an absolute clock_nanosleep, records
    /// the overshoot; waking after `needed_ns` (the moment the process has
    /// work: its tick, the expected state) is a gap off the CPU.
    #[inline]
    fn sleep_to(&mut self, deadline_ns: u64, needed_ns: u64) -> u64 {
        let before = monotonic_ns();
        if before >= deadline_ns {
            return before;
        }
        sleep_until_ns(deadline_ns);
        let woke = monotonic_ns();
        let overshoot = woke.saturating_sub(deadline_ns);
        self.overshoot.record(overshoot);
        self.margin.observe(overshoot);
        self.off_cpu.held_off(needed_ns, woke);
        self.guard.rested(before, woke);
        woke
    }

    #[inline]
    fn spin_to(&mut self, deadline_ns: u64) -> u64 {
        let mut last = monotonic_ns();
        loop {
            let now = monotonic_ns();
            self.off_cpu.held_off(last, now);
            if now >= deadline_ns {
                return now;
            }
            last = now;
            std::hint::spin_loop();
        }
    }

    /// The plant's tick: returns when `tick_ns` is reached, with the time it
    /// woke (hybrid: sleep to tick - margin, then spin; else a plain sleep).
    #[inline]
    pub fn tick(&mut self, tick_ns: u64) -> u64 {
        match self.wait {
            Wait::Hybrid => {
                let woke = self.sleep_to(tick_ns.saturating_sub(self.margin.get()), tick_ns);
                if woke >= tick_ns {
                    woke
                } else {
                    self.spin_to(tick_ns)
                }
            }
            Wait::Spin | Wait::Event => self.sleep_to(tick_ns, tick_ns),
        }
    }

    /// The peer's next sample, or None at `deadline_ns` (or on a stop
    /// request). `expected_ns`: when it should come, if known (hybrid
    /// sleeps until shortly before).
    #[inline]
    pub fn receive<L: Endpoint>(
        &mut self,
        link: &L,
        deadline_ns: u64,
        expected_ns: Option<u64>,
    ) -> Option<L::Rx> {
        self.event_wait_from = None;
        match self.wait {
            Wait::Event => {
                let from = monotonic_ns();
                let sample = link.receive_until(deadline_ns);
                if sample.is_some() {
                    self.returned_from_event_wait(from, expected_ns.is_some());
                }
                sample
            }
            Wait::Spin => {
                if let Some(sample) = link.try_receive() {
                    return Some(sample);
                }
                // Pure spinning under SCHED_FIFO: the guard's rest, if one
                // is due, now rather than while the sample may be arriving.
                // With the period known the controller is here right after
                // a cycle, the next state most of a period away (not so the
                // plant waiting for the answer to the state it just sent).
                let now = monotonic_ns();
                if self.period_ns.is_some() && expected_ns.is_some_and(|e| e > now) {
                    if let Some((planned, woke)) = self.guard.between_cycles(now) {
                        self.off_cpu.held_off(planned, woke);
                    }
                }
                self.spin_receive(link, deadline_ns)
            }
            Wait::Hybrid => {
                if let Some(sample) = link.try_receive() {
                    return Some(sample);
                }
                let margin = self.margin.get();
                let mut running_since = monotonic_ns();
                let spin_end = match expected_ns {
                    Some(expected) if expected > margin => {
                        let wake = (expected - margin).min(deadline_ns);
                        if wake > running_since {
                            running_since = self.sleep_to(wake, expected);
                        }
                        // Spin past the expected moment too: the peer's
                        // own wake-up may be late (`late_spin_ns`).
                        expected.max(monotonic_ns()) + margin.max(self.late_spin_ns)
                    }
                    // No schedule yet (the start of a run, lockstep). Not
                    // the late spin: spinning 20 ms here made the first 20
                    // periods of a SCHED_FIFO run miss, in CI, right after
                    // the soak test (not found why).
                    _ => monotonic_ns() + margin.max(SPIN_BEFORE_EVENT_NS),
                };
                if let Some(sample) =
                    self.spin_receive_from(link, spin_end.min(deadline_ns), running_since)
                {
                    return Some(sample);
                }
                if monotonic_ns() >= deadline_ns || stop_requested() {
                    return None;
                }
                self.event_fallbacks += 1;
                let from = monotonic_ns();
                let sample = link.receive_until(deadline_ns);
                self.guard.rested(from, monotonic_ns());
                if sample.is_some() {
                    self.returned_from_event_wait(from, expected_ns.is_some());
                }
                sample
            }
        }
    }

    /// Busy-polls until a sample arrives or `deadline_ns`, the guard sleeping when due.
    #[inline]
    fn spin_receive<L: Endpoint>(&mut self, link: &L, deadline_ns: u64) -> Option<L::Rx> {
        self.spin_receive_from(link, deadline_ns, monotonic_ns())
    }

    /// `spin_receive`, the process known to be running at `since` (a
    /// sleep's wake-up): a gap before the first poll, or inside the poll
    /// that finds the sample, counts too.
    #[inline]
    fn spin_receive_from<L: Endpoint>(
        &mut self,
        link: &L,
        deadline_ns: u64,
        since: u64,
    ) -> Option<L::Rx> {
        let mut last = since;
        loop {
            if let Some(sample) = link.try_receive() {
                self.off_cpu.held_off(last, monotonic_ns());
                return Some(sample);
            }
            let now = monotonic_ns();
            self.off_cpu.held_off(last, now);
            if now >= deadline_ns || stop_requested() {
                return None;
            }
            // The guard's rest is voluntary, only oversleeping it is a gap;
            // the next poll gap starts after it.
            last = match self.guard.check(now) {
                Some((planned, woke)) => {
                    self.off_cpu.held_off(planned, woke);
                    woke
                }
                None => now,
            };
            std::hint::spin_loop();
        }
    }

    /// Whether this process's latest gap off the CPU spans `t_ns` (a
    /// deadline just past: the process could not look in time).
    pub fn held_off_at(&self, t_ns: u64) -> bool {
        self.off_cpu.latest_covers(t_ns)
    }

    /// An event wait begun at `from_ns` returned a sample: kept when the
    /// sample had an expected moment (a realtime loop's; lockstep has no
    /// deadline to sleep through, and its report stays small).
    #[inline]
    fn returned_from_event_wait(&mut self, from_ns: u64, expected: bool) {
        self.event_wait_from = Some(from_ns);
        if !expected {
            return;
        }
        if self.event_waits.len() < self.event_waits.capacity() {
            self.event_waits.push(Gap {
                from_ns,
                to_ns: monotonic_ns(),
            });
        } else {
            self.event_waits_not_itemised += 1;
        }
    }

    /// Whether the last `receive` returned from an event wait.
    pub fn returned_from_event(&self) -> bool {
        self.event_wait_from.is_some()
    }

    /// The sample the last `receive` returned was published at
    /// `published_ns` (the controller's states carry it). When an event wait
    /// returned it, the process had work from its publication (or the
    /// wait's start) on: waking a quarter period later than that is a gap
    /// off the CPU, as a timed sleep waking late is.
    #[inline]
    pub fn received_sample_published_at(&mut self, published_ns: u64) {
        if let Some(from) = self.event_wait_from.take() {
            let slow = self.period_ns.map_or(0, |h| h / 4);
            self.off_cpu
                .held_off_longer_than(published_ns.max(from), monotonic_ns(), slow);
        }
    }

    /// Work (a step and its publish) from `from_ns` to `to_ns` during which
    /// the thread ran for `cpu_ns`: the rest, when longer than `GAP_NS`, was
    /// time held off the CPU (`OffCpu::worked`).
    #[inline]
    pub fn worked(&mut self, from_ns: u64, to_ns: u64, cpu_ns: u64) {
        self.off_cpu.worked(from_ns, to_ns, cpu_ns);
    }

    /// CPU use since the start of the run.
    pub fn cpu_use(&self) -> CpuUse {
        self.cpu.read()
    }

    pub fn summary(&self) -> WaitSummary {
        let cpu = self.cpu.read();
        WaitSummary {
            wait: self.wait.key().to_string(),
            cpu_percent: cpu.percent(),
            cpu_seconds: cpu.cpu_seconds,
            wall_seconds: cpu.wall_seconds,
            voluntary_switches: cpu.voluntary_switches,
            involuntary_switches: cpu.involuntary_switches,
            rt_scheduled: self.rt_scheduled,
            throttling: self.throttling_note(),
            guard_sleeps: self.guard.sleeps,
            guard_sleep_ms: self.guard.slept_ns as f64 / 1e6,
            margin_us: self.margin.get() as f64 / 1000.0,
            widest_margin_us: self.margin.widest() as f64 / 1000.0,
            event_fallbacks: self.event_fallbacks,
            sleep_overshoot: self.overshoot.summary(),
            off_cpu: self.off_cpu.summary(),
            event_waits: self.event_waits.clone(),
            event_waits_not_itemised: self.event_waits_not_itemised,
        }
    }
}

impl std::fmt::Display for WaitSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} waits: CPU {:.1} % ({:.2} s of {:.2} s), {} voluntary / {} involuntary context switches",
            self.wait,
            self.cpu_percent,
            self.cpu_seconds,
            self.wall_seconds,
            self.voluntary_switches,
            self.involuntary_switches
        )?;
        if self.wait == Wait::Hybrid.key() {
            write!(
                f,
                "; margin {:.1} us (widest {:.1}), {} event fallbacks",
                self.margin_us, self.widest_margin_us, self.event_fallbacks
            )?;
        }
        if self.guard_sleeps > 0 {
            write!(
                f,
                "; {} throttling-guard sleeps ({:.1} ms)",
                self.guard_sleeps, self.guard_sleep_ms
            )?;
        }
        if self.off_cpu.gaps > 0 {
            write!(f, "; {}", self.off_cpu)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wait_names_parse_back() {
        for w in Wait::ALL {
            assert_eq!(w.key().parse::<Wait>(), Ok(w));
        }
        assert!("busy".parse::<Wait>().unwrap_err().contains("hybrid"));
    }

    #[test]
    fn margin_follows_the_high_percentile_and_is_clamped() {
        let mut m = Margin::new(200_000);
        assert_eq!(m.get(), INITIAL_MARGIN_NS);
        // A window of 4096 overshoots, interleaved: 32 at 80 us (0.8 %, fewer
        // than the 40 the 99th percentile leaves above it: the maximum), 224
        // at 20 us (5.5 %: the 99th percentile falls among them), the rest at
        // 5 us (the median). The margin covers the 99th percentile: the upper
        // edge of its 1 us bucket, 21 us, x 1.25 + 3 us = 29.25 us (following
        // the median it would be 10.5 us, the maximum 104.25 us).
        for i in 0..WINDOW {
            m.observe(match i % 128 {
                0 => 80_000,
                k if k % 20 == 1 => 20_000,
                _ => 5_000,
            });
        }
        let count = |ns: u32| m.ring.iter().filter(|&&v| v == ns).count();
        assert_eq!((count(80_000), count(20_000)), (32, 224));
        assert_eq!(m.get(), 29_250);
        // A slow machine: everything 1 ms late; the margin stops at its cap.
        for _ in 0..WINDOW {
            m.observe(1_000_000);
        }
        assert_eq!(m.get(), 200_000);
        // A quiet one: down to the floor.
        for _ in 0..WINDOW {
            m.observe(0);
        }
        assert_eq!(
            m.get(),
            MIN_MARGIN_NS.max(BUCKET_NS * 5 / 4 + MARGIN_PAD_NS)
        );
        assert_eq!(m.widest(), 200_000);
    }

    #[test]
    fn arrivals_predict_periodic_states_and_reset_on_lockstep() {
        let h = 1_000_000;
        let mut a = Arrivals::new(h);
        assert_eq!(a.expected_next(), None);
        // The plant publishes 5 us after each tick, 30 us late once.
        let start = 10_000_000_000;
        for seq in 0..10u64 {
            let late = if seq == 4 { 30_000 } else { 5_000 };
            a.observe(seq, start + seq * h + late);
        }
        assert_eq!(a.expected_next(), Some(start + 10 * h + 5_000));
        // Back-to-back states (lockstep): no prediction.
        a.observe(10, start + 10 * h + 5_000);
        a.observe(11, start + 10 * h + 8_000);
        assert_eq!(a.expected_next(), None);
        // A restarted plant (sequence from 0 again) is learnt afresh.
        let mut b = a;
        for seq in 0..4u64 {
            b.observe(seq, 2 * start + seq * h + 1_000);
        }
        assert_eq!(b.expected_next(), Some(2 * start + 4 * h + 1_000));
    }

    #[test]
    fn arrivals_keep_the_schedule_while_the_plant_catches_up() {
        let h = 1_000_000;
        let start = 10_000_000_000;
        let mut a = Arrivals::new(h);
        for seq in 0..5u64 {
            a.observe(seq, start + seq * h + 5_000);
        }
        // The plant stalled 3 ms and publishes 5, 6, 7 back to back.
        a.observe(5, start + 8 * h + 10_000);
        a.observe(6, start + 8 * h + 20_000);
        assert_eq!(a.expected_next(), Some(start + 7 * h + 5_000));
        a.observe(7, start + 8 * h + 30_000);
        a.observe(8, start + 8 * h + 40_000);
        assert_eq!(a.expected_next(), Some(start + 9 * h + 5_000));
        // Back-to-back states before the schedule is trusted: no prediction.
        let mut b = Arrivals::new(h);
        b.observe(0, start);
        b.observe(1, start + 10_000);
        b.observe(2, start + 20_000);
        assert_eq!(b.expected_next(), None);
    }

    #[test]
    fn arrivals_learn_the_schedule_from_states_that_skip_ahead() {
        // 5 kHz: the controller sees only every second or third state at the
        // start of a run (the newest wins while it is in an event wait).
        let h = 200_000;
        let start = 10_000_000_000;
        let mut a = Arrivals::new(h);
        for seq in [0u64, 2, 5] {
            a.observe(seq, start + seq * h + 3_000);
        }
        assert_eq!(a.expected_next(), Some(start + 6 * h + 3_000));
        // States that skip ahead but come back to back are no schedule.
        let mut b = Arrivals::new(h);
        b.observe(0, start);
        b.observe(3, start + 10_000);
        b.observe(7, start + 20_000);
        assert_eq!(b.expected_next(), None);
    }

    #[test]
    fn a_hybrid_guard_slices_long_and_a_spin_guard_at_half_a_period() {
        let h = 1_000_000;
        let hybrid = Waiter::new(Wait::Hybrid, Some(h));
        assert_eq!(hybrid.guard.slice_ns, HYBRID_GUARD_SLICE_NS);
        let spin = Waiter::new(Wait::Spin, Some(h));
        assert_eq!(spin.guard.slice_ns, h / 2);
        assert_eq!(Waiter::new(Wait::Spin, None).guard.slice_ns, 1_000_000);
    }

    #[test]
    fn guard_forces_rest_only_when_active() {
        let limited = RtThrottling {
            runtime_us: Some(950_000),
            period_us: Some(1_000_000),
        };
        let mut idle = SpinGuard::new(&limited, false, 10_000);
        idle.check(monotonic_ns() + 1_000_000_000);
        assert_eq!(idle.sleeps, 0);
        let mut guard = SpinGuard::new(&limited, true, 10_000);
        let start = monotonic_ns();
        guard.check(start + 1_000);
        assert_eq!(guard.sleeps, 0, "within the slice");
        let busy_from = guard.running_since;
        guard.check(busy_from + 100_000);
        assert_eq!(guard.sleeps, 1);
        // 100 us busy at a 90 % busy fraction owes 11 us of rest.
        assert!(guard.slept_ns >= 11_000, "{}", guard.slept_ns);
        assert_eq!(guard.debt_ns, 0);
        // A sleep long enough for the running before it pays it all.
        let t = guard.running_since + 50_000;
        guard.rested(t, t + 10_000);
        assert_eq!((guard.running_since, guard.debt_ns), (t + 10_000, 0));
        // One too short leaves the rest owed: 500 us of running owe 55 us.
        let t2 = guard.running_since + 500_000;
        guard.rested(t2, t2 + 1_000);
        assert_eq!(guard.debt_ns, 55_555 - 1_000);
        // The time asleep is not running: a later long sleep pays it all,
        // however long ago the debt began (it once counted as running, and
        // a hybrid wait sleeping every period ended up resting 7.7 ms).
        let t3 = t2 + 1_000 + 100_000;
        guard.rested(t3, t3 + 700_000);
        assert_eq!(guard.debt_ns, 0);
    }

    /// A hybrid wait catching up after a stall sleeps little for a few
    /// periods, then its usual 700 us a period: what it owed is paid, and
    /// its guard never rests. (The time asleep once counted as running:
    /// the debt then outgrew any period's sleep, and the guard rested up
    /// to 7.7 ms in the middle of a run.)
    #[test]
    fn a_hybrid_guard_catching_up_pays_its_debt_by_sleeping() {
        let limited = RtThrottling {
            runtime_us: Some(950_000),
            period_us: Some(1_000_000),
        };
        let mut guard = SpinGuard::new(&limited, true, HYBRID_GUARD_SLICE_NS);
        let mut t = guard.running_since;
        for _ in 0..12 {
            // 950 us running, 50 us asleep.
            t += 950_000;
            assert!(guard.check(t).is_none());
            guard.rested(t, t + 50_000);
            t += 50_000;
        }
        assert!(guard.debt_ns > 0);
        for _ in 0..100 {
            t += 300_000;
            assert!(guard.check(t).is_none());
            guard.rested(t, t + 700_000);
            t += 700_000;
        }
        assert_eq!((guard.sleeps, guard.debt_ns), (0, 0));
    }
}
