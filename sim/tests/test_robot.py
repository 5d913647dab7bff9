"""The MuJoCo side in-process: unit mapping, torque on/off, and the run statistics."""

from __future__ import annotations

import mujoco

from symoflow_sim.robot import DynamixelRobot, LIMIT_TOLERANCE_RAD
from symoflow_sim.servo import TORQUE_ENABLE


def command(r: DynamixelRobot, goals: dict[str, float], torque: bool = True) -> None:
    for s, sm in zip(r.servos, r.map):
        s.table[TORQUE_ENABLE] = 1 if torque else 0
        ticks = r.rad_to_ticks(sm, goals.get(sm.joint, 0.0))
        assert s.write(116, ticks.to_bytes(4, "little", signed=True)) == 0


def test_ticks_round_trip_and_driver_toml_order():
    r = DynamixelRobot("op3", "fixed")
    assert [sm.servo_id for sm in r.map] == list(range(1, 21))
    sm = r.map[0]
    for rad in (-1.0, 0.0, 0.37, 2.5):
        assert abs(r.ticks_to_rad(sm, r.rad_to_ticks(sm, rad)) - rad) < 3.14159 / 4096


def test_goal_is_tracked_only_with_torque_on():
    """From a bent elbow, goal 0: torque on drives it there; torque off leaves the joint to
    gravity and the back-driven gearbox (MJCF damping), far from the goal."""
    finals = {}
    for torque in (True, False):
        r = DynamixelRobot("op3", "fixed")
        r.data.qpos[r.map[4].qpos_adr] = 0.8  # r_el
        mujoco.mj_forward(r.model, r.data)
        command(r, {"r_el": 0.0}, torque=torque)
        r.step(500)
        finals[torque] = r.joint_positions_rad()["r_el"]
        assert (r.stats.err_samples.sum() > 0) == torque  # tracking statistics only when driven
        peak = r.stats.joints()["r_el"]["peak_actuator_force_nm"]
        assert (peak > 1.0) == torque, peak
    assert abs(finals[True]) < 0.02
    assert abs(finals[False]) > 0.5


def test_self_collisions_and_limit_violations_are_counted():
    r = DynamixelRobot("op3", "fixed")
    command(r, {})
    r.step(100)
    assert r.stats.self_contacts == 0
    curled = {"r_hip_pitch": -1.5, "l_hip_pitch": 1.5, "r_knee": -2.3, "l_knee": 2.3}
    command(r, curled)
    r.step(1000)
    assert r.stats.self_contacts > 0
    assert ("body_link", "l_ank_roll_link") in r.stats.self_pairs
    assert r.stats.limit_violations.sum() == 0
    # Forced past the range (as a fall would): counted.
    sm = r.map[18]  # head_pan, range +-1.8
    r.data.qpos[sm.qpos_adr] = sm.range_rad[1] + 5 * LIMIT_TOLERANCE_RAD
    r.step(1)
    assert r.stats.limit_violations[18] == 1
    assert r.stats.joints()["head_pan"]["limit_violation_steps"] == 1
