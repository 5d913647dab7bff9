"""MuJoCo's forward kinematics for the Rust cross-check (retarget/tests/mujoco_crosscheck.rs).

Usage: python mujoco_fk.py INPUT.json OUTPUT.json
INPUT:  {"cases": [{"model": "path.xml", "qpos": [[...nq...], ...]}, ...]}
OUTPUT: {"cases": [{"nq", "nv", "bodies": [names], "sites": [names], "joints": [names],
          "body_pos": [[[x,y,z] per body] per qpos], "body_quat": [[[w,x,y,z] ...] ...],
          "site_pos": [[[x,y,z] per site] per qpos],
          "jac_site_pos": [[3 x nv rows] per site] for the first qpos only}]}
Floats are written with repr (exact round trip).
"""

import json
import sys

import mujoco
import numpy as np


def run_case(case):
    model = mujoco.MjModel.from_xml_path(case["model"])
    data = mujoco.MjData(model)
    out = {
        "nq": int(model.nq),
        "nv": int(model.nv),
        "bodies": [model.body(i).name for i in range(model.nbody)],
        "sites": [model.site(i).name for i in range(model.nsite)],
        "joints": [model.joint(i).name for i in range(model.njnt)],
        "qpos0": model.qpos0.tolist(),
        "body_pos": [],
        "body_quat": [],
        "site_pos": [],
        "jac_site_pos": [],
    }
    for k, qpos in enumerate(case["qpos"]):
        if len(qpos) != model.nq:
            raise SystemExit(f"{case['model']}: qpos has {len(qpos)} entries, nq = {model.nq}")
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        out["body_pos"].append(data.xpos.tolist())
        out["body_quat"].append(data.xquat.tolist())
        out["site_pos"].append(data.site_xpos.tolist())
        if k == 0:
            mujoco.mj_comPos(model, data)
            for s in range(model.nsite):
                jacp = np.zeros((3, model.nv))
                mujoco.mj_jacSite(model, data, jacp, None, s)
                out["jac_site_pos"].append(jacp.tolist())
    return out


def main():
    with open(sys.argv[1]) as f:
        request = json.load(f)
    result = {"cases": [run_case(c) for c in request["cases"]]}
    with open(sys.argv[2], "w") as f:
        json.dump(result, f)


if __name__ == "__main__":
    main()
