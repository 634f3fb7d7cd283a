//! The plant process loop around a `PlantDriver`: publish the state, take the
//! command that answers it, apply it. Two timing modes (see `LoopMode`).

use std::time::Duration;

use ctc_shared::classify::Ending;
use ctc_shared::deadline::{DeadlineRecord, DeadlineSummary};
use ctc_shared::latency::{Latency, LatencySummary};
use ctc_shared::monitor::{Mirror, MonitorSample, MIRROR_INTERVAL_S};
use ctc_shared::periods::{Applied, Arrival, Period, PeriodLog, Received};
use ctc_shared::rt::{monotonic_ns, stop_requested, thread_cpu_ns};
use ctc_shared::sample::{CommandSample, CommandStatus, PlantStatus, StateSample, MAX_L};
use ctc_shared::scenario::{Letter, LoopMode, SafeCommand, Scenario};
use ctc_shared::schedstat::RunQueue;
use ctc_shared::trace::{Row, Trace};
use ctc_shared::transport::{PlantEndpoint, PlantLink, SendError};
use ctc_shared::wait::{WaitSummary, Waiter};
use ctc_shared::{Coordinates, Inputs, Sizes};

use crate::driver::PlantDriver;
use crate::judge::{Judged, PeriodJudge};
use crate::Measurement;

/// Realtime: a command must arrive within this fraction of the period.
pub const DEADLINE_FRACTION: f64 = 0.8;
/// Realtime: this many missed deadlines in a row are an outage: the
/// controller is taken as gone, and the scenario's safe command replaces the
/// late-command policy until a timely command arrives again.
pub const OUTAGE_AFTER_MISSES: u64 = 10;
/// Outages itemised in the report (storage reserved up front); later ones are only counted.
pub const MAX_OUTAGES: usize = 64;

#[derive(Clone, Copy, Debug)]
pub struct PlantOptions {
    pub mode: LoopMode,
    /// Lockstep: how long to wait for the answer to one state before giving up.
    pub command_timeout: Duration,
    /// Keep every period's row (for the CSV): reserved up front, about 100
    /// bytes per period. Without it memory stays flat however long the run.
    pub record_trace: bool,
}

/// What the plant saw over one run.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct PlantReport {
    pub scenario: String,
    /// What sigma is measured in (`Scenario::sigma_unit`: m, rad or none).
    #[serde(default = "metres")]
    pub sigma_unit: String,
    pub mode: String,
    pub letter: String,
    pub ending: String,
    pub steps: u64,
    pub final_sigma: f64,
    pub tail_max_sigma: f64,
    pub max_drift: f64,
    /// Realtime: periods without a timely command.
    pub deadline_misses: u64,
    /// Realtime: commands that answered the previous state, after its deadline.
    pub late_commands: u64,
    /// Realtime: commands for states older than the previous one.
    pub stale_commands: u64,
    /// Lockstep: commands for another state than the one waiting (duplicated,
    /// skipped ahead or out of order); never applied.
    pub out_of_sequence_commands: u64,
    /// Commands refused by the plant (non-finite or beyond the actuator limit).
    pub rejected_commands: u64,
    /// Commands whose status was not ok.
    pub failed_commands: u64,
    /// Periods in which the safe command was applied.
    pub safe_applied: u64,
    /// Realtime: periods of controller silence (`OUTAGE_AFTER_MISSES` or more missed deadlines in a row).
    pub outages: Vec<OutageRecord>,
    /// Outages beyond the `MAX_OUTAGES` itemised ones.
    pub outages_not_itemised: u64,
    pub round_trip: LatencySummary,
    pub tick_jitter: Option<LatencySummary>,
    /// Realtime: the lateness of the ticks the plant waited for (not yet
    /// due when its wait began), as cyclictest counts wake-ups. After a
    /// stall the plant runs the periods it owes back to back, each tick
    /// already late; `tick_jitter` counts those too, this does not, so this
    /// is the one to hold against the timer floor.
    #[serde(default)]
    pub tick_wake_up: Option<LatencySummary>,
    /// Realtime: misses, machine stalls, the longest run, the periods of the misses.
    pub deadlines: Option<DeadlineSummary>,
    /// How the plant waited, and its CPU use.
    pub waiting: WaitSummary,
    /// The transport (`iceoryx2`, `zenoh`).
    #[serde(default)]
    pub transport: String,
    /// Samples that reached the plant but were not its controller's (zenoh:
    /// another sender, a wrong size, type or loop): dropped.
    #[serde(default)]
    pub refused_samples: u64,
}

