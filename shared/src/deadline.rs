//! The plant's deadline record of a realtime run: misses, machine stalls
//! (misses in periods where the plant itself woke or published after the
//! deadline, or so shortly before it that not even the run's fastest round
//! trip would have made it, or was held off its CPU across it: the
//! controller could not have made it), the longest run of
//! consecutive misses, the worst tick lateness, the periods of the misses
//! (a bounded list) and, on request, a per-period timeline for `ctc plot`.
//! All storage is reserved at construction: recording never allocates.

use crate::wait::WaitSummary;
use std::io::Write;
use std::path::Path;

/// Misses itemised in the report; later ones are only counted.
pub const MAX_MISSES_ITEMISED: usize = 10_000;

/// One missed deadline.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MissRecord {
    /// The period (the state's sequence number) and its plant time (s).
    pub seq: u64,
    pub t: f64,
    /// How late the plant woke for that period's tick (us).
    pub tick_lateness_us: f64,
    /// The plant's own wake-up or publish was already past the deadline
    /// (or closer to it than the run's fastest round trip), or the plant was
    /// held off its CPU across it (`offcpu`).
    pub machine_stall: bool,
    /// The deadline, CLOCK_MONOTONIC ns (0 in reports from before it was kept).
    #[serde(default)]
    pub deadline_ns: u64,
    /// The kernel's word: how long the plant's thread waited on a run
    /// queue (runnable, not running) from before its tick wait to the end
    /// of its state's publish (us; schedstat). None where not read.
    #[serde(default)]
    pub plant_run_queue_us: Option<f64>,
    /// The period's tick, CLOCK_MONOTONIC ns (0 in reports from before it was kept).
    #[serde(default)]
    pub tick_ns: u64,
    /// When the plant had published the period's state (the publish's
    /// end), CLOCK_MONOTONIC ns (0 in reports from before it was kept).
    #[serde(default)]
    pub published_ns: u64,
}

impl MissRecord {
    /// The time the period had for a round trip: its tick to its deadline,
    /// less the run's fastest round trip (no answer takes less). None in
    /// reports from before the tick was kept.
    pub fn slack_ns(&self, fastest_round_trip_ns: u64) -> Option<u64> {
        (self.tick_ns != 0 && self.deadline_ns != 0).then(|| {
            self.deadline_ns
                .saturating_sub(self.tick_ns)
                .saturating_sub(fastest_round_trip_ns)
        })
    }

    /// The plant thread's run-queue wait before its state was out (ns).
    pub fn plant_run_queue_ns(&self) -> Option<u64> {
        self.plant_run_queue_us.map(|w| (w * 1000.0).round() as u64)
    }

    /// The plant's wait alone was the period's slack: the machine's on the
    /// plant's evidence.
    pub fn plant_evidence(&self, fastest_round_trip_ns: u64) -> bool {
        self.slack_ns(fastest_round_trip_ns)
            .zip(self.plant_run_queue_ns())
            .is_some_and(|(slack, w)| w >= slack)
    }

    /// The controller thread's run-queue wait in the stretches of its log
    /// overlapping the state's publication to the deadline (ns; a stretch
    /// counts whole). 0 for a state published after its deadline: no
    /// controller could have made that one. None where the log cannot tell.
    pub fn controller_run_queue_ns(&self, controller: &RunQueueLog) -> Option<u64> {
        if self.published_ns == 0 || self.deadline_ns == 0 {
            None
        } else if self.published_ns > self.deadline_ns {
            Some(0)
        } else {
            controller.waited_within(self.published_ns, self.deadline_ns)
        }
    }
}

/// The itemised misses the kernel's evidence puts on the machine: the
/// plant's and the controller's loop threads waited on a run queue
/// (runnable, not running: schedstat) for at least the period's slack
/// (`MissRecord::slack_ns`), so that no loop could have answered in time.
/// Every other miss is the loop's, whatever its clocks say.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Evidence {
    /// The plant's wait alone was the slack; the controller's alone; the two together.
    pub plant: u64,
    pub controller: u64,
    pub machine: u64,
    /// Misses not on the machine by what is known that the records cannot
    /// tell (not itemised, from older reports, past the controller's
    /// list): counted as the loop's.
    pub unknown: u64,
}

/// One period of the timeline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimelinePoint {
    pub seq: u64,
    pub t: f64,
    /// The plant's wake-up after its tick (us).
    pub tick_lateness_us: f64,
    /// State published to command received (us); NaN when the deadline was missed.
    pub round_trip_us: f64,
    pub missed: bool,
    pub machine_stall: bool,
    /// A miss in a period the controller was stalled (`peer_stalls`); None
    /// where not known: the plant writes its file without the column, `ctc
    /// run` adds it.
    pub controller_stall: Option<bool>,
}

