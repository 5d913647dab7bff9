"""MuJoCo's self-collision pairs and distances for the Rust cross-check
(retarget/tests/mujoco_self_collision.rs).

Usage: python mujoco_contacts.py INPUT.json OUTPUT.json
INPUT:  {"cases": [{"model": "path.xml", "qpos": [[...nq...], ...]}, ...]}
OUTPUT: {"cases": [{"pairs": [[geom1, geom2], ...] (names, sorted within and across pairs),
          "distance": [[signed distance per pair, in "pairs" order] per qpos]}]}

The pairs are those MuJoCo's collision filters let through (contype / conaffinity, welds,
the parent filter, <contact><exclude>): with every geom's margin set to 10 m (the midphase off,
boxes turned into spheres, whose collisions honour the margin), mj_collision reports a contact
for each of them. Geoms on the world body are left out. Distances are
mj_geomDistance (negative: penetration).
"""

import json
import sys

import mujoco
import numpy as np


def run_case(case):
    model = mujoco.MjModel.from_xml_path(case["model"])
    data = mujoco.MjData(model)
    wide = mujoco.MjModel.from_xml_path(case["model"])
    wide.geom_margin[:] = 10.0
    # The midphase culls the geoms of a many-geom body by their boxes without the margin.
    wide.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_MIDPHASE
    # Box-box collisions ignore the margin: as spheres, the pair shows whenever it is allowed.
    wide.geom_type[wide.geom_type == mujoco.mjtGeom.mjGEOM_BOX] = mujoco.mjtGeom.mjGEOM_SPHERE
    wdata = mujoco.MjData(wide)
    mujoco.mj_forward(wide, wdata)
    pairs = set()
    for c in wdata.contact[: wdata.ncon]:
        if wide.geom_bodyid[c.geom1] == 0 or wide.geom_bodyid[c.geom2] == 0:
            continue
        pairs.add(tuple(sorted((wide.geom(c.geom1).name, wide.geom(c.geom2).name))))
    pairs = sorted(pairs)
    ids = [(model.geom(a).id, model.geom(b).id) for a, b in pairs]
    fromto = np.zeros(6)
    distances = []
    for q in case["qpos"]:
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        distances.append(
            [float(mujoco.mj_geomDistance(model, data, a, b, 10.0, fromto)) for a, b in ids]
        )
    return {"pairs": [list(p) for p in pairs], "distance": distances}


def main():
    with open(sys.argv[1]) as f:
        cases = json.load(f)["cases"]
    out = {"cases": [run_case(c) for c in cases]}
    with open(sys.argv[2], "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