/// One period of controller silence in a realtime run.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OutageRecord {
    /// Plant time of the first missed deadline (s).
    pub start_t: f64,
    /// Plant time of the first timely command after it (s); absent when the run ended first.
    pub end_t: Option<f64>,
    /// Periods without a timely command.
    pub periods: u64,
    /// What was applied: the late-command policy for the first
    /// `OUTAGE_AFTER_MISSES` periods, then this safe command.
    pub safe_command: String,
}

/// An outage while it is recorded (no strings: the loop does not allocate).
#[derive(Clone, Copy, Debug)]
struct Outage {
    start_t: f64,
    end_t: Option<f64>,
    periods: u64,
}

/// One period's clock readings (monotonic ns): its tick, the wake-up for it
/// and the thread CPU clock then (realtime; else 0), the state's send and
/// the end of its publish.
#[derive(Clone, Copy, Debug, Default)]
struct PeriodClock {
    tick_ns: u64,
    /// The plant thread's run-queue wait (schedstat, ns) before its tick
    /// wait; after the publish, how much it grew from there.
    run_queue_ns: Option<u64>,
    woke_ns: u64,
    woke_cpu_ns: u64,
    sent_ns: u64,
    published_ns: u64,
}

/// Why the plant loop stopped before doing its job.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    #[error(transparent)]
    Send(#[from] SendError),
}

/// Runs the plant side of one loop to the scenario's horizon.
pub struct PlantLoop<'a, D: PlantDriver, L: PlantEndpoint = PlantLink> {
    scenario: &'a Scenario,
    driver: D,
    link: &'a L,
    options: PlantOptions,
    pub trace: Trace,
    pub round_trip: Latency,
    pub tick_jitter: Latency,
    pub tick_wake_up: Latency,
    counters: Counters,
    outages: Vec<Outage>,
    /// Missed deadlines in a row (realtime).
    misses_in_row: u64,
    /// sigma of the latest measurement (the report's final |sigma|).
    last_sigma: f64,
    /// q of the latest measurement (the monitors' last sample).
    last_q: Coordinates,
    sizes: Sizes,
    last_u: Inputs,
    gravity_u: Inputs,
    waiter: Waiter,
    deadlines: DeadlineRecord,
    /// The kernel's evidence of the plant waiting for a CPU.
    run_queue: RunQueue,
    periods: PeriodLog,
    /// The read-only mirror for monitors (`ctc monitor`), if any.
    mirror: Option<&'a Mirror>,
    /// Periods between two mirror samples.
    mirror_every: u64,
    /// The controller's compute time of the latest command received (ns).
    last_compute_ns: u64,
    last_status: u32,
}

#[derive(Default, Clone, Copy)]
struct Counters {
    deadline_misses: u64,
    late: u64,
    stale: u64,
    out_of_sequence: u64,
    outages_not_itemised: u64,
    rejected: u64,
    failed: u64,
    safe_applied: u64,
    singular_seen: Option<(f64, f64)>,
}