/// What the report says about deadlines.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DeadlineSummary {
    /// Periods with a deadline (realtime) and the time they cover (s).
    pub periods: u64,
    pub seconds: f64,
    /// Periods without a timely command, machine stalls included.
    pub misses: u64,
    /// Of those, periods in which the plant's own wake-up or publish was already
    /// past the deadline (or closer to it than the run's fastest round trip),
    /// or the plant was held off its CPU across it.
    pub machine_stalls: u64,
    /// misses / periods, in percent; and misses per second of run.
    pub miss_percent: f64,
    pub misses_per_second: f64,
    /// misses without the kernel's evidence against the machine at the
    /// plant (`plant_run_queue_misses` left out), in percent. (Before
    /// issue 23: without the machine stalls of the loop's rules.) `ctc run`
    /// weighs the controller's evidence too (`kernel_evidence`).
    pub loop_miss_percent: f64,
    pub longest_miss_run: u64,
    /// The plant's worst wake-up after its tick (us).
    pub worst_tick_lateness_us: f64,
    /// The first `MAX_MISSES_ITEMISED` misses, and how many more there were.
    pub misses_itemised: Vec<MissRecord>,
    pub misses_not_itemised: u64,
    /// The run's fastest round trip, state published to command received
    /// (ns; 0 when none arrived or in reports from before it was kept).
    #[serde(default)]
    pub fastest_round_trip_ns: u64,
    /// Misses in periods the plant entered late through its own overrun:
    /// its previous period's work (from the end of that period's wait)
    /// ran past this tick, or the period before it did and the plant has
    /// not caught up since (`DeadlineRecord::plant_work`). Counted apart,
    /// not a new rule: the machine stalls still include some of them.
    #[serde(default)]
    pub plant_overrun_misses: u64,
    /// Of those, the ones also counted as machine stalls.
    #[serde(default)]
    pub plant_overrun_stalls: u64,
    /// Itemised misses in periods whose plant thread waited on a run queue
    /// (schedstat) for at least the period's slack before its state was out
    /// (`MissRecord::slack_ns`: the kernel's evidence that the machine held
    /// the plant up past any answer), whatever the stall rules above say;
    /// and whether the kernel gave that figure at all.
    #[serde(default)]
    pub plant_run_queue_misses: u64,
    #[serde(default)]
    pub run_queue_read: bool,
}

use crate::schedstat::RunQueueLog;
pub use crate::schedstat::EVIDENCE_NS;

pub struct DeadlineRecord {
    period_ns: u64,
    periods: u64,
    misses: u64,
    stalls: u64,
    run: u64,
    longest_run: u64,
    worst_tick_ns: u64,
    itemised: Vec<MissRecord>,
    not_itemised: u64,
    timeline: Vec<TimelinePoint>,
    record_timeline: bool,
    /// The fastest round trip so far (None before the first answer).
    fastest_round_trip_ns: Option<u64>,
    /// The period being entered is late through the plant's own overrun.
    overrun: bool,
    overrun_misses: u64,
    overrun_stalls: u64,
    /// The run-queue wait of the period being recorded (`run_queue`).
    run_queue_ns: Option<u64>,
    run_queue_read: bool,
}

impl DeadlineRecord {
    pub fn new(period_ns: u64) -> Self {
        DeadlineRecord {
            period_ns,
            periods: 0,
            misses: 0,
            stalls: 0,
            run: 0,
            longest_run: 0,
            worst_tick_ns: 0,
            itemised: Vec::with_capacity(MAX_MISSES_ITEMISED),
            not_itemised: 0,
            timeline: Vec::new(),
            record_timeline: false,
            fastest_round_trip_ns: None,
            overrun: false,
            overrun_misses: 0,
            overrun_stalls: 0,
            run_queue_ns: None,
            run_queue_read: false,
        }
    }

    /// The plant thread's run-queue wait over the period about to be
    /// recorded by `period` (None: not read).
    #[inline]
    pub fn run_queue(&mut self, waited_ns: Option<u64>) {
        self.run_queue_ns = waited_ns;
        self.run_queue_read |= waited_ns.is_some();
    }

    /// The plant's work between two periods: its previous wait ended at
    /// `from_ns`, and it reached the next period at `now_ns`, whose tick is
    /// `tick_ns`. That period is late through the plant's own overrun when
    /// the work ran past the tick, or when the previous wait already ended
    /// after it and the previous period was late the same way (the periods
    /// run back to back after an overrun until the plant catches up).
    #[inline]
    pub fn plant_work(&mut self, from_ns: u64, now_ns: u64, tick_ns: u64) {
        self.overrun = now_ns > tick_ns && (from_ns < tick_ns || self.overrun);
    }

    /// Keeps a timeline point per period, reserved here for `periods` periods
    /// (about 48 bytes each); later periods are not kept.
    pub fn keep_timeline(&mut self, periods: usize) {
        self.timeline = Vec::with_capacity(periods);
        self.record_timeline = true;
    }

    /// A tick the plant woke for `lateness_ns` late (every tick, the last one included).
    #[inline]
    pub fn tick(&mut self, lateness_ns: u64) {
        self.worst_tick_ns = self.worst_tick_ns.max(lateness_ns);
    }

