//! The controller process loop: receive a state, step the controller,
//! publish the command that answers it. Nothing here allocates per cycle
//! beyond what the transport does (see BENCHMARKS.md).

use ctc_shared::classify::within_bounds;
use ctc_shared::latency::{Latency, LatencySummary};
use ctc_shared::rt::{monotonic_ns, stop_requested, thread_cpu_ns};
use ctc_shared::sample::{CommandSample, CommandStatus, PlantStatus, StateSample, MAX_N};
use ctc_shared::transport::{ControllerEndpoint, ControllerLink, SendError};
use ctc_shared::wait::{Arrivals, WaitSummary, Waiter};
use ctc_shared::Sizes;

use crate::command::{Command, Controller, StepError};
use crate::slow::{SlowCycle, SlowCycles};
use ctc_shared::schedstat::{RunQueueLog, RunQueueMeter};

/// Why the controller loop ended.
#[derive(Debug, PartialEq, Eq)]
pub enum Exit {
    /// The plant said the run is over.
    Finished,
    /// SIGINT or SIGTERM.
    Stopped,
    /// No state arrived for the timeout: the plant is gone.
    PlantSilent,
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct ControllerReport {
    pub cycles: u64,
    pub rejected_inputs: u64,
    /// States whose sequence number repeated or went back (a plant's bug):
    /// answered with `rejected-input` and no force, never stepped on.
    #[serde(default)]
    pub out_of_sequence_states: u64,
    pub failed_steps: u64,
    pub compute: LatencySummary,
    pub wake_up: LatencySummary,
    /// How the controller waited, and its CPU use.
    pub waiting: WaitSummary,
    /// Samples that reached the controller but were not its plant's (zenoh:
    /// another sender, a wrong size, type or loop): dropped.
    #[serde(default)]
    pub refused_samples: u64,
    /// Realtime: cycles answered more than a tenth of a period after their state.
    #[serde(default)]
    pub slow_cycles: SlowCycles,
    /// Realtime: the stretches in which the loop thread waited on a run
    /// queue for more than 20 us (schedstat), for the plant's misses to be
    /// judged by the kernel's evidence.
    #[serde(default)]
    pub run_queue: RunQueueLog,
}

pub struct ControllerLoop<'a, C: Controller, L: ControllerEndpoint = ControllerLink> {
    controller: C,
    /// The model's sizes: a state of another n is rejected.
    sizes: Sizes,
    link: &'a L,
    /// Exit when no state arrives for this long (ns).
    state_timeout_ns: u64,
    pub compute: Latency,
    pub wake_up: Latency,
    cycles: u64,
    rejected: u64,
    failed: u64,
    out_of_sequence: u64,
    /// The sequence number of the last state served.
    last_seq: u64,
    /// Whether a state was served yet (`last_seq` means something).
    served_any: bool,
    waiter: Waiter,
    /// When the next state is due (known once the period is, see `period`).
    arrivals: Option<Arrivals>,
    slow: SlowCycles,
    /// Realtime: the loop thread's run-queue waits, read after each answer
    /// (opened by `run`, on the loop's thread).
    run_queue: RunQueueMeter,
    /// The states come on a schedule (`Arrivals::expected_next`): a realtime
    /// loop. Only then does a cycle keep its CPU clock and run-queue
    /// records; in lockstep the next state follows the answer within
    /// microseconds, and those system calls (about 2 us a cycle) would
    /// delay it.
    scheduled: bool,
    /// When the last answer was published (realtime), by the wall and the
    /// thread CPU clock.
    answered_ns: u64,
    answered_cpu_ns: u64,
}

impl<'a, C: Controller, L: ControllerEndpoint> ControllerLoop<'a, C, L> {
    pub fn new(
        controller: C,
        sizes: Sizes,
        link: &'a L,
        state_timeout: std::time::Duration,
    ) -> Self {
        ControllerLoop {
            controller,
            sizes,
            link,
            state_timeout_ns: state_timeout.as_nanos() as u64,
            compute: Latency::new("controller compute"),
            wake_up: Latency::new("controller wake-up"),
            cycles: 0,
            rejected: 0,
            failed: 0,
            out_of_sequence: 0,
            last_seq: 0,
            served_any: false,
            waiter: Waiter::for_endpoint(link, None),
            arrivals: None,
            slow: SlowCycles::new(),
            run_queue: RunQueueMeter::default(),
            scheduled: false,
            answered_ns: 0,
            answered_cpu_ns: 0,
        }
    }