impl<'a, D: PlantDriver, L: PlantEndpoint> PlantLoop<'a, D, L> {
    pub fn new(scenario: &'a Scenario, driver: D, link: &'a L, options: PlantOptions) -> Self {
        PlantLoop {
            scenario,
            driver,
            link,
            options,
            trace: Trace::with_capacity(
                if options.record_trace {
                    scenario.steps() + 1
                } else {
                    0
                },
                scenario.sizes().n,
                scenario.sizes().l,
            ),
            last_sigma: f64::NAN,
            last_q: Coordinates::zeros(scenario.sizes().n),
            round_trip: Latency::new("plant round trip"),
            tick_jitter: Latency::new("plant tick jitter"),
            tick_wake_up: Latency::new("plant tick wake-up (ticks waited for)"),
            counters: Counters::default(),
            outages: Vec::with_capacity(MAX_OUTAGES),
            misses_in_row: 0,
            sizes: scenario.sizes(),
            last_u: Inputs::zeros(scenario.sizes().l),
            gravity_u: Inputs::from_slice(&scenario.gravity_compensation())
                .unwrap_or(Inputs::zeros(scenario.sizes().l)),
            waiter: Waiter::for_endpoint(link, Some(period_ns(scenario))),
            deadlines: DeadlineRecord::new(period_ns(scenario)),
            // Opened here, on the loop's thread (`run` runs on it too).
            run_queue: RunQueue::of_this_thread(),
            periods: PeriodLog::off(),
            mirror: None,
            mirror_every: ((MIRROR_INTERVAL_S / scenario.h).round() as u64).max(1),
            last_compute_ns: 0,
            last_status: CommandStatus::Ok as u32,
        }
    }

    /// Publishes a `MonitorSample` to `mirror` every `MIRROR_INTERVAL_S` of
    /// plant time while a monitor is attached, after the period's command is
    /// applied (in the period's slack, never between a state and its command).
    pub fn mirror_to(&mut self, mirror: &'a Mirror) {
        self.mirror = Some(mirror);
    }

    /// Keeps every period's arrival, latencies, deadline and applied command
    /// and every command received, for a recording (reserved here for the
    /// whole run; `periods()` after it).
    pub fn keep_periods(&mut self) {
        self.periods = PeriodLog::with_capacity(self.scenario.steps() + 1);
    }

    pub fn periods(&self) -> &PeriodLog {
        &self.periods
    }

    /// Keeps a per-period timeline of tick lateness, round trip and misses
    /// (reserved here for the whole run; `deadlines().write_timeline_csv`).
    pub fn keep_timeline(&mut self) {
        self.deadlines.keep_timeline(self.scenario.steps() + 1);
    }

    pub fn deadlines(&self) -> &DeadlineRecord {
        &self.deadlines
    }

    /// What RT throttling means for this plant's waits (say it at start).
    pub fn throttling_note(&self) -> String {
        self.waiter.throttling_note()
    }

    /// Runs to the horizon, a failure, or a stop request; then tells the controller to finish.
    pub fn run(&mut self) -> Result<PlantReport, PlantError> {
        let steps = self.scenario.steps();
        let h = self.scenario.h;
        let period_ns = period_ns(self.scenario);
        self.waiter.restart_cpu_meter();
        let mut judge = PeriodJudge::new(self.scenario);
        let mut ending = Ending::Completed;
        let mut completed = 0u64;
        let start_ns = monotonic_ns() + 2_000_000;
        let mut seq = 0u64;
        let realtime = self.options.mode == LoopMode::Realtime;
        // Realtime: the wall and thread CPU clocks when the last period's
        // wait for its command ended, to measure the work from there (the
        // integration, the records) to the next tick.
        let mut waited: Option<(u64, u64)> = None;

        while seq <= steps as u64 {
            if stop_requested() {
                ending = Ending::Failed { t: seq as f64 * h };
                break;
            }
            let mut clock = PeriodClock {
                tick_ns: start_ns + seq * period_ns,
                ..PeriodClock::default()
            };
            if realtime {
                self.wait_for_tick(&mut clock, waited.take());
            }
            let m = self.driver.read_state();
            let Judged { mut row, diverged } = judge.judge(&m, self.driver.constraint_drift());
            let sigma = row.sigma;
            let last = seq == steps as u64;
            if last || diverged {
                self.record(row);
                if diverged {
                    ending = Ending::Failed { t: m.t };
                }
                break;
            }
            self.publish_state(seq, &m, &mut clock)?;

            let mut period = Period {
                seq,
                t: m.t,
                tick_lateness_ns: None,
                round_trip_ns: None,
                compute_ns: None,
                deadline_missed: false,
                machine_stall: false,
                applied: Applied::Nothing,
            };
            let answer = self.await_answer(seq, &m, &clock, &mut period, &mut waited);
            let u = match self.settle(seq, &m, answer, &mut period, &mut row) {
                Ok(u) => u,
                Err(stop) => {
                    self.periods.period(period);
                    self.record(row);
                    ending = stop;
                    break;
                }
            };
            self.periods.period(period);
            row.u = u;
            self.record(row);
            self.driver.apply_command(&u);
            self.last_u = u;
            completed += 1;
            if seq.is_multiple_of(self.mirror_every) {
                self.mirror(seq, m.t, sigma, &m.q, completed, None);
            }
            seq += 1;
        }
        self.finish(seq)?;
        Ok(self.report(seq, completed, ending, &judge))
    }

