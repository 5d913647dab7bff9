"""zenoh JointState in and out of the MuJoCo robot (`--zenoh`).

Commands arrive as `sensor_msgs/JointState` on the zenoh-bridge-ros2dds key of the command
topic (CDR) and on its `symoflow/` compact key; feedback goes out on the feedback topic's keys
(both encodings by default). Keys: ROS topic `/a/b` with namespace `/ns` -> `ns/a/b`; compact:
`symoflow/ns/a/b`. A command's shape says what it means (the Rust ZenohJointGroup uses the same
rule): positions -> drive those joints' position actuators to them; no positions and all-zero
velocities -> damp; names only -> torque off. Joints a command does not name keep their state.

Lock-step: each command advances physics `--steps-per-sync` steps, then one feedback message
goes out; with no command for IDLE_FEEDBACK_S the last state is republished (so a controller
can connect). Real time: physics follows the wall clock; feedback at `--zenoh-rate-hz`.
On SIGTERM the commands still arriving are applied before the report (quiet STOP_QUIET_S).
Scouting is always off: only the listen / connect endpoints given are used.
"""

from __future__ import annotations

import json
import math
import queue
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from . import jointstate as js
from .robot import RunStats, load_model

IDLE_FEEDBACK_S = 0.05
# On stop, commands still arriving are applied until none came for STOP_QUIET_S (bounded).
STOP_QUIET_S = 0.25
STOP_DRAIN_MAX_S = 2.0
QUEUE_DEPTH = 1024
# Damping gain of a damped joint, as a fraction of its position gain (N m s/rad per N m/rad).
DAMP_KV_PER_KP = 0.1
# Velocity gain of a position-driven joint, as a fraction of its position gain: a joint
# position controller is a PD, not a bare spring. 0.025 is the ratio of the G1's MIT gains in
# robots/g1/driver.toml (arms kp 60 / kd 1.5). Without it (joint damping alone) the G1's arms
# overshot their commands and the wrists hit the hips in the end-to-end scenarios.
DRIVE_KV_PER_KP = 0.025


def ros_key(namespace: str, topic: str) -> str:
    parts = [p for p in namespace.strip("/").split("/") if p]
    parts += [p for p in topic.strip("/").split("/") if p]
    if not parts or not topic.strip("/"):
        raise ValueError(f"topic {topic!r} is empty")
    return "/".join(parts)


def compact_key(namespace: str, topic: str) -> str:
    return "symoflow/" + ros_key(namespace, topic)


@dataclass
class ZenohCounters:
    commands: int = 0
    commands_cdr: int = 0
    commands_compact: int = 0
    decode_errors: int = 0
    unknown_joints: int = 0
    position_commands: int = 0
    damp_commands: int = 0
    release_commands: int = 0
    feedback_published: int = 0
    queue_overflows: int = 0