    /// The control period h (s): hybrid waits then sleep until shortly
    /// before each state is due, and every wait paces itself to it.
    pub fn period(mut self, h: f64) -> Self {
        let period_ns = (h * 1e9).round() as u64;
        self.waiter = Waiter::for_endpoint(self.link, Some(period_ns));
        self.arrivals = Some(Arrivals::new(period_ns));
        self
    }

    /// What RT throttling means for this controller's waits (say it at start).
    pub fn throttling_note(&self) -> String {
        self.waiter.throttling_note()
    }

    /// Serves states until the plant finishes, goes silent, or a signal arrives.
    pub fn run(&mut self) -> Result<Exit, SendError> {
        self.waiter.restart_cpu_meter();
        if self.waiter.period_ns().is_some() {
            self.run_queue = RunQueueMeter::of_this_thread();
        }
        let link = self.link;
        // Realtime: the wall and thread CPU clocks when the last answer went
        // out, to measure the bookkeeping from there to the next wait.
        let mut answered_cpu: Option<(u64, u64)> = None;
        loop {
            let expected = self.arrivals.as_ref().and_then(Arrivals::expected_next);
            self.scheduled = expected.is_some();
            let wait_from = monotonic_ns();
            if let Some((answered, cpu)) = answered_cpu.take() {
                let cpu_ns = thread_cpu_ns().saturating_sub(cpu);
                self.waiter.worked(answered, wait_from, cpu_ns);
            }
            let Some(state) =
                self.waiter
                    .receive(link, monotonic_ns() + self.state_timeout_ns, expected)
            else {
                if stop_requested() {
                    self.shut_down()?;
                    return Ok(Exit::Stopped);
                }
                return Ok(Exit::PlantSilent);
            };
            if state.status == PlantStatus::Finished as u32 {
                return Ok(Exit::Finished);
            }
            let via_event = self.waiter.returned_from_event();
            self.waiter.received_sample_published_at(state.sent_ns);
            let received = monotonic_ns();
            self.wake_up.record(received.saturating_sub(state.sent_ns));
            let served = self.serve(&state)?;
            if self.scheduled {
                // One pread (about 1 us), after the answer, off its path:
                // a stretch is one cycle, the wait and the step.
                self.run_queue.mark(monotonic_ns());
            }
            // Only with a schedule (realtime): lockstep has no deadlines (a
            // peer on the same core preempts the bookkeeping every cycle
            // there), and its report stays small.
            if let (Some(h), Some(expected_ns)) = (self.waiter.period_ns(), expected) {
                let cycle = SlowCycle {
                    seq: state.seq,
                    published_ns: state.sent_ns,
                    wait_from_ns: wait_from,
                    expected_ns,
                    received_ns: received,
                    via_event,
                    answered_ns: self.answered_ns,
                };
                self.slow.observe(cycle, h / 10);
                answered_cpu = Some((self.answered_ns, self.answered_cpu_ns));
            }
            if served {
                if let Some(arrivals) = &mut self.arrivals {
                    arrivals.observe(state.seq, state.sent_ns);
                }
                self.last_seq = state.seq;
                self.served_any = true;
            }
            if stop_requested() {
                self.shut_down()?;
                return Ok(Exit::Stopped);
            }
        }
    }

    /// True when `seq` repeats or goes back behind the last state served.
    /// States may skip ahead (realtime: the newest one wins); seq 0 always
    /// starts a run again (a plant restarted on the loop).
    pub fn out_of_sequence(&self, seq: u64) -> bool {
        self.served_any && seq != 0 && seq <= self.last_seq
    }

    /// One cycle: step on the state, publish the answer. False when the
    /// state was out of sequence (answered with `rejected-input`, not stepped on).
    #[inline]
    pub fn serve(&mut self, state: &StateSample) -> Result<bool, SendError> {
        self.cycles += 1;
        if self.out_of_sequence(state.seq) {
            self.out_of_sequence += 1;
            // Timed like a step (one compute sample per cycle).
            self.compute.record(0);
            let seq = state.seq;
            self.link.send(CommandSample::EMPTY, |c| {
                c.seq = seq;
                c.status = CommandStatus::RejectedInput as u32;
                c.residual = f64::NAN;
                c.condition = f64::NAN;
            })?;
            if self.scheduled {
                self.answered_cpu_ns = thread_cpu_ns();
            }
            self.answered_ns = monotonic_ns();
            return Ok(false);
        }
        // On a schedule only (where deadlines are): a system call, about 0.3 us.
        let realtime = self.scheduled;
        let cpu_start = if realtime { thread_cpu_ns() } else { 0 };
        let start = monotonic_ns();
        let result = step_on(&mut self.controller, self.sizes, state);
        let compute_ns = monotonic_ns() - start;
        self.compute.record(compute_ns);
        match &result {
            Err(StepError::NonFiniteInput) => self.rejected += 1,
            Err(_) => self.failed += 1,
            Ok(_) => {}
        }
        let answer = reply(state.seq, compute_ns, &result);
        let sent = self.link.send(CommandSample::EMPTY, |c| *c = answer);
        // Held off the CPU inside the step or the publish: a gap like one
        // in a wait (the plant's deadline may fall in it).
        if realtime {
            self.answered_cpu_ns = thread_cpu_ns();
            self.answered_ns = monotonic_ns();
            let cpu_ns = self.answered_cpu_ns.saturating_sub(cpu_start);
            self.waiter.worked(start, self.answered_ns, cpu_ns);
        }
        sent.map(|()| true)
    }