    /// Realtime: waits for the period's tick, after charging the work since
    /// the last period's wait for its command ended (`waited`: the wall and
    /// thread CPU clocks then); records the tick's lateness.
    fn wait_for_tick(&mut self, clock: &mut PeriodClock, waited: Option<(u64, u64)>) {
        let tick_ns = clock.tick_ns;
        clock.run_queue_ns = self.run_queue.waited_ns();
        let now = monotonic_ns();
        if let Some((from, cpu)) = waited {
            let cpu_ns = thread_cpu_ns().saturating_sub(cpu);
            self.waiter.worked(from, now, cpu_ns);
            self.deadlines.plant_work(from, now, tick_ns);
        }
        let waited_for_tick = now < tick_ns;
        clock.woke_ns = self.waiter.tick(tick_ns);
        clock.woke_cpu_ns = thread_cpu_ns();
        let lateness = clock.woke_ns.saturating_sub(tick_ns);
        self.tick_jitter.record(lateness);
        if waited_for_tick {
            self.tick_wake_up.record(lateness);
        }
        self.deadlines.tick(lateness);
    }

    /// Publishes the state `m` of period `seq`; its send and publish-end times go into `clock`.
    fn publish_state(
        &mut self,
        seq: u64,
        m: &Measurement,
        clock: &mut PeriodClock,
    ) -> Result<(), SendError> {
        let sent_ns = monotonic_ns();
        self.link.send(StateSample::EMPTY, |s| {
            s.seq = seq;
            s.t = m.t;
            s.sent_ns = sent_ns;
            s.n = m.q.len() as u32;
            s.m = self.sizes.m as u32;
            s.l = self.sizes.l as u32;
            s.q = m.q.padded();
            s.qd = m.qd.padded();
        })?;
        // Realtime: held off the CPU from the wake-up to the end of the
        // publish is a gap like one in a wait (a thread CPU clock read
        // is a system call, about 0.3 us).
        // The state is visible to the controller by the publish's end
        // (a stall inside it, charged to the thread or not, delays that).
        let published_ns = monotonic_ns();
        if self.options.mode == LoopMode::Realtime {
            let cpu_ns = thread_cpu_ns().saturating_sub(clock.woke_cpu_ns);
            self.waiter.worked(clock.woke_ns, published_ns, cpu_ns);
            // The run-queue wait that delayed the state: from before the
            // tick wait (its wake-up included) to the publish's end. One
            // pread, while the controller works. (A wait after it delays
            // nothing: an answer there by the plant's look is taken.)
            clock.run_queue_ns = clock
                .run_queue_ns
                .zip(self.run_queue.waited_ns())
                .map(|(before, now)| now.saturating_sub(before));
        }
        clock.sent_ns = sent_ns;
        clock.published_ns = published_ns;
        Ok(())
    }

