"""The official ROBOTIS dynamixel_sdk (an independent protocol 2.0 implementation) against the
sidecar's emulated OP3 bus on its pseudo-terminal, with MuJoCo in lock-step."""

from __future__ import annotations

import math
import time

import dynamixel_sdk as sdk
import pytest

from symoflow_sim.servo import (
    BUS_WATCHDOG,
    GOAL_POSITION,
    HARDWARE_ERROR_STATUS,
    MODEL_NUMBER,
    MODEL_XM430_W350,
    PRESENT_POSITION,
    PROFILE_VELOCITY,
    TORQUE_ENABLE,
)

IDS = list(range(1, 21))
ARM_GOALS_RAD = {1: 0.6, 2: -0.6, 3: 0.4, 4: -0.4, 5: 0.8, 6: -0.8, 19: 0.3, 20: -0.2}
CYCLES = 100  # sync write + sync read pairs: 100 x 5 steps x 2 ms = 1 s of physics
# Where the goals must be reached after 1 s of physics (kp 21.1 N m/rad vs gravity on the arm).
SETTLED_TOLERANCE_RAD = 0.05


def rad_to_ticks(rad: float) -> int:
    return round(2048 + rad * 4096 / (2 * math.pi))


def ticks_to_rad(ticks: int) -> float:
    return (ticks - 2048) * 2 * math.pi / 4096


def signed32(v: int) -> int:
    return v - (1 << 32) if v & 0x80000000 else v


# The SDK waits 2 x LATENCY_TIMER + 2 ms (34 ms) for a reply, tuned for an FTDI adapter; a
# loaded 2-core test machine can deschedule the sidecar for longer than that.
sdk.port_handler.LATENCY_TIMER = 100


@pytest.fixture
def port(lock_step_sidecar):
    ph = sdk.PortHandler(str(lock_step_sidecar.link))
    assert ph.openPort()
    assert ph.setBaudRate(1_000_000)
    yield ph
    ph.closePort()


def test_ping_and_model_number_of_every_servo(lock_step_sidecar, port):
    pk = sdk.PacketHandler(2.0)
    for i in IDS:
        model, result, error = pk.ping(port, i)
        assert result == sdk.COMM_SUCCESS, (i, pk.getTxRxResult(result))
        assert error == 0
        assert model == MODEL_XM430_W350
        value, result, error = pk.read2ByteTxRx(port, i, MODEL_NUMBER)
        assert (value, result, error) == (MODEL_XM430_W350, sdk.COMM_SUCCESS, 0)
    # An id that is not on the bus stays silent.
    _, result, _ = pk.ping(port, 42)
    assert result == sdk.COMM_RX_TIMEOUT
    # The SDK's broadcast ping collects every servo's answer.
    found, result = pk.broadcastPing(port)
    assert result == sdk.COMM_SUCCESS
    assert sorted(found) == IDS
    report = lock_step_sidecar.stop()
    assert report["packets"]["crc_errors"] == 0
    assert report["packets"]["unknown_id"] == 1