    /// Tells the plant that no more commands follow (a clean stop, not a crash).
    fn shut_down(&self) -> Result<(), SendError> {
        let seq = self.last_seq;
        self.link.send(CommandSample::EMPTY, |c| {
            c.seq = seq;
            c.status = CommandStatus::Shutdown as u32;
        })
    }

    pub fn report(&self) -> ControllerReport {
        ControllerReport {
            cycles: self.cycles,
            rejected_inputs: self.rejected,
            out_of_sequence_states: self.out_of_sequence,
            failed_steps: self.failed,
            compute: self.compute.summary(),
            wake_up: self.wake_up.summary(),
            waiting: self.waiter.summary(),
            refused_samples: self.link.refused_samples(),
            slow_cycles: self.slow.clone(),
            run_queue: self.run_queue.log().clone(),
        }
    }
}

impl std::fmt::Display for ControllerReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "controller: {} cycles, {} rejected inputs, {} out-of-sequence states, {} failed steps",
            self.cycles, self.rejected_inputs, self.out_of_sequence_states, self.failed_steps
        )?;
        writeln!(f, "  {}", self.compute)?;
        writeln!(f, "  {}", self.wake_up)?;
        writeln!(f, "  {}", self.waiting)?;
        if self.slow_cycles.count() > 0 {
            writeln!(
                f,
                "  {} cycles answered more than a tenth of a period after their state (itemised in the report)",
                self.slow_cycles.count()
            )?;
        }
        if self.refused_samples > 0 {
            writeln!(
                f,
                "  {} samples refused (not the plant's: another sender, size, type or loop)",
                self.refused_samples
            )?;
        }
        Ok(())
    }
}

/// The controller's step on one state as the controller process takes it:
/// a state of another n, with a non-finite time or entry, or beyond the
/// model's bounds is not stepped on (`NonFiniteInput`).
#[inline]
pub fn step_on<C: Controller>(
    controller: &mut C,
    sizes: Sizes,
    state: &StateSample,
) -> Result<Command, StepError> {
    let n = sizes.n;
    let usable = state.n as usize == n
        && n <= MAX_N
        && state.t.is_finite()
        && within_bounds(&state.q[..n], &state.qd[..n]);
    if usable {
        controller.step(&state.q[..n], &state.qd[..n], state.t)
    } else {
        Err(StepError::NonFiniteInput)
    }
}

/// The command sample answering state `seq` with a step's result, as the
/// controller process publishes it: a command, or a failure status with no
/// force (l = 0, u zeroed).
#[inline]
pub fn reply(seq: u64, compute_ns: u64, result: &Result<Command, StepError>) -> CommandSample {
    let mut c = CommandSample::EMPTY;
    c.seq = seq;
    c.compute_ns = compute_ns;
    match *result {
        Ok(command) => {
            c.l = command.u.len() as u32;
            c.status = CommandStatus::Ok as u32;
            c.iterations = command.diagnostics.iterations;
            c.rank = command.diagnostics.rank;
            c.residual = command.diagnostics.residual;
            c.condition = command.diagnostics.condition;
            c.u = command.u.padded();
        }
        Err(error) => {
            let (status, condition, iterations, residual) = match error {
                StepError::Singular { condition } => {
                    (CommandStatus::Singular, condition, 0, f64::NAN)
                }
                StepError::NotConverged {
                    iterations,
                    residual,
                } => (CommandStatus::NotConverged, f64::NAN, iterations, residual),
                StepError::NonFiniteInput => (CommandStatus::RejectedInput, f64::NAN, 0, f64::NAN),
                StepError::NonFiniteOutput => (CommandStatus::SolverFailure, f64::NAN, 0, f64::NAN),
            };
            c.status = status as u32;
            c.iterations = iterations;
            c.residual = residual;
            c.condition = condition;
        }
    }
    c
}
