"""The person in the scene: the sidecar plays a partner's motion file on simulation time,
publishes each frame to the daemon over zenoh (the skeleton message of
`daemon/src/input/zenoh.rs`), places the person in the MuJoCo world beside the robot, and
measures what a safety reviewer asks of the run: the robot's separation from the person over
time, contacts between them by body pair, the robot's reaction onset after the partner's cue,
and a trajectory (robot qpos + person joints) that `symoflow_sim.render` turns into a video.

The sidecar owns the truth here: it places the person with its own copy of the placement rule
(`--partner-position`, `--partner-yaw`, `--partner-face-robot`: the daemon's
`partner.position_m`, `yaw_rad`, `face_robot`), and measures on the robot MuJoCo simulates, so a
placement or kinematics mistake in the daemon shows up as a measured separation it did not
expect rather than hiding in its own counters.

Frames: the file is an InterHuman processed person file (`(T, 492)`, 30 fps, the first 66
numbers the 22 SMPL joints in its raw Z-up axes). Placement, as the daemon's ingest does it:
Z up -> Y up `(x, y, z) -> (x, z, -y)`; with face-robot the first frame's pelvis is moved onto
the vertical axis and its facing (`Y x (r_hip - l_hip)`) turned to +z; then the model frame
(Y up, forward +z) -> the robot frame `(x, y, z) -> (z, x, y)`, turned by the yaw about z and
moved by the position. Frame k is shown (and published) at simulation time
`start_s + k / fps`; with `--partner-loop` the file starts again after its last frame, without
it the last pose is held (and still published: a person who stopped moving is still tracked).

The person is 24 capsules on mocap bodies (21 bones, two hands, the head), contype 0: MuJoCo
never pushes the robot with them, and `mj_geomDistance` measures them against the robot's
collision geoms.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .partner_pub import PartnerFileError, load_positions, zup_to_yup

JOINT_NAMES = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
]
PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
NUM_JOINTS = 22
R_HIP, L_HIP, PELVIS, HEAD, NECK = 2, 1, 0, 15, 12
WRISTS = (20, 21)
ELBOWS = (18, 19)
# The sidecar's own person (m): an adult's limbs, a little fuller than a skeleton's bones.
RADIUS_BY_JOINT = {
    "left_hip": 0.08, "right_hip": 0.08, "left_knee": 0.07, "right_knee": 0.07,
    "left_ankle": 0.05, "right_ankle": 0.05, "left_foot": 0.04, "right_foot": 0.04,
    "spine1": 0.11, "spine2": 0.11, "spine3": 0.11, "neck": 0.06,
    "left_collar": 0.05, "right_collar": 0.05, "left_shoulder": 0.05, "right_shoulder": 0.05,
    "left_elbow": 0.045, "right_elbow": 0.045, "left_wrist": 0.04, "right_wrist": 0.04,
}
HAND_LENGTH_M = 0.09
HAND_RADIUS_M = 0.045
HEAD_RADIUS_M = 0.10
HEAD_OFFSET_M = 0.08
# Distances at or below this count as a contact, m (MuJoCo's capsule distances are exact).
CONTACT_M = 0.005
# Pairs whose bounding spheres are farther apart than this are not measured exactly, m.
MEASURE_WITHIN_M = 1.0
# Where the person's capsules wait before the first frame (out of every measurement).
PARKED_Z_M = -50.0
PARTNER_BODY_PREFIX = "partner/"


def place(raw_zup: np.ndarray, position: tuple[float, float, float], yaw: float,
          face_robot: bool) -> np.ndarray:
    """`(T, 22, 3)` raw Z-up joint positions -> the robot/MuJoCo world frame (Z up, m)."""
    yup = zup_to_yup(raw_zup)
    if face_robot:
        f0 = yup[0]
        across = f0[R_HIP] - f0[L_HIP]
        forward = np.cross([0.0, 1.0, 0.0], across)
        heading = math.atan2(forward[0], forward[2])
        if not math.isfinite(heading):
            heading = 0.0
        c, s = math.cos(-heading), math.sin(-heading)
        # Rotation about +y by -heading: x' = c x + s z, z' = -s x + c z.
        x = c * yup[..., 0] + s * yup[..., 2]
        z = -s * yup[..., 0] + c * yup[..., 2]
        yup = np.stack([x, yup[..., 1], z], axis=-1)
        yup = yup - np.array([yup[0, PELVIS, 0], 0.0, yup[0, PELVIS, 2]])
    robot = np.stack([yup[..., 2], yup[..., 0], yup[..., 1]], axis=-1)
    c, s = math.cos(yaw), math.sin(yaw)
    x = c * robot[..., 0] - s * robot[..., 1]
    y = s * robot[..., 0] + c * robot[..., 1]
    return np.stack([x, y, robot[..., 2]], axis=-1) + np.asarray(position, dtype=np.float64)


# How long the commanded goals are watched after an e-stop, s; and how close to their final
# (held) value they must be to count as stopped, rad.
ESTOP_WATCH_S = 0.5
ESTOP_SETTLED_RAD = 0.005

# The broken messages `--partner-corrupt-every` sends in turn, in place of a frame.
CORRUPTIONS = ("not_json", "nan_token", "wrong_joint_count", "far_jump")


def corrupt(kind: str, seq: int, stamp_s: float, joints: np.ndarray) -> bytes:
    """One broken skeleton message of `kind` (a glitching mocap system's output)."""
    if kind == "not_json":
        return b"\x00\xff{garbage" + bytes(range(16))
    if kind == "nan_token":
        bad = joints.tolist()
        bad[21][0] = float("nan")
        return json.dumps({"seq": seq, "stamp_s": stamp_s, "up": "z", "joints": bad}).encode()
    if kind == "wrong_joint_count":
        return json.dumps({"seq": seq, "stamp_s": stamp_s, "up": "z",
                           "joints": joints[:21].tolist()}).encode()
    far = joints.copy()
    far[21, 0] += 5.0  # the right wrist 5 m away: an implausible jump
    return json.dumps({"seq": seq, "stamp_s": stamp_s, "up": "z", "joints": far.tolist()}).encode()


def detect_cue(raw_zup: np.ndarray, threshold_m: float) -> int | None:
    """The first frame where a wrist has moved more than `threshold_m` from its frame-0
    position relative to the pelvis (the partner starts the interaction), or None."""
    rel = raw_zup[:, WRISTS, :] - raw_zup[:, PELVIS:PELVIS + 1, :]
    moved = np.linalg.norm(rel - rel[0], axis=-1).max(axis=-1)
    hit = np.nonzero(moved > threshold_m)[0]
    return int(hit[0]) if len(hit) else None


@dataclass(frozen=True)
class Capsule:
    name: str
    joint: int  # the SMPL joint the capsule ends at (a hand: its wrist; the head: the head)
    a: int  # joint index at one end (-1: computed, see segment())
    b: int
    radius: float


def capsules() -> list[Capsule]:
    out = [Capsule(JOINT_NAMES[j], j, PARENTS[j], j, RADIUS_BY_JOINT.get(JOINT_NAMES[j], 0.1))
           for j in range(1, NUM_JOINTS) if JOINT_NAMES[j] != "head"]
    out.append(Capsule("head", HEAD, NECK, HEAD, 0.06))
    for w in WRISTS:
        out.append(Capsule(JOINT_NAMES[w] + "_hand", w, -1, w, HAND_RADIUS_M))
    out.append(Capsule("head_top", HEAD, -2, HEAD, HEAD_RADIUS_M))
    return out


def segment(c: Capsule, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The capsule's end points for one frame's `(22, 3)` positions."""
    if c.a >= 0:
        return p[c.a], p[c.b]
    if c.a == -1:  # a hand beyond its wrist, along the forearm
        elbow = ELBOWS[WRISTS.index(c.b)]
        d = p[c.b] - p[elbow]
        n = np.linalg.norm(d)
        d = d / n if n > 1e-9 else np.zeros(3)
        return p[c.b], p[c.b] + d * HAND_LENGTH_M
    up = p[HEAD] - p[NECK]  # the head's sphere above the head joint
    n = np.linalg.norm(up)
    up = up / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])
    top = p[HEAD] + up * HEAD_OFFSET_M
    return top, top


def quat_z_to(d: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) turning +z onto the unit vector `d`."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, d))
    if c < -1.0 + 1e-9:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, d)
    q = np.array([1.0 + c, axis[0], axis[1], axis[2]])
    return q / np.linalg.norm(q)


class PartnerScene:
    """The partner's file, its placement, the mocap capsules and the run's measurements."""

    def __init__(self, args) -> None:
        self.args = args
        self.file = Path(args.partner_file)
        raw = load_positions(self.file)
        self.raw = raw
        self.frames = len(raw)
        self.fps = float(args.partner_fps)
        # Messages per second (a mocap system streams faster than the file's frame rate: the
        # pose shown is the file's frame at that time).
        self.rate = float(args.partner_rate_hz or self.fps)
        self.start_s = float(args.partner_start_s)
        self.loop = bool(args.partner_loop)
        self.placed = place(raw, tuple(args.partner_position), float(args.partner_yaw),
                            bool(args.partner_face_robot))
        if args.cue_frame is not None:
            if not 0 <= args.cue_frame < self.frames:
                raise PartnerFileError(
                    f"--cue-frame {args.cue_frame}: {self.file} has frames 0..{self.frames - 1}")
            self.cue_frame: int | None = int(args.cue_frame)
            self.cue_source = "given"
        else:
            self.cue_frame = detect_cue(raw, float(args.cue_threshold_m))
            self.cue_source = f"wrist moved > {args.cue_threshold_m} m"
        self.cue_s = None if self.cue_frame is None else self.start_s + self.cue_frame / self.fps
        self.caps = capsules()
        # Capsule half lengths from the first frame (a skeleton's bones keep their length).
        self.half_len = []
        for c in self.caps:
            a, b = segment(c, self.placed[0])
            self.half_len.append(0.5 * float(np.linalg.norm(b - a)))
        self.allowed: list[tuple[str, str]] = []
        for spec in args.allowed_contact:
            body, _, joint = spec.partition(":")
            if not body or joint not in JOINT_NAMES:
                raise ValueError(f"--allowed-contact {spec!r}: expected ROBOT_BODY:SMPL_JOINT "
                                 f"(a joint of {', '.join(JOINT_NAMES)})")
            self.allowed.append((body, joint))
        self.session = None
        self.own_session = None
        self.publisher = None
        self.wall0 = time.time()
        self.shown = -1  # index of the last frame shown (counting across loops)
        self.published = 0
        self.withheld = 0
        self.stopped_at_s: float | None = None
        self.corrupted: dict[str, int] = {}
        self.estop_sent_s: float | None = None
        self.estop_released_s: float | None = None
        # The robot's commanded goals for ESTOP_WATCH_S after the e-stop was sent (the
        # sidecar wires goal_source to the robot's present goals).
        self.goal_source = None
        self.estop_goals: list[tuple[float, np.ndarray]] = []
        self.finished = False
        self.sample_dt = 1.0 / float(args.trajectory_hz)
        self.next_sample_s = 0.0
        self.traj_t: list[float] = []
        self.traj_qpos: list[np.ndarray] = []
        self.traj_partner: list[np.ndarray] = []
        self.traj_sep: list[float] = []
        self.min_sep = math.inf
        self.min_sep_pair: tuple[str, str] | None = None
        self.min_sep_t: float | None = None
        self.min_sep_other = math.inf
        self.min_sep_other_pair: tuple[str, str] | None = None
        self.min_sep_other_t: float | None = None
        self.contacts: dict[tuple[str, str], dict] = {}
        self.cue_pose: np.ndarray | None = None
        self.onset_s: float | None = None
        self.onset_joint: str | None = None
        self.pre_cue_motion = 0.0
        self.pre_cue_ref: np.ndarray | None = None
        self.max_motion_after_cue = 0.0
        self.model: mujoco.MjModel | None = None

    def open_publisher(self, session=None) -> None:
        """Publishes the frames on `--partner-listen` / `--partner-connect` (an own session),
        else on `session` (the zenoh bridge's), else nowhere (shown and measured only)."""
        a = self.args
        if a.partner_listen or a.partner_connect:
            import zenoh

            from .zenoh_bridge import zenoh_config

            self.own_session = zenoh.open(zenoh_config(a.partner_listen, a.partner_connect))
            session = self.own_session
        if session is not None:
            import zenoh

            self.session = session
            self.publisher = session.declare_publisher(
                a.partner_key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)

    # The model ---------------------------------------------------------------------------
    def edit_spec(self, spec) -> None:
        """Adds the person's mocap capsules to the robot's scene before it is compiled."""
        for c, hl in zip(self.caps, self.half_len):
            body = spec.worldbody.add_body(name=PARTNER_BODY_PREFIX + c.name, mocap=True,
                                           pos=[0.0, 0.0, PARKED_Z_M])
            body.add_geom(name=PARTNER_BODY_PREFIX + c.name,
                          type=mujoco.mjtGeom.mjGEOM_CAPSULE if hl > 1e-6
                          else mujoco.mjtGeom.mjGEOM_SPHERE,
                          size=[c.radius, max(hl, 1e-6), 0.0], contype=0, conaffinity=0,
                          group=3, rgba=[0.85, 0.55, 0.35, 1.0])

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Resolves the capsules, the robot's joints (every hinge and slide: the reaction onset
        watches them all) and its collision geoms in the compiled model."""
        self.model, self.data = model, data
        hinge = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        joints = [j for j in range(model.njnt) if int(model.jnt_type[j]) in hinge]
        self.joint_qpos = np.array([int(model.jnt_qposadr[j]) for j in joints], dtype=np.int64)
        self.joint_names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or str(j)
                            for j in joints]
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, PARTNER_BODY_PREFIX + c.name)
               for c in self.caps]
        self.mocap = np.array([model.body_mocapid[b] for b in ids])
        self.partner_geoms = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, PARTNER_BODY_PREFIX + c.name)
             for c in self.caps])
        partner_bodies = set(ids)
        robot = []
        for g in range(model.ngeom):
            b = int(model.geom_bodyid[g])
            if b == 0 or b in partner_bodies:
                continue
            if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
                continue
            robot.append(g)
        if not robot:
            raise ValueError("the robot has no collision geoms to measure the separation with")
        self.robot_geoms = np.array(robot)
        self.robot_geom_body = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY,
                                                  int(model.geom_bodyid[g])) or str(g)
                                for g in robot]
        self.allowed_mask = np.zeros((len(robot), len(self.caps)), dtype=bool)
        for i, body in enumerate(self.robot_geom_body):
            for k, c in enumerate(self.caps):
                if (body, JOINT_NAMES[c.joint]) in self.allowed:
                    self.allowed_mask[i, k] = True
        known = set(self.robot_geom_body)
        for body, _ in self.allowed:
            if body not in known:
                raise ValueError(f"--allowed-contact: {body!r} is not a robot body with collision "
                                 f"geoms (those are: {', '.join(sorted(known))})")
        self.fromto = np.zeros(6)

    # Per physics step ------------------------------------------------------------------
    def frame_index(self, t: float) -> int | None:
        """The frame count shown at simulation time t (counting across loops and, without a
        loop, on past the end while the last pose is held), or None before the start."""
        if t < self.start_s:
            return None
        return int(math.floor((t - self.start_s) * self.rate + 1e-9))

    def pose_index(self, k: int) -> int:
        """The file's frame shown with the k-th message: looped, or the last one held after
        the end (a person who stopped moving is still tracked, and still streamed)."""
        j = int(math.floor(k * self.fps / self.rate + 1e-9))
        return j % self.frames if self.loop else min(j, self.frames - 1)

    def after_step(self) -> None:
        d = self.data
        t = float(d.time)
        k = self.frame_index(t)
        if k is not None and k > self.shown:
            for kk in range(self.shown + 1, k + 1):
                self._publish(kk)
            self.shown = k
            self.finished = not self.loop and self.pose_index(k) >= self.frames - 1
            self._show(self.placed[self.pose_index(k)])
        self._estop(t)
        if (self.estop_sent_s is not None and self.goal_source is not None
                and t <= self.estop_sent_s + ESTOP_WATCH_S):
            self.estop_goals.append((t, np.array(self.goal_source(), dtype=np.float64)))
        if self.cue_s is not None and self.cue_pose is None and t >= self.cue_s:
            self.cue_pose = d.qpos[self.joint_qpos].copy()
        if self.cue_pose is not None:
            moved = np.abs(d.qpos[self.joint_qpos] - self.cue_pose)
            j = int(np.argmax(moved))
            self.max_motion_after_cue = max(self.max_motion_after_cue, float(moved[j]))
            if self.onset_s is None and moved[j] > self.args.onset_threshold_rad:
                self.onset_s = t
                self.onset_joint = self.joint_names[j]
        elif self.cue_s is not None and t >= self.cue_s - 1.0:
            # How much the robot moved in the second before the cue (idle motion).
            q = d.qpos[self.joint_qpos]
            if self.pre_cue_ref is None:
                self.pre_cue_ref = q.copy()
            self.pre_cue_motion = max(self.pre_cue_motion,
                                      float(np.max(np.abs(q - self.pre_cue_ref))))
        if t + 1e-12 >= self.next_sample_s:
            self.next_sample_s += self.sample_dt
            if self.next_sample_s <= t:
                self.next_sample_s = t + self.sample_dt
            self._sample(t, k)

    def _publish(self, k: int) -> None:
        if self.publisher is None:
            return
        from .partner_pub import message

        a = self.args
        t = self.start_s + k / self.rate
        if a.partner_stop_at_s is not None and t >= a.partner_stop_at_s:
            # The stream stops (a mocap system that lost the person); the person goes on.
            if self.stopped_at_s is None:
                self.stopped_at_s = t
            self.withheld += 1
            return
        pose = self.raw[self.pose_index(k)]
        n = a.partner_corrupt_every
        if n is not None and k % n == n - 1:
            kind = CORRUPTIONS[(k // n) % len(CORRUPTIONS)]
            self.publisher.put(corrupt(kind, k, self.wall0 + t, pose))
            self.corrupted[kind] = self.corrupted.get(kind, 0) + 1
            return
        self.publisher.put(message(k, self.wall0 + t, "z", pose))
        self.published += 1

    def _estop(self, t: float) -> None:
        a = self.args
        if self.session is None or a.estop_at_s is None:
            return
        if self.estop_sent_s is None and t >= a.estop_at_s:
            self.session.put(f"symoflow/{a.robot}/estop", b"pressed")
            self.estop_sent_s = t
        if (a.estop_release_at_s is not None and self.estop_sent_s is not None
                and self.estop_released_s is None and t >= a.estop_release_at_s):
            # The button released: the daemon stays latched until `symoflow reset`.
            self.session.put(f"symoflow/{a.robot}/estop", b"released")
            self.estop_released_s = t

    def _show(self, p: np.ndarray) -> None:
        d = self.data
        for c, mid in zip(self.caps, self.mocap):
            a, b = segment(c, p)
            d.mocap_pos[mid] = 0.5 * (a + b)
            v = b - a
            n = float(np.linalg.norm(v))
            d.mocap_quat[mid] = quat_z_to(v / n) if n > 1e-9 else (1.0, 0.0, 0.0, 0.0)
        # Geom poses of mocap bodies follow at the next mj_step's forward; the distances need
        # them now.
        mujoco.mj_kinematics(self.model, d)

    def _sample(self, t: float, k: int | None) -> None:
        d = self.data
        self.traj_t.append(t)
        self.traj_qpos.append(d.qpos.copy())
        if k is None:
            self.traj_partner.append(np.full((NUM_JOINTS, 3), np.nan))
            self.traj_sep.append(math.nan)
            return
        self.traj_partner.append(self.placed[self.pose_index(k)].copy())
        sep = self._measure(t)
        self.traj_sep.append(sep)

    def _measure(self, t: float) -> float:
        m, d = self.model, self.data
        rg, pg = self.robot_geoms, self.partner_geoms
        centre = np.linalg.norm(d.geom_xpos[rg][:, None, :] - d.geom_xpos[pg][None, :, :], axis=-1)
        lower = centre - m.geom_rbound[rg][:, None] - m.geom_rbound[pg][None, :]
        best = math.inf
        for i, kk in zip(*np.nonzero(lower < MEASURE_WITHIN_M)):
            dist = mujoco.mj_geomDistance(m, d, int(rg[i]), int(pg[kk]), MEASURE_WITHIN_M,
                                          self.fromto)
            pair = (self.robot_geom_body[i], self.caps[kk].name)
            best = min(best, dist)
            if dist < self.min_sep:
                self.min_sep, self.min_sep_pair, self.min_sep_t = dist, pair, t
            if not self.allowed_mask[i, kk] and dist < self.min_sep_other:
                self.min_sep_other, self.min_sep_other_pair, self.min_sep_other_t = dist, pair, t
            if dist <= CONTACT_M:
                c = self.contacts.setdefault(pair, {
                    "robot_body": pair[0], "partner": pair[1],
                    "allowed": bool(self.allowed_mask[i, kk]),
                    "first_s": t, "samples": 0, "deepest_m": dist})
                c["samples"] += 1
                c["deepest_m"] = min(c["deepest_m"], dist)
        return best

    # Results ---------------------------------------------------------------------------
    def report(self) -> dict:
        def fin(x: float) -> float | None:
            return x if math.isfinite(x) else None

        latency = None if self.onset_s is None or self.cue_s is None else self.onset_s - self.cue_s
        series = [[round(t, 3), round(s, 4)] for t, s in zip(self.traj_t, self.traj_sep)
                  if math.isfinite(s)]
        contacts = sorted(self.contacts.values(), key=lambda c: c["first_s"])
        return {
            "file": str(self.file),
            "frames_in_file": self.frames,
            "fps": self.fps,
            "rate_hz": self.rate,
            "start_s": self.start_s,
            "loop": self.loop,
            "position_m": list(self.args.partner_position),
            "yaw_rad": self.args.partner_yaw,
            "face_robot": bool(self.args.partner_face_robot),
            "frames_shown": self.shown + 1,
            "file_finished": self.finished,
            "published": self.published,
            "key": self.args.partner_key if self.publisher is not None else None,
            "stream_stopped_at_s": self.stopped_at_s,
            "withheld": self.withheld,
            "corrupted": self.corrupted,
            "estop_sent_at_s": self.estop_sent_s,
            "estop_released_at_s": self.estop_released_s,
            "estop_response": self._estop_response(),
            "cue_frame": self.cue_frame,
            "cue_source": self.cue_source,
            "cue_s": self.cue_s,
            "onset_threshold_rad": self.args.onset_threshold_rad,
            "reaction_onset_s": self.onset_s,
            "reaction_onset_joint": self.onset_joint,
            "reaction_latency_s": latency,
            "robot_motion_in_second_before_cue_rad": self.pre_cue_motion,
            "robot_max_motion_after_cue_rad": self.max_motion_after_cue,
            "separation": {
                "contact_m": CONTACT_M,
                "min_m": fin(self.min_sep),
                "min_pair": list(self.min_sep_pair) if self.min_sep_pair else None,
                "min_at_s": self.min_sep_t,
                "min_excluding_allowed_m": fin(self.min_sep_other),
                "min_excluding_allowed_pair":
                    list(self.min_sep_other_pair) if self.min_sep_other_pair else None,
                "min_excluding_allowed_at_s": self.min_sep_other_t,
                "allowed_contact": [f"{b}:{j}" for b, j in self.allowed],
                "measured_within_m": MEASURE_WITHIN_M,
                "series_hz": float(self.args.trajectory_hz),
                "series": series,
            },
            "contacts": contacts,
            "disallowed_contacts": sum(c["samples"] for c in contacts if not c["allowed"]),
        }

    def _estop_response(self) -> dict | None:
        """When the commanded goals reached the pose they then held after the e-stop."""
        if self.estop_sent_s is None or not self.estop_goals:
            return None
        final = self.estop_goals[-1][1]
        settled = None
        for t, g in reversed(self.estop_goals):
            if float(np.max(np.abs(g - final), initial=0.0)) >= ESTOP_SETTLED_RAD:
                break
            settled = t
        first = self.estop_goals[0][1]
        return {
            "watched_s": ESTOP_WATCH_S,
            "settled_within_rad": ESTOP_SETTLED_RAD,
            "goals_settled_at_s": settled,
            "settled_after_s": None if settled is None else settled - self.estop_sent_s,
            "goal_travel_after_press_rad": float(np.max(np.abs(final - first), initial=0.0)),
            # The first 0.1 s: (s after the press, largest distance of a goal from its final).
            "deviation_rad": [[round(t - self.estop_sent_s, 4),
                               round(float(np.max(np.abs(g - final), initial=0.0)), 5)]
                              for t, g in self.estop_goals if t <= self.estop_sent_s + 0.1],
        }

    def write_trajectory(self, path: Path, robot: str, scene: str) -> None:
        n = len(self.traj_t)
        nq = self.model.nq if self.model is not None else 0
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(
            tmp, robot=np.array(robot), scene=np.array(scene),
            time_s=np.array(self.traj_t, dtype=np.float64),
            qpos=np.array(self.traj_qpos, dtype=np.float64).reshape(n, nq),
            partner=np.array(self.traj_partner, dtype=np.float64).reshape(n, NUM_JOINTS, 3),
            # Beyond MEASURE_WITHIN_M nothing is measured: unknown (NaN) in the file.
            min_separation_m=np.nan_to_num(np.array(self.traj_sep, dtype=np.float64),
                                           nan=np.nan, posinf=np.nan),
            caption=np.array(self.args.partner_caption or ""),
            report=np.array(json.dumps(self.report())))
        tmp.replace(path)

    def close(self) -> None:
        if self.publisher is not None:
            self.publisher.undeclare()
            self.publisher = None
        if self.own_session is not None:
            self.own_session.close()
            self.own_session = None


# The options add_arguments declared (check_arguments refuses them without --partner-file).
PARTNER_GROUP_ACTIONS: list = []


def add_arguments(ap) -> None:
    """The partner options of `python -m symoflow_sim`."""
    g = ap.add_argument_group("the partner (a person in the scene, published to the daemon)")
    PARTNER_GROUP_ACTIONS.clear()
    g.add_argument("--partner-file", type=Path, default=None, metavar="PERSON.npy",
                   help="InterHuman processed person file (T, 492) to play on simulation time")
    g.add_argument("--partner-position", type=_vec3, default=(1.2, 0.0, 0.0), metavar="X,Y,Z",
                   help="where the person stands in the robot frame, m (default 1.2,0,0)")
    g.add_argument("--partner-yaw", type=float, default=math.pi, metavar="RAD",
                   help="the person's yaw about z, rad (default pi: facing the robot)")
    g.add_argument("--partner-face-robot", action=argparse.BooleanOptionalAction, default=True,
                   help="re-anchor the file on its first frame (pelvis on the axis, facing +x) "
                        "before placing it, as the daemon's partner.face_robot (default on)")
    g.add_argument("--partner-start-s", type=float, default=1.0,
                   help="simulation time of the file's first frame, s (default 1)")
    g.add_argument("--partner-fps", type=float, default=30.0, help="the file's frame rate")
    g.add_argument("--partner-rate-hz", type=float, default=None,
                   help="messages per second (default: the file's frame rate; e.g. 120 as a "
                        "mocap system streams)")
    g.add_argument("--partner-loop", action="store_true", help="start again after the last frame")
    g.add_argument("--partner-listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint the partner's publisher listens on (default: the "
                        "--zenoh bridge's session, or none: shown and measured, not published)")
    g.add_argument("--partner-connect", action="append", default=[], metavar="ENDPOINT")
    g.add_argument("--partner-key", default="symoflow/partner/skeleton")
    g.add_argument("--partner-caption", default=None, help="text shown in the rendered video")
    g.add_argument("--cue-frame", type=int, default=None,
                   help="the partner's cue, a frame of the file (default: detected, "
                        "--cue-threshold-m)")
    g.add_argument("--cue-threshold-m", type=float, default=0.05,
                   help="cue = first frame where a wrist moved this far relative to the pelvis")
    g.add_argument("--onset-threshold-rad", type=float, default=0.05,
                   help="reaction onset = first time after the cue a robot joint moved this far")
    g.add_argument("--allowed-contact", action="append", default=[], metavar="BODY:JOINT",
                   help="a robot body that may touch the partner's capsule ending at an SMPL "
                        "joint (e.g. right_wrist_yaw_link:right_wrist), repeatable")
    g.add_argument("--partner-stop-at-s", type=float, default=None, metavar="S",
                   help="fault: stop publishing at this simulation time (the person goes on)")
    g.add_argument("--partner-corrupt-every", type=int, default=None, metavar="N",
                   help="fault: every N-th message is broken instead (not JSON, a NaN, 21 "
                        "joints, a 5 m jump, in turn)")
    g.add_argument("--estop-at-s", type=float, default=None, metavar="S",
                   help="press the daemon's e-stop (zenoh, symoflow/<robot>/estop) at this "
                        "simulation time")
    g.add_argument("--estop-release-at-s", type=float, default=None, metavar="S",
                   help="release the e-stop button at this simulation time (the daemon stays "
                        "latched until symoflow reset)")
    g.add_argument("--record-trajectory", type=Path, default=None, metavar="FILE.npz",
                   help="write robot qpos + person joints for symoflow_sim.render")
    g.add_argument("--trajectory-hz", type=float, default=30.0,
                   help="rate of the trajectory and separation samples (default 30)")
    PARTNER_GROUP_ACTIONS.extend(g._group_actions)


def check_arguments(ap, a) -> None:
    if a.partner_file is None:
        # Every other option of the group acts through the partner scene: refused without it
        # rather than silently ignored.
        for action in PARTNER_GROUP_ACTIONS:
            if action.dest != "partner_file" and getattr(a, action.dest) != action.default:
                ap.error(f"{action.option_strings[0]} needs --partner-file")
        return
    if not (a.partner_fps > 0 and math.isfinite(a.partner_fps)):
        ap.error(f"--partner-fps {a.partner_fps}: must be a positive number")
    if a.partner_rate_hz is not None and not 0 < a.partner_rate_hz <= 1000:
        ap.error(f"--partner-rate-hz {a.partner_rate_hz}: must be in (0, 1000]")
    if not (a.partner_start_s >= 0 and math.isfinite(a.partner_start_s)):
        ap.error(f"--partner-start-s {a.partner_start_s}: must be >= 0")
    if not math.isfinite(a.partner_yaw):
        ap.error(f"--partner-yaw {a.partner_yaw}: must be finite")
    if not 0 < a.trajectory_hz <= 1000:
        ap.error(f"--trajectory-hz {a.trajectory_hz}: must be in (0, 1000]")
    if a.partner_corrupt_every is not None and a.partner_corrupt_every < 2:
        ap.error(f"--partner-corrupt-every {a.partner_corrupt_every}: must be >= 2")
    if (a.estop_at_s is not None and not a.partner_listen and not a.partner_connect
            and not getattr(a, "zenoh", False)):
        ap.error("--estop-at-s needs a zenoh session: --partner-listen / --partner-connect "
                 "or --zenoh")
    if not (a.onset_threshold_rad > 0 and a.cue_threshold_m > 0):
        ap.error("--onset-threshold-rad and --cue-threshold-m must be > 0")


def _vec3(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        v = tuple(float(x) for x in parts)
    except ValueError:
        v = ()
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise argparse.ArgumentTypeError(f"{text!r}: expected three finite numbers X,Y,Z")
    return v  # type: ignore[return-value]