def test_sync_write_goals_move_the_robot_in_mujoco(lock_step_sidecar, port):
    pk = sdk.PacketHandler(2.0)
    for i in IDS:
        assert pk.write1ByteTxRx(port, i, TORQUE_ENABLE, 1)[:2] == (sdk.COMM_SUCCESS, 0)
    goals = {i: rad_to_ticks(ARM_GOALS_RAD.get(i, 0.0)) for i in IDS}
    writer = sdk.GroupSyncWrite(port, pk, GOAL_POSITION, 4)
    for i, g in goals.items():
        assert writer.addParam(i, list(g.to_bytes(4, "little", signed=True)))
    reader = sdk.GroupSyncRead(port, pk, PRESENT_POSITION, 4)
    for i in IDS:
        assert reader.addParam(i)
    first = None
    for _ in range(CYCLES):
        assert writer.txPacket() == sdk.COMM_SUCCESS
        assert reader.txRxPacket() == sdk.COMM_SUCCESS
        present = {i: signed32(reader.getData(i, PRESENT_POSITION, 4)) for i in IDS}
        first = first or present
    for i in IDS:
        err = abs(ticks_to_rad(present[i]) - ticks_to_rad(goals[i]))
        assert err < SETTLED_TOLERANCE_RAD, (i, err)
    # The arm really travelled (it started near 0 rad, hanging limp).
    assert abs(ticks_to_rad(present[5]) - ticks_to_rad(first[5])) > 0.5
    report = lock_step_sidecar.stop()
    assert report["packets"]["sync_goal_writes"] == CYCLES
    assert report["packets"]["by_instruction"]["sync_read"] == CYCLES
    assert report["packets"]["crc_errors"] == 0
    assert report["physics_steps"] == CYCLES * report["steps_per_sync"]
    assert report["limit_violations"] == 0
    assert report["joints"]["r_el"]["final_error_rad"] < SETTLED_TOLERANCE_RAD
    assert 0.0 < report["peak_actuator_force_nm"] <= 5.0 + 1e-9  # forcerange of the MJCF


def test_byte_stuffing_both_ways(lock_step_sidecar, port):
    pk = sdk.PacketHandler(2.0)
    # FF FF FD 00 in the parameters: the SDK stuffs its write, the sidecar its reply.
    value = 0x00FDFFFF
    assert pk.write4ByteTxRx(port, 7, PROFILE_VELOCITY, value)[:2] == (sdk.COMM_SUCCESS, 0)
    assert pk.read4ByteTxRx(port, 7, PROFILE_VELOCITY) == (value, sdk.COMM_SUCCESS, 0)
    assert lock_step_sidecar.stop()["packets"]["crc_errors"] == 0


def test_bad_crc_is_counted_and_not_answered(lock_step_sidecar, port):
    packet = bytearray(b"\xff\xff\xfd\x00\x01\x03\x00\x01\x19\x4e")
    packet[-1] ^= 0xFF
    port.writePort(bytes(packet))
    deadline = time.monotonic() + 0.2
    got = b""
    while time.monotonic() < deadline:
        got += port.readPort(64)
        time.sleep(0.01)
    assert got == b""
    pk = sdk.PacketHandler(2.0)
    assert pk.ping(port, 1)[1] == sdk.COMM_SUCCESS
    assert lock_step_sidecar.stop()["packets"]["crc_errors"] == 1


def test_bus_watchdog_freezes_the_goal(lock_step_sidecar, port):
    pk = sdk.PacketHandler(2.0)
    assert pk.write1ByteTxRx(port, 5, TORQUE_ENABLE, 1)[:2] == (sdk.COMM_SUCCESS, 0)
    assert pk.write1ByteTxRx(port, 5, BUS_WATCHDOG, 1)[:2] == (sdk.COMM_SUCCESS, 0)  # 20 ms
    time.sleep(0.15)
    assert pk.read1ByteTxRx(port, 5, BUS_WATCHDOG) == (0xFF, sdk.COMM_SUCCESS, 0)
    result, error = pk.write4ByteTxRx(port, 5, GOAL_POSITION, rad_to_ticks(0.5))
    assert (result, error) == (sdk.COMM_SUCCESS, 0x04)  # data range: goal frozen
    assert pk.write1ByteTxRx(port, 5, BUS_WATCHDOG, 0)[:2] == (sdk.COMM_SUCCESS, 0)
    assert pk.write4ByteTxRx(port, 5, GOAL_POSITION, rad_to_ticks(0.5)) == (sdk.COMM_SUCCESS, 0)
    assert pk.read1ByteTxRx(port, 5, TORQUE_ENABLE) == (1, sdk.COMM_SUCCESS, 0)
    report = lock_step_sidecar.stop()
    assert report["joints"]["r_el"]["watchdog_trips"] == 1
    assert report["joints"]["r_el"]["goals_refused"] == 1


