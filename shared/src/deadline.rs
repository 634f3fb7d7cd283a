//! The plant's deadline record of a realtime run: misses, machine stalls
//! (misses in periods where the plant itself woke or published after the
//! deadline, so the controller could not have made it), the longest run of
//! consecutive misses, the worst tick lateness, the periods of the misses
//! (a bounded list) and, on request, a per-period timeline for `ctc plot`.
//! All storage is reserved at construction: recording never allocates.

use crate::offcpu::OffCpuSummary;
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
    /// The plant's own wake-up or publish was already past the deadline,
    /// or the plant was held off its CPU across it (`offcpu`).
    pub machine_stall: bool,
    /// The deadline, CLOCK_MONOTONIC ns (0 in reports from before it was kept).
    #[serde(default)]
    pub deadline_ns: u64,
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
    /// past the deadline, or the plant was held off its CPU across it.
    pub machine_stalls: u64,
    /// misses / periods, in percent; and misses per second of run.
    pub miss_percent: f64,
    pub misses_per_second: f64,
    /// The same two without the machine stalls.
    pub loop_miss_percent: f64,
    pub longest_miss_run: u64,
    /// The plant's worst wake-up after its tick (us).
    pub worst_tick_lateness_us: f64,
    /// The first `MAX_MISSES_ITEMISED` misses, and how many more there were.
    pub misses_itemised: Vec<MissRecord>,
    pub misses_not_itemised: u64,
}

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
        }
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
    /// `woke_ns`, published at `sent_ns`; the command was due at
    /// `deadline_ns` and arrived at `answered_ns` (None: missed). Returns
    /// whether the period was a machine stall.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn period(
        &mut self,
        seq: u64,
        t: f64,
        tick_ns: u64,
        woke_ns: u64,
        sent_ns: u64,
        deadline_ns: u64,
        answered_ns: Option<u64>,
        held_off_at_deadline: bool,
    ) -> bool {
        self.periods += 1;
        let tick_lateness_us = woke_ns.saturating_sub(tick_ns) as f64 / 1000.0;
        let missed = answered_ns.is_none();
        let stall =
            missed && (woke_ns > deadline_ns || sent_ns > deadline_ns || held_off_at_deadline);
        if missed {
            self.misses += 1;
            self.stalls += stall as u64;
            self.run += 1;
            self.longest_run = self.longest_run.max(self.run);
            let record = MissRecord {
                seq,
                t,
                tick_lateness_us,
                machine_stall: stall,
                deadline_ns,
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
            loop_miss_percent: percent(self.misses - self.stalls),
            longest_miss_run: self.longest_run,
            worst_tick_lateness_us: self.worst_tick_ns as f64 / 1000.0,
            misses_itemised: self.itemised.clone(),
            misses_not_itemised: self.not_itemised,
        }
    }

    /// The timeline as CSV: `seq,t,tick_lateness_us,round_trip_us,missed,machine_stall`.
    pub fn write_timeline_csv(&self, path: &Path) -> std::io::Result<()> {
        write_timeline_csv(&self.timeline, path)
    }
}

pub const TIMELINE_HEADER: &str = "seq,t,tick_lateness_us,round_trip_us,missed,machine_stall";

pub fn write_timeline_csv(points: &[TimelinePoint], path: &Path) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "{TIMELINE_HEADER}")?;
    for p in points {
        writeln!(
            w,
            "{},{},{},{},{},{}",
            p.seq, p.t, p.tick_lateness_us, p.round_trip_us, p.missed as u8, p.machine_stall as u8
        )?;
    }
    w.flush()
}

/// Reads a timeline CSV; the error names the line and what is wrong.
pub fn parse_timeline_csv(text: &str) -> Result<Vec<TimelinePoint>, String> {
    let mut lines = text.lines();
    match lines.next() {
        Some(h) if h.trim() == TIMELINE_HEADER => {}
        Some(h) => {
            return Err(format!(
                "line 1: header `{h}`, expected `{TIMELINE_HEADER}`"
            ))
        }
        None => return Err("empty file, expected the header".into()),
    }
    let mut points = Vec::new();
    for (i, line) in lines.enumerate() {
        let n = i + 2;
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = line.split(',').collect();
        if cols.len() != 6 {
            return Err(format!("line {n}: {} columns, expected 6", cols.len()));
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
    /// Classifies the misses that were not machine stalls of the plant by
    /// `peer`'s gaps: a stall of the peer when it was off its CPU at the deadline.
    pub fn peer_stalls(&self, peer: &OffCpuSummary) -> PeerStalls {
        let mut found = PeerStalls {
            stalls: 0,
            unknown: self.misses_not_itemised,
        };
        for m in self.misses_itemised.iter().filter(|m| !m.machine_stall) {
            if m.deadline_ns == 0 {
                found.unknown += 1;
            } else if peer.covers(m.deadline_ns) {
                found.stalls += 1;
            }
        }
        found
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
            "deadlines: {} missed of {} ({:.4} %, {:.2}/s), {} of them machine stalls \
             (loop alone {:.4} %); longest run {}; worst tick lateness {:.1} us",
            self.misses,
            self.periods,
            self.miss_percent,
            self.misses_per_second,
            self.machine_stalls,
            self.loop_miss_percent,
            self.longest_miss_run,
            self.worst_tick_lateness_us
        )?;
        const SHOWN: usize = 8;
        if !self.misses_itemised.is_empty() {
            write!(f, "\n    missed at")?;
            for m in self.misses_itemised.iter().take(SHOWN) {
                write!(
                    f,
                    " t = {:.4} s{}",
                    m.t,
                    if m.machine_stall { " (stall)" } else { "" }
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
                deadline,
                answered,
                held_off,
            );
        }
        let s = r.summary();
        assert_eq!((s.periods, s.misses, s.machine_stalls), (10, 5, 2));
        assert_eq!(s.longest_miss_run, 3);
        assert!((s.miss_percent - 50.0).abs() < 1e-9);
        assert!((s.loop_miss_percent - 30.0).abs() < 1e-9);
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
            r.period(seq, 0.0, tick, woke, woke, tick + 800_000, answered, false);
        }
        let s = r.summary();
        let mut controller = crate::offcpu::OffCpu::new();
        // Off its CPU across the deadlines of periods 2 and 3, and of the
        // plant's own stall 8; back before period 6's deadline.
        controller.held_off(2_500_000, 3_900_000);
        controller.held_off(6_100_000, 6_700_000);
        controller.held_off(8_000_000, 8_900_000);
        let peer = s.peer_stalls(&controller.summary());
        assert_eq!(
            peer,
            PeerStalls {
                stalls: 2,
                unknown: 0
            }
        );
        assert!((s.loop_alone_percent(peer) - 10.0).abs() < 1e-9);
    }

    #[test]
    fn the_itemised_list_is_bounded() {
        let mut r = DeadlineRecord::new(1000);
        for seq in 0..(MAX_MISSES_ITEMISED as u64 + 5) {
            r.period(seq, 0.0, 0, 0, 0, 800, None, false);
        }
        let s = r.summary();
        assert_eq!(s.misses_itemised.len(), MAX_MISSES_ITEMISED);
        assert_eq!(s.misses_not_itemised, 5);
        assert_eq!(s.longest_miss_run, MAX_MISSES_ITEMISED as u64 + 5);
    }
}