    /// The command that answers the state of period `seq`, if one comes in
    /// time (lockstep: within the command timeout; realtime: by the
    /// deadline, which is judged here); its timing goes into `period`.
    fn await_answer(
        &mut self,
        seq: u64,
        m: &Measurement,
        clock: &PeriodClock,
        period: &mut Period,
        waited: &mut Option<(u64, u64)>,
    ) -> Option<CommandSample> {
        let PeriodClock {
            tick_ns,
            woke_ns,
            sent_ns,
            published_ns,
            ..
        } = *clock;
        let answer = match self.options.mode {
            LoopMode::Lockstep => self.await_lockstep(seq, m.t, sent_ns),
            LoopMode::Realtime => {
                let deadline =
                    tick_ns + (period_ns(self.scenario) as f64 * DEADLINE_FRACTION) as u64;
                let answer = self.await_realtime(seq, m.t, sent_ns, deadline);
                *waited = Some((monotonic_ns(), thread_cpu_ns()));
                self.deadlines.run_queue(clock.run_queue_ns);
                period.tick_lateness_ns = Some(woke_ns.saturating_sub(tick_ns));
                period.deadline_missed = answer.is_none();
                period.machine_stall = self.deadlines.period(
                    seq,
                    m.t,
                    tick_ns,
                    woke_ns,
                    sent_ns,
                    published_ns,
                    deadline,
                    answer.map(|(_, received_ns)| received_ns),
                    self.waiter.held_off_at(deadline),
                );
                answer
            }
        };
        if let Some((_, received_ns)) = answer {
            period.round_trip_ns = Some(received_ns.saturating_sub(sent_ns));
        }
        answer.map(|(command, _)| command)
    }

    /// What period `seq` applies, given its `answer`: the command's force
    /// (its diagnostics into `row`), else the late-command policy or the safe
    /// command (`period.applied` says which). Err: how the run ends here
    /// (the controller shut down; lockstep: a failed step, or no answer).
    fn settle(
        &mut self,
        seq: u64,
        m: &Measurement,
        answer: Option<CommandSample>,
        period: &mut Period,
        row: &mut Row,
    ) -> Result<Inputs, Ending> {
        if let Some(command) = answer.filter(|c| c.status == CommandStatus::Shutdown as u32) {
            eprintln!(
                "plant: the controller shut down (answering state {}); stopping at t = {:.3} s",
                command.seq, m.t
            );
            return Err(Ending::Failed { t: m.t });
        }
        if let Some(command) = answer {
            period.compute_ns = Some(command.compute_ns);
            self.last_compute_ns = command.compute_ns;
            self.last_status = command.status;
            self.periods.command(Received {
                period: seq,
                t: m.t,
                arrival: Arrival::InTime,
                command,
            });
        }
        let policies = self.scenario.control_loop;
        let (u, applied) = match answer {
            Some(command) => {
                self.controller_back(m.t);
                match self.usable(&command) {
                    Ok(u) => {
                        row.iterations = command.iterations;
                        row.residual = command.residual;
                        row.condition = command.condition;
                        (u, Applied::Command)
                    }
                    Err(Some(stop)) if self.options.mode == LoopMode::Lockstep => {
                        // Lockstep mirrors the in-process runner: a failed step ends the run.
                        return Err(stop);
                    }
                    Err(_) => (
                        self.safe(policies.safe_command),
                        Applied::Safe(policies.safe_command),
                    ),
                }
            }
            None if self.options.mode == LoopMode::Lockstep => {
                eprintln!(
                    "plant: no command for state {seq} within {:?}; stopping",
                    self.options.command_timeout
                );
                return Err(Ending::Failed { t: m.t });
            }
            None => {
                self.counters.deadline_misses += 1;
                if self.missed(m.t) {
                    (
                        self.safe(policies.safe_command),
                        Applied::Safe(policies.safe_command),
                    )
                } else {
                    (
                        self.safe(policies.late_command),
                        Applied::LatePolicy(policies.late_command),
                    )
                }
            }
        };
        period.applied = applied;
        Ok(u)
    }

