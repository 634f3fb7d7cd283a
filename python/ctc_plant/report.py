"""What a run leaves: the trajectory CSV in the Rust plant's columns and the
report as TOML in the Rust plant's schema (plant/src/serve.rs PlantReport),
so `ctc run --plant ...` reads and prints it as it does the Rust plant's."""

from __future__ import annotations

import json
import math
import os
import resource
import time

import numpy as np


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


def latency_summary(name: str, values_ns: list) -> dict:
    """shared/src/latency.rs LatencySummary of values in ns (percentiles of the recorded values)."""
    out = {"name": name, "count": len(values_ns)}
    keys = [("p50_us", 0.5), ("p90_us", 0.9), ("p99_us", 0.99), ("p999_us", 0.999), ("p9999_us", 0.9999)]
    if not values_ns:
        out.update({k: 0.0 for k, _ in keys})
        out["max_us"] = 0.0
        return out
    a = np.asarray(values_ns, dtype=float) / 1e3
    for key, q in keys:
        out[key] = float(np.quantile(a, q, method="inverted_cdf"))
    out["max_us"] = float(a.max())
    return out


class Usage:
    """CPU time, wall time and context switches from the loop's start (WaitSummary's)."""

    def __init__(self):
        self.wall = time.monotonic()
        self.cpu = time.process_time()
        self.rusage = resource.getrusage(resource.RUSAGE_SELF)

    def summary(self, wait: str) -> dict:
        wall = time.monotonic() - self.wall
        cpu = time.process_time() - self.cpu
        now = resource.getrusage(resource.RUSAGE_SELF)
        try:
            rt = os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)
        except OSError:
            rt = False
        return {
            "wait": wait,
            "cpu_percent": 100.0 * cpu / wall if wall > 0 else 0.0,
            "cpu_seconds": cpu,
            "wall_seconds": wall,
            "voluntary_switches": now.ru_nvcsw - self.rusage.ru_nvcsw,
            "involuntary_switches": now.ru_nivcsw - self.rusage.ru_nivcsw,
            "rt_scheduled": rt,
            "throttling": "not checked (a Python plant)",
            "guard_sleeps": 0,
            "guard_sleep_ms": 0.0,
            "margin_us": 0.0,
            "widest_margin_us": 0.0,
            "event_fallbacks": 0,
            "sleep_overshoot": latency_summary("sleep overshoot", []),
        }


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    return str(int(value))


def report_toml(report: dict) -> str:
    """The report as TOML: its plain keys, then its tables, then its lists of tables."""
    plain = {k: v for k, v in report.items() if not isinstance(v, (dict, list)) and v is not None}
    tables = {k: v for k, v in report.items() if isinstance(v, dict)}
    lists = {k: v for k, v in report.items() if isinstance(v, list) and v}
    lines = [f"{key} = {_value(value)}" for key, value in plain.items()]
    lines += [f"{key} = []" for key, value in report.items() if isinstance(value, list) and not value]

    def table(name: str, t: dict, header: str) -> None:
        lines.append("")
        lines.append(header)
        for key, value in t.items():
            if not isinstance(value, dict) and value is not None:
                lines.append(f"{key} = {_value(value)}")
        for key, value in t.items():
            if isinstance(value, dict):
                table(f"{name}.{key}", value, f"[{name}.{key}]")

    for name, t in tables.items():
        table(name, t, f"[{name}]")
    for name, items in lists.items():
        for item in items:
            table(name, item, f"[[{name}]]")
    return "\n".join(lines) + "\n"


def _finite(x: float):
    """JSON has no NaN: null stands for it (infinities as strings, as the recordings write them)."""
    x = float(x)
    if math.isnan(x):
        return None
    if math.isinf(x):
        return "Infinity" if x > 0 else "-Infinity"
    return x


def write_periods(path: str, periods: list, commands: list) -> None:
    """Every period's record and every command received, as JSON: what a
    recording needs beyond the trajectory CSV (`ctc run --plant mujoco
    --mcap` writes the MCAP file from both with the project's writer)."""
    out = {
        "periods": periods,
        "commands": [
            {
                "period": r["period"],
                "t": r["t"],
                "arrival": r["arrival"],
                "seq": r["command"].seq,
                "compute_ns": r["command"].compute_ns,
                "l": r["command"].l,
                "status": r["command"].status,
                "iterations": r["command"].iterations,
                "rank": r["command"].rank,
                "residual": _finite(r["command"].residual),
                "condition": _finite(r["command"].condition),
                "u": [_finite(x) for x in r["command"].u],
            }
            for r in commands
        ],
    }
    with open(path, "w") as f:
        json.dump(out, f, allow_nan=False)
