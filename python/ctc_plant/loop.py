"""The plant's periodic loop (plant/src/serve.rs PlantLoop::run) around a driver.

The loop publishes state i with seq = i and waits for its answer:

* lockstep applies only the command answering i (others are counted as out
  of sequence, never applied) and ends when a step fails, as the in-process
  runner does;
* realtime applies a command only if it arrives before 0.8 h after its tick
  (a later one for the previous state is late, an older one stale), and the
  scenario's late command stands in otherwise; after 10 misses in a row the
  controller is taken as gone (an outage) and the safe command applies;
* a command that is not ok, of the wrong size, not finite or beyond the
  actuator limit is not applied (the safe command is);
* the run ends with a state of status Finished; a controller's Shutdown
  command ends it early.

The plan is what the loop needs of the scenario: `name`, `mode`, `h`,
`horizon`, `steps`, `n`, `m`, `l`, `late_command`, `safe_command`,
`actuator_limit`, `gravity_command` and `sigma(q, t, seq)` (the servo error
the letter is judged on; the largest row by magnitude for several outputs).
The driver has `read_state() -> (t, q, qd)`, `apply_command(u)` and
`constraint_drift()`; both run inside the period, so keep them bounded.
"""

from __future__ import annotations

import gc
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .link import STOP, PlantLink, monotonic_ns
from .samples import (
    MAX_L,
    PLANT_FINISHED,
    PLANT_RUNNING,
    STATUS_OK,
    STATUS_REJECTED_INPUT,
    STATUS_SHUTDOWN,
    STATUS_SINGULAR,
    CommandSample,
)

DEADLINE_FRACTION = 0.8
OUTAGE_AFTER_MISSES = 10
SIGMA_TOLERANCE = 1e-3
STATE_BOUND = 1e6
TAIL_FRACTION = 0.2
# The loop starts this long after the peer connected (room for the first state).
START_DELAY_NS = 2_000_000

FAULTS = ("nan-q", "wrong-sequence", "wrong-size", "wrong-type-name")


@dataclass
class Counters:
    deadline_misses: int = 0
    late_commands: int = 0
    stale_commands: int = 0
    out_of_sequence_commands: int = 0
    rejected_commands: int = 0
    failed_commands: int = 0
    safe_applied: int = 0
    # --fault: states corrupted on purpose, and how the controller answered them.
    faults_injected: int = 0
    fault_answers_rejected: int = 0
    fault_answers_unexpected: int = 0
    fault_answers_missing: int = 0


@dataclass
class Row:
    t: float
    q: np.ndarray
    qd: np.ndarray
    sigma: float
    u: np.ndarray
    iterations: int = 0
    residual: float = math.nan
    condition: float = math.nan


