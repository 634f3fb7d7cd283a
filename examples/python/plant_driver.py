#!/usr/bin/env python3
"""A ctc plant driver in Python: the plant end of a ctc control loop.

It speaks the loop exactly as the Rust `plant` process does (plant/src/serve.rs,
shared/src/transport.rs), with the official iceoryx2 Python package:

* the four services of loop NAME: `ctc/NAME/state` (StateSample.v2, published
  here), `ctc/NAME/command` (CommandSample.v2, received here), and the events
  `ctc/NAME/state-ready` (notified here) and `ctc/NAME/command-ready`;
* publish-subscribe configured for a control loop: latest value only
  (subscriber buffer 1, no history, safe overflow), one publisher, one subscriber;
* the samples as ctypes structures with the Rust types' layout and iceoryx2
  type names, so that the services the Rust controller created open (and the
  Rust controller opens the ones created here);
* the loop identity as service attributes (model, coordinates, sizes, h, the
  model's parameters and their FNV-1a hash): open-then-create, a peer with
  another scenario or other model parameters is refused, as in Rust;
* the sequence discipline: state i carries seq = i; lockstep applies only the
  command answering i (others are counted as out of sequence), realtime
  applies a command only before 0.8 h after its tick (a late or stale one is
  counted), and the scenario's late and safe commands stand in otherwise;
* the end of a run: a state with status Finished; a controller's Shutdown
  command ends the run.

The plant itself is a small simulator of the scenario's model (numpy): the
paper's benchmark chain (`[model] kind = "chain"`, absolute or relative
coordinates, any of its four tasks, `[plant.model]` overrides), integrated the
way the Rust plant integrates it (index-1 KKT dynamics, RK4 sub-steps with u
held, projection onto phi = 0 and phi_q q' = 0). It reads what it needs from
the scenario file; other model kinds are refused with the field that says so.
For hardware, replace `ChainSimulator` by a class with the same three methods
(`read_state`, `apply_command`, `constraint_drift`): see `HardwareDriver`.

    python3 -m pip install iceoryx2==0.10.0 numpy
    python3 examples/python/plant_driver.py scenarios/canonical.toml --loop-name cell7 &
    ./target/release/controller scenarios/canonical.toml --loop-name cell7

Exit codes as the Rust plant's: 0 done, 1 runtime failure, 2 bad input (file
or arguments), 3 refused to connect, 4 no controller within --connect-timeout.
"""

from __future__ import annotations

import argparse
import ctypes
import decimal
import math
import signal
import struct
import sys
import time
import tomllib
from dataclasses import dataclass, field

import numpy as np

# ---------------------------------------------------------------------------
# The samples (shared/src/sample.rs and shared/src/capacity.rs).

MAX_N = 32  # descriptor coordinates
MAX_M = 16  # geometric constraints
MAX_L = 8  # inputs

PLANT_RUNNING = 0
PLANT_FINISHED = 1

COMMAND_STATUS = {
    0: "ok",
    1: "singular",
    2: "not-converged",
    3: "rejected-input",
    4: "solver-failure",
    5: "shutdown",
}
STATUS_OK = 0
STATUS_SINGULAR = 1
STATUS_REJECTED_INPUT = 3
STATUS_SHUTDOWN = 5


