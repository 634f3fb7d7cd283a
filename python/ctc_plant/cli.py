"""The command line every Python plant shares: its options, the exit codes
(the Rust plant's: 0 done, 1 runtime failure, 2 bad input, 3 refused to
connect, 4 no controller within --connect-timeout), the signals, real-time
settings, the connection, the loop and what it leaves (CSV, report, summary)."""

from __future__ import annotations

import argparse
import os
import signal
import sys

from . import EXIT_BAD_INPUT, EXIT_DONE, EXIT_NO_PEER, EXIT_REFUSED, EXIT_RUNTIME
from .identity import Identity
from .link import STOP, PlantLink, Refused
from .loop import FAULTS, PlantLoop
from .report import Usage, latency_summary, report_toml, write_csv, write_periods
from .samples import StateSample, malformed_state_sample


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("scenario", nargs="?", help="scenario file (the controller's)")
    p.add_argument("--loop-name", help="loop name (service names derive from it); default: the scenario's name")
    p.add_argument("--mode", choices=["lockstep", "realtime"], help="default: the scenario's loop.mode")
    p.add_argument("--connect-timeout", type=float, default=10.0, help="wait this long for the controller (s)")
    p.add_argument("--command-timeout", type=float, default=5.0, help="lockstep: wait this long per command (s)")
    p.add_argument("--csv", help="write the trajectory as CSV")
    p.add_argument("--report", help="write the report as TOML (the Rust plant's schema)")
    p.add_argument(
        "--periods",
        help="write every period's record and every command received as JSON (for a recording: "
        "`ctc run --plant mujoco --mcap` makes the MCAP file from it and the CSV)",
    )
    p.add_argument("--core", type=int, help="pin the plant to this CPU core")
    p.add_argument("--rt-priority", type=int, help="run under SCHED_FIFO at this priority (1-99)")
    p.add_argument(
        "--wait",
        choices=["spin", "event"],
        default="event",
        help="realtime: how to wait for the answer until its deadline (lockstep waits on the event); "
        "event leaves the CPU to the controller, which on a 2-core machine missed fewer deadlines",
    )
    p.add_argument("--identity", action="store_true", help="print the loop identity this plant announces and exit")
    p.add_argument("--fault", choices=FAULTS, help="publish malformed samples on purpose (for the tests)")
    p.add_argument("--fault-every", type=int, default=100, help="nan-q, wrong-sequence: one state in this many")
    return p


def error(message: str, code: int) -> int:
    print(f"plant: error: {message}", file=sys.stderr)
    return code


def real_time(core: int | None, priority: int | None) -> str | None:
    """Pins and raises the process as asked; the reason it could not, if any."""
    try:
        if core is not None:
            os.sched_setaffinity(0, {core})
        if priority is not None:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, ValueError) as e:
        return f"--core {core} / --rt-priority {priority}: {e}"
    return None


def run(args, plan, identity: Identity, driver, label: str) -> int:
    """Connects to the loop as its plant, runs it with `driver`, writes what was asked; the exit code."""
    if args.identity:
        print(identity.toml(), end="")
        return EXIT_DONE
    if args.fault_every < 2:
        return error("--fault-every must be at least 2", EXIT_BAD_INPUT)
    try:
        import iceoryx2 as iox2
    except ImportError:
        return error("the iceoryx2 package is missing: python3 -m pip install iceoryx2==0.10.0", EXIT_BAD_INPUT)
    problem = real_time(args.core, args.rt_priority)
    if problem:
        return error(problem, EXIT_BAD_INPUT)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: setattr(STOP, "requested", True))
    loop_name = args.loop_name or plan.name
    state_type = malformed_state_sample(args.fault) if args.fault in ("wrong-size", "wrong-type-name") else StateSample
    try:
        link = PlantLink(iox2, loop_name, identity, state_type)
    except Refused as e:
        return error(str(e), EXIT_REFUSED)
    if link.model_differences:
        print(
            f"plant: warning: the controller believes other model parameters ({', '.join(link.model_differences)}); "
            "it accepts that (--allow-model-mismatch)",
            file=sys.stderr,
        )
    if not link.wait_for_peer(args.connect_timeout):
        return error(f"no controller connected to loop `{loop_name}` within {args.connect_timeout} s", EXIT_NO_PEER)
    plant_loop = PlantLoop(
        plan,
        driver,
        link,
        args.command_timeout,
        args.fault,
        args.fault_every,
        spin=args.wait == "spin",
        record=args.periods is not None,
    )
    usage = Usage()
    report = plant_loop.run()
    report["outages"] = plant_loop.outages
    report["outages_not_itemised"] = 0
    report["round_trip"] = latency_summary("plant round trip", plant_loop.round_trips)
    if plant_loop.wake_ups:
        report["tick_wake_up"] = latency_summary("plant tick wake-up", plant_loop.wake_ups)
    wait = "event (lockstep)" if plan.mode == "lockstep" else f"sleep to the tick, then {args.wait} (realtime)"
    report["waiting"] = usage.summary(wait)
    report["transport"] = "iceoryx2"
    report["plant"] = label
    ok = True
    if args.csv:
        try:
            write_csv(args.csv, plant_loop.rows, plan.n, plan.l)
        except OSError as e:
            ok = not error(f"{args.csv}: {e}", EXIT_RUNTIME)
    if args.periods:
        try:
            write_periods(args.periods, plant_loop.periods, plant_loop.commands)
        except OSError as e:
            ok = not error(f"{args.periods}: {e}", EXIT_RUNTIME)
    if args.report:
        try:
            with open(args.report, "w") as f:
                f.write(report_toml(report))
        except OSError as e:
            ok = not error(f"{args.report}: {e}", EXIT_RUNTIME)
    c = plant_loop.counters
    print(
        f"plant ({label}): {report['scenario']} ({report['mode']}): letter {report['letter']}, {report['ending']}, "
        f"{report['steps']} steps\n"
        f"  final |sigma| {abs(report['final_sigma']):.3e}, tail max |sigma| {report['tail_max_sigma']:.3e}, "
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
    return EXIT_DONE if ok else EXIT_RUNTIME