    /// One period with a deadline: the plant ticked at `tick_ns`, woke at
    /// `woke_ns`, stamped its state at `sent_ns` and had published it by
    /// `published_ns`; the command was due at
    /// `deadline_ns` and arrived at `answered_ns` (None: missed). Returns
    /// whether the period was a machine stall: a miss in a period the plant
    /// woke or published too late for any round trip the run has made, or
    /// was held off its CPU across the deadline.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn period(
        &mut self,
        seq: u64,
        t: f64,
        tick_ns: u64,
        woke_ns: u64,
        sent_ns: u64,
        published_ns: u64,
        deadline_ns: u64,
        answered_ns: Option<u64>,
        held_off_at_deadline: bool,
    ) -> bool {
        self.periods += 1;
        let tick_lateness_us = woke_ns.saturating_sub(tick_ns) as f64 / 1000.0;
        let missed = answered_ns.is_none();
        if let Some(answered) = answered_ns {
            let round_trip = answered.saturating_sub(sent_ns);
            self.fastest_round_trip_ns = Some(
                self.fastest_round_trip_ns
                    .map_or(round_trip, |f| f.min(round_trip)),
            );
        }
        let too_late_to_answer = self
            .fastest_round_trip_ns
            .map_or(published_ns > deadline_ns, |f| {
                published_ns + f > deadline_ns
            });
        let stall = missed && (woke_ns > deadline_ns || too_late_to_answer || held_off_at_deadline);
        if missed {
            self.misses += 1;
            self.stalls += stall as u64;
            self.overrun_misses += self.overrun as u64;
            self.overrun_stalls += (self.overrun && stall) as u64;
            self.run += 1;
            self.longest_run = self.longest_run.max(self.run);
            let record = MissRecord {
                seq,
                t,
                tick_lateness_us,
                machine_stall: stall,
                deadline_ns,
                plant_run_queue_us: self.run_queue_ns.map(|w| w as f64 / 1000.0),
                tick_ns,
                published_ns,
            };
            if self.itemised.len() < self.itemised.capacity() {
                self.itemised.push(record);
            } else {
                self.not_itemised += 1;
            }
        } else {
            self.run = 0;
        }
        if self.record_timeline && self.timeline.len() < self.timeline.capacity() {
            self.timeline.push(TimelinePoint {
                seq,
                t,
                tick_lateness_us,
                round_trip_us: answered_ns
                    .map_or(f64::NAN, |a| a.saturating_sub(sent_ns) as f64 / 1000.0),
                missed,
                machine_stall: stall,
                controller_stall: None,
            });
        }
        stall
    }

    /// Misses in periods where the plant itself woke or published too late.
    pub fn machine_stalls(&self) -> u64 {
        self.stalls
    }

    /// The longest run of consecutive misses so far.
    pub fn longest_miss_run(&self) -> u64 {
        self.longest_run
    }

    pub fn misses(&self) -> u64 {
        self.misses
    }

    pub fn timeline(&self) -> &[TimelinePoint] {
        &self.timeline
    }

    pub fn summary(&self) -> DeadlineSummary {
        let seconds = self.periods as f64 * self.period_ns as f64 / 1e9;
        let percent = |n: u64| {
            if self.periods > 0 {
                100.0 * n as f64 / self.periods as f64
            } else {
                0.0
            }
        };
        let fastest_round_trip_ns = self.fastest_round_trip_ns.unwrap_or(0);
        // The plant's evidence alone (`Evidence::plant`), over the itemised misses.
        let run_queue_misses = self
            .itemised
            .iter()
            .filter(|m| m.plant_evidence(fastest_round_trip_ns))
            .count() as u64;
        DeadlineSummary {
            periods: self.periods,
            seconds,
            misses: self.misses,
            machine_stalls: self.stalls,
            miss_percent: percent(self.misses),
            misses_per_second: if seconds > 0.0 {
                self.misses as f64 / seconds
            } else {
                0.0
            },
            loop_miss_percent: percent(self.misses - run_queue_misses),
            longest_miss_run: self.longest_run,
            worst_tick_lateness_us: self.worst_tick_ns as f64 / 1000.0,
            misses_itemised: self.itemised.clone(),
            misses_not_itemised: self.not_itemised,
            fastest_round_trip_ns: self.fastest_round_trip_ns.unwrap_or(0),
            plant_overrun_misses: self.overrun_misses,
            plant_overrun_stalls: self.overrun_stalls,
            plant_run_queue_misses: run_queue_misses,
            run_queue_read: self.run_queue_read,
        }
    }

    /// The timeline as CSV: `seq,t,tick_lateness_us,round_trip_us,missed,machine_stall`.
    pub fn write_timeline_csv(&self, path: &Path) -> std::io::Result<()> {
        write_timeline_csv(&self.timeline, path)
    }
}

pub const TIMELINE_HEADER: &str = "seq,t,tick_lateness_us,round_trip_us,missed,machine_stall";
/// The header once the controller's stalls are marked (`ctc run`).
pub const TIMELINE_HEADER_MARKED: &str =
    "seq,t,tick_lateness_us,round_trip_us,missed,machine_stall,controller_stall";

