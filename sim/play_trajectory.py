"""Play a retargeted joint trajectory on a robot's fixed-base MuJoCo scene and report JSON.

The trajectory (``symoflow retarget --out FILE.csv|FILE.npz``) is played through the model's
position actuators: at every physics step ``ctrl`` is the target joint angle, interpolated
linearly between trajectory frames. Reported:

- self-collision: contacts whose two geoms belong to robot bodies (the floor and anything else
  on the world body are excluded), per physics step, per trajectory frame (a frame counts when
  any physics step inside it had one), in total, and per body pair;
- tracking error: |qpos - target| of every actuated joint (rad), max and mean;
- actuator forces: peak |actuator_force| per actuator and overall (N m), and the largest
  fraction of an actuator's force range used.

Usage: ``.venv/bin/python sim/play_trajectory.py --robot g1 --trajectory traj.csv [more.csv ...]
[--report out.json]``
Exit status 2 on bad input (missing file, unknown joint names), with a message naming it.
"""

import argparse
import json
import os
import sys

import mujoco
import numpy as np

ROBOTS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "robots")


class BadInput(Exception):
    pass


def load_trajectory(path):
    """(names, values (T, n), fps): one named column per qpos entry of the trajectory."""
    if not os.path.isfile(path):
        raise BadInput(f"trajectory {path}: no such file")
    if path.endswith(".npz"):
        d = np.load(path)
        names = [str(n) for n in d["qpos_names"]]
        return names, np.asarray(d["qpos"], dtype=np.float64), float(np.asarray(d["fps"]).ravel()[0])
    if path.endswith(".csv"):
        with open(path) as f:
            header = f.readline().strip().split(",")
        if not header or header[0] != "time_s":
            raise BadInput(f"trajectory {path}: the CSV header must start with time_s")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        if data.shape[0] < 2:
            raise BadInput(f"trajectory {path}: fewer than two frames")
        # From the whole span: the time column is rounded to 1e-6 s.
        fps = (data.shape[0] - 1) / (data[-1, 0] - data[0, 0])
        return header[1:], data[:, 1:], fps
    raise BadInput(f"trajectory {path}: unknown format (expected .csv or .npz)")


def play(robot, trajectory_path, robots_dir=ROBOTS_DIR):
    scene = os.path.join(robots_dir, robot, "scene_fixed.xml")
    if not os.path.isfile(scene):
        raise BadInput(f"robot {robot}: no {scene}")
    names, values, fps = load_trajectory(trajectory_path)
    if not np.all(np.isfinite(values)):
        raise BadInput(f"trajectory {trajectory_path}: non-finite values")
    model = mujoco.MjModel.from_xml_path(scene)
    data = mujoco.MjData(model)
    column = {n: i for i, n in enumerate(names)}

    act_joint, act_col, act_names = [], [], []
    for a in range(model.nu):
        j = model.actuator_trnid[a, 0]
        jname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if jname not in column:
            raise BadInput(f"trajectory {trajectory_path}: no column for joint {jname}")
        act_joint.append(model.jnt_qposadr[j])
        act_col.append(column[jname])
        act_names.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or jname)
    act_joint = np.array(act_joint)
    targets = values[:, act_col]

    data.qpos[act_joint] = targets[0]
    data.ctrl[:] = targets[0]
    mujoco.mj_forward(model, data)

    frames = targets.shape[0]
    duration = (frames - 1) / fps
    dt = model.opt.timestep
    steps = int(round(duration / dt))
    frame_times = np.arange(frames) / fps

    self_contacts_per_step = np.zeros(steps, dtype=np.int64)
    frame_has_contact = np.zeros(frames, dtype=bool)
    pairs = {}
    max_err, sum_err, n_err = 0.0, 0.0, 0
    peak_force = np.zeros(model.nu)
    step_times = (np.arange(steps) + 1) * dt
    step_targets = np.stack(
        [np.interp(step_times, frame_times, targets[:, k]) for k in range(model.nu)], axis=1
    ) if model.nu else np.zeros((steps, 0))
    for s in range(steps):
        t = step_times[s]
        target = step_targets[s]
        data.ctrl[:] = target
        mujoco.mj_step(model, data)
        n = 0
        for c in data.contact[: data.ncon]:
            b1 = model.geom_bodyid[c.geom1]
            b2 = model.geom_bodyid[c.geom2]
            if b1 == 0 or b2 == 0:
                continue
            n += 1
            key = "/".join(sorted([
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b1),
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b2),
            ]))
            pairs[key] = pairs.get(key, 0) + 1
        self_contacts_per_step[s] = n
        if n:
            frame_has_contact[min(int(t * fps), frames - 1)] = True
        err = np.abs(data.qpos[act_joint] - target)
        max_err = max(max_err, float(err.max()))
        sum_err += float(err.sum())
        n_err += err.size
        peak_force = np.maximum(peak_force, np.abs(data.actuator_force))

    frange = model.actuator_forcerange
    limited = frange[:, 1] > frange[:, 0]
    fraction = np.where(limited, peak_force / np.maximum(np.abs(frange).max(axis=1), 1e-12), 0.0)
    return {
        "robot": robot,
        "scene": os.path.abspath(scene),
        "trajectory": trajectory_path,
        "frames": frames,
        "fps": fps,
        "physics_steps": steps,
        "timestep_s": dt,
        "self_collision": {
            "contacts_total": int(self_contacts_per_step.sum()),
            "steps_with_contact": int((self_contacts_per_step > 0).sum()),
            "frames_with_contact": int(frame_has_contact.sum()),
            "frame_fraction": float(frame_has_contact.sum()) / frames,
            "per_frame": [int(x) for x in frame_has_contact],
            "pairs": dict(sorted(pairs.items(), key=lambda kv: -kv[1])),
        },
        "tracking_error_rad": {"max": max_err, "mean": sum_err / max(n_err, 1)},
        "actuator_force": {
            "peak_abs": float(peak_force.max()) if model.nu else 0.0,
            "peak_fraction_of_range": float(fraction.max()) if model.nu else 0.0,
            "per_actuator": {n: float(f) for n, f in zip(act_names, peak_force)},
        },
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", required=True)
    p.add_argument("--trajectory", required=True, nargs="+",
                   help="one or more trajectories; with several the report is a list")
    p.add_argument("--robots-dir", default=ROBOTS_DIR)
    p.add_argument("--report", help="also write the JSON report here")
    args = p.parse_args(argv)
    try:
        reports = [play(args.robot, t, args.robots_dir) for t in args.trajectory]
        report = reports[0] if len(reports) == 1 else reports
    except BadInput as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    text = json.dumps(report, indent=1)
    if args.report:
        with open(args.report, "w") as f:
            f.write(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
