"""MuJoCo's dynamics of a URDF at given states, for tests/tests/mujoco.rs.

Reads JSON on stdin: {"urdf": PATH, "states": [{"q": {JOINT: VALUE},
"v": {JOINT: VALUE}}, ...]} (values by joint name). Loads the URDF with
MuJoCo's own importer, told what the project's model assumes: visuals and
collision meshes dropped (no geometry, so no contacts and no inertia from
geometry), fixed links kept as bodies, the URDF's inertias used as written
(no `balanceinertia`); `<ros2_control>` (which MuJoCo does not read) and
comments removed first. Writes JSON on stdout: the joints in MuJoCo's dof
order, per joint its damping, armature, frictionloss and whether it is
limited, and per state the joint-space mass matrix (mj_fullM), the bias
forces qfrc_bias (C(q, q') q' + g(q)) and the passive forces qfrc_passive
(-D q' for the joint dampers), with MuJoCo's default gravity (0, 0, -9.81).
"""

import json
import re
import sys

import mujoco
import numpy as np

COMPILER = (
    '<mujoco><compiler discardvisual="true" fusestatic="false" '
    'balanceinertia="false" strippath="true"/></mujoco>'
)


def load(path):
    text = open(path).read()
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    text = re.sub(r"<ros2_control.*?</ros2_control>", "", text, flags=re.S)
    text = re.sub(r"(<robot[^>]*>)", r"\1" + COMPILER, text, count=1)
    return mujoco.MjModel.from_xml_string(text)


def main():
    request = json.load(sys.stdin)
    model = load(request["urdf"])
    data = mujoco.MjData(model)
    joints = [model.joint(j) for j in range(model.njnt)]
    one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    if any(int(model.jnt_type[j.id]) not in one_dof for j in joints):
        sys.exit("mujoco_reference.py: a joint that is not a hinge or a slide")
    by_dof = sorted(joints, key=lambda j: model.jnt_dofadr[j.id])
    out = {
        "joints": [j.name for j in by_dof],
        "dofs": {
            j.name: {
                "damping": float(model.dof_damping[model.jnt_dofadr[j.id]]),
                "armature": float(model.dof_armature[model.jnt_dofadr[j.id]]),
                "frictionloss": float(model.dof_frictionloss[model.jnt_dofadr[j.id]]),
                "limited": bool(model.jnt_limited[j.id]),
            }
            for j in joints
        },
        "gravity": model.opt.gravity.tolist(),
        "states": [],
    }
    mass = np.zeros((model.nv, model.nv))
    for state in request["states"]:
        for j in joints:
            data.qpos[model.jnt_qposadr[j.id]] = state["q"][j.name]
            data.qvel[model.jnt_dofadr[j.id]] = state["v"][j.name]
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, mass)
        out["states"].append(
            {
                "mass": mass.tolist(),
                "bias": data.qfrc_bias.tolist(),
                "passive": data.qfrc_passive.tolist(),
            }
        )
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