/// Writes the timeline, with the `controller_stall` column when the points
/// know it.
pub fn write_timeline_csv(points: &[TimelinePoint], path: &Path) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    let marked = points.iter().any(|p| p.controller_stall.is_some());
    writeln!(
        w,
        "{}",
        if marked {
            TIMELINE_HEADER_MARKED
        } else {
            TIMELINE_HEADER
        }
    )?;
    for p in points {
        write!(
            w,
            "{},{},{},{},{},{}",
            p.seq, p.t, p.tick_lateness_us, p.round_trip_us, p.missed as u8, p.machine_stall as u8
        )?;
        if marked {
            write!(w, ",{}", p.controller_stall.unwrap_or(false) as u8)?;
        }
        writeln!(w)?;
    }
    w.flush()
}

/// Reads a timeline CSV; the error names the line and what is wrong.
pub fn parse_timeline_csv(text: &str) -> Result<Vec<TimelinePoint>, String> {
    let mut lines = text.lines();
    let columns = match lines.next() {
        Some(h) if h.trim() == TIMELINE_HEADER => 6,
        Some(h) if h.trim() == TIMELINE_HEADER_MARKED => 7,
        Some(h) => {
            return Err(format!(
                "line 1: header `{h}`, expected `{TIMELINE_HEADER}` or `{TIMELINE_HEADER_MARKED}`"
            ))
        }
        None => return Err("empty file, expected the header".into()),
    };
    let mut points = Vec::new();
    for (i, line) in lines.enumerate() {
        let n = i + 2;
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = line.split(',').collect();
        if cols.len() != columns {
            return Err(format!(
                "line {n}: {} columns, expected {columns}",
                cols.len()
            ));
        }
        let number = |k: usize| -> Result<f64, String> {
            cols[k]
                .trim()
                .parse::<f64>()
                .map_err(|e| format!("line {n}, column {}: `{}`: {e}", k + 1, cols[k]))
        };
        let flag = |k: usize| -> Result<bool, String> {
            match cols[k].trim() {
                "0" => Ok(false),
                "1" => Ok(true),
                other => Err(format!(
                    "line {n}, column {}: `{other}` is not 0 or 1",
                    k + 1
                )),
            }
        };
        points.push(TimelinePoint {
            seq: cols[0]
                .trim()
                .parse()
                .map_err(|e| format!("line {n}, column 1: `{}`: {e}", cols[0]))?,
            t: number(1)?,
            tick_lateness_us: number(2)?,
            round_trip_us: number(3)?,
            missed: flag(4)?,
            machine_stall: flag(5)?,
            controller_stall: if columns == 7 { Some(flag(6)?) } else { None },
        });
    }
    Ok(points)
}

/// The misses that were not the plant's own stalls, against the gaps of the
/// controller (both processes on one machine, one clock).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PeerStalls {
    /// Misses whose deadline fell in a gap of the controller.
    pub stalls: u64,
    /// Misses that cannot be told (not itemised, or from an older report).
    pub unknown: u64,
}

impl DeadlineSummary {
    /// Which misses the kernel's evidence, the plant's (in each miss) and
    /// the controller's (`controller`, its loop thread's run-queue waits),
    /// puts on the machine (`Evidence`).
    pub fn kernel_evidence(&self, controller: &RunQueueLog) -> Evidence {
        let mut e = Evidence {
            unknown: self.misses_not_itemised,
            ..Evidence::default()
        };
        for m in &self.misses_itemised {
            let Some(slack) = m.slack_ns(self.fastest_round_trip_ns) else {
                e.unknown += 1;
                continue;
            };
            let peer = m.controller_run_queue_ns(controller);
            e.plant += m.plant_evidence(self.fastest_round_trip_ns) as u64;
            e.controller += peer.is_some_and(|w| w >= slack) as u64;
            let machine = self.on_the_machine(m, controller);
            e.machine += machine as u64;
            e.unknown += (!machine && peer.is_none()) as u64;
        }
        e
    }

    /// Whether the kernel's evidence puts miss `m` on the machine (`kernel_evidence`).
    pub fn on_the_machine(&self, m: &MissRecord, controller: &RunQueueLog) -> bool {
        m.slack_ns(self.fastest_round_trip_ns).is_some_and(|slack| {
            m.plant_run_queue_ns().unwrap_or(0) + m.controller_run_queue_ns(controller).unwrap_or(0)
                >= slack
        })
    }

    /// Misses without the kernel's evidence against the machine (`e`),
    /// in percent of the periods: the loop's own.
    pub fn loop_own_percent(&self, e: Evidence) -> f64 {
        if self.periods == 0 {
            return 0.0;
        }
        100.0 * (self.misses - e.machine) as f64 / self.periods as f64
    }

