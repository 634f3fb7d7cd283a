"""Pinocchio's dynamics of a URDF at given states, for tests/tests/pinocchio.rs.

Reads JSON on stdin: {"urdf": PATH, "states": [{"q": {JOINT: VALUE},
"v": {JOINT: VALUE}}, ...]} (values by joint name, so that the two sides
need not number the joints alike; a continuous joint's angle becomes
Pinocchio's (cos, sin)). Writes JSON on stdout: the joints in Pinocchio's
velocity order, their URDF damping, the frames (name and type), and per
state the CRBA mass matrix (symmetrised), nonLinearEffects, the
generalised gravity, and every frame's placement and LOCAL_WORLD_ALIGNED
Jacobian (rows: linear, then angular), with Pinocchio's default gravity.
"""

import json
import sys

import numpy as np
import pinocchio as pin


def main():
    request = json.load(sys.stdin)
    model = pin.buildModelFromUrdf(request["urdf"])
    data = model.createData()
    joints = [(model.names[j], model.joints[j]) for j in range(1, model.njoints)]
    if any(j.nv != 1 for _, j in joints):
        sys.exit("pinocchio_reference.py: a joint with nv != 1")
    frames = [f for f in model.frames if f.name != "universe"]
    out = {
        "joints": [name for name, _ in sorted(joints, key=lambda nj: nj[1].idx_v)],
        "damping": {name: float(model.damping[j.idx_v]) for name, j in joints},
        "frames": [{"name": f.name, "type": str(f.type)} for f in frames],
        "states": [],
    }
    for state in request["states"]:
        q = np.zeros(model.nq)
        v = np.zeros(model.nv)
        for name, j in joints:
            angle = state["q"][name]
            if j.nq == 2:
                q[j.idx_q : j.idx_q + 2] = [np.cos(angle), np.sin(angle)]
            else:
                q[j.idx_q] = angle
            v[j.idx_v] = state["v"][name]
        mass = pin.crba(model, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        nle = pin.nonLinearEffects(model, data, q, v).copy()
        gravity = pin.computeGeneralizedGravity(model, data, q).copy()
        pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        placements = {}
        for f in frames:
            fid = model.getFrameId(f.name, f.type)
            placement = data.oMf[fid]
            jacobian = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            placements[f.name + "/" + str(f.type)] = {
                "rotation": placement.rotation.tolist(),
                "translation": placement.translation.tolist(),
                "jacobian": jacobian.tolist(),
            }
        out["states"].append(
            {
                "mass": mass.tolist(),
                "nle": nle.tolist(),
                "gravity": gravity.tolist(),
                "frames": placements,
            }
        )
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