class StateSample(ctypes.Structure):
    """`ctc::StateSample.v2`: the measured state of the plant at one sample."""

    _fields_ = [
        ("seq", ctypes.c_uint64),  # sample index i (t = i h)
        ("t", ctypes.c_double),  # plant time (s)
        ("sent_ns", ctypes.c_uint64),  # CLOCK_MONOTONIC when sent (ns)
        ("n", ctypes.c_uint32),  # valid entries in q and qd
        ("status", ctypes.c_uint32),  # PLANT_RUNNING or PLANT_FINISHED
        ("m", ctypes.c_uint32),
        ("l", ctypes.c_uint32),
        ("q", ctypes.c_double * MAX_N),
        ("qd", ctypes.c_double * MAX_N),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name the Rust type registers (#[type_name])."""
        return "ctc::StateSample.v2"


class CommandSample(ctypes.Structure):
    """`ctc::CommandSample.v2`: the controller's answer to one state."""

    _fields_ = [
        ("seq", ctypes.c_uint64),  # the seq of the state it answers
        ("compute_ns", ctypes.c_uint64),
        ("l", ctypes.c_uint32),  # valid entries in u: 0 unless the status is ok
        ("status", ctypes.c_uint32),  # a COMMAND_STATUS code
        ("iterations", ctypes.c_uint32),
        ("rank", ctypes.c_uint32),
        ("residual", ctypes.c_double),
        ("condition", ctypes.c_double),
        ("u", ctypes.c_double * MAX_L),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name the Rust type registers (#[type_name])."""
        return "ctc::CommandSample.v2"


def malformed_state_sample(kind: str) -> type:
    """A state sample type that is wrong on purpose (`--fault wrong-size|wrong-type-name`)."""
    if kind == "wrong-size":
        fields = [f for f in StateSample._fields_ if f[0] not in ("q", "qd")]
        fields += [("q", ctypes.c_double * (MAX_N - 1)), ("qd", ctypes.c_double * (MAX_N - 1))]
        name = StateSample.type_name()
    else:
        fields = list(StateSample._fields_)
        name = "ctc::StateSample.v1"
    return type("StateSample", (ctypes.Structure,), {"_fields_": fields, "type_name": staticmethod(lambda: name)})


def layout_toml() -> str:
    """Size, alignment, field offsets and type name of both samples, as TOML."""
    lines = []
    for cls in (StateSample, CommandSample):
        lines.append(f"[{cls.__name__}]")
        lines.append(f'type_name = "{cls.type_name()}"')
        lines.append(f"size = {ctypes.sizeof(cls)}")
        lines.append(f"alignment = {ctypes.alignment(cls)}")
        lines.append(f"[{cls.__name__}.offsets]")
        for name, _ in cls._fields_:
            lines.append(f"{name} = {getattr(cls, name).offset}")
        lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# The scenario: what this driver needs from the file (the Rust side checks
# the rest; a misread value shows as an identity mismatch at connection).


class BadScenario(Exception):
    """A scenario this driver cannot run; the message names the field."""


CHAIN_DEFAULTS = {"m1": 1.0, "m2": 1.0, "m3": 1.0, "k": 100.0, "d": 10.0, "l23": 0.5, "g": 9.81}
CHAIN_KEYS = ["m1", "m2", "m3", "k", "d", "l23", "g"]  # the order of ModelSpec::parameters

# (row S of sigma = S q - w zd, weight w), shared/src/model/chain.rs ChainTask::servo_row.
SERVO_ROWS = {
    ("absolute", "collocated"): ([1.0, 0.0, 0.0], 1.0),
    ("relative", "collocated"): ([1.0, 0.0, 0.0], 1.0),
    ("absolute", "non-collocated-1"): ([0.0, 1.0, 0.0], 1.0),
    ("relative", "non-collocated-1"): ([1.0, 1.0, 0.0], 1.0),
    ("absolute", "non-collocated-2"): ([0.0, 0.0, 1.0], 1.0),
    ("relative", "non-collocated-2"): ([1.0, 1.0, 1.0], 1.0),
    ("absolute", "general"): ([1.0, 1.0, 0.0], 2.0),
    ("relative", "general"): ([2.0, 1.0, 0.0], 2.0),
}


@dataclass
class Trajectory:
    kind: str
    values: dict

    def position(self, t: float) -> float:
        v = self.values
        if self.kind == "quintic":
            x = min(max((t - v.get("start", 0.0)) / v["duration"], 0.0), 1.0)
            return v["from"] + (v["to"] - v["from"]) * x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)
        if self.kind == "sine":
            return v.get("offset", 0.0) + v["amplitude"] * math.sin(math.tau * v["frequency"] * t)
        return v["value"]  # constant


@dataclass
class Scenario:
    name: str
    coordinates: str
    model: dict  # the parameters the controller believes ([model])
    plant_model: dict  # the parameters this plant simulates ([model] + [plant.model])
    servo_row: list
    servo_weight: float
    trajectory: Trajectory
    h: float
    horizon: float
    initial_sigma: float
    initial_q: list | None
    initial_qd: list | None
    substeps: int
    mode: str
    late_command: str
    safe_command: str
    actuator_limit: float
    n: int = 3
    m: int = 1
    l: int = 1

    @property
    def steps(self) -> int:
        return round(self.horizon / self.h)

    def sigma(self, q: np.ndarray, t: float) -> float:
        """The servo error S q - w zd(t)."""
        s = 0.0
        for j, c in enumerate(self.servo_row):
            s += c * q[j]
        return s - self.servo_weight * self.trajectory.position(t)


def _number(table: dict, key: str, where: str, default: float | None = None) -> float:
    value = table.get(key, default)
    if value is None:
        raise BadScenario(f"field `{where}.{key}` is missing")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BadScenario(f"field `{where}.{key}` = {value!r}: must be a number")
    return float(value)


def load_scenario(path: str, mode: str | None) -> Scenario:
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except OSError as e:
        raise BadScenario(f"cannot read it: {e}") from e
    except tomllib.TOMLDecodeError as e:
        raise BadScenario(f"not TOML: {e}") from e
    model = raw.get("model", {})
    kind = model.get("kind")
    if kind != "chain":
        raise BadScenario(
            f'field `model.kind` = {kind!r}: this driver simulates the chain (kind = "chain") only; '
            "the crane and the N-mass chain run on the Rust plant"
        )
    coordinates = model.get("coordinates")
    if coordinates not in ("absolute", "relative"):
        raise BadScenario(f'field `model.coordinates` = {coordinates!r}: must be "absolute" or "relative"')
    params = {k: _number(model, k, "model", CHAIN_DEFAULTS[k]) for k in CHAIN_KEYS}
    overrides = raw.get("plant", {}).get("model", {})
    for key in overrides:
        if key not in CHAIN_KEYS:
            raise BadScenario(f"field `plant.model.{key}`: not a parameter of the chain ({', '.join(CHAIN_KEYS)})")
    plant_params = dict(params)
    plant_params.update({k: _number(overrides, k, "plant.model") for k in overrides})
    task = raw.get("task", {}).get("kind")
    if (coordinates, task) not in SERVO_ROWS:
        raise BadScenario(f"field `task.kind` = {task!r}: not a task of the chain")
    row, weight = SERVO_ROWS[(coordinates, task)]
    traj = raw.get("trajectory", {})
    tkind = traj.get("kind")
    needed = {"quintic": ["from", "to", "duration"], "sine": ["amplitude", "frequency"], "constant": ["value"]}
    if tkind not in needed:
        raise BadScenario(f"field `trajectory.kind` = {tkind!r}: this driver knows quintic, sine and constant")
    tvalues = {k: _number(traj, k, "trajectory") for k in needed[tkind]}
    for k in ("start", "offset"):
        if k in traj:
            tvalues[k] = _number(traj, k, "trajectory")
    timing = raw.get("timing", {})
    h = _number(timing, "h", "timing")
    horizon = _number(timing, "horizon", "timing")
    initial = raw.get("initial", {})
    loop = raw.get("loop", {})
    chosen_mode = mode or loop.get("mode", "lockstep")
    if chosen_mode not in ("lockstep", "realtime"):
        raise BadScenario(f"loop mode {chosen_mode!r}: must be lockstep or realtime")
    commands = ("hold-last", "zero", "gravity")
    for key in ("late_command", "safe_command"):
        if loop.get(key, "hold-last") not in commands:
            raise BadScenario(f"field `loop.{key}` = {loop[key]!r}: must be one of {', '.join(commands)}")
    limit = _number(loop, "actuator_limit", "loop", math.inf)
    substeps = raw.get("plant", {}).get("substeps", 4)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= 10_000:
        raise BadScenario(f"field `plant.substeps` = {substeps!r}: must be an integer between 1 and 10000")
    return Scenario(
        name=raw.get("name", path.rsplit("/", 1)[-1].removesuffix(".toml")),
        coordinates=coordinates,
        model=params,
        plant_model=plant_params,
        servo_row=row,
        servo_weight=weight,
        trajectory=Trajectory(tkind, tvalues),
        h=h,
        horizon=horizon,
        initial_sigma=_number(initial, "sigma", "initial", 0.0),
        initial_q=initial.get("q"),
        initial_qd=initial.get("qd"),
        substeps=substeps,
        mode=chosen_mode,
        late_command=loop.get("late_command", "hold-last"),
        safe_command=loop.get("safe_command", "hold-last"),
        actuator_limit=limit,
    )


# ---------------------------------------------------------------------------
# The chain's equations (shared/src/model/chain.rs): M q'' + K q + D q' = Q + H u
# with the rod phi = A q + b = 0.


@dataclass
class LinearModel:
    mass: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    applied: np.ndarray
    input: np.ndarray
    constraint_matrix: np.ndarray
    constraint_offset: np.ndarray


def chain_model(p: dict, coordinates: str) -> LinearModel:
    k, d, g = p["k"], p["d"], p["g"]
    H = np.array([[1.0], [0.0], [0.0]])
    if coordinates == "absolute":
        return LinearModel(
            np.diag([p["m1"], p["m2"], p["m3"]]),
            np.array([[k, -k, 0.0], [-k, k, 0.0], [0.0, 0.0, 0.0]]),
            np.array([[d, -d, 0.0], [-d, d, 0.0], [0.0, 0.0, 0.0]]),
            np.array([-p["m1"] * g, -p["m2"] * g, -p["m3"] * g]),
            H,
            np.array([[0.0, 1.0, -1.0]]),
            np.array([-p["l23"]]),
        )
    m23 = p["m2"] + p["m3"]
    m123 = p["m1"] + m23
    m3 = p["m3"]
    return LinearModel(
        np.array([[m123, m23, m3], [m23, m23, m3], [m3, m3, m3]]),
        np.array([[0.0, 0.0, 0.0], [0.0, k, 0.0], [0.0, 0.0, 0.0]]),
        np.array([[0.0, 0.0, 0.0], [0.0, d, 0.0], [0.0, 0.0, 0.0]]),
        np.array([-m123 * g, -m23 * g, -m3 * g]),
        H,
        np.array([[0.0, 0.0, 1.0]]),
        np.array([p["l23"]]),
    )


def rest_configuration(p: dict, coordinates: str) -> np.ndarray:
    """The chain at rest with the spring at its static deflection and z1 = 0, in the coordinates."""
    z2 = -(p["m2"] + p["m3"]) * p["g"] / p["k"]
    z = np.array([0.0, z2, z2 - p["l23"]])
    if coordinates == "absolute":
        return z
    return np.array([z[0], z[1] - z[0], z[2] - z[1]])


def initial_state(s: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Scenario::initial_state: the rest configuration translated rigidly to sigma(0)."""
    qd = np.array(s.initial_qd, dtype=float) if s.initial_qd is not None else np.zeros(s.n)
    if s.initial_q is not None:
        return np.array(s.initial_q, dtype=float), qd
    base = rest_configuration(s.model, s.coordinates)
    direction = np.array([1.0, 1.0, 1.0] if s.coordinates == "absolute" else [1.0, 0.0, 0.0])
    slope = sum(c * d for c, d in zip(s.servo_row, direction))
    shift = (s.initial_sigma - s.sigma(base, 0.0)) / slope
    return base + direction * shift, qd


def gravity_compensation(s: Scenario) -> np.ndarray:
    """The input that holds the rest configuration: [H -phi_q^T][u; lambda] = C - Q (least squares)."""
    model = chain_model(s.model, s.coordinates)
    q = rest_configuration(s.model, s.coordinates)
    a = np.hstack([model.input, -model.constraint_matrix.T])
    rhs = model.stiffness @ q - model.applied
    x = np.linalg.solve(a.T @ a, a.T @ rhs)
    return x[: s.l]


# ---------------------------------------------------------------------------
# The simulator: the Rust plant's path (plant/src/integrator.rs, simulator.rs).

POSITION_TOLERANCE = 1e-14
PROJECTION_ITERATIONS = 8
START_PROJECTIONS = 16
START_DRIFT = 1e-12


class ChainSimulator:
    """A plant driver around a simulated chain: read_state, apply_command, constraint_drift."""

    def __init__(self, s: Scenario):
        self.model = chain_model(s.plant_model, s.coordinates)
        self.n, self.m = self.model.mass.shape[0], self.model.constraint_matrix.shape[0]
        # M and phi_q are constant: the KKT matrix [M phi_q^T; phi_q 0] is factored once.
        kkt = np.zeros((self.n + self.m, self.n + self.m))
        kkt[: self.n, : self.n] = self.model.mass
        kkt[: self.n, self.n :] = self.model.constraint_matrix.T
        kkt[self.n :, : self.n] = self.model.constraint_matrix
        self.kkt_inverse = np.linalg.inv(kkt)
        self.h = s.h
        self.substeps = s.substeps
        self.step = 0
        q, qd = initial_state(s)
        self.q, self.qd = q.copy(), qd.copy()
        self._project()
        self.drift = self._drift()
        for _ in range(START_PROJECTIONS):
            if self.drift <= START_DRIFT or math.isnan(self.drift):
                break
            self._project()
            self.drift = self._drift()

    def _solve(self, top: np.ndarray, bottom: np.ndarray) -> np.ndarray:
        return self.kkt_inverse @ np.concatenate([top, bottom])

    def _acceleration(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray) -> np.ndarray:
        # Affine constraints: gamma = d/dt(phi_q) q' = 0.
        model = self.model
        force = model.applied - (model.stiffness @ q + model.damping @ qd) + model.input @ u
        return self._solve(force, np.zeros(self.m))[: self.n]

    def _project(self) -> None:
        """Mass-weighted projection onto phi = 0 and phi_q q' = 0."""
        a, b = self.model.constraint_matrix, self.model.constraint_offset
        zeros = np.zeros(self.n)
        for _ in range(PROJECTION_ITERATIONS):
            phi = b + a @ self.q
            if np.max(np.abs(phi)) <= POSITION_TOLERANCE:
                break
            self.q = self.q + self._solve(zeros, -phi)[: self.n]
        self.qd = self.qd + self._solve(zeros, -(a @ self.qd))[: self.n]

    def _drift(self) -> float:
        a, b = self.model.constraint_matrix, self.model.constraint_offset
        return float(max(np.max(np.abs(b + a @ self.q)), np.max(np.abs(a @ self.qd))))

    def _rk4_step(self, u: np.ndarray, dt: float) -> None:
        q, qd = self.q, self.qd
        k1q, k1v = qd, self._acceleration(q, qd, u)
        q2, v2 = q + 0.5 * dt * k1q, qd + 0.5 * dt * k1v
        k2q, k2v = v2, self._acceleration(q2, v2, u)
        q3, v3 = q + 0.5 * dt * k2q, qd + 0.5 * dt * k2v
        k3q, k3v = v3, self._acceleration(q3, v3, u)
        q4, v4 = q + dt * k3q, qd + dt * k3v
        k4q, k4v = v4, self._acceleration(q4, v4, u)
        self.q = q + dt / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
        self.qd = qd + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        self._project()

    # The driver interface -------------------------------------------------

    def read_state(self) -> tuple[float, np.ndarray, np.ndarray]:
        """The measured descriptor state now: (t, q, q')."""
        return self.step * self.h, self.q.copy(), self.qd.copy()

    def apply_command(self, u: np.ndarray) -> None:
        """Applies u, held for one period (the simulator advances one period)."""
        dt = self.h / self.substeps
        for _ in range(self.substeps):
            self._rk4_step(u, dt)
        self.step += 1
        self.drift = self._drift()

    def constraint_drift(self) -> float:
        """max(|phi(q)|, |phi_q q'|) now."""
        return self.drift


# The template for a rig: a class with the same three methods, given to
# PlantLoop in main() instead of ChainSimulator; the loop stays as it is.
# read_state and apply_command run inside the period: keep them bounded and
# non-blocking; n and the coordinate set must be the scenario's.
#
#     class MyRig:
#         def __init__(self, scenario):
#             self.encoders, self.amplifier = open_encoders(), open_amplifier()
#
#         def read_state(self):
#             t, q, qd = self.encoders.sample()  # n positions, n velocities
#             return t, np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
#
#         def apply_command(self, u):
#             self.amplifier.set_force(u[0])
#
#         def constraint_drift(self):
#             return 0.0  # unknown on hardware


# ---------------------------------------------------------------------------
# The loop identity (shared/src/transport.rs LoopIdentity).


def rust_display(x: float) -> str:
    """f64 as Rust's `{}` prints it: the shortest string that reads back, never an exponent."""
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    text = repr(x)
    if "e" in text or "E" in text:
        text = format(decimal.Decimal(text), "f")
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return text


def parameter_hash(params: dict) -> str:
    """ModelSpec::parameter_hash: 64-bit FNV-1a over each key and the value's bits (little endian)."""
    h = 0xCBF29CE484222325
    for key in CHAIN_KEYS:
        for byte in key.encode() + struct.pack("<d", params[key]):
            h ^= byte
            h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def parameter_string(params: dict) -> str:
    return ";".join(f"model.{k}={rust_display(params[k])}" for k in CHAIN_KEYS)


def identity_entries(s: Scenario) -> list[tuple[str, str]]:
    """The structure both ends must share (LoopIdentity::entries)."""
    return [
        ("model", "chain"),
        ("coordinates", s.coordinates),
        ("sizes", f"n={s.n},m={s.m},l={s.l}"),
        ("h", rust_display(s.h)),
    ]


def parameter_differences(ours: dict, theirs: str) -> list[str]:
    """LoopIdentity::differences against a peer's `model-parameters` attribute."""
    mine = [(f"model.{k}", rust_display(ours[k])) for k in CHAIN_KEYS]
    other = [tuple(kv.split("=", 1)) for kv in theirs.split(";") if "=" in kv]
    out = []
    for key, value in mine:
        found = [v for k, v in other if k == key]
        if not found:
            out.append(f"{key} is absent there, {value} here")
        elif found[0] != value:
            out.append(f"{key} is {found[0]} there, {value} here")
    for key, value in other:
        if not any(k == key for k, _ in mine):
            out.append(f"{key} is {value} there, absent here")
    return out


def identity_toml(s: Scenario) -> str:
    """The attributes this plant defines when it creates the loop's services, as TOML."""
    lines = [f'{key} = "{value}"' for key, value in identity_entries(s)]
    lines.append(f'model-parameters = "{parameter_string(s.plant_model)}"')
    lines.append(f'model-hash = "{parameter_hash(s.plant_model)}"')
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------
# The transport (shared/src/transport.rs LinkBuilder::plant).


class Refused(Exception):
    """The loop refused this plant (exit code 3)."""


def monotonic_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class PlantLink:
    """The plant's end of a loop: publishes states, receives commands."""

    def __init__(self, iox2, loop_name: str, scenario: Scenario, state_type: type = StateSample):
        self.iox2 = iox2
        self.loop_name = loop_name
        self.scenario = scenario
        self.model_differences: list[str] = []
        iox2.set_log_level(iox2.LogLevel.Error)
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(f"ctc-plant-{loop_name}"))
            # SIGINT/SIGTERM are ours: the loop stops at the next period (see main).
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        state, command, state_ready, command_ready = (
            f"ctc/{loop_name}/state",
            f"ctc/{loop_name}/command",
            f"ctc/{loop_name}/state-ready",
            f"ctc/{loop_name}/command-ready",
        )
        self.tx_service, peer = self._pubsub(state, state_type)
        self.rx_service, _ = self._pubsub(command, CommandSample)
        if peer is not None and peer[0]:
            differences, allows = peer
            if not allows:
                raise Refused(
                    f"loop `{loop_name}`: the peer's model has other parameters ({', '.join(differences)}); "
                    "start the controller with --allow-model-mismatch to run a plant that differs on purpose"
                )
            self.model_differences = differences

        def taken(e: Exception) -> Refused:
            return Refused(f"loop `{loop_name}` already has a plant ({e})")

        try:
            self.publisher = self.tx_service.publisher_builder().create()
            self.subscriber = self.rx_service.subscriber_builder().create()
            self.state_ready = self._event(state_ready)
            self.notifier = self.state_ready.notifier_builder().create()
            self.listener = self._event(command_ready).listener_builder().create()
        except (iox2.PublisherCreateError, iox2.SubscriberCreateError) as e:
            raise taken(e) from e
        except (iox2.NotifierCreateError, iox2.ListenerCreateError) as e:
            raise taken(e) from e

    def _attributes_specifier(self):
        iox2 = self.iox2
        s = self.scenario
        spec = iox2.AttributeSpecifier.new()
        extra = [
            ("model-parameters", parameter_string(s.plant_model)),
            ("model-hash", parameter_hash(s.plant_model)),
            # Only a controller may accept another model; a plant never says so.
            ("creator-allows-model-mismatch", "false"),
        ]
        for key, value in identity_entries(s) + extra:
            spec = spec.define(iox2.AttributeKey.new(key), iox2.AttributeValue.new(value))
        return spec

    def _attributes_verifier(self):
        iox2 = self.iox2
        v = iox2.AttributeVerifier.new()
        for key, value in identity_entries(self.scenario):
            v = v.require(iox2.AttributeKey.new(key), iox2.AttributeValue.new(value))
        return v

    def _builder(self, name: str, sample_type: type):
        # control_loop_service: latest value only, one publisher, one subscriber.
        return (
            self.node.service_builder(self.iox2.ServiceName.new(name))
            .publish_subscribe(sample_type)
            .subscriber_max_buffer_size(1)
            .history_size(0)
            .enable_safe_overflow(True)
            .max_publishers(1)
            .max_subscribers(1)
        )

    @staticmethod
    def _attribute(service, key: str, iox2) -> str | None:
        values = service.attributes.key_values(iox2.AttributeKey.new(key))
        return values[0].to_string() if values else None

    def _pubsub(self, name: str, sample_type: type):
        """Opens the loop's service (verifying the structure) or creates it with our attributes."""
        iox2 = self.iox2
        for _ in range(100):
            try:
                service = self._builder(name, sample_type).open_with_attributes(self._attributes_verifier())
                theirs = self._attribute(service, "model-parameters", iox2) or ""
                allows = self._attribute(service, "creator-allows-model-mismatch", iox2) == "true"
                return service, (parameter_differences(self.scenario.plant_model, theirs), allows)
            except iox2.PublishSubscribeOpenError as e:
                reason = str(e)
                if reason == "DoesNotExist":
                    try:
                        return self._builder(name, sample_type).create_with_attributes(
                            self._attributes_specifier()
                        ), None
                    except iox2.PublishSubscribeCreateError as c:
                        if str(c) in ("AlreadyExists", "IsBeingCreatedByAnotherInstance"):
                            time.sleep(0.002)
                            continue
                        raise Refused(f"iceoryx2: create service `{name}`: {c}") from c
                if reason == "IncompatibleAttributes":
                    theirs = self._builder(name, sample_type).open()
                    differences = []
                    for key, ours in identity_entries(self.scenario):
                        value = self._attribute(theirs, key, iox2) or "(none)"
                        if value != ours:
                            differences.append(f"{key} is {value} there, {ours} here")
                    raise Refused(
                        f"loop `{self.loop_name}`: the peer runs a different scenario: {', '.join(differences)}"
                    ) from e
                if reason == "IncompatibleTypes":
                    raise Refused(
                        f"loop `{self.loop_name}`: service `{name}` carries another sample type than "
                        f"`{sample_type.type_name()}` of {ctypes.sizeof(sample_type)} bytes, alignment "
                        f"{ctypes.alignment(sample_type)} (type name, size or alignment differ)"
                    ) from e
                if reason in ("InternalFailure", "ServiceInCorruptedState"):
                    # A service another instance is still creating reads as corrupt briefly.
                    time.sleep(0.002)
                    continue
                raise Refused(f"iceoryx2: open service `{name}`: {reason}") from e
        raise Refused(f"iceoryx2: open or create service `{name}`: gave up after 100 attempts")

    def _event(self, name: str):
        return (
            self.node.service_builder(self.iox2.ServiceName.new(name))
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .open_or_create()
        )

    def peer_connected(self) -> bool:
        return (
            self.tx_service.dynamic_config.number_of_subscribers > 0
            and self.rx_service.dynamic_config.number_of_publishers > 0
        )

    def wait_for_peer(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not self.peer_connected():
            if time.monotonic() > end or STOP.requested:
                return False
            time.sleep(0.0002)
        return True

    def send(self, fill) -> None:
        """Loans a sample, writes it in place, sends it and notifies the controller."""
        sample = self.publisher.loan_uninit()
        payload = sample.payload().contents
        ctypes.memset(ctypes.addressof(payload), 0, ctypes.sizeof(payload))
        fill(payload)
        sample.assume_init().send()
        if self.state_ready.dynamic_config.number_of_listeners > 0:
            self.notifier.notify()

    def try_receive(self) -> CommandSample | None:
        """The newest command that arrived, if any (older ones are dropped), as a copy."""
        newest = None
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                return newest
            newest = CommandSample.from_buffer_copy(sample.payload().contents)

    def receive_until(self, deadline_ns: int, spin: bool) -> CommandSample | None:
        """Waits for the next command until the CLOCK_MONOTONIC deadline: spinning, or on the event."""
        while True:
            command = self.try_receive()
            if command is not None:
                return command
            now = monotonic_ns()
            if now >= deadline_ns or STOP.requested:
                return None
            if not spin:
                # Bounded naps so that a stop request is seen promptly.
                nap = min(deadline_ns - now, 50_000_000)
                self.listener.timed_wait(self.iox2.Duration.from_nanos(nap))


# ---------------------------------------------------------------------------
# The loop (plant/src/serve.rs PlantLoop::run).

DEADLINE_FRACTION = 0.8
OUTAGE_AFTER_MISSES = 10
SIGMA_TOLERANCE = 1e-3
STATE_BOUND = 1e6
TAIL_FRACTION = 0.2


class Stop:
    requested = False


STOP = Stop()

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
    outages: int = 0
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
    scenario: Scenario
    driver: object
    link: PlantLink
    command_timeout: float
    fault: str | None = None
    fault_every: int = 100
    counters: Counters = field(default_factory=Counters)
    rows: list = field(default_factory=list)

    def __post_init__(self):
        self.last_u = np.zeros(self.scenario.l)
        self.gravity_u = gravity_compensation(self.scenario)
        self.misses_in_row = 0

    def safe(self, which: str) -> np.ndarray:
        self.counters.safe_applied += 1
        if which == "hold-last":
            return self.last_u.copy()
        if which == "zero":
            return np.zeros(self.scenario.l)
        return self.gravity_u.copy()

    def corrupts(self, seq: int) -> bool:
        """The states `--fault nan-q|wrong-sequence` corrupts: the middle of every fault_every."""
        return self.fault in ("nan-q", "wrong-sequence") and seq % self.fault_every == self.fault_every // 2

    def run(self) -> dict:
        s = self.scenario
        steps = s.steps
        period_ns = round(s.h * 1e9)
        realtime = s.mode == "realtime"
        tail_start = s.horizon * (1.0 - TAIL_FRACTION)
        tail_max_sigma = 0.0
        max_drift = 0.0
        ending = ("completed", None)
        singular_seen = None
        completed = 0
        start_ns = monotonic_ns() + 2_000_000
        seq = 0
        while seq <= steps:
            if STOP.requested:
                ending = ("failed", seq * s.h)
                break
            tick_ns = start_ns + seq * period_ns
            if realtime:
                wait_for_tick(tick_ns)
            t, q, qd = self.driver.read_state()
            sigma = s.sigma(q, t)
            max_drift = max(max_drift, self.driver.constraint_drift())
            if t >= tail_start - 1e-12:
                tail_max_sigma = max(tail_max_sigma, abs(sigma))
            row = Row(t, q, qd, sigma, np.full(s.l, math.nan))
            diverged = not all(abs(x) <= STATE_BOUND for x in np.concatenate([q, qd]))
            if seq == steps or diverged:
                self.rows.append(row)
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
                    sample.q[1] = math.nan

            self.link.send(fill)
            if corrupt:
                self.counters.faults_injected += 1
            if realtime:
                deadline = tick_ns + int(period_ns * DEADLINE_FRACTION)
                answer = self.await_realtime(sent_seq, deadline)
            else:
                answer = self.await_lockstep(sent_seq, sent_ns)
            if answer is not None and answer.status == STATUS_SHUTDOWN:
                print(
                    f"plant: the controller shut down (answering state {answer.seq}); stopping at t = {t:.3f} s",
                    file=sys.stderr,
                )
                self.rows.append(row)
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
            elif answer is not None:
                self.controller_back()
                u, stop = self.usable(answer)
                if u is not None:
                    row.iterations, row.residual, row.condition = answer.iterations, answer.residual, answer.condition
                elif stop is not None and not realtime:
                    # Lockstep mirrors the in-process runner: a failed step ends the run.
                    self.rows.append(row)
                    ending = stop
                    break
                else:
                    if stop is not None and stop[0] == "singular" and singular_seen is None:
                        singular_seen = stop
                    u = self.safe(s.safe_command)
            elif not realtime:
                print(f"plant: no command for state {seq} within {self.command_timeout} s; stopping", file=sys.stderr)
                self.rows.append(row)
                ending = ("failed", t)
                break
            else:
                self.counters.deadline_misses += 1
                u = self.safe(s.safe_command if self.missed(t) else s.late_command)
            row.u = u
            self.rows.append(row)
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

    def await_lockstep(self, seq: int, sent_ns: int) -> CommandSample | None:
        """The command answering seq; others are counted as out of sequence, never applied."""
        deadline = sent_ns + int(self.command_timeout * 1e9)
        while True:
            command = self.link.receive_until(deadline, spin=False)
            if command is None:
                return None
            if command.seq == seq or command.status == STATUS_SHUTDOWN:
                return command
            self.counters.out_of_sequence_commands += 1

    def await_realtime(self, seq: int, deadline: int) -> CommandSample | None:
        """The command answering seq if it arrives before the deadline; late and stale ones are counted."""
        while True:
            command = self.link.receive_until(deadline, spin=True)
            if command is None:
                return None
            if command.seq == seq or command.status == STATUS_SHUTDOWN:
                return command
            if command.seq + 1 == seq:
                self.counters.late_commands += 1
            else:
                self.counters.stale_commands += 1

    def usable(self, command: CommandSample):
        """(u, None) when the plant accepts the command; (None, how a lockstep run ends) otherwise."""
        t = command.seq * self.scenario.h
        if command.status == STATUS_SINGULAR:
            self.counters.failed_commands += 1
            return None, ("singular", t)
        if command.status != STATUS_OK:
            self.counters.failed_commands += 1
            return None, ("failed", t)
        l = self.scenario.l
        if command.l != l or l > MAX_L:
            self.counters.rejected_commands += 1
            return None, None
        u = np.array(command.u[:l])
        if not all(math.isfinite(x) and abs(x) <= self.scenario.actuator_limit for x in u):
            self.counters.rejected_commands += 1
            return None, None
        return u, None

    def missed(self, t: float) -> bool:
        """One more missed deadline; true while in an outage."""
        self.misses_in_row += 1
        if self.misses_in_row == OUTAGE_AFTER_MISSES:
            start = t - (OUTAGE_AFTER_MISSES - 1) * self.scenario.h
            print(
                f"plant: no command for {OUTAGE_AFTER_MISSES} periods since t = {start:.3f} s: the controller "
                f"is taken as gone; applying the safe command ({self.scenario.safe_command})",
                file=sys.stderr,
            )
            self.counters.outages += 1
        return self.misses_in_row >= OUTAGE_AFTER_MISSES

    def controller_back(self) -> None:
        self.misses_in_row = 0


def finish(sample, seq: int) -> None:
    """Tells the controller the run is over."""
    sample.seq = seq
    sample.status = PLANT_FINISHED
    sample.sent_ns = monotonic_ns()


def wait_for_tick(tick_ns: int, margin_ns: int = 300_000) -> None:
    """Sleeps until shortly before the tick, then spins to it."""
    while True:
        remaining = tick_ns - monotonic_ns()
        if remaining <= 0:
            return
        if remaining > margin_ns:
            time.sleep((remaining - margin_ns) / 1e9)


def write_csv(path: str, rows: list, n: int, l: int) -> None:
    """The trajectory in the Rust plant's CSV columns (full precision)."""
    with open(path, "w") as f:
        header = ["t"] + [f"q{i}" for i in range(n)] + [f"qd{i}" for i in range(n)] + ["sigma"]
        header += [f"u{i}" for i in range(l)] + ["iterations", "residual", "condition"]
        f.write(",".join(header) + "\n")
        for r in rows:
            values = [r.t, *r.q, *r.qd, r.sigma, *r.u]
            f.write(",".join(repr(float(v)) for v in values))
            f.write(f",{r.iterations},{float(r.residual)!r},{float(r.condition)!r}\n")


def report_toml(report: dict) -> str:
    lines = []
    for key, value in report.items():
        if isinstance(value, str):
            lines.append(f'{key} = "{value}"')
        elif isinstance(value, (float, np.floating)):
            value = float(value)
            lines.append(f"{key} = {'nan' if math.isnan(value) else repr(value)}")
        else:
            lines.append(f"{key} = {value}")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description="A ctc plant driver in Python (iceoryx2 + numpy)")
    parser.add_argument("scenario", nargs="?", help="scenario file (the controller's)")
    parser.add_argument("--loop-name", help="loop name (service names derive from it); default: the scenario's name")
    parser.add_argument("--mode", choices=["lockstep", "realtime"], help="default: the scenario's loop.mode")
    parser.add_argument("--connect-timeout", type=float, default=10.0, help="wait this long for the controller (s)")
    parser.add_argument("--command-timeout", type=float, default=5.0, help="lockstep: wait this long per command (s)")
    parser.add_argument("--csv", help="write the trajectory as CSV")
    parser.add_argument("--report", help="write the report as TOML")
    parser.add_argument("--layout", action="store_true", help="print the samples' layout as TOML and exit")
    parser.add_argument(
        "--identity", action="store_true", help="print the loop identity attributes this plant announces and exit"
    )
    parser.add_argument("--fault", choices=FAULTS, help="publish malformed samples on purpose (for the tests)")
    parser.add_argument("--fault-every", type=int, default=100, help="nan-q, wrong-sequence: one state in this many")
    args = parser.parse_args()
    if args.layout:
        print(layout_toml(), end="")
        return 0
    if args.scenario is None:
        parser.error("the scenario file is required")
    if args.fault_every < 2:
        parser.error("--fault-every must be at least 2")
    try:
        scenario = load_scenario(args.scenario, args.mode)
    except BadScenario as e:
        print(f"plant: error: {args.scenario}: {e}", file=sys.stderr)
        return 2
    if args.identity:
        print(identity_toml(scenario), end="")
        return 0
    try:
        import iceoryx2 as iox2
    except ImportError:
        print("plant: error: the iceoryx2 package is missing: python3 -m pip install iceoryx2==0.10.0", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: setattr(STOP, "requested", True))
    loop_name = args.loop_name or scenario.name
    state_type = malformed_state_sample(args.fault) if args.fault in ("wrong-size", "wrong-type-name") else StateSample
    try:
        link = PlantLink(iox2, loop_name, scenario, state_type)
    except Refused as e:
        print(f"plant: error: {e}", file=sys.stderr)
        return 3
    if link.model_differences:
        print(
            f"plant: warning: the controller believes other model parameters ({', '.join(link.model_differences)}); "
            "it accepts that (--allow-model-mismatch)",
            file=sys.stderr,
        )
    if not link.wait_for_peer(args.connect_timeout):
        print(
            f"plant: error: no controller connected to loop `{loop_name}` within {args.connect_timeout} s",
            file=sys.stderr,
        )
        return 4
    plant_loop = PlantLoop(scenario, ChainSimulator(scenario), link, args.command_timeout, args.fault, args.fault_every)
    report = plant_loop.run()
    ok = True
    if args.csv:
        try:
            write_csv(args.csv, plant_loop.rows, scenario.n, scenario.l)
        except OSError as e:
            print(f"plant: error: {args.csv}: {e}", file=sys.stderr)
            ok = False
    if args.report:
        try:
            with open(args.report, "w") as f:
                f.write(report_toml(report))
        except OSError as e:
            print(f"plant: error: {args.report}: {e}", file=sys.stderr)
            ok = False
    c = plant_loop.counters
    print(
        f"plant (python): {report['scenario']} ({report['mode']}): letter {report['letter']}, {report['ending']}, "
        f"{report['steps']} steps\n"
        f"  final |sigma| {abs(report['final_sigma']):.3e} m, tail max |sigma| {report['tail_max_sigma']:.3e} m, "
        f"max constraint drift {report['max_drift']:.1e}\n"
        f"  deadline misses {c.deadline_misses}, late {c.late_commands}, stale {c.stale_commands}, "
        f"out of sequence {c.out_of_sequence_commands}, rejected {c.rejected_commands}, failed {c.failed_commands}, "
        f"safe command applied {c.safe_applied}"
    )
    if args.fault:
        print(
            f"  faults ({args.fault}): {c.faults_injected} injected, {c.fault_answers_rejected} answered with "
            f"rejected-input, {c.fault_answers_unexpected} otherwise, {c.fault_answers_missing} not at all"
        )
    if STOP.requested:
        print("plant: stopped by signal", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
