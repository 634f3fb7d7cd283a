//! What the plant saw at each period beyond its trace row, kept for a
//! recording (`--mcap`): how the command arrived and what was applied, the
//! period's latencies and deadline, and every command received (in time,
//! late, stale or out of sequence). Storage is reserved before the loop
//! starts, so keeping the log never allocates; the recording is written from
//! it after the loop, off the loop's timing.

use crate::sample::CommandSample;
use crate::scenario::SafeCommand;

/// What the plant applied over one period.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Applied {
    /// The controller's command answering this period's state.
    Command,
    /// No timely command: the scenario's late-command policy.
    LatePolicy(SafeCommand),
    /// The safe command (an outage, or a refused or failed command).
    Safe(SafeCommand),
    /// Nothing: the run ended at this state.
    Nothing,
}

const POLICIES: [SafeCommand; 3] = [
    SafeCommand::HoldLast,
    SafeCommand::Zero,
    SafeCommand::Gravity,
];

impl Applied {
    /// `command`, `late:hold-last`, `safe:zero`, `none`.
    pub fn key(self) -> String {
        match self {
            Applied::Command => "command".into(),
            Applied::LatePolicy(p) => format!("late:{}", p.key()),
            Applied::Safe(p) => format!("safe:{}", p.key()),
            Applied::Nothing => "none".into(),
        }
    }

    pub fn from_key(key: &str) -> Option<Applied> {
        let policy = |k: &str| POLICIES.into_iter().find(|p| p.key() == k);
        match key {
            "command" => Some(Applied::Command),
            "none" => Some(Applied::Nothing),
            _ => match key.split_once(':') {
                Some(("late", p)) => policy(p).map(Applied::LatePolicy),
                Some(("safe", p)) => policy(p).map(Applied::Safe),
                _ => None,
            },
        }
    }
}

/// How a received command related to the state the plant was waiting on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arrival {
    /// It answered the waiting state in time (realtime) or at all (lockstep).
    InTime,
    /// Realtime: it answered the previous state, after that state's deadline.
    Late,
    /// Realtime: it answered an older state.
    Stale,
    /// Lockstep: it answered another state than the waiting one.
    OutOfSequence,
}

impl Arrival {
    pub const ALL: [Arrival; 4] = [
        Arrival::InTime,
        Arrival::Late,
        Arrival::Stale,
        Arrival::OutOfSequence,
    ];

    pub fn key(self) -> &'static str {
        match self {
            Arrival::InTime => "in-time",
            Arrival::Late => "late",
            Arrival::Stale => "stale",
            Arrival::OutOfSequence => "out-of-sequence",
        }
    }

    pub fn from_key(key: &str) -> Option<Arrival> {
        Arrival::ALL.into_iter().find(|a| a.key() == key)
    }
}

/// One period: a state published, and what followed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Period {
    /// The state's sequence number and plant time (s).
    pub seq: u64,
    pub t: f64,
    /// Realtime: how late the plant woke for its tick (ns).
    pub tick_lateness_ns: Option<u64>,
    /// State published to its answer received (ns); None without an answer.
    pub round_trip_ns: Option<u64>,
    /// The controller's step time, as its answer says (ns).
    pub compute_ns: Option<u64>,
    /// Realtime: no timely command; and whether the plant itself was past the deadline.
    pub deadline_missed: bool,
    pub machine_stall: bool,
    pub applied: Applied,
}

/// A command the plant received while waiting on the state of `period`.
#[derive(Clone, Copy, Debug)]
pub struct Received {
    pub period: u64,
    /// Plant time of that period (s).
    pub t: f64,
    pub arrival: Arrival,
    pub command: CommandSample,
}

/// The periods and the commands of a run.
#[derive(Clone, Debug, Default)]
pub struct PeriodLog {
    periods: Vec<Period>,
    commands: Vec<Received>,
    /// Commands beyond the reserved room (a peer sending more than two per period).
    commands_not_kept: u64,
    keep: bool,
}

impl PeriodLog {
    /// Keeps nothing (no storage).
    pub fn off() -> Self {
        PeriodLog::default()
    }

    /// Room for `periods` periods and twice as many commands.
    pub fn with_capacity(periods: usize) -> Self {
        PeriodLog {
            periods: Vec::with_capacity(periods),
            commands: Vec::with_capacity(2 * periods),
            commands_not_kept: 0,
            keep: true,
        }
    }

    pub fn is_kept(&self) -> bool {
        self.keep
    }

    /// Appends a period (within the reserved room; later ones are not kept).
    #[inline]
    pub fn period(&mut self, period: Period) {
        if self.keep && self.periods.len() < self.periods.capacity() {
            self.periods.push(period);
        }
    }

    /// Appends a received command (within the reserved room; later ones are only counted).
    #[inline]
    pub fn command(&mut self, received: Received) {
        if !self.keep {
            return;
        }
        if self.commands.len() < self.commands.capacity() {
            self.commands.push(received);
        } else {
            self.commands_not_kept += 1;
        }
    }

    pub fn periods(&self) -> &[Period] {
        &self.periods
    }

    pub fn commands(&self) -> &[Received] {
        &self.commands
    }

    pub fn commands_not_kept(&self) -> u64 {
        self.commands_not_kept
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        for a in [
            Applied::Command,
            Applied::Nothing,
            Applied::LatePolicy(SafeCommand::HoldLast),
            Applied::Safe(SafeCommand::Gravity),
            Applied::Safe(SafeCommand::Zero),
        ] {
            assert_eq!(Applied::from_key(&a.key()), Some(a));
        }
        assert_eq!(Applied::from_key("late:brake"), None);
        assert_eq!(Applied::from_key("whatever"), None);
        for a in Arrival::ALL {
            assert_eq!(Arrival::from_key(a.key()), Some(a));
        }
    }

    #[test]
    fn the_log_stays_within_its_room() {
        let mut log = PeriodLog::with_capacity(1);
        let p = Period {
            seq: 0,
            t: 0.0,
            tick_lateness_ns: None,
            round_trip_ns: Some(5),
            compute_ns: None,
            deadline_missed: false,
            machine_stall: false,
            applied: Applied::Command,
        };
        log.period(p);
        log.period(p);
        assert_eq!(log.periods().len(), 1);
        let r = Received {
            period: 0,
            t: 0.0,
            arrival: Arrival::InTime,
            command: CommandSample::EMPTY,
        };
        for _ in 0..3 {
            log.command(r);
        }
        assert_eq!((log.commands().len(), log.commands_not_kept()), (2, 1));
        let mut off = PeriodLog::off();
        off.period(p);
        off.command(r);
        assert!(off.periods().is_empty() && off.commands().is_empty());
    }
}
