"""A ctc plant simulated by MuJoCo: `python -m ctc_plant.mujoco SCENARIO`.

It loads the scenario's URDF (the plant's: `[plant.model]` when it names
another) with MuJoCo's own importer and makes it the project's model, no
more and no less:

* meshes, visuals and collisions dropped (no geometry: no contacts, no
  inertia from geometry), fixed links kept as bodies (`fusestatic` off, so
  every frame an output names is a body), the inertias as written
  (`balanceinertia` off);
* the joints the scenario locks deleted (held at 0, as the project holds them);
* per joint: the project's damper (the URDF's `damping` plus its spring's),
  its spring as MuJoCo joint stiffness about the spring's rest, no armature,
  no friction loss (the URDF's `friction` is not modelled by the project),
  no joint limits;
* gravity as the project's; RK4 with a time step of h / substeps, the
  project's plant's sub-steps;
* each command applied as the actuated joints' generalised force
  (`qfrc_applied`), held over the period.

The state it publishes is the project's joint coordinates in the project's
order (mapped by joint name). The servo error it judges the letter on takes
frame outputs from MuJoCo's own forward kinematics (`xpos`). Loop closures
(`[[model.robot.closures]]`) are refused: MuJoCo's importer does not read
them and this plant does not add them as equality constraints yet.

What the scenario says comes from `ctc plant-description` (the `ctc`
binary on PATH, `$CTC`, or the repository's build), or from `--description
FILE` (what `ctc run --plant mujoco` passes).
"""

from __future__ import annotations

import re
import sys

import numpy as np

from . import EXIT_BAD_INPUT, cli
from .description import BadDescription, Description

COMPILER = (
    '<mujoco><compiler discardvisual="true" fusestatic="false" '
    'balanceinertia="false" strippath="true" angle="radian"/></mujoco>'
)


def mujoco_urdf(text: str) -> str:
    """The URDF as MuJoCo's importer should read it: comments and `<ros2_control>`
    (which it does not read) removed, the compiler options above added."""
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    text = re.sub(r"<ros2_control.*?</ros2_control>", "", text, flags=re.S)
    return re.sub(r"(<robot[^>]*>)", r"\1" + COMPILER, text, count=1)


class MujocoPlant:
    """A plant driver (`read_state`, `apply_command`, `constraint_drift`) simulated by MuJoCo."""

    def __init__(self, d: Description, mujoco):
        robot = d.robot
        if robot is None:
            raise BadDescription(
                f"scenario `{d.name}`: its plant model is not a URDF robot; the MuJoCo plant loads "
                '`[model] urdf = "..."` scenarios (scenarios/machines/*-urdf.toml, gantry-crane-3d, panda-*)'
            )
        if robot["closure_equations"] > 0:
            raise BadDescription(
                f"scenario `{d.name}`: {robot['closure_equations']} loop-closure equations "
                "([[model.robot.closures]]): the MuJoCo plant does not hold loop closures yet"
            )
        self.mujoco = mujoco
        joints = list(robot["joints"])
        try:
            spec = mujoco.MjSpec.from_string(mujoco_urdf(robot["urdf_text"]))
        except ValueError as e:
            raise BadDescription(f"{robot['urdf']}: MuJoCo cannot read it: {e}") from e
        locked = [j.name for j in spec.joints if j.name not in joints]
        # A URDF <mimic> becomes a joint equality: gone with its locked joint.
        for equality in list(spec.equalities):
            if equality.name1 in locked or equality.name2 in locked:
                spec.delete(equality)
        for joint in list(spec.joints):
            if joint.name in locked:
                spec.delete(joint)  # locked: its child is welded at q = 0
        if spec.equalities:
            raise BadDescription(
                f"{robot['urdf']}: MuJoCo adds {len(spec.equalities)} equality constraints "
                "(<mimic> joints) the project's model does not have"
            )
        springs = {s["joint"]: s for s in robot["springs"]}
        by_name = {j.name: j for j in spec.joints}
        for name, damping in zip(joints, robot["damping"]):
            joint = by_name.get(name)
            if joint is None:
                raise BadDescription(f"{robot['urdf']}: MuJoCo has no joint `{name}`")
            joint.damping = [damping, 0.0, 0.0]
            spring = springs.get(name)
            joint.stiffness = [spring["stiffness"] if spring else 0.0, 0.0, 0.0]
            joint.springref = spring["rest"] if spring else 0.0
            joint.armature = 0.0
            joint.frictionloss = 0.0
            joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        spec.option.gravity = robot["gravity"]
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
        spec.option.timestep = d.h / d.substeps
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        model = self.model
        ids = [model.joint(name).id for name in joints]
        self.qpos = np.array([model.jnt_qposadr[i] for i in ids])
        self.dof = np.array([model.jnt_dofadr[i] for i in ids])
        index = {name: k for k, name in enumerate(joints)}
        missing = [name for name in robot["actuated"] if name not in index]
        if missing:
            raise BadDescription(f"{robot['urdf']}: the actuated joints {missing} are not coordinates")
        self.inputs = self.dof[[index[name] for name in robot["actuated"]]]
        self.bodies = {}
        for o in d.outputs:
            if o.frame is not None:
                try:
                    self.bodies[o.frame] = model.body(o.frame).id
                except KeyError as e:
                    raise BadDescription(f"{robot['urdf']}: the output's frame `{o.frame}` is not a body") from e
        self.h = d.h
        self.substeps = d.substeps
        self.periods = 0
        self.data.qpos[self.qpos] = d.initial_q
        self.data.qvel[self.dof] = d.initial_qd
        mujoco.mj_kinematics(model, self.data)

    def read_state(self) -> tuple[float, np.ndarray, np.ndarray]:
        return self.periods * self.h, self.data.qpos[self.qpos].copy(), self.data.qvel[self.dof].copy()

    def apply_command(self, u: np.ndarray) -> None:
        """One period with u held: `substeps` RK4 steps of MuJoCo."""
        self.data.qfrc_applied[self.inputs] = u
        for _ in range(self.substeps):
            self.mujoco.mj_step(self.model, self.data)
        self.periods += 1
        # xpos of the new state, for the frame outputs (mj_step leaves the previous one's).
        self.mujoco.mj_kinematics(self.model, self.data)

    def constraint_drift(self) -> float:
        return 0.0  # no loop closures

    def frame_origin(self, frame: str) -> np.ndarray:
        return self.data.xpos[self.bodies[frame]]


def main() -> int:
    p = cli.parser("A ctc plant simulated by MuJoCo (iceoryx2 + mujoco)")
    p.add_argument(
        "--description",
        help="read the loop from this file (as `ctc plant-description SCENARIO` prints it) instead of running ctc",
    )
    args = p.parse_args()
    if args.scenario is None and args.description is None:
        p.error("the scenario file (or --description FILE) is required")
    try:
        import mujoco
    except ImportError:
        return cli.error("the mujoco package is missing: python3 -m pip install mujoco", EXIT_BAD_INPUT)
    try:
        if args.description:
            d = Description.read(args.description)
        else:
            d = Description.of_scenario(args.scenario)
        d.with_mode(args.mode)
        plant = MujocoPlant(d, mujoco)
    except BadDescription as e:
        return cli.error(str(e), EXIT_BAD_INPUT)
    d.frame_origin = plant.frame_origin
    return cli.run(args, d, d.identity, plant, "mujoco")


if __name__ == "__main__":
    sys.exit(main())
