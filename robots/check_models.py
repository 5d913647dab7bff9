"""Check every robot model under robots/: it loads in MuJoCo, every hinge joint has exactly one
actuator, and the fixed-base variant in its rest pose has no contacts (no self-collision; the
fixed-base robots float above the floor).

Usage: python robots/check_models.py   (exit status 1 on any failure; one line per file)
"""

import pathlib
import sys

import mujoco

ROBOTS = pathlib.Path(__file__).resolve().parent
# Partial files are only meant to be included by the full models.
PARTIAL_SUFFIXES = ("_common.xml", "_body.xml")


def main() -> int:
    failures = 0
    for path in sorted(ROBOTS.glob("*/*.xml")):
        if path.name.endswith(PARTIAL_SUFFIXES):
            continue
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except Exception as exc:  # noqa: BLE001 - report any load failure with the file
            print(f"FAIL {path.relative_to(ROBOTS)}: {exc}")
            failures += 1
            continue
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        contacts = [
            (model.geom(c.geom1).name, model.geom(c.geom2).name) for c in data.contact[: data.ncon]
        ]
        line = (
            f"{path.relative_to(ROBOTS)}: nbody={model.nbody} njnt={model.njnt} nq={model.nq} "
            f"nu={model.nu} mass={model.body_subtreemass[0]:.3f} rest_contacts={len(contacts)}"
        )
        hinge = {model.joint(j).name for j in range(model.njnt) if model.jnt_type[j] == 3}
        driven = [model.joint(model.actuator_trnid[a][0]).name for a in range(model.nu)]
        if sorted(driven) != sorted(hinge):
            print(f"FAIL {path.relative_to(ROBOTS)}: actuators {sorted(driven)} != joints {sorted(hinge)}")
            failures += 1
            continue
        if "fixed" in path.name and contacts:
            print(f"FAIL {line} {contacts}")
            failures += 1
        else:
            print(f"ok   {line}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
