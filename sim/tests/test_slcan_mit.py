"""python-can's `slcan` interface (an independent SLCAN implementation) against the sidecar's
emulated adapter with the G1's right-arm MIT motors (bus can3) behind it, lock-step."""

from __future__ import annotations

import time

import can

MOTORS = {1: "right_shoulder_pitch_joint", 2: "right_shoulder_roll_joint",
          3: "right_shoulder_yaw_joint", 4: "right_elbow_joint", 5: "right_wrist_roll_joint",
          6: "right_wrist_pitch_joint", 7: "right_wrist_yaw_joint"}
# (p_max, v_max, t_max) of DM4340 (ids 1-4) and DM4310 (5-7), from robots/g1/driver.toml.
LIMITS = {i: (12.5, 8.0, 28.0) if i <= 4 else (12.5, 30.0, 10.0) for i in MOTORS}
GOALS_RAD = {1: -0.4, 2: -0.3, 3: 0.3, 4: 0.6, 5: 0.2, 6: -0.2, 7: 0.3}
ENABLE = bytes([0xFF] * 7 + [0xFC])
DISABLE = bytes([0xFF] * 7 + [0xFD])
ROUNDS = 150  # 150 x 5 steps x 2 ms = 1.5 s of physics
# Measured: 0.016 rad worst (shoulder pitch against gravity at kp 200).
SETTLED_TOLERANCE_RAD = 0.03
RECV_TIMEOUT_S = 0.5


def to_uint(x: float, lo: float, hi: float, bits: int) -> int:
    x = min(max(x, lo), hi)
    return int((x - lo) / (hi - lo) * ((1 << bits) - 1))


def mit_command(i: int, q: float, kp: float, kd: float) -> bytes:
    p, v, t = LIMITS[i]
    qu, vu = to_uint(q, -p, p, 16), to_uint(0.0, -v, v, 12)
    ku, du, tu = to_uint(kp, 0, 500, 12), to_uint(kd, 0, 5, 12), to_uint(0.0, -t, t, 12)
    return bytes([qu >> 8, qu & 0xFF, vu >> 4, ((vu & 0xF) << 4) | (ku >> 8), ku & 0xFF,
                  du >> 4, ((du & 0xF) << 4) | (tu >> 8), tu & 0xFF])


def feedback(data: bytes) -> tuple[int, int, float]:
    motor = data[0] & 0xF
    p = LIMITS[motor][0]
    q = ((data[1] << 8) | data[2]) * 2 * p / 0xFFFF - p
    return motor, data[0] >> 4, q


def exchange(bus: can.BusABC, i: int, data: bytes) -> tuple[int, int, float]:
    bus.send(can.Message(arbitration_id=i, is_extended_id=False, data=data))
    deadline = time.monotonic() + RECV_TIMEOUT_S
    while time.monotonic() < deadline:
        msg = bus.recv(timeout=0.05)
        if msg is not None:
            assert msg.arbitration_id == 0 and not msg.is_extended_id and msg.dlc == 8
            return feedback(bytes(msg.data))
    raise TimeoutError(f"motor {i} did not answer")


def test_python_can_slcan_drives_the_g1_arm_in_mujoco(sidecar_factory):
    sc = sidecar_factory("--lock-step", "--robot", "g1", "--can-bus", "can3", "--slcan")
    bus = can.Bus(interface="slcan", channel=str(sc.link), bitrate=1_000_000,
                  sleep_after_open=0.0)
    try:
        for i in MOTORS:
            motor, err, _ = exchange(bus, i, ENABLE)
            assert (motor, err) == (i, 1)
        present = {}
        for _ in range(ROUNDS):
            for i in MOTORS:
                motor, err, q = exchange(bus, i, mit_command(i, GOALS_RAD[i], 200.0, 4.0))
                assert (motor, err) == (i, 1)
                present[i] = q
        for i in MOTORS:
            assert abs(present[i] - GOALS_RAD[i]) < SETTLED_TOLERANCE_RAD, (MOTORS[i], present[i])
        for i in MOTORS:
            motor, err, _ = exchange(bus, i, DISABLE)
            assert (motor, err) == (i, 0)
    finally:
        bus.shutdown()
    report = sc.stop()
    assert report["slcan"]["bitrate"] == 1_000_000
    assert report["slcan"]["malformed"] == 0
    assert report["slcan"]["unknown_motor"] == 0
    assert report["physics_steps"] == ROUNDS * report["steps_per_sync"]
    assert report["limit_violations"] == 0
    for i, name in MOTORS.items():
        j = report["joints"][name]
        assert j["torque_on"] is False
        assert j["commands"] == ROUNDS
        assert abs(j["present_rad"] - GOALS_RAD[i]) < SETTLED_TOLERANCE_RAD
        assert j["peak_actuator_force_nm"] <= LIMITS[i][2] + 1e-9