def test_hardware_error_sets_the_alert_bit_and_refuses_torque(sidecar_factory):
    sc = sidecar_factory("--lock-step", "--hardware-error", "3:0x20")
    ph = sdk.PortHandler(str(sc.link))
    assert ph.openPort()
    try:
        pk = sdk.PacketHandler(2.0)
        _, result, error = pk.ping(ph, 3)
        assert result == sdk.COMM_SUCCESS and error & 0x80
        value, result, _ = pk.read1ByteTxRx(ph, 3, HARDWARE_ERROR_STATUS)
        assert (value, result) == (0x20, sdk.COMM_SUCCESS)
        result, error = pk.write1ByteTxRx(ph, 3, TORQUE_ENABLE, 1)
        assert result == sdk.COMM_SUCCESS and error == 0x80 | 0x01
        assert pk.ping(ph, 4)[1:] == (sdk.COMM_SUCCESS, 0)
    finally:
        ph.closePort()
    sc.stop()


def test_stuffing_after_a_run_of_ff_is_decoded_by_the_sdk(lock_step_sidecar, port):
    """`FF FF FF FD` in a reply (e.g. a slow negative Present_Velocity followed by a
    Present_Position whose low byte is 0xFD) is stuffed after its last `FF FF FD`; the SDK
    reads it back intact. (dynamixel2 0.9.1's unstuff misses this case: see sim/README.md.)"""
    pk = sdk.PacketHandler(2.0)
    assert pk.write4ByteTxRx(port, 6, PROFILE_VELOCITY - 4, 0xFFFFFFFF)[:2] == (sdk.COMM_SUCCESS, 0)
    assert pk.write4ByteTxRx(port, 6, PROFILE_VELOCITY, 0x07FD)[:2] == (sdk.COMM_SUCCESS, 0)
    data, result, error = pk.readTxRx(port, 6, PROFILE_VELOCITY - 4, 8)
    assert (result, error) == (sdk.COMM_SUCCESS, 0)
    assert list(data) == [0xFF, 0xFF, 0xFF, 0xFF, 0xFD, 0x07, 0x00, 0x00]
    reader = sdk.GroupSyncRead(port, pk, PROFILE_VELOCITY - 4, 8)
    assert reader.addParam(6)
    assert reader.txRxPacket() == sdk.COMM_SUCCESS
    assert reader.getData(6, PROFILE_VELOCITY, 4) == 0x07FD
    assert lock_step_sidecar.stop()["packets"]["crc_errors"] == 0


def test_real_time_mode_moves_without_sync_writes(sidecar_factory):
    """Without --lock-step physics follows the wall clock: one goal write, then polling."""
    sc = sidecar_factory()
    ph = sdk.PortHandler(str(sc.link))
    assert ph.openPort()
    try:
        pk = sdk.PacketHandler(2.0)
        assert pk.write1ByteTxRx(ph, 5, TORQUE_ENABLE, 1)[:2] == (sdk.COMM_SUCCESS, 0)
        goal = rad_to_ticks(0.8)
        assert pk.write4ByteTxRx(ph, 5, GOAL_POSITION, goal) == (sdk.COMM_SUCCESS, 0)
        deadline = time.monotonic() + 10.0
        err = math.inf
        while time.monotonic() < deadline and err >= SETTLED_TOLERANCE_RAD:
            present, result, _ = pk.read4ByteTxRx(ph, 5, PRESENT_POSITION)
            if result == sdk.COMM_SUCCESS:
                err = abs(ticks_to_rad(signed32(present)) - 0.8)
            time.sleep(0.02)
        assert err < SETTLED_TOLERANCE_RAD
    finally:
        ph.closePort()
    report = sc.stop()
    assert report["mode"] == "real_time"
    assert report["physics_steps"] > 0
    assert report["packets"]["sync_goal_writes"] == 0
