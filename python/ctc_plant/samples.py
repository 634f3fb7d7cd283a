"""The loop's samples (shared/src/sample.rs, shared/src/capacity.rs) as ctypes
structures with the Rust layout and the iceoryx2 type names."""

from __future__ import annotations

import ctypes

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
