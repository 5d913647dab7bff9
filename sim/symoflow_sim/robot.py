"""The robot in MuJoCo behind emulated Dynamixel servos, and the statistics of the run.

Joint <-> tick conversion follows the robot's `driver.toml`:
`goal_tick = centre + direction * (rad + zero_offset_rad) * ticks_per_rev / 2 pi` and
`rad = direction * (tick - centre) * 2 pi / ticks_per_rev - zero_offset_rad`.
A servo with torque on drives its MuJoCo position actuator to the goal (only the position
operating modes 3, 4 and 5 are emulated); with torque off the actuator's gain and bias are
zeroed, so the joint is limp (joint damping and friction loss remain, like a back-driven servo).
"""

from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .servo import (
    CURRENT_UNIT_A,
    POSITION_MODES,
    VELOCITY_UNIT_RAD_S,
    XSeriesServo,
)

# Joint beyond its MJCF range by more than this counts as a limit violation: MuJoCo's soft
# limits let a driven joint sink in by a few mrad, which the real hard stop also allows.
LIMIT_TOLERANCE_RAD = 0.02
# Torque constant of an XM430-W350 (stall 4.1 N m at 2.3 A), as the Rust driver assumes.
TORQUE_CONSTANT_NM_PER_A = 1.78
# How often the commanded pose is checked for self-contacts (physics steps).
COMMANDED_CHECK_STEPS = 10
# Goal changes closer together than this belong to one interval of commanded motion, s.
MOTION_MERGE_GAP_S = 0.05
# A goal that moved more than this since the previous step counts as commanded motion, rad.
GOAL_CHANGE_RAD = 1e-6
# The timelines keep at most this many entries (a run that flips more is summarised by counts).
TIMELINE_MAX = 2000


def repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class ServoMap:
    """One servo of driver.toml, resolved against the MuJoCo model."""

    joint: str
    servo_id: int
    direction: int
    zero_offset_rad: float
    qpos_adr: int
    dof_adr: int
    actuator: int
    range_rad: tuple[float, float]


def scene_path(robot: str, scene: str) -> Path:
    name = {"fixed": "scene_fixed.xml", "free": "scene.xml"}[scene]
    return repo_root() / "robots" / robot / name


def load_model(robot: str, scene: str, edit_spec=None) -> mujoco.MjModel:
    """The robot's scene; `edit_spec(spec)` may add to it first (the partner's capsules)."""
    path = scene_path(robot, scene)
    if edit_spec is None:
        return mujoco.MjModel.from_xml_path(str(path))
    spec = mujoco.MjSpec.from_file(str(path))
    edit_spec(spec)
    return spec.compile()