    /// The run's report once its loop is over (`seq` periods, `completed`
    /// of them applied, `ending` how); the monitors learn how it ended.
    fn report(
        &self,
        seq: u64,
        completed: u64,
        mut ending: Ending,
        judge: &PeriodJudge,
    ) -> PlantReport {
        let h = self.scenario.h;
        if let (Some((t, condition)), Ending::Completed) = (self.counters.singular_seen, ending) {
            ending = Ending::Singular { t, condition };
        }
        let c = self.counters;
        let letter: Letter = judge.letter(ending);
        // The monitors learn how the run ended.
        let final_q = self.last_q;
        self.mirror(
            seq,
            seq as f64 * h,
            self.last_sigma,
            &final_q,
            completed,
            Some(letter),
        );
        PlantReport {
            scenario: self.scenario.name.clone(),
            sigma_unit: self.scenario.sigma_unit().to_string(),
            mode: self.options.mode.key().into(),
            letter: letter.to_string(),
            ending: describe(ending),
            steps: completed,
            final_sigma: self.last_sigma,
            tail_max_sigma: judge.tail_max_sigma(),
            max_drift: judge.max_drift(),
            deadline_misses: c.deadline_misses,
            late_commands: c.late,
            stale_commands: c.stale,
            out_of_sequence_commands: c.out_of_sequence,
            transport: self.link.transport().to_string(),
            refused_samples: self.link.refused_samples(),
            outages: self
                .outages
                .iter()
                .map(|o| OutageRecord {
                    start_t: o.start_t,
                    end_t: o.end_t,
                    periods: o.periods,
                    safe_command: self.scenario.control_loop.safe_command.key().to_string(),
                })
                .collect(),
            outages_not_itemised: c.outages_not_itemised,
            rejected_commands: c.rejected,
            failed_commands: c.failed,
            safe_applied: c.safe_applied,
            round_trip: self.round_trip.summary(),
            tick_jitter: (self.options.mode == LoopMode::Realtime)
                .then(|| self.tick_jitter.summary()),
            tick_wake_up: (self.options.mode == LoopMode::Realtime)
                .then(|| self.tick_wake_up.summary()),
            deadlines: (self.options.mode == LoopMode::Realtime).then(|| self.deadlines.summary()),
            waiting: self.waiter.summary(),
        }
    }

    /// Lockstep: the command answering `seq` and when it was received;
    /// duplicates and out-of-order ones are counted, never applied.
    fn await_lockstep(&mut self, seq: u64, t: f64, sent_ns: u64) -> Option<(CommandSample, u64)> {
        let deadline = sent_ns + self.options.command_timeout.as_nanos() as u64;
        let link = self.link;
        while let Some(command) = self.waiter.receive(link, deadline, None) {
            let received_ns = monotonic_ns();
            if command.seq == seq {
                self.round_trip.record(received_ns - sent_ns);
                return Some((command, received_ns));
            }
            if command.status == CommandStatus::Shutdown as u32 {
                return Some((command, received_ns));
            }
            self.counters.out_of_sequence += 1;
            self.periods.command(Received {
                period: seq,
                t,
                arrival: Arrival::OutOfSequence,
                command,
            });
        }
        None
    }

    /// Realtime: the command answering `seq` if it arrives before
    /// `deadline`, and when it was received.
    fn await_realtime(
        &mut self,
        seq: u64,
        t: f64,
        sent_ns: u64,
        deadline: u64,
    ) -> Option<(CommandSample, u64)> {
        let link = self.link;
        // The answer is due from the state's publication on: a pinned
        // SCHED_FIFO hybrid wait spins for it up to the deadline instead of
        // waking late from an event wait on a halted vCPU.
        while let Some(command) = self.waiter.receive(link, deadline, Some(sent_ns)) {
            let received_ns = monotonic_ns();
            if command.seq == seq {
                self.round_trip.record(received_ns - sent_ns);
                return Some((command, received_ns));
            }
            if command.status == CommandStatus::Shutdown as u32 {
                return Some((command, received_ns));
            }
            // (A peer's seq may be anything, u64::MAX too: no arithmetic on it.)
            let arrival = if seq.checked_sub(1) == Some(command.seq) {
                self.counters.late += 1;
                Arrival::Late
            } else {
                self.counters.stale += 1;
                Arrival::Stale
            };
            self.periods.command(Received {
                period: seq,
                t,
                arrival,
                command,
            });
        }
        None
    }