    /// Classifies the misses that were not machine stalls of the plant by
    /// how `peer` waited: a stall of the peer when it was off its CPU at the
    /// deadline or until less than the run's fastest round trip before it
    /// (no answer fits in that), or asleep in an event wait from before the state's
    /// publication (which notified it) until after the deadline, with at
    /// least a quarter period between the two (a wake-up takes tens of
    /// microseconds on a healthy machine).
    pub fn peer_stalls(&self, peer: &WaitSummary) -> PeerStalls {
        let mut found = PeerStalls {
            stalls: 0,
            unknown: self.misses_not_itemised,
        };
        for m in self.misses_itemised.iter().filter(|m| !m.machine_stall) {
            if m.deadline_ns == 0 {
                found.unknown += 1;
            } else if self.peer_stall(m, peer) {
                found.stalls += 1;
            }
        }
        found
    }

    /// Whether miss `m` (not a machine stall) was a stall of `peer`
    /// (`peer_stalls`).
    pub fn peer_stall(&self, m: &MissRecord, peer: &WaitSummary) -> bool {
        if m.machine_stall || m.deadline_ns == 0 {
            return false;
        }
        let quarter_period = if self.periods > 0 {
            (self.seconds * 1e9 / self.periods as f64 / 4.0) as u64
        } else {
            0
        };
        let slept_through =
            m.published_ns != 0 && m.deadline_ns >= m.published_ns + quarter_period && {
                // In time order, not overlapping: the last one begun by then.
                let waits = &peer.event_waits;
                let after = waits.partition_point(|w| w.from_ns <= m.published_ns);
                after > 0 && waits[after - 1].to_ns > m.deadline_ns
            };
        let came_back_from = m.deadline_ns.saturating_sub(self.fastest_round_trip_ns);
        slept_through || peer.off_cpu.held_off_within(came_back_from, m.deadline_ns)
    }

    /// Marks each missed point of `timeline` with whether it was a stall of
    /// `peer`; misses not itemised stay unknown (false).
    pub fn mark_peer_stalls(&self, timeline: &mut [TimelinePoint], peer: &WaitSummary) {
        for p in timeline.iter_mut() {
            let miss = self
                .misses_itemised
                .binary_search_by_key(&p.seq, |m| m.seq)
                .ok()
                .map(|i| &self.misses_itemised[i]);
            p.controller_stall = Some(miss.is_some_and(|m| self.peer_stall(m, peer)));
        }
    }

    /// Misses that were neither stall, in percent of the periods.
    pub fn loop_alone_percent(&self, peer: PeerStalls) -> f64 {
        if self.periods == 0 {
            return 0.0;
        }
        100.0 * (self.misses - self.machine_stalls - peer.stalls) as f64 / self.periods as f64
    }
}