class DynamixelRobot:
    """MuJoCo model + data, the servos of its bus, and the run statistics."""

    def __init__(self, robot: str, scene: str, edit_spec=None) -> None:
        self.robot = robot
        self.scene = scene
        self.model = load_model(robot, scene, edit_spec)
        self.data = mujoco.MjData(self.model)
        cfg = tomllib.loads((repo_root() / "robots" / robot / "driver.toml").read_text())
        if cfg.get("bus") != "dynamixel":
            raise ValueError(f"robots/{robot}/driver.toml: bus is {cfg.get('bus')!r}, not dynamixel")
        self.ticks_per_rev = int(cfg.get("ticks_per_rev", 4096))
        self.centre_tick = int(cfg.get("centre_tick", self.ticks_per_rev // 2))
        m = self.model
        self.map: list[ServoMap] = []
        for s in cfg["servo"]:
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, s["joint"])
            if j < 0:
                raise ValueError(f"driver.toml joint {s['joint']!r} is not in the model")
            acts = [a for a in range(m.nu) if m.actuator_trnid[a, 0] == j]
            if len(acts) != 1:
                raise ValueError(f"joint {s['joint']!r} needs exactly one actuator, has {len(acts)}")
            self.map.append(
                ServoMap(
                    joint=s["joint"],
                    servo_id=int(s["id"]),
                    direction=int(s.get("direction", 1)),
                    zero_offset_rad=float(s.get("zero_offset_rad", 0.0)),
                    qpos_adr=int(m.jnt_qposadr[j]),
                    dof_adr=int(m.jnt_dofadr[j]),
                    actuator=acts[0],
                    range_rad=(float(m.jnt_range[j, 0]), float(m.jnt_range[j, 1])),
                )
            )
        self.kp = m.actuator_gainprm[:, 0].copy()
        self.servos: list[XSeriesServo] = []
        for sm in self.map:
            a, b = (self.rad_to_ticks(sm, r) for r in sm.range_rad)
            self.servos.append(XSeriesServo(sm.servo_id, min(a, b), max(a, b)))
        self.qpos_idx = np.array([sm.qpos_adr for sm in self.map])
        self.act_idx = np.array([sm.actuator for sm in self.map])
        self.range_lo = np.array([sm.range_rad[0] for sm in self.map])
        self.range_hi = np.array([sm.range_rad[1] for sm in self.map])
        # Refreshed by apply_goals: what each servo is commanding, for the statistics.
        self.goal_rad = np.zeros(len(self.map))
        self.driven_mask = np.zeros(len(self.map), dtype=bool)
        mujoco.mj_forward(m, self.data)
        self.stats = RunStats(self)
        self.publish_present()

    # Units -------------------------------------------------------------------------------
    def rad_to_ticks(self, sm: ServoMap, rad: float) -> int:
        return round(
            self.centre_tick
            + sm.direction * (rad + sm.zero_offset_rad) * self.ticks_per_rev / (2 * math.pi)
        )

    def ticks_to_rad(self, sm: ServoMap, ticks: int) -> float:
        return (
            sm.direction * (ticks - self.centre_tick) * 2 * math.pi / self.ticks_per_rev
            - sm.zero_offset_rad
        )

    # Coupling ---------------------------------------------------------------------------
    def driven(self, servo: XSeriesServo) -> bool:
        return servo.torque_on and servo.operating_mode in POSITION_MODES

    def apply_goals(self) -> None:
        m, d = self.model, self.data
        for k, (sm, s) in enumerate(zip(self.map, self.servos)):
            a = sm.actuator
            self.driven_mask[k] = self.driven(s)
            self.goal_rad[k] = self.ticks_to_rad(sm, s.goal_ticks)
            if self.driven_mask[k]:
                m.actuator_gainprm[a, 0] = self.kp[a]
                m.actuator_biasprm[a, 1] = -self.kp[a]
                d.ctrl[a] = self.goal_rad[k]
            else:
                m.actuator_gainprm[a, 0] = 0.0
                m.actuator_biasprm[a, 1] = 0.0
                d.ctrl[a] = d.qpos[sm.qpos_adr]

    def publish_present(self) -> None:
        d = self.data
        tick_ms = int(d.time * 1000.0)
        for sm, s in zip(self.map, self.servos):
            q = float(d.qpos[sm.qpos_adr])
            qd = float(d.qvel[sm.dof_adr])
            f = float(d.actuator_force[sm.actuator])
            ticks = self.rad_to_ticks(sm, q)
            vel = round(sm.direction * qd / VELOCITY_UNIT_RAD_S)
            cur = round(sm.direction * f / TORQUE_CONSTANT_NM_PER_A / CURRENT_UNIT_A)
            cur = max(-32768, min(32767, cur))
            s.set_present(ticks, vel, cur, tick_ms)

    def step(self, n: int = 1) -> None:
        """Advances physics `n` steps with the servos' present goals and torque states."""
        self.apply_goals()
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
            self.stats.after_step()
        self.publish_present()

    @property
    def joint_names(self) -> list[str]:
        return [sm.joint for sm in self.map]

    def joint_forces(self) -> np.ndarray:
        return self.data.actuator_force[self.act_idx]

    def joint_extras(self, k: int) -> dict:
        s = self.servos[k]
        return {
            "servo_id": s.id,
            "torque_on": s.torque_on,
            "goals_clamped": s.goals_clamped,
            "goals_refused": s.goals_refused,
            "watchdog_trips": s.watchdog_trips,
        }

    def joint_positions_rad(self) -> dict[str, float]:
        return {sm.joint: float(self.data.qpos[sm.qpos_adr]) for sm in self.map}


class RunStats:
    """Tracking error, limit violations, self-collisions and peak forces over a run."""

    def __init__(self, robot: DynamixelRobot) -> None:
        self.r = robot
        n = len(robot.map)
        self.steps = 0
        self.err_sq = np.zeros(n)
        self.err_max = np.zeros(n)
        self.err_samples = np.zeros(n, dtype=np.int64)
        self.limit_violations = np.zeros(n, dtype=np.int64)
        self.limit_excess_max = np.zeros(n)
        self.peak_force = np.zeros(n)
        self.self_contacts = 0
        self.self_contact_steps = 0
        self.self_pairs: set[tuple[str, str]] = set()
        # Called after every physics step (the partner scene's measurements).
        self.observers: list = []
        # The commanded pose (goals of the driven joints, the rest as measured), checked for
        # self-contacts every COMMANDED_CHECK_STEPS: tells a command that collides (the
        # controller's fault) from a tracking lag that does (the physics').
        self.scratch: mujoco.MjData | None = None
        self.commanded_checks = 0
        self.commanded_self_contact_checks = 0
        self.commanded_self_pairs: set[tuple[str, str]] = set()
        # What the controller commanded over time: intervals of changing goals, and the number
        # of driven (torque on, position-controlled) joints whenever it changes.
        self.goal_prev: np.ndarray | None = None
        # Wall clock at the first physics step (the real-time factor counts from there).
        self.first_step_wall_s: float | None = None
        self.moving: list[list[float]] = []
        self.driven_timeline: list[list[float]] = []
        self.timeline_dropped = 0

    def after_step(self) -> None:
        if self.first_step_wall_s is None:
            self.first_step_wall_s = time.monotonic()
        self._count()
        self._timeline()
        if self.steps % COMMANDED_CHECK_STEPS == 0 and self.r.driven_mask.any():
            self._check_commanded()
        for f in self.observers:
            f()

    def _timeline(self) -> None:
        r = self.r
        t = float(r.data.time)
        n = int(r.driven_mask.sum())
        if not self.driven_timeline or self.driven_timeline[-1][1] != n:
            self._append(self.driven_timeline, [t, n])
        goal = r.goal_rad
        if self.goal_prev is not None and r.driven_mask.any():
            changed = np.abs(goal - self.goal_prev)[r.driven_mask]
            if changed.size and float(changed.max()) > GOAL_CHANGE_RAD:
                if self.moving and t - self.moving[-1][1] <= MOTION_MERGE_GAP_S:
                    self.moving[-1][1] = t
                else:
                    self._append(self.moving, [t, t])
        self.goal_prev = goal.copy()

    def _append(self, timeline: list, entry: list) -> None:
        if len(timeline) < TIMELINE_MAX:
            timeline.append(entry)
        else:
            self.timeline_dropped += 1

    def real_time_factor(self) -> float | None:
        """Simulated seconds per wall-clock second since the first step."""
        if self.first_step_wall_s is None:
            return None
        wall = time.monotonic() - self.first_step_wall_s
        return float(self.r.data.time) / wall if wall > 0 else None

    def timeline_report(self) -> dict:
        return {
            "goal_change_rad": GOAL_CHANGE_RAD,
            "merge_gap_s": MOTION_MERGE_GAP_S,
            "moving_intervals_s": [[round(a, 4), round(b, 4)] for a, b in self.moving],
            "driven_joints": [[round(t, 4), n] for t, n in self.driven_timeline],
            "dropped_entries": self.timeline_dropped,
        }

    def _self_pairs(self, m: mujoco.MjModel, d: mujoco.MjData) -> list[tuple[str, str]]:
        ncon = d.ncon
        if not ncon:
            return []
        out = []
        b1s = m.geom_bodyid[d.contact.geom1[:ncon]]
        b2s = m.geom_bodyid[d.contact.geom2[:ncon]]
        for b1, b2 in zip(b1s.tolist(), b2s.tolist()):
            # Body 0 is the world (floor); every other contact is the robot touching itself.
            if b1 != 0 and b2 != 0:
                n1 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b1) or str(b1)
                n2 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b2) or str(b2)
                out.append(tuple(sorted((n1, n2))))
        return out

    def _check_commanded(self) -> None:
        r, m = self.r, self.r.model
        if self.scratch is None:
            self.scratch = mujoco.MjData(m)
        sd = self.scratch
        sd.qpos[:] = r.data.qpos
        sd.mocap_pos[:] = r.data.mocap_pos
        sd.mocap_quat[:] = r.data.mocap_quat
        idx = r.qpos_idx[r.driven_mask]
        sd.qpos[idx] = r.goal_rad[r.driven_mask]
        mujoco.mj_kinematics(m, sd)
        mujoco.mj_collision(m, sd)
        self.commanded_checks += 1
        pairs = self._self_pairs(m, sd)
        if pairs:
            self.commanded_self_contact_checks += 1
            self.commanded_self_pairs.update(pairs)

    def commanded_report(self) -> dict:
        return {
            "checked_every_steps": COMMANDED_CHECK_STEPS,
            "checks": self.commanded_checks,
            "self_collision_checks": self.commanded_self_contact_checks,
            "self_collision_pairs": sorted(list(p) for p in self.commanded_self_pairs),
        }

    def _count(self) -> None:
        r, d, m = self.r, self.r.data, self.r.model
        self.steps += 1
        q = d.qpos[r.qpos_idx]
        excess = np.maximum(np.maximum(r.range_lo - q, q - r.range_hi), 0.0)
        self.limit_violations += excess > LIMIT_TOLERANCE_RAD
        np.maximum(self.limit_excess_max, excess, out=self.limit_excess_max)
        np.maximum(self.peak_force, np.abs(r.joint_forces()), out=self.peak_force)
        driven = r.driven_mask
        e = np.abs(r.goal_rad - q) * driven
        self.err_sq += e * e
        np.maximum(self.err_max, e, out=self.err_max)
        self.err_samples += driven
        pairs = self._self_pairs(m, d)
        self.self_pairs.update(pairs)
        self.self_contacts += len(pairs)
        self.self_contact_steps += 1 if pairs else 0

    def summary(self, joints: dict[str, dict]) -> dict:
        """The report keys every bus shares, from the statistics and `joints()`."""
        rms = [j["rms_error_rad"] for j in joints.values() if j["rms_error_rad"] is not None]
        mx = [j["max_error_rad"] for j in joints.values() if j["max_error_rad"] is not None]
        return {
            "limit_violations": sum(j["limit_violation_steps"] for j in joints.values()),
            "limit_tolerance_rad": LIMIT_TOLERANCE_RAD,
            "self_collision_contacts": self.self_contacts,
            "self_collision_steps": self.self_contact_steps,
            "self_collision_pairs": sorted(list(pr) for pr in self.self_pairs),
            "commanded_pose": self.commanded_report(),
            "commands": self.timeline_report(),
            "tracking_rms_error_rad_max": max(rms) if rms else None,
            "tracking_max_error_rad": max(mx) if mx else None,
            "peak_actuator_force_nm": max(j["peak_actuator_force_nm"] for j in joints.values()),
        }

    def joints(self) -> dict[str, dict]:
        r, d = self.r, self.r.data
        out = {}
        for k, name in enumerate(r.joint_names):
            n = int(self.err_samples[k])
            q = float(d.qpos[r.qpos_idx[k]])
            goal = float(r.goal_rad[k])
            out[name] = {
                "torque_on": bool(r.driven_mask[k]),
                "goal_rad": goal,
                "present_rad": q,
                "final_error_rad": abs(goal - q),
                "rms_error_rad": math.sqrt(self.err_sq[k] / n) if n else None,
                "max_error_rad": float(self.err_max[k]) if n else None,
                "driven_steps": n,
                "limit_violation_steps": int(self.limit_violations[k]),
                "limit_excess_max_rad": float(self.limit_excess_max[k]),
                "peak_actuator_force_nm": float(self.peak_force[k]),
                **r.joint_extras(k),
            }
        return out


