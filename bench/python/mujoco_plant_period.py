"""The MuJoCo plant's costs, outside the loop: one mj_step (RK4) and one
plant period as the loop runs it (read the state, judge sigma, the
period's RK4 sub-steps with u held, forward kinematics for the frame
outputs), medians and p99 over many, for each machine given.

    ctc plant-description gantry-crane-3d > /tmp/crane.toml
    taskset -c 1 python3 bench/python/mujoco_plant_period.py /tmp/crane.toml ...
"""

import sys
import time

import mujoco
import numpy as np

from ctc_plant.description import Description
from ctc_plant.mujoco import MujocoPlant


def measure(path: str, steps: int = 20000, periods: int = 5000) -> str:
    d = Description.read(path)
    plant = MujocoPlant(d, mujoco)
    d.frame_origin = plant.frame_origin
    step = []
    for _ in range(steps):
        t0 = time.perf_counter_ns()
        mujoco.mj_step(plant.model, plant.data)
        step.append(time.perf_counter_ns() - t0)
    plant = MujocoPlant(d, mujoco)
    d.frame_origin = plant.frame_origin
    u = np.zeros(d.l)
    period = []
    for k in range(periods):
        t0 = time.perf_counter_ns()
        t, q, _ = plant.read_state()
        d.sigma(q, t, k % (d.steps + 1))
        plant.apply_command(u)
        period.append(time.perf_counter_ns() - t0)
    us = lambda v, p: np.percentile(v, p) / 1e3  # noqa: E731
    return (
        f"{d.name} (n = {d.n}): mj_step median {us(step, 50):.2f} us, p99 {us(step, 99):.2f}; "
        f"plant period ({d.substeps} RK4 steps) median {us(period, 50):.1f} us, p99 {us(period, 99):.1f}"
    )


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print(measure(arg))
