"""The loop's sequence rules (ctc_plant.loop), driven through a scripted peer:
a link whose controller answers each state as the test says. The real
iceoryx2 link is exercised by the Rust tests (tests/tests/python_driver.rs,
tests/tests/mujoco_plant.rs) against the Rust controller."""

import math
from types import SimpleNamespace

import numpy as np

from ctc_plant.loop import OUTAGE_AFTER_MISSES, PlantLoop
from ctc_plant.samples import STATUS_OK, STATUS_SHUTDOWN, CommandSample, StateSample


def plan(steps=20, mode="lockstep", limit=math.inf):
    return SimpleNamespace(
        name="test", mode=mode, h=0.001, horizon=steps * 0.001, steps=steps, n=1, m=0, l=1,
        late_command="hold-last", safe_command="zero", actuator_limit=limit, gravity_command=[0.0],
        sigma=lambda q, t, seq: 0.0,
    )


class Integrator:
    """x' = u: the applied inputs are the trajectory."""

    def __init__(self):
        self.x, self.t, self.applied = 0.0, 0.0, []

    def read_state(self):
        return self.t, np.array([self.x]), np.array([0.0])

    def apply_command(self, u):
        self.applied.append(float(u[0]))
        self.x += float(u[0])
        self.t += 0.001

    def constraint_drift(self):
        return 0.0


class ScriptedLink:
    """The controller's answers to state seq: `answer(seq)` gives a list of commands (or none)."""

    def __init__(self, answer):
        self.answer, self.queue, self.sent = answer, [], []

    def send(self, fill):
        sample = StateSample()
        fill(sample)
        self.sent.append(sample.seq)
        self.queue = list(self.answer(sample.seq)) if sample.status == 0 else []

    def receive_until(self, deadline_ns, spin):
        return self.queue.pop(0) if self.queue else None


def command(seq, u=1.0, status=STATUS_OK):
    c = CommandSample(seq=seq, l=1, status=status)
    c.u[0] = u
    return c


def run(p, answer):
    driver = Integrator()
    loop = PlantLoop(p, driver, ScriptedLink(answer), command_timeout=0.01)
    return loop, loop.run(), driver.applied


def test_lockstep_applies_only_the_answer_to_the_waiting_state():
    loop, report, applied = run(plan(), lambda seq: [command(seq - 1, 9.0), command(seq, 1.0)])
    assert report["letter"] == "A" and report["steps"] == 20
    assert applied == [1.0] * 20
    assert report["out_of_sequence_commands"] == 20
    assert loop.link.sent == list(range(20)) + [20]  # and the Finished state


def test_lockstep_without_an_answer_stops_the_run():
    _, report, applied = run(plan(), lambda seq: [] if seq == 5 else [command(seq)])
    assert report["letter"] == "B" and report["steps"] == 5 and len(applied) == 5


def test_realtime_misses_apply_the_late_command_then_an_outage_the_safe_one():
    silent = range(3, 3 + OUTAGE_AFTER_MISSES + 2)
    loop, report, applied = run(plan(mode="realtime"), lambda seq: [] if seq in silent else [command(seq, 2.0)])
    assert report["deadline_misses"] == len(silent)
    # hold-last for the first nine misses, zero once the controller is taken as gone.
    assert applied[3 : 3 + OUTAGE_AFTER_MISSES - 1] == [2.0] * (OUTAGE_AFTER_MISSES - 1)
    assert applied[3 + OUTAGE_AFTER_MISSES - 1 : 3 + len(silent)] == [0.0] * 3
    assert len(loop.outages) == 1
    assert loop.outages[0]["periods"] == len(silent) and loop.outages[0]["safe_command"] == "zero"
    assert math.isclose(loop.outages[0]["start_t"], 0.003) and math.isclose(loop.outages[0]["end_t"], 0.015)


def test_realtime_late_and_stale_answers_are_counted_not_applied():
    def answer(seq):
        return [command(seq - 1, 5.0), command(seq - 3, 7.0), command(seq, 1.0)] if seq >= 3 else [command(seq, 1.0)]

    _, report, applied = run(plan(mode="realtime"), answer)
    assert applied == [1.0] * 20
    assert report["late_commands"] == 17 and report["stale_commands"] == 17


def test_a_command_beyond_the_actuator_limit_is_refused_for_the_safe_one():
    _, report, applied = run(plan(limit=1.5), lambda seq: [command(seq, 3.0 if seq == 4 else 1.0)])
    assert report["rejected_commands"] == 1 and report["safe_applied"] == 1
    assert applied[4] == 0.0 and applied[5] == 1.0


def test_a_shutdown_command_ends_the_run():
    _, report, applied = run(plan(), lambda seq: [command(seq, status=STATUS_SHUTDOWN)] if seq == 7 else [command(seq)])
    assert report["letter"] == "B" and report["steps"] == 7 and len(applied) == 7