impl std::fmt::Display for DeadlineSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "deadlines: {} missed of {} ({:.4} %, {:.2}/s); longest run {}; worst tick lateness {:.1} us",
            self.misses,
            self.periods,
            self.miss_percent,
            self.misses_per_second,
            self.longest_miss_run,
            self.worst_tick_lateness_us
        )?;
        if self.misses > 0 {
            if self.run_queue_read {
                write!(
                    f,
                    "\n    the kernel's evidence: in {} of them the plant waited for a CPU (schedstat's \
                     run-queue time) as long as the period's slack (tick to deadline, less the fastest \
                     round trip); the plant has none for the other {} ({:.4} %)",
                    self.plant_run_queue_misses,
                    self.misses - self.plant_run_queue_misses,
                    self.loop_miss_percent
                )?;
            } else {
                write!(
                    f,
                    "\n    no evidence from the kernel (schedstat not readable): every miss is the loop's"
                )?;
            }
            write!(
                f,
                "\n    by the loop's own clocks (a diagnostic, not an excuse): {} in periods the plant \
                 woke or published too late, or was off its CPU across the deadline",
                self.machine_stalls
            )?;
        }
        if self.plant_overrun_misses > 0 {
            write!(
                f,
                "\n    {} missed in periods the plant entered late through its own overrun \
                 (its previous period's work past the tick)",
                self.plant_overrun_misses
            )?;
        }
        const SHOWN: usize = 8;
        if !self.misses_itemised.is_empty() {
            write!(f, "\n    missed at")?;
            for m in self.misses_itemised.iter().take(SHOWN) {
                write!(
                    f,
                    " t = {:.4} s{}",
                    m.t,
                    if m.plant_evidence(self.fastest_round_trip_ns) {
                        " (plant waited for a CPU)"
                    } else {
                        ""
                    }
                )?;
            }
            let more =
                self.misses_itemised.len().saturating_sub(SHOWN) as u64 + self.misses_not_itemised;
            if more > 0 {
                write!(f, " and {more} more (all in the report)")?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn misses_after_the_plants_own_overrun_are_named() {
        let h = 1_000_000;
        let mut r = DeadlineRecord::new(h);
        let deadline = |seq: u64| seq * h + 800_000;
        // Period 0: waited for its tick, answered.
        r.period(0, 0.0, 0, 10, 20, 30, deadline(0), Some(100), false);
        // Its work after the wait (ended at 100) ran to 3.5 periods later:
        // periods 1 to 3 run back to back, past their deadlines.
        r.plant_work(100, 3_500_000, h);
        r.period(
            1,
            0.001,
            h,
            3_500_000,
            3_500_010,
            3_500_020,
            deadline(1),
            None,
            false,
        );
        r.plant_work(3_500_030, 3_500_040, 2 * h);
        r.period(
            2,
            0.002,
            2 * h,
            3_500_040,
            3_500_050,
            3_500_060,
            deadline(2),
            None,
            false,
        );
        r.plant_work(3_500_070, 3_500_080, 3 * h);
        r.period(
            3,
            0.003,
            3 * h,
            3_500_080,
            3_500_090,
            3_500_100,
            deadline(3),
            None,
            false,
        );
        // Caught up: period 4 waits for its tick; a miss there is not an overrun.
        r.plant_work(3_500_200, 3_500_300, 4 * h);
        r.period(
            4,
            0.004,
            4 * h,
            4 * h + 10,
            4 * h + 20,
            4 * h + 30,
            deadline(4),
            None,
            false,
        );
        // A late wake-up that is not the plant's work (the wait ended after
        // the tick, the previous period was not an overrun).
        r.plant_work(5 * h - 100, 5 * h - 50, 5 * h);
        r.plant_work(5 * h + 10, 5 * h + 900_000, 5 * h);
        let s = r.summary();
        assert_eq!(s.misses, 4, "{s:?}");
        assert_eq!(s.plant_overrun_misses, 3, "{s:?}");
        // Today's rules count periods 1 and 2 (woken past their deadlines)
        // as machine stalls; period 3 woke before its deadline.
        assert_eq!((s.machine_stalls, s.plant_overrun_stalls), (2, 2), "{s:?}");
        assert!(
            !r.overrun,
            "a late wait's end after a timely period is not an overrun"
        );
        assert!(s
            .to_string()
            .contains("3 missed in periods the plant entered late through its own overrun"));
    }

    #[test]
    fn misses_stalls_runs_and_timeline() {
        let h = 1_000_000;
        let mut r = DeadlineRecord::new(h);
        r.keep_timeline(10);
        for seq in 0..10u64 {
            let tick = 1_000_000_000 + seq * h;
            let deadline = tick + 800_000;
            let (woke, answered, held_off) = match seq {
                2..=4 => (tick + 10_000, None, false), // the controller is late three times
                7 => (tick + 900_000, None, false),    // the plant itself woke after the deadline
                9 => (tick + 5_000, None, true),       // the plant was off its CPU across it
                _ => (tick + 5_000, Some(tick + 20_000), false),
            };
            r.tick(woke - tick);
            r.period(
                seq,
                seq as f64 * 1e-3,
                tick,
                woke,
                woke + 1_000,
                woke + 2_000,
                deadline,
                answered,
                held_off,
            );
        }
        let s = r.summary();
        assert_eq!((s.periods, s.misses, s.machine_stalls), (10, 5, 2));
        assert_eq!(s.longest_miss_run, 3);
        assert!((s.miss_percent - 50.0).abs() < 1e-9);
        // No run-queue wait was read: the kernel gave no evidence, and every
        // miss is the loop's (the rules' two stalls excuse none).
        assert!((s.loop_miss_percent - 50.0).abs() < 1e-9);
        assert!((s.misses_per_second - 500.0).abs() < 1e-6);
        assert_eq!(s.worst_tick_lateness_us, 900.0);
        let seqs: Vec<u64> = s.misses_itemised.iter().map(|m| m.seq).collect();
        assert_eq!(seqs, [2, 3, 4, 7, 9]);
        assert!(s.misses_itemised[3].machine_stall);
        assert!(s.misses_itemised[4].machine_stall);
        assert_eq!(r.timeline().len(), 10);
        assert_eq!(r.timeline()[0].round_trip_us, 14.0);

        let file = std::env::temp_dir().join(format!("timeline-{}.csv", std::process::id()));
        r.write_timeline_csv(&file).expect("temp dir is writable");
        let text = std::fs::read_to_string(&file).expect("written");
        let _ = std::fs::remove_file(&file);
        let back = parse_timeline_csv(&text).expect("parses");
        assert_eq!(back.len(), 10);
        for (a, b) in back.iter().zip(r.timeline()) {
            assert_eq!(
                (a.seq, a.missed, a.machine_stall),
                (b.seq, b.missed, b.machine_stall)
            );
            assert_eq!(a.tick_lateness_us, b.tick_lateness_us);
        }
        assert!(parse_timeline_csv("t,x\n").unwrap_err().contains("header"));
        let bad = format!("{TIMELINE_HEADER}\n1,0.001,3,4,2,0\n");
        assert!(parse_timeline_csv(&bad).unwrap_err().contains("line 2"));
    }

    #[test]
    fn misses_in_a_gap_of_the_controller_are_its_stalls() {
        let h = 1_000_000;
        let mut r = DeadlineRecord::new(h);
        for seq in 0..10u64 {
            let tick = seq * h;
            let missed = matches!(seq, 2 | 3 | 6 | 8);
            let woke = if seq == 8 {
                tick + 900_000
            } else {
                tick + 5_000
            };
            let answered = (!missed).then_some(tick + 20_000);
            r.period(
                seq,
                0.0,
                tick,
                woke,
                woke,
                woke,
                tick + 800_000,
                answered,
                false,
            );
        }
        let s = r.summary();
        let mut controller = crate::offcpu::OffCpu::new();
        // Off its CPU across the deadlines of periods 2 and 3, and of the
        // plant's own stall 8; back before period 6's deadline.
        controller.held_off(2_500_000, 3_900_000);
        controller.held_off(6_100_000, 6_700_000);
        controller.held_off(8_000_000, 8_900_000);
        let mut peer = crate::wait::Waiter::new(crate::wait::Wait::Hybrid, Some(h)).summary();
        peer.off_cpu = controller.summary();
        let stalls = s.peer_stalls(&peer);
        assert_eq!(
            stalls,
            PeerStalls {
                stalls: 2,
                unknown: 0
            }
        );
        assert!((s.loop_alone_percent(stalls) - 10.0).abs() < 1e-9);

        // Asleep in an event wait from before period 6's publication (at
        // 6 005 000) to after its deadline: notified, not run: a stall too.
        // One that began after the publication, or ended before the
        // deadline, is not.
        let wait = |from_ns, to_ns| crate::offcpu::Gap { from_ns, to_ns };
        peer.event_waits = vec![wait(5_900_000, 6_850_000)];
        assert_eq!(s.peer_stalls(&peer).stalls, 3);
        peer.event_waits = vec![wait(6_010_000, 6_850_000)];
        assert_eq!(s.peer_stalls(&peer).stalls, 2);
        peer.event_waits = vec![wait(5_900_000, 6_790_000)];
        assert_eq!(s.peer_stalls(&peer).stalls, 2);

        // Back on its CPU 10 us before period 6's deadline, less than the
        // fastest round trip (15 us): no answer fits, a stall; 20 us before
        // one might have.
        peer.event_waits.clear();
        assert_eq!(s.fastest_round_trip_ns, 15_000);
        for (back, stalls) in [(6_790_000, 3), (6_780_000, 2)] {
            let mut off = crate::offcpu::OffCpu::new();
            off.held_off(2_500_000, 3_900_000);
            off.held_off(6_100_000, back);
            peer.off_cpu = off.summary();
            assert_eq!(s.peer_stalls(&peer).stalls, stalls, "back at {back}");
        }
    }

    #[test]
    fn a_publish_closer_to_the_deadline_than_the_fastest_round_trip_is_a_stall() {
        let h = 1_000_000;
        let mut r = DeadlineRecord::new(h);
        let mut period = |seq: u64, sent_before_deadline: u64, answered_after_sent: Option<u64>| {
            let tick = seq * h;
            let deadline = tick + 800_000;
            let sent = deadline - sent_before_deadline;
            let answered = answered_after_sent.map(|a| sent + a);
            r.period(seq, 0.0, tick, sent, sent, sent, deadline, answered, false)
        };
        // Before any answer there is no round trip to compare with.
        assert!(!period(0, 3_000, None));
        assert!(!period(1, 795_000, Some(40_000)));
        assert!(!period(2, 795_000, Some(12_000)));
        // 11 us left against a fastest round trip of 12 us: no loop makes it.
        assert!(period(3, 11_000, None));
        // 13 us left: the fastest round trip would have made it.
        assert!(!period(4, 13_000, None));
        // Stamped 30 us before the deadline, but the publish ended only
        // 5 us before it (stalled inside): too late as well.
        let (tick, deadline) = (5 * h, 5 * h + 800_000);
        assert!(r.period(
            5,
            0.0,
            tick,
            deadline - 31_000,
            deadline - 30_000,
            deadline - 5_000,
            deadline,
            None,
            false
        ));
        let s = r.summary();
        assert_eq!((s.misses, s.machine_stalls), (4, 2));
        assert_eq!(s.misses_itemised[1].published_ns, 3 * h + 800_000 - 11_000);
    }

    #[test]
    fn the_timeline_marks_controller_stalls_and_reads_back_both_headers() {
        let h = 1_000_000;
        let mut r = DeadlineRecord::new(h);
        r.keep_timeline(6);
        for seq in 0..6u64 {
            let tick = seq * h;
            let answered = (!matches!(seq, 2 | 4)).then_some(tick + 20_000);
            r.period(
                seq,
                seq as f64 * 1e-3,
                tick,
                tick + 5_000,
                tick + 5_000,
                tick + 5_000,
                tick + 800_000,
                answered,
                false,
            );
        }
        let s = r.summary();
        let mut off = crate::offcpu::OffCpu::new();
        off.held_off(2_500_000, 2_900_000); // across period 2's deadline, not 4's
        let mut peer = crate::wait::Waiter::new(crate::wait::Wait::Hybrid, Some(h)).summary();
        peer.off_cpu = off.summary();
        let mut points = r.timeline().to_vec();
        assert!(points.iter().all(|p| p.controller_stall.is_none()));
        s.mark_peer_stalls(&mut points, &peer);
        let stalled: Vec<u64> = points
            .iter()
            .filter(|p| p.controller_stall == Some(true))
            .map(|p| p.seq)
            .collect();
        assert_eq!(stalled, [2]);

        let file = std::env::temp_dir().join(format!("marked-{}.csv", std::process::id()));
        write_timeline_csv(&points, &file).expect("temp dir is writable");
        let marked = std::fs::read_to_string(&file).expect("written");
        r.write_timeline_csv(&file).expect("temp dir is writable");
        let plain = std::fs::read_to_string(&file).expect("written");
        let _ = std::fs::remove_file(&file);
        assert!(marked.starts_with(TIMELINE_HEADER_MARKED));
        assert!(plain.starts_with(TIMELINE_HEADER) && !plain.starts_with(TIMELINE_HEADER_MARKED));
        let flags = |ps: &[TimelinePoint]| -> Vec<(u64, bool, bool, Option<bool>)> {
            ps.iter()
                .map(|p| (p.seq, p.missed, p.machine_stall, p.controller_stall))
                .collect()
        };
        assert_eq!(
            flags(&parse_timeline_csv(&marked).expect("parses")),
            flags(&points)
        );
        let back = parse_timeline_csv(&plain).expect("parses");
        assert!(back.iter().all(|p| p.controller_stall.is_none()));
        let short = format!("{TIMELINE_HEADER_MARKED}\n1,0.001,3,4,1,0\n");
        assert!(parse_timeline_csv(&short)
            .unwrap_err()
            .contains("expected 7"));
    }

    #[test]
    fn a_miss_is_the_machines_when_the_threads_waited_for_a_cpu_as_long_as_its_slack() {
        let h = 1_000_000;
        let deadline = |seq: u64| seq * h + 800_000;
        let mut r = DeadlineRecord::new(h);
        // Answered in time (a round trip of 80 ns) after a long run-queue
        // wait: not a miss, not counted. The slack of a period is then
        // 800 000 - 80 ns.
        r.run_queue(Some(500_000));
        r.period(0, 0.0, 0, 10, 20, 30, deadline(0), Some(100), false);
        let slack = 800_000 - 80;
        let missed = |r: &mut DeadlineRecord, seq: u64, waited: Option<u64>| {
            r.run_queue(waited);
            let tick = seq * h;
            r.period(
                seq,
                seq as f64 * 1e-3,
                tick,
                tick + 10,
                tick + 20,
                tick + 30,
                deadline(seq),
                None,
                false,
            );
        };
        // The plant waited the whole slack: no answer could have come.
        missed(&mut r, 1, Some(slack));
        // A little less: the loop's, on the plant's evidence alone.
        missed(&mut r, 2, Some(slack - 30_000));
        // Not read: no evidence.
        missed(&mut r, 3, None);
        let s = r.summary();
        assert_eq!((s.misses, s.plant_run_queue_misses), (3, 1), "{s:?}");
        assert!(s.run_queue_read);
        assert_eq!(
            s.misses_itemised
                .iter()
                .map(|m| m.plant_evidence(s.fastest_round_trip_ns))
                .collect::<Vec<_>>(),
            [true, false, false]
        );
        assert!(
            s.to_string()
                .contains("the kernel's evidence: in 1 of them the plant waited for a CPU"),
            "{s}"
        );
        // Two of the four periods are the loop's on the plant's evidence.
        assert!((s.loop_miss_percent - 50.0).abs() < 1e-9, "{s:?}");
        // The controller waited 40 us in a stretch overlapping period 2's
        // publication to its deadline: with the plant's wait, the slack.
        // Its log cannot tell about period 3 (past its list, more counted).
        let controller = RunQueueLog {
            read: true,
            waits: vec![crate::schedstat::RunQueueWait {
                from_ns: 2 * h + 100,
                to_ns: 2 * h + 900_000,
                waited_ns: 40_000,
            }],
            not_itemised: 1,
        };
        let e = s.kernel_evidence(&controller);
        assert_eq!(
            e,
            Evidence {
                plant: 1,
                controller: 0,
                machine: 2,
                unknown: 1
            }
        );
        let on: Vec<bool> = s
            .misses_itemised
            .iter()
            .map(|m| s.on_the_machine(m, &controller))
            .collect();
        assert_eq!(on, [true, true, false]);
        assert!((s.loop_own_percent(e) - 25.0).abs() < 1e-9, "{e:?}");
        // A state published after its deadline is never the controller's:
        // its waits then do not count.
        let mut late = s.misses_itemised[1];
        late.published_ns = late.deadline_ns + 1;
        assert_eq!(late.controller_run_queue_ns(&controller), Some(0));
    }

    #[test]
    fn the_itemised_list_is_bounded() {
        let mut r = DeadlineRecord::new(1000);
        for seq in 0..(MAX_MISSES_ITEMISED as u64 + 5) {
            r.period(seq, 0.0, 0, 0, 0, 0, 800, None, false);
        }
        let s = r.summary();
        assert_eq!(s.misses_itemised.len(), MAX_MISSES_ITEMISED);
        assert_eq!(s.misses_not_itemised, 5);
        assert_eq!(s.longest_miss_run, MAX_MISSES_ITEMISED as u64 + 5);
    }
}