@dataclass(frozen=True)
class MotorMap:
    """One MIT motor of driver.toml, resolved against the MuJoCo model."""

    joint: str
    motor_id: int
    direction: int
    zero_offset_rad: float
    qpos_adr: int
    dof_adr: int
    actuator: int
    range_rad: tuple[float, float]
    bus: str = ""


class MitRobot:
    """MuJoCo model whose joints on some CAN buses are driven by emulated MIT motors.

    `buses` is one bus name or a list of them. Motor ids are unique per bus only, so a motor is
    addressed by (bus, id). The buses' joints get the MIT torque (`motor.torque_nm`, mapped through direction and
    zero offset: motor angle = direction * (joint + zero_offset)) as an applied generalised
    force, with their MJCF position actuators switched off; every other joint is held at 0
    rad by its position actuator (the buses the sidecar does not emulate).
    """

    def __init__(self, robot: str, scene: str, buses: str | list[str], edit_spec=None) -> None:
        from .can_mit import MitLimits, MitMotor

        self.robot = robot
        self.scene = scene
        self.buses: list[str] = [buses] if isinstance(buses, str) else list(buses)
        if not self.buses or len(set(self.buses)) != len(self.buses):
            raise ValueError(f"CAN buses {self.buses}: none or one given twice")
        # The one-bus case's name (None with several buses).
        self.bus = self.buses[0] if len(self.buses) == 1 else None
        self.model = load_model(robot, scene, edit_spec)
        self.data = mujoco.MjData(self.model)
        cfg = tomllib.loads((repo_root() / "robots" / robot / "driver.toml").read_text())
        if cfg.get("bus") != "can" or cfg.get("protocol") != "mit":
            raise ValueError(f"robots/{robot}/driver.toml: not a MIT-mode CAN robot")
        models = {
            name: MitLimits(float(v["p_max_rad"]), float(v["v_max_rad_s"]), float(v["t_max_nm"]))
            for name, v in cfg["models"].items()
        }
        m = self.model
        self.map: list[MotorMap] = []
        self.motors: list[MitMotor] = []
        for s in cfg["motor"]:
            if s["bus"] not in self.buses:
                continue
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, s["joint"])
            if j < 0:
                raise ValueError(f"driver.toml joint {s['joint']!r} is not in the model")
            acts = [a for a in range(m.nu) if m.actuator_trnid[a, 0] == j]
            self.map.append(
                MotorMap(
                    joint=s["joint"],
                    motor_id=int(s["id"]),
                    direction=int(s.get("direction", 1)),
                    zero_offset_rad=float(s.get("zero_offset_rad", 0.0)),
                    qpos_adr=int(m.jnt_qposadr[j]),
                    dof_adr=int(m.jnt_dofadr[j]),
                    actuator=acts[0] if acts else -1,
                    range_rad=(float(m.jnt_range[j, 0]), float(m.jnt_range[j, 1])),
                    bus=s["bus"],
                )
            )
            self.motors.append(MitMotor(int(s["id"]), models[s["model"]]))
        # (bus, motor id) -> index into map / motors; bus -> its indices.
        self.index: dict[tuple[str, int], int] = {}
        self.bus_motors: dict[str, list[int]] = {b: [] for b in self.buses}
        for k, mm in enumerate(self.map):
            if (mm.bus, mm.motor_id) in self.index:
                raise ValueError(f"robots/{robot}/driver.toml: motor id {mm.motor_id} twice "
                                 f"on bus {mm.bus!r}")
            self.index[(mm.bus, mm.motor_id)] = k
            self.bus_motors[mm.bus].append(k)
        for b, ks in self.bus_motors.items():
            if not ks:
                raise ValueError(f"robots/{robot}/driver.toml has no motor on bus {b!r}")
        for mm in self.map:
            if mm.actuator >= 0:
                m.actuator_gainprm[mm.actuator, 0] = 0.0
                m.actuator_biasprm[mm.actuator, 1] = 0.0
        self.qpos_idx = np.array([mm.qpos_adr for mm in self.map])
        self.range_lo = np.array([mm.range_rad[0] for mm in self.map])
        self.range_hi = np.array([mm.range_rad[1] for mm in self.map])
        self.goal_rad = np.zeros(len(self.map))
        self.driven_mask = np.zeros(len(self.map), dtype=bool)
        self.applied = np.zeros(len(self.map))
        self.data.ctrl[:] = 0.0
        mujoco.mj_forward(m, self.data)
        self.stats = RunStats(self)

    @property
    def joint_names(self) -> list[str]:
        return [mm.joint for mm in self.map]

    def motor_angle(self, k: int) -> tuple[float, float]:
        mm, d = self.map[k], self.data
        q = mm.direction * (float(d.qpos[mm.qpos_adr]) + mm.zero_offset_rad)
        return q, mm.direction * float(d.qvel[mm.dof_adr])

    def motor_index(self, motor_id: int, bus: str | None = None) -> int | None:
        """Index of motor `motor_id` on `bus` (may be left out with one bus), or None."""
        if bus is None:
            if len(self.buses) != 1:
                raise ValueError("motor_index needs the bus when several are emulated")
            bus = self.buses[0]
        return self.index.get((bus, motor_id))

    def step(self, n: int = 1) -> None:
        d = self.data
        for _ in range(n):
            for k, (mm, motor) in enumerate(zip(self.map, self.motors)):
                q, dq = self.motor_angle(k)
                tau = motor.torque_nm(q, dq)
                self.applied[k] = tau
                d.qfrc_applied[mm.dof_adr] = mm.direction * tau
                c = motor.command
                self.driven_mask[k] = motor.enabled and c is not None and c.kp > 0.0
                if c is not None:
                    self.goal_rad[k] = mm.direction * (c.position_rad + motor.zero_rad) - mm.zero_offset_rad
            mujoco.mj_step(self.model, d)
            self.stats.after_step()

    def joint_forces(self) -> np.ndarray:
        return self.applied

    def joint_extras(self, k: int) -> dict:
        mo = self.motors[k]
        return {"can_bus": self.map[k].bus, "motor_id": mo.id, "torque_on": mo.enabled,
                "commands": mo.commands}