class PositionRobot:
    """Every joint of the scene that has a position actuator, addressed by name."""

    def __init__(self, robot: str, scene: str, edit_spec=None) -> None:
        self.robot = robot
        self.scene = scene
        self.model = load_model(robot, scene, edit_spec)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.names: list[str] = []
        qpos, dof, act, lo, hi = [], [], [], [], []
        for a in range(m.nu):
            j = int(m.actuator_trnid[a, 0])
            if int(m.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT) or j < 0:
                continue
            if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE),
                                          int(mujoco.mjtJoint.mjJNT_SLIDE)):
                continue
            self.names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j))
            qpos.append(int(m.jnt_qposadr[j]))
            dof.append(int(m.jnt_dofadr[j]))
            act.append(a)
            lo.append(float(m.jnt_range[j, 0]))
            hi.append(float(m.jnt_range[j, 1]))
        if not self.names:
            raise ValueError(f"robots/{robot}: the {scene} scene has no position actuators")
        self.index = {n: k for k, n in enumerate(self.names)}
        self.qpos_idx = np.array(qpos)
        self.dof_idx = np.array(dof)
        self.act_idx = np.array(act)
        self.range_lo = np.array(lo)
        self.range_hi = np.array(hi)
        self.kp = m.actuator_gainprm[self.act_idx, 0].copy()
        self.map = self.names  # RunStats sizes its arrays from len(map)
        self.goal_rad = np.zeros(len(self.names))
        self.driven_mask = np.zeros(len(self.names), dtype=bool)
        self.damped = np.zeros(len(self.names), dtype=bool)
        for k in range(len(self.names)):
            self._release(k)
        mujoco.mj_forward(m, self.data)
        self.stats = RunStats(self)

    @property
    def joint_names(self) -> list[str]:
        return self.names

    def _release(self, k: int) -> None:
        m, a = self.model, self.act_idx[k]
        self.data.qfrc_applied[self.dof_idx[k]] = 0.0
        m.actuator_gainprm[a, 0] = 0.0
        m.actuator_biasprm[a, 1] = 0.0
        m.actuator_biasprm[a, 2] = 0.0
        self.driven_mask[k] = False
        self.damped[k] = False

    def drive(self, k: int, goal: float, velocity: float = 0.0) -> None:
        """PD toward `goal` with `velocity` as feed-forward:
        force = kp (goal - q) + kv (velocity - dq), kv = DRIVE_KV_PER_KP kp."""
        m, a = self.model, self.act_idx[k]
        kv = DRIVE_KV_PER_KP * self.kp[k]
        m.actuator_gainprm[a, 0] = self.kp[k]
        m.actuator_biasprm[a, 1] = -self.kp[k]
        m.actuator_biasprm[a, 2] = -kv
        self.data.ctrl[a] = goal
        self.data.qfrc_applied[self.dof_idx[k]] = kv * velocity
        self.goal_rad[k] = goal
        self.driven_mask[k] = True
        self.damped[k] = False

    def damp(self, k: int) -> None:
        self._release(k)
        self.model.actuator_biasprm[self.act_idx[k], 2] = -DAMP_KV_PER_KP * self.kp[k]
        self.damped[k] = True

    def release(self, k: int) -> None:
        self._release(k)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
            self.stats.after_step()

    def joint_forces(self) -> np.ndarray:
        return self.data.actuator_force[self.act_idx]

    def joint_extras(self, k: int) -> dict:
        return {"torque_on": bool(self.driven_mask[k]), "damped": bool(self.damped[k])}

    def state(self) -> js.JointState:
        d = self.data
        t = float(d.time)
        sec = int(math.floor(t))
        return js.JointState(
            sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000, frame_id="",
            name=list(self.names),
            position=[float(v) for v in d.qpos[self.qpos_idx]],
            velocity=[float(v) for v in d.qvel[self.dof_idx]],
            effort=[float(v) for v in self.joint_forces()],
        )


def zenoh_config(listen: list[str], connect: list[str]):
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    return c