    /// The force a command carries, if the plant accepts it. Err carries how a
    /// lockstep run ends on it.
    fn usable(&mut self, command: &CommandSample) -> Result<Inputs, Option<Ending>> {
        let t = command.seq as f64 * self.scenario.h;
        match CommandStatus::from_code(command.status) {
            Some(CommandStatus::Ok) => {}
            Some(CommandStatus::Singular) => {
                self.counters.failed += 1;
                self.counters
                    .singular_seen
                    .get_or_insert((t, command.condition));
                return Err(Some(Ending::Singular {
                    t,
                    condition: command.condition,
                }));
            }
            _ => {
                self.counters.failed += 1;
                return Err(Some(Ending::Failed { t }));
            }
        }
        let limit = self.scenario.control_loop.actuator_limit;
        let l = self.sizes.l;
        let u = (command.l as usize == l && l <= MAX_L)
            .then(|| Inputs::from_slice(&command.u[..l]))
            .flatten();
        match u {
            Some(u) if u.iter().all(|x| x.is_finite() && x.abs() <= limit) => Ok(u),
            _ => {
                self.counters.rejected += 1;
                Err(None)
            }
        }
    }

    /// One mirror sample, when a monitor is attached. A failed publish is
    /// not the loop's business: it is dropped.
    fn mirror(&self, seq: u64, t: f64, sigma: f64, q: &[f64], steps: u64, letter: Option<Letter>) {
        let Some(mirror) = self.mirror.filter(|m| m.watched()) else {
            return;
        };
        let c = &self.counters;
        let _ = mirror.publish(|s: &mut MonitorSample| {
            s.seq = seq;
            s.t = t;
            s.sigma = sigma;
            s.steps = steps;
            s.total_steps = self.scenario.steps() as u64;
            s.deadline_misses = c.deadline_misses;
            s.machine_stalls = self.deadlines.machine_stalls();
            s.longest_miss_run = self.deadlines.longest_miss_run();
            s.outages = self.outages.len() as u64 + c.outages_not_itemised;
            s.rejected_commands = c.rejected;
            s.failed_commands = c.failed;
            s.safe_applied = c.safe_applied;
            s.compute_ns = self.last_compute_ns;
            self.round_trip.percentiles_ns(&mut s.round_trip_ns);
            self.tick_jitter.percentiles_ns(&mut s.tick_lateness_ns);
            s.round_trip_count = self.round_trip.count();
            s.tick_lateness_count = self.tick_jitter.count();
            s.realtime = (self.options.mode == LoopMode::Realtime) as u32;
            s.in_outage = (self.misses_in_row >= OUTAGE_AFTER_MISSES) as u32;
            s.command_status = self.last_status;
            s.letter = match letter {
                None => 0,
                Some(Letter::A) => 'A' as u32,
                Some(Letter::B) => 'B' as u32,
                Some(Letter::C) => 'C' as u32,
            };
            let n = q.len().min(s.q.len());
            s.n = n as u32;
            s.q[..n].copy_from_slice(&q[..n]);
            let l = self.last_u.len().min(s.u.len());
            s.l = l as u32;
            s.u[..l].copy_from_slice(&self.last_u[..l]);
            s.sent_ns = monotonic_ns();
        });
    }

    fn record(&mut self, row: Row) {
        self.last_sigma = row.sigma;
        self.last_q = row.q;
        if self.options.record_trace {
            self.trace.push(&row);
        }
    }

    /// Realtime: one more missed deadline at plant time `t`; true while in an outage.
    fn missed(&mut self, t: f64) -> bool {
        self.misses_in_row += 1;
        if self.misses_in_row < OUTAGE_AFTER_MISSES {
            return false;
        }
        if self.misses_in_row == OUTAGE_AFTER_MISSES {
            // No write here: the outage goes to storage reserved up front,
            // and `OutageRecord::notice` says it on stderr after the run.
            let start_t = t - (OUTAGE_AFTER_MISSES - 1) as f64 * self.scenario.h;
            if self.outages.len() < MAX_OUTAGES {
                self.outages.push(Outage {
                    start_t,
                    end_t: None,
                    periods: OUTAGE_AFTER_MISSES,
                });
            } else {
                self.counters.outages_not_itemised += 1;
            }
        } else if let Some(o) = self.outages.last_mut().filter(|o| o.end_t.is_none()) {
            o.periods += 1;
        }
        true
    }

    /// A command arrived in time at plant time `t`: an outage, if any, is over.
    fn controller_back(&mut self, t: f64) {
        if self.misses_in_row >= OUTAGE_AFTER_MISSES {
            if let Some(o) = self.outages.last_mut().filter(|o| o.end_t.is_none()) {
                o.end_t = Some(t);
            }
        }
        self.misses_in_row = 0;
    }