@dataclass
class PlantLoop:
    plan: object
    driver: object
    link: PlantLink
    command_timeout: float
    fault: str | None = None
    fault_every: int = 100
    # Realtime: spin for the answer (else wait on the controller's event).
    spin: bool = True
    counters: Counters = field(default_factory=Counters)
    rows: list = field(default_factory=list)
    # Realtime: the periods of controller silence, as the Rust plant lists them.
    outages: list = field(default_factory=list)
    # Per answered state: from its send to the answer's arrival (ns).
    round_trips: list = field(default_factory=list)
    # Realtime: how late the plant woke for each tick (ns).
    wake_ups: list = field(default_factory=list)
    # Keep every period's record and every command received (for a recording).
    record: bool = False
    periods: list = field(default_factory=list)
    commands: list = field(default_factory=list)

    def __post_init__(self):
        self.last_u = np.zeros(self.plan.l)
        self.gravity_u = np.asarray(self.plan.gravity_command, dtype=float)
        self.misses_in_row = 0

    def safe(self, which: str) -> np.ndarray:
        self.counters.safe_applied += 1
        if which == "hold-last":
            return self.last_u.copy()
        if which == "zero":
            return np.zeros(self.plan.l)
        return self.gravity_u.copy()

    def corrupts(self, seq: int) -> bool:
        """The states `--fault nan-q|wrong-sequence` corrupts: the middle of every fault_every."""
        return self.fault in ("nan-q", "wrong-sequence") and seq % self.fault_every == self.fault_every // 2

    def run(self) -> dict:
        # No cyclic garbage collection inside the loop: a collection walks
        # every object alive (the rows kept for the CSV grow each period)
        # and would stall a period by milliseconds late in a long run.
        collecting = gc.isenabled()
        gc.disable()
        try:
            return self._run()
        finally:
            if collecting:
                gc.enable()

    def _run(self) -> dict:
        s = self.plan
        steps = s.steps
        period_ns = round(s.h * 1e9)
        realtime = s.mode == "realtime"
        tail_start = s.horizon * (1.0 - TAIL_FRACTION)
        tail_max_sigma = 0.0
        max_drift = 0.0
        ending = ("completed", None)
        singular_seen = None
        completed = 0
        start_ns = monotonic_ns() + START_DELAY_NS
        seq = 0
        while seq <= steps:
            if STOP.requested:
                ending = ("failed", seq * s.h)
                break
            tick_ns = start_ns + seq * period_ns
            if realtime:
                woke = wait_for_tick(tick_ns)
                self.wake_ups.append(woke - tick_ns)
            t, q, qd = self.driver.read_state()
            sigma = s.sigma(q, t, seq)
            max_drift = max(max_drift, self.driver.constraint_drift())
            if t >= tail_start - 1e-12:
                tail_max_sigma = max(tail_max_sigma, abs(sigma))
            row = Row(t, q, qd, sigma, np.full(s.l, math.nan))
            # The period as a recording keeps it (shared/src/periods.rs Period).
            period = {
                "seq": seq,
                "t": t,
                "tick_lateness_ns": max(woke - tick_ns, 0) if realtime else None,
                "round_trip_ns": None,
                "compute_ns": None,
                "deadline_missed": False,
                "machine_stall": False,
                "applied": "none",
            }
            diverged = not all(abs(x) <= STATE_BOUND for x in np.concatenate([q, qd]))
            if seq == steps or diverged:
                self.keep(row, period)
                if diverged:
                    ending = ("failed", t)
                break
            corrupt = self.corrupts(seq)
            sent_seq = seq - 1 if corrupt and self.fault == "wrong-sequence" else seq
            sent_ns = monotonic_ns()

            def fill(sample, t=t, q=q, qd=qd):
                sample.seq = sent_seq
                sample.t = t
                sample.sent_ns = sent_ns
                sample.n = s.n
                sample.status = PLANT_RUNNING
                sample.m = s.m
                sample.l = s.l
                for i in range(s.n):
                    sample.q[i] = q[i]
                    sample.qd[i] = qd[i]
                if corrupt and self.fault == "nan-q":
                    sample.q[min(1, s.n - 1)] = math.nan

            self.link.send(fill)
            if corrupt:
                self.counters.faults_injected += 1
            if realtime:
                deadline = tick_ns + int(period_ns * DEADLINE_FRACTION)
                answer = self.await_realtime(seq, sent_seq, t, deadline)
            else:
                answer = self.await_lockstep(seq, sent_seq, t, sent_ns)
            if answer is not None:
                self.round_trips.append(monotonic_ns() - sent_ns)
                period["round_trip_ns"] = self.round_trips[-1]
                period["compute_ns"] = answer.compute_ns
            elif realtime:
                period["deadline_missed"] = True
                # The plant itself was past the deadline when it woke or published.
                period["machine_stall"] = max(woke, sent_ns) >= deadline
            if answer is not None and answer.status == STATUS_SHUTDOWN:
                print(
                    f"plant: the controller shut down (answering state {answer.seq}); stopping at t = {t:.3f} s",
                    file=sys.stderr,
                )
                self.keep(row, period)
                ending = ("failed", t)
                break
            if corrupt:
                # A state corrupted on purpose: the controller must answer it
                # with rejected-input and no force; the loop goes on with the
                # safe command (a run of the Rust plant would count it as failed).
                if answer is None:
                    self.counters.fault_answers_missing += 1
                elif (
                    answer.status == STATUS_REJECTED_INPUT
                    and answer.l == 0
                    and all(x == 0.0 for x in answer.u)
                ):
                    self.counters.fault_answers_rejected += 1
                else:
                    self.counters.fault_answers_unexpected += 1
                u = self.safe(s.safe_command)
                period["applied"] = f"safe:{s.safe_command}"
            elif answer is not None:
                self.controller_back(t)
                u, stop = self.usable(answer)
                if u is not None:
                    row.iterations, row.residual, row.condition = answer.iterations, answer.residual, answer.condition
                    period["applied"] = "command"
                elif stop is not None and not realtime:
                    # Lockstep mirrors the in-process runner: a failed step ends the run.
                    self.keep(row, period)
                    ending = stop
                    break
                else:
                    if stop is not None and stop[0] == "singular" and singular_seen is None:
                        singular_seen = stop
                    u = self.safe(s.safe_command)
                    period["applied"] = f"safe:{s.safe_command}"
            elif not realtime:
                print(f"plant: no command for state {seq} within {self.command_timeout} s; stopping", file=sys.stderr)
                self.keep(row, period)
                ending = ("failed", t)
                break
            else:
                self.counters.deadline_misses += 1
                outage = self.missed(t)
                u = self.safe(s.safe_command if outage else s.late_command)
                period["applied"] = f"safe:{s.safe_command}" if outage else f"late:{s.late_command}"
            row.u = u
            self.keep(row, period)
            self.driver.apply_command(u)
            self.last_u = u
            completed += 1
            seq += 1
        self.link.send(lambda sample: finish(sample, seq))
        if singular_seen is not None and ending[0] == "completed":
            ending = singular_seen
        if ending[0] == "singular":
            letter = "C"
        elif ending[0] == "failed":
            letter = "B"
        else:
            letter = "A" if tail_max_sigma < SIGMA_TOLERANCE else "B"
        describe = {
            "completed": lambda: "completed",
            "failed": lambda: f"stopped at t = {ending[1]:.3f} s",
            "singular": lambda: f"singular system at t = {ending[1]:.3f} s",
        }[ending[0]]()
        return {
            "scenario": s.name,
            "mode": s.mode,
            "letter": letter,
            "ending": describe,
            "steps": completed,
            "final_sigma": self.rows[-1].sigma if self.rows else math.nan,
            "tail_max_sigma": tail_max_sigma,
            "max_drift": max_drift,
            **self.counters.__dict__,
        }

    def keep(self, row: Row, period: dict) -> None:
        """The period's trace row, and its record when the run is recorded."""
        self.rows.append(row)
        if self.record:
            self.periods.append(period)

    def received(self, period: int, t: float, arrival: str, command: CommandSample) -> None:
        """A command that arrived while the plant waited on state `period` (recorded runs)."""
        if self.record:
            self.commands.append({"period": period, "t": t, "arrival": arrival, "command": command})

    def await_lockstep(self, period: int, seq: int, t: float, sent_ns: int) -> CommandSample | None:
        """The command answering seq; others are counted as out of sequence, never applied."""
        deadline = sent_ns + int(self.command_timeout * 1e9)
        while True:
            command = self.link.receive_until(deadline, spin=False)
            if command is None:
                return None
            if command.seq == seq or command.status == STATUS_SHUTDOWN:
                self.received(period, t, "in-time", command)
                return command
            self.received(period, t, "out-of-sequence", command)
            self.counters.out_of_sequence_commands += 1

    def await_realtime(self, period: int, seq: int, t: float, deadline: int) -> CommandSample | None:
        """The command answering seq if it arrives before the deadline; late and stale ones are counted."""
        while True:
            command = self.link.receive_until(deadline, spin=self.spin)
            if command is None:
                return None
            if command.seq == seq or command.status == STATUS_SHUTDOWN:
                self.received(period, t, "in-time", command)
                return command
            if command.seq + 1 == seq:
                self.received(period, t, "late", command)
                self.counters.late_commands += 1
            else:
                self.received(period, t, "stale", command)
                self.counters.stale_commands += 1

    def usable(self, command: CommandSample):
        """(u, None) when the plant accepts the command; (None, how a lockstep run ends) otherwise."""
        t = command.seq * self.plan.h
        if command.status == STATUS_SINGULAR:
            self.counters.failed_commands += 1
            return None, ("singular", t)
        if command.status != STATUS_OK:
            self.counters.failed_commands += 1
            return None, ("failed", t)
        l = self.plan.l
        if command.l != l or l > MAX_L:
            self.counters.rejected_commands += 1
            return None, None
        u = np.array(command.u[:l])
        if not all(math.isfinite(x) and abs(x) <= self.plan.actuator_limit for x in u):
            self.counters.rejected_commands += 1
            return None, None
        return u, None

    def missed(self, t: float) -> bool:
        """One more missed deadline; true while in an outage."""
        self.misses_in_row += 1
        if self.misses_in_row == OUTAGE_AFTER_MISSES:
            start = t - (OUTAGE_AFTER_MISSES - 1) * self.plan.h
            print(
                f"plant: no command for {OUTAGE_AFTER_MISSES} periods since t = {start:.3f} s: the controller "
                f"is taken as gone; applying the safe command ({self.plan.safe_command})",
                file=sys.stderr,
            )
            self.outages.append(
                {"start_t": start, "end_t": None, "periods": 0, "safe_command": self.plan.safe_command}
            )
        if self.misses_in_row >= OUTAGE_AFTER_MISSES:
            self.outages[-1]["periods"] = self.misses_in_row
        return self.misses_in_row >= OUTAGE_AFTER_MISSES

    def controller_back(self, t: float) -> None:
        if self.misses_in_row >= OUTAGE_AFTER_MISSES:
            self.outages[-1]["end_t"] = t
        self.misses_in_row = 0


def finish(sample, seq: int) -> None:
    """Tells the controller the run is over."""
    sample.seq = seq
    sample.status = PLANT_FINISHED
    sample.sent_ns = monotonic_ns()


def wait_for_tick(tick_ns: int, margin_ns: int = 300_000) -> int:
    """Sleeps until shortly before the tick, then spins to it; the time it returned (ns)."""
    while True:
        now = monotonic_ns()
        remaining = tick_ns - now
        if remaining <= 0:
            return now
        if remaining > margin_ns:
            time.sleep((remaining - margin_ns) / 1e9)