class ZenohBridge:
    """The robot behind zenoh: a subscriber queue filled by zenoh's thread, drained here."""

    def __init__(self, args) -> None:
        import zenoh

        self.args = args
        from .partner import PartnerScene

        self.partner = PartnerScene(args) if args.partner_file else None
        self.robot = PositionRobot(args.robot, args.scene,
                                   self.partner.edit_spec if self.partner else None)
        if self.partner:
            self.partner.bind(self.robot.model, self.robot.data)
            self.partner.goal_source = lambda: self.robot.goal_rad
            self.robot.stats.observers.append(self.partner.after_step)
        self.counters = ZenohCounters()
        self.queue: queue.Queue[tuple[str, bytes]] = queue.Queue(QUEUE_DEPTH)
        self.compact_in = js.CompactDecoder()
        self.seq = 0
        ns = args.zenoh_namespace
        self.command_keys = [ros_key(ns, args.zenoh_command_topic),
                             compact_key(ns, args.zenoh_command_topic)]
        self.feedback_keys: list[tuple[str, str]] = []
        if args.zenoh_feedback_encoding in ("cdr", "both"):
            self.feedback_keys.append(("cdr", ros_key(ns, args.zenoh_feedback_topic)))
        if args.zenoh_feedback_encoding in ("compact", "both"):
            self.feedback_keys.append(("compact", compact_key(ns, args.zenoh_feedback_topic)))
        self.session = zenoh.open(zenoh_config(args.zenoh_listen, args.zenoh_connect))
        self.subscribers = [self.session.declare_subscriber(k, self._on_sample)
                            for k in self.command_keys]
        # Every feedback message delivered, in order (the compact stream needs each one).
        self.publishers = [(enc, self.session.declare_publisher(
                                k, congestion_control=zenoh.CongestionControl.BLOCK, express=True))
                           for enc, k in self.feedback_keys]
        self.latencies_s: list[float] = []
        self.started_s = time.monotonic()
        if self.partner:
            self.partner.open_publisher(self.session)

    def _on_sample(self, sample) -> None:
        try:
            self.queue.put_nowait((str(sample.key_expr), sample.payload.to_bytes()))
        except queue.Full:
            self.counters.queue_overflows += 1

    def apply(self, payload: bytes) -> bool:
        """Decodes and applies one command; False if it was not a valid JointState."""
        c = self.counters
        try:
            enc, m = js.decode_any(payload, self.compact_in)
        except (js.CodecError, UnicodeDecodeError, IndexError, ValueError):
            c.decode_errors += 1
            return False
        c.commands += 1
        if enc == "cdr":
            c.commands_cdr += 1
        else:
            c.commands_compact += 1
        r = self.robot
        if m.position:
            c.position_commands += 1
        elif m.velocity and all(v == 0.0 for v in m.velocity):
            c.damp_commands += 1
        elif not m.velocity and not m.effort:
            c.release_commands += 1
        for i, name in enumerate(m.name):
            k = r.index.get(name)
            if k is None:
                c.unknown_joints += 1
                continue
            if m.position:
                ff = m.velocity[i] if len(m.velocity) == len(m.name) else 0.0
                r.drive(k, m.position[i], ff if math.isfinite(ff) else 0.0)
            elif m.velocity and m.velocity[i] == 0.0:
                r.damp(k)
            elif not m.velocity and not m.effort:
                r.release(k)
        return True

    def publish_feedback(self) -> None:
        m = self.robot.state()
        for enc, pub in self.publishers:
            if enc == "cdr":
                pub.put(js.encode_cdr(m))
            else:
                # Names every 50 messages, as the Rust CompactEncoder does by default.
                pub.put(js.encode_compact(m, self.seq, with_names=self.seq % 50 == 0))
        self.seq += 1
        self.counters.feedback_published += 1

    def run(self, should_stop, duration_s: float | None) -> None:
        a, r = self.args, self.robot
        dt = float(r.model.opt.timestep)
        t0 = time.monotonic()
        steps_done = 0
        last_feedback = 0.0
        period = 1.0 / a.zenoh_rate_hz
        self.publish_feedback()
        while not should_stop():
            now = time.monotonic()
            if duration_s is not None and now - t0 >= duration_s:
                break
            timeout = IDLE_FEEDBACK_S if a.lock_step else min(period, dt)
            try:
                key, payload = self.queue.get(timeout=timeout)
            except queue.Empty:
                key = None
            if key is not None and self.handle(payload):
                last_feedback = time.monotonic()
            now = time.monotonic()
            if a.lock_step:
                if now - last_feedback >= IDLE_FEEDBACK_S and self.queue.empty():
                    self.publish_feedback()
                    last_feedback = now
                continue
            due = int((now - t0) / dt) - steps_done
            if due > 0:
                r.step(min(due, 50))
                steps_done += due
            if now - last_feedback >= period:
                self.publish_feedback()
                last_feedback = now
        self.drain_on_stop()

    def handle(self, payload: bytes) -> bool:
        """Applies one command; in lock-step also steps and answers. True if it answered."""
        a = self.args
        t_rx = time.monotonic()
        if not self.apply(payload) or not a.lock_step:
            return False
        self.robot.step(a.steps_per_sync)
        self.publish_feedback()
        self.latencies_s.append(time.monotonic() - t_rx)
        return True

    def drain_on_stop(self) -> None:
        """Applies the commands still arriving when asked to stop (a controller's last
        release must not be lost): until none came for STOP_QUIET_S, at most STOP_DRAIN_MAX_S."""
        deadline = time.monotonic() + STOP_DRAIN_MAX_S
        while (left := deadline - time.monotonic()) > 0:
            try:
                _, payload = self.queue.get(timeout=min(STOP_QUIET_S, left))
            except queue.Empty:
                return
            self.handle(payload)

    def report(self) -> dict:
        r = self.robot
        joints = r.stats.joints()
        lat = sorted(self.latencies_s)
        out = {
            "robot": r.robot,
            "scene": r.scene,
            "bus": "zenoh",
            "mode": "lock_step" if self.args.lock_step else "real_time",
            "steps_per_sync": self.args.steps_per_sync,
            "timestep_s": float(r.model.opt.timestep),
            "sim_time_s": float(r.data.time),
            "physics_steps": r.stats.steps,
            "zenoh": {
                **self.counters.__dict__,
                "command_keys": self.command_keys,
                "feedback_keys": [k for _, k in self.feedback_keys],
                "listen": self.args.zenoh_listen,
                "connect": self.args.zenoh_connect,
                "step_and_publish_us_p50": lat[len(lat) // 2] * 1e6 if lat else None,
            },
            **r.stats.summary(joints),
            "joints": joints,
        }
        out["wall_time_s"] = time.monotonic() - self.started_s
        out["real_time_factor"] = self.robot.stats.real_time_factor()
        if self.partner:
            out["partner"] = self.partner.report()
        return out

    def close(self) -> None:
        if self.partner:
            self.partner.close()
        for s in self.subscribers:
            s.undeclare()
        for _, p in self.publishers:
            p.undeclare()
        self.session.close()
