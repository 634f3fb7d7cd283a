#!/usr/bin/env python3
"""A ctc plant driver in Python around a simulator of the paper's chain.

The loop's protocol (samples, services, identity, sequence rules, report)
is the package `ctc_plant` (python/, `pip install ./python`); this file is
its first user, a simulator of the chain (`[model] kind = "chain"`,
absolute or relative coordinates, any of its four tasks, `[plant.model]`
overrides), integrated the way the Rust plant integrates it (index-1 KKT
dynamics, RK4 sub-steps with u held, projection onto phi = 0 and
phi_q q' = 0). It reads what it needs from the scenario file and computes
the chain's identity itself; other model kinds are refused with the field
that says so (a URDF robot runs on `python -m ctc_plant.mujoco`). For
hardware, replace `ChainSimulator` by a class with the same three methods
(`read_state`, `apply_command`, `constraint_drift`): see the rig template.

    python3 -m pip install ./python      # ctc_plant, iceoryx2==0.10.0, numpy
    python3 examples/python/plant_driver.py scenarios/canonical.toml --loop-name cell7 &
    ./target/release/controller scenarios/canonical.toml --loop-name cell7

Exit codes as the Rust plant's: 0 done, 1 runtime failure, 2 bad input (file
or arguments), 3 refused to connect, 4 no controller within --connect-timeout.
"""

from __future__ import annotations

import math
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:
    import ctc_plant
except ImportError:  # run from the repository without installing the package
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python"))
    import ctc_plant
from ctc_plant import EXIT_BAD_INPUT, EXIT_DONE, cli
from ctc_plant.identity import Identity, rust_display
from ctc_plant.samples import layout_toml

assert ctc_plant  # the package itself; its modules are imported above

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

    @property
    def gravity_command(self) -> np.ndarray:
        """The input that holds the rest configuration (the `gravity` safe command)."""
        return gravity_compensation(self)

    def sigma(self, q: np.ndarray, t: float, seq: int = 0) -> float:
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
# cli.run in main() instead of ChainSimulator; the loop stays as it is.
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
# The chain's loop identity (shared/src/transport/identity.rs LoopIdentity).


def identity(s: Scenario) -> Identity:
    """The structure both ends must share and the parameters this plant integrates."""
    entries = [
        ("model", "chain"),
        ("coordinates", s.coordinates),
        ("sizes", f"n={s.n},m={s.m},l={s.l}"),
        ("h", rust_display(s.h)),
    ]
    return Identity.of_parameters(entries, [(k, s.plant_model[k]) for k in CHAIN_KEYS])


def main() -> int:
    parser = cli.parser("A ctc plant driver in Python around a simulator of the chain (iceoryx2 + numpy)")
    parser.add_argument("--layout", action="store_true", help="print the samples' layout as TOML and exit")
    args = parser.parse_args()
    if args.layout:
        print(layout_toml(), end="")
        return EXIT_DONE
    if args.scenario is None:
        parser.error("the scenario file is required")
    try:
        scenario = load_scenario(args.scenario, args.mode)
    except BadScenario as e:
        return cli.error(f"{args.scenario}: {e}", EXIT_BAD_INPUT)
    return cli.run(args, scenario, identity(scenario), ChainSimulator(scenario), "python")


if __name__ == "__main__":
    sys.exit(main())