    fn safe(&mut self, which: SafeCommand) -> Inputs {
        self.counters.safe_applied += 1;
        match which {
            SafeCommand::HoldLast => self.last_u,
            SafeCommand::Zero => Inputs::zeros(self.sizes.l),
            SafeCommand::Gravity => self.gravity_u,
        }
    }

    /// Tells the controller the run is over.
    fn finish(&self, seq: u64) -> Result<(), SendError> {
        self.link.send(StateSample::EMPTY, |s| {
            s.seq = seq;
            s.status = PlantStatus::Finished as u32;
            s.sent_ns = monotonic_ns();
        })
    }
}

/// The control period in nanoseconds.
pub fn period_ns(scenario: &Scenario) -> u64 {
    (scenario.h * 1e9).round() as u64
}

pub fn describe(ending: Ending) -> String {
    match ending {
        Ending::Completed => "completed".into(),
        Ending::Singular { t, condition } => {
            format!("singular system at t = {t:.3} s (condition {condition:.1e})")
        }
        Ending::Failed { t } => format!("stopped at t = {t:.3} s"),
    }
}

fn metres() -> String {
    "m".into()
}

/// " m", " rad", or nothing for a unitless sigma.
pub fn unit_suffix(unit: &str) -> String {
    if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    }
}

impl std::fmt::Display for PlantReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "plant: {} ({}): letter {}, {}, {} steps",
            self.scenario, self.mode, self.letter, self.ending, self.steps
        )?;
        writeln!(
            f,
            "  final |sigma| {:.3e}{u}, tail max |sigma| {:.3e}{u}, max constraint drift {:.1e}",
            self.final_sigma.abs(),
            self.tail_max_sigma,
            self.max_drift,
            u = unit_suffix(&self.sigma_unit)
        )?;
        writeln!(
            f,
            "  deadline misses {}, late {}, stale {}, out of sequence {}, rejected {}, failed {}, safe command applied {}",
            self.deadline_misses,
            self.late_commands,
            self.stale_commands,
            self.out_of_sequence_commands,
            self.rejected_commands,
            self.failed_commands,
            self.safe_applied
        )?;
        for o in &self.outages {
            writeln!(f, "  {o}")?;
        }
        if self.outages_not_itemised > 0 {
            writeln!(f, "  {} more outages", self.outages_not_itemised)?;
        }
        writeln!(f, "  {}", self.round_trip)?;
        for j in [&self.tick_jitter, &self.tick_wake_up]
            .into_iter()
            .flatten()
        {
            writeln!(f, "  {j}")?;
        }
        if let Some(d) = &self.deadlines {
            writeln!(f, "  {d}")?;
        }
        writeln!(f, "  {}", self.waiting)?;
        if self.refused_samples > 0 {
            writeln!(
                f,
                "  {} samples refused over {} (not the controller's: another sender, size, type or loop)",
                self.refused_samples, self.transport
            )?;
        }
        Ok(())
    }
}

impl OutageRecord {
    /// What the plant says on stderr about this outage after the run (the
    /// loop itself makes no write: see `PlantLoop::missed`).
    pub fn notice(&self) -> String {
        let mut text = format!(
            "plant: no command for {OUTAGE_AFTER_MISSES} periods since t = {:.3} s: \
             the controller was taken as gone; the safe command ({}) was applied",
            self.start_t, self.safe_command
        );
        match self.end_t {
            Some(end) => text.push_str(&format!(
                " until a controller answered again at t = {end:.3} s after {} periods",
                self.periods
            )),
            None => text.push_str(&format!(
                " to the end of the run ({} periods)",
                self.periods
            )),
        }
        text
    }
}

impl std::fmt::Display for OutageRecord {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "controller outage from t = {:.3} s ", self.start_t)?;
        match self.end_t {
            Some(end) => write!(f, "to t = {end:.3} s")?,
            None => write!(f, "to the end of the run")?,
        }
        write!(
            f,
            ": {} periods, safe command `{}` after the first {OUTAGE_AFTER_MISSES}",
            self.periods, self.safe_command
        )
    }
}
