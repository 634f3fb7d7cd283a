"""A scenario's loop as `ctc plant-description` gives it (ctc/src/plant_description.rs):
the identity to announce, timing, safe commands, the initial state, the
robot and the servo outputs with their desired values per sample. A plant
that reads this never re-implements the scenario's checks, the URDF loader,
the trajectories or the identity: the Rust side computes them once."""

from __future__ import annotations

import os
import shutil
import subprocess
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .identity import Identity


class BadDescription(Exception):
    """A description this plant cannot use; the message names what."""


def ctc_binary() -> str:
    """`$CTC` if set, else `ctc` on PATH, else the repository's release or quick build."""
    given = os.environ.get("CTC")
    if given:
        return given
    on_path = shutil.which("ctc")
    if on_path:
        return on_path
    root = Path(__file__).resolve().parents[2]
    for profile in ("release", "quick", "debug"):
        candidate = root / "target" / profile / "ctc"
        if candidate.is_file():
            return str(candidate)
    raise BadDescription("no `ctc` binary: put it on PATH or name it with CTC=/path/to/ctc")


def describe(scenario: str) -> str:
    """The TOML `ctc plant-description SCENARIO` prints."""
    done = subprocess.run([ctc_binary(), "plant-description", scenario], capture_output=True, text=True)
    if done.returncode != 0:
        raise BadDescription(done.stderr.strip() or f"ctc plant-description exited with {done.returncode}")
    return done.stdout


@dataclass
class Output:
    name: str
    row: np.ndarray
    frame: str | None
    direction: np.ndarray | None


class Description:
    """The loop's plan (see `ctc_plant.loop`) and what a simulator needs of the robot."""

    def __init__(self, text: str, where: str):
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise BadDescription(f"{where}: not TOML: {e}") from e
        try:
            self.name = raw["scenario"]
            self.mode = raw["mode"]
            self.h = float(raw["h"])
            self.horizon = float(raw["horizon"])
            self.steps = int(raw["steps"])
            self.substeps = int(raw["substeps"])
            self.n, self.m, self.l = int(raw["n"]), int(raw["m"]), int(raw["l"])
            self.late_command = raw["late_command"]
            self.safe_command = raw["safe_command"]
            self.actuator_limit = float(raw["actuator_limit"])
            self.gravity_command = np.array(raw["gravity_command"], dtype=float)
            self.initial_q = np.array(raw["initial_q"], dtype=float)
            self.initial_qd = np.array(raw["initial_qd"], dtype=float)
            self.identity = Identity.of_attributes([(k, v) for k, v in raw["identity"]])
            self.outputs = [
                Output(
                    o["name"],
                    np.array(o["row"], dtype=float),
                    o.get("frame"),
                    np.array(o["direction"], dtype=float) if "direction" in o else None,
                )
                for o in raw["outputs"]
            ]
            self.desired = np.array(raw["desired"], dtype=float).reshape(self.steps + 1, self.l)
            self.robot = raw.get("robot")
        except (KeyError, TypeError, ValueError) as e:
            raise BadDescription(f"{where}: not a plant description ({type(e).__name__}: {e})") from e
        # s(q) of the frame outputs: the simulator's frame origin (world), set by the plant.
        self.frame_origin = None

    @classmethod
    def of_scenario(cls, scenario: str) -> Description:
        return cls(describe(scenario), f"ctc plant-description {scenario}")

    @classmethod
    def read(cls, path: str) -> Description:
        try:
            text = Path(path).read_text()
        except OSError as e:
            raise BadDescription(f"{path}: {e}") from e
        return cls(text, path)

    def with_mode(self, mode: str | None) -> Description:
        if mode is not None:
            self.mode = mode
        return self

    def sigma(self, q: np.ndarray, t: float, seq: int) -> float:
        """Servo::error: the row of sigma = S q + s(q) - w zd with the largest magnitude."""
        worst = 0.0
        k = min(seq, self.steps)
        for i, o in enumerate(self.outputs):
            s = float(np.dot(o.row, q)) - self.desired[k, i]
            if o.frame is not None:
                s += float(np.dot(self.frame_origin(o.frame), o.direction))
            if i == 0 or abs(s) > abs(worst) or s != s:
                worst = s
        return worst
