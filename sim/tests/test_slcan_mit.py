"""python-can's `slcan` interface (an independent SLCAN implementation) against the sidecar's
emulated adapter with the G1's right-arm MIT motors (bus can3) behind it, lock-step."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import can

SIM_DIR = Path(__file__).resolve().parents[1]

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
    assert report["can_bus"] == "can3" and list(report["can_buses"]) == ["can3"]
    assert report["can_buses"]["can3"]["slcan"] == report["slcan"]
    assert report["pty"] == report["can_buses"]["can3"]["pty"]
    assert sorted(report["motor_timeouts"]) == [f"can3/{i}" for i in MOTORS]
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


# --- Several buses in one sidecar: `--slcan BUS=LINK` per bus, one physics -------------------

G1_BUSES = ("can0", "can1", "can2", "can3")
# Joint goals (rad): the legs bent so the feet leave the floor of the fixed scene; the same
# motor id on two buses gets goals far apart, so a reply on the wrong bus shows.
JOINT_GOALS_RAD = {
    "left_hip_pitch_joint": -0.3, "left_hip_roll_joint": 0.1, "left_hip_yaw_joint": 0.2,
    "left_knee_joint": 0.6, "left_ankle_pitch_joint": -0.3, "left_ankle_roll_joint": 0.1,
    "right_hip_pitch_joint": -0.6, "right_hip_roll_joint": -0.1, "right_hip_yaw_joint": -0.2,
    "right_knee_joint": 1.0, "right_ankle_pitch_joint": -0.5, "right_ankle_roll_joint": -0.1,
    "waist_yaw_joint": 0.3, "waist_roll_joint": 0.3, "waist_pitch_joint": 0.0,
    "left_shoulder_pitch_joint": 0.3, "left_shoulder_roll_joint": 0.3,
    "left_shoulder_yaw_joint": 0.4, "left_elbow_joint": 0.8, "left_wrist_roll_joint": 0.3,
    "left_wrist_pitch_joint": -0.3, "left_wrist_yaw_joint": 0.2,
    "right_shoulder_pitch_joint": 0.0, "right_shoulder_roll_joint": -0.4,
    "right_shoulder_yaw_joint": 0.5, "right_elbow_joint": 1.3, "right_wrist_roll_joint": 0.6,
    "right_wrist_pitch_joint": -0.4, "right_wrist_yaw_joint": 0.3,
}
MULTI_ROUNDS = 100  # 100 x 5 steps x 2 ms = 1 s of physics
MULTI_SETTLED_TOLERANCE_RAD = 0.06
START_TIMEOUT_S = 20.0


def g1_motors() -> dict[str, list[dict]]:
    """bus -> its motors (id, limits, motor-frame goal inside the joint range), from
    driver.toml and the MJCF model (MitRobot resolves both)."""
    from symoflow_sim.robot import MitRobot

    r = MitRobot("g1", "fixed", list(G1_BUSES))
    out: dict[str, list[dict]] = {b: [] for b in G1_BUSES}
    for mm, mo in zip(r.map, r.motors):
        lo, hi = mm.range_rad
        joint = JOINT_GOALS_RAD[mm.joint]
        assert lo < joint < hi, mm.joint
        goal = mm.direction * (joint + mm.zero_offset_rad)
        lim = mo.limits
        out[mm.bus].append({
            "id": mm.motor_id, "joint": mm.joint,
            "limits": (lim.p_max_rad, lim.v_max_rad_s, lim.t_max_nm), "goal": goal,
        })
    return out


def command_bytes(limits: tuple[float, float, float], q: float, kp: float, kd: float) -> bytes:
    p, v, t = limits
    qu, vu = to_uint(q, -p, p, 16), to_uint(0.0, -v, v, 12)
    ku, du, tu = to_uint(kp, 0, 500, 12), to_uint(kd, 0, 5, 12), to_uint(0.0, -t, t, 12)
    return bytes([qu >> 8, qu & 0xFF, vu >> 4, ((vu & 0xF) << 4) | (ku >> 8), ku & 0xFF,
                  du >> 4, ((du & 0xF) << 4) | (tu >> 8), tu & 0xFF])


class RawSlcan:
    """The controller's end of one emulated adapter, raw SLCAN lines over the pty."""

    def __init__(self, link: Path) -> None:
        self.fd = os.open(link, os.O_RDWR | os.O_NOCTTY)
        self.buffer = b""

    def write(self, data: bytes) -> None:
        os.write(self.fd, data)

    def lines(self, n: int) -> list[bytes]:
        """The next n replies (`\\r`-terminated, or a lone BELL)."""
        out: list[bytes] = []
        deadline = time.monotonic() + RECV_TIMEOUT_S * 4
        while len(out) < n:
            while len(out) < n and self.buffer:
                if self.buffer[:1] == b"\x07":
                    out.append(b"\x07")
                    self.buffer = self.buffer[1:]
                    continue
                end = self.buffer.find(b"\r")
                if end < 0:
                    break
                out.append(self.buffer[: end + 1])
                self.buffer = self.buffer[end + 1:]
            if len(out) == n:
                break
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"{len(out)} of {n} replies: {out!r} {self.buffer!r}")
            if select.select([self.fd], [], [], left)[0]:
                self.buffer += os.read(self.fd, 4096)
        return out

    def pending(self) -> bytes:
        while select.select([self.fd], [], [], 0.05)[0]:
            self.buffer += os.read(self.fd, 4096)
        return self.buffer

    def close(self) -> None:
        os.close(self.fd)


def frame(i: int, data: bytes) -> bytes:
    return f"t{i:03X}8{data.hex().upper()}\r".encode()


def replies(adapter: RawSlcan, n: int) -> list[bytes]:
    """n frames' worth of answers: an ack and a MIT reply (on id 0) per frame; the data."""
    out = []
    for line in adapter.lines(2 * n):
        if line == b"z\r":
            continue
        assert line[:5] == b"t0008" and len(line) == 22, line
        out.append(bytes.fromhex(line[5:21].decode()))
    assert len(out) == n
    return out


def start_multi_bus(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, dict[str, Path], Path]:
    links = {b: tmp_path / b for b in G1_BUSES}
    report = tmp_path / "report.json"
    args = [x for b, link in links.items() for x in ("--slcan", f"{b}={link}")]
    proc = subprocess.Popen(
        [sys.executable, "-m", "symoflow_sim", "--robot", "g1", "--scene", "fixed", *args,
         "--report", str(report), "--duration-s", "60", *extra],
        cwd=SIM_DIR, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + START_TIMEOUT_S
    while not all(link.is_symlink() for link in links.values()):
        if proc.poll() is not None:
            raise RuntimeError(f"sidecar exited: {proc.communicate()[1].decode()}")
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            raise TimeoutError("the sidecar did not publish its pty links")
        time.sleep(0.02)
    return proc, links, report


def test_one_sidecar_emulates_all_four_g1_buses_in_one_physics(tmp_path):
    motors = g1_motors()
    assert sum(len(v) for v in motors.values()) == 29
    ids = {b: {m["id"] for m in v} for b, v in motors.items()}
    assert ids["can0"] & ids["can1"], "ids repeat across buses (what (bus, id) is for)"
    for a in G1_BUSES:  # the same id on two buses has distinct goals
        for b in G1_BUSES:
            for ma in motors[a]:
                for mb in motors[b]:
                    if a < b and ma["id"] == mb["id"]:
                        assert abs(ma["goal"] - mb["goal"]) > 2 * MULTI_SETTLED_TOLERANCE_RAD
    proc, links, report_path = start_multi_bus(tmp_path, "--lock-step")
    ptys = {b: os.readlink(link) for b, link in links.items()}
    assert len(set(ptys.values())) == len(G1_BUSES)
    adapters: dict[str, RawSlcan] = {}
    try:
        for b, link in links.items():
            adapters[b] = ad = RawSlcan(link)
            ad.write(b"S8\rO\r")
            assert ad.lines(2) == [b"\r", b"\r"]
        for b, ad in adapters.items():
            ad.write(b"".join(frame(m["id"], ENABLE) for m in motors[b]))
            fb = replies(ad, len(motors[b]))
            assert [(d[0] & 0xF, d[0] >> 4) for d in fb] == [(m["id"], 1) for m in motors[b]]
        present: dict[tuple[str, int], float] = {}
        for _ in range(MULTI_ROUNDS):
            for b, ad in adapters.items():
                ad.write(b"".join(frame(m["id"], command_bytes(m["limits"], m["goal"], 200.0, 4.0))
                                  for m in motors[b]))
                fb = replies(ad, len(motors[b]))
                for m, d in zip(motors[b], fb):
                    assert (d[0] & 0xF, d[0] >> 4) == (m["id"], 1)
                    p = m["limits"][0]
                    present[(b, m["id"])] = ((d[1] << 8) | d[2]) * 2 * p / 0xFFFF - p
        for b in G1_BUSES:
            for m in motors[b]:
                q = present[(b, m["id"])]
                assert abs(q - m["goal"]) < MULTI_SETTLED_TOLERANCE_RAD, (b, m["joint"], q, m["goal"])
        # A partial round (every motor but can3's last): no physics.
        for b, ad in adapters.items():
            ms = motors[b][:-1] if b == "can3" else motors[b]
            ad.write(b"".join(frame(m["id"], command_bytes(m["limits"], m["goal"], 200.0, 4.0))
                              for m in ms))
            replies(ad, len(ms))
        # can0 has no motor 8 (can2 has): acknowledged, unanswered, counted on can0 only.
        adapters["can0"].write(frame(8, ENABLE))
        assert adapters["can0"].lines(1) == [b"z\r"]
        for b, ad in adapters.items():
            assert ad.pending() == b"", f"stray bytes on {b}"
        for b, ad in adapters.items():
            ad.write(b"".join(frame(m["id"], DISABLE) for m in motors[b]))
            assert [d[0] >> 4 for d in replies(ad, len(motors[b]))] == [0] * len(motors[b])
    finally:
        for ad in adapters.values():
            ad.close()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, proc.stderr.read().decode()
    report = json.loads(report_path.read_text())
    assert report["physics_steps"] == MULTI_ROUNDS * report["steps_per_sync"]
    assert report["can_bus"] == list(G1_BUSES)
    assert set(report["can_buses"]) == set(G1_BUSES)
    for b in G1_BUSES:
        rb = report["can_buses"][b]
        assert rb["motors"] == {str(m["id"]): m["joint"] for m in motors[b]}
        assert (rb["pty"], rb["link"]) == (ptys[b], str(links[b]))
        assert not links[b].exists(), "the links are removed at exit"
        assert rb["slcan"]["bitrate"] == 1_000_000 and rb["slcan"]["open"]
        assert rb["slcan"]["malformed"] == 0
        n = len(motors[b])
        partial = n - 1 if b == "can3" else n
        stray = 1 if b == "can0" else 0
        assert rb["slcan"]["frames"] == n * (MULTI_ROUNDS + 2) + partial + stray
        assert rb["slcan"]["replies"] == n * (MULTI_ROUNDS + 2) + partial
        assert rb["unknown_motor"] == stray
        for m in motors[b]:
            assert f"{b}/{m['id']}" in report["motor_timeouts"]
    assert report["slcan"]["unknown_motor"] == 1
    assert report["slcan"]["frames"] == sum(rb["slcan"]["frames"]
                                            for rb in report["can_buses"].values())
    assert len(report["motor_timeouts"]) == 29
    assert len(report["joints"]) == 29
    for name, j in report["joints"].items():
        assert j["torque_on"] is False, name


def run_args(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "symoflow_sim", *args], cwd=SIM_DIR,
                          capture_output=True, text=True, timeout=60)


def test_slcan_bus_errors_are_argparse_errors(tmp_path):
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    cases = {
        ("--slcan", f"can7={a}"): "'can7' is not in robots/g1/driver.toml",
        ("--slcan", f"can0={a}", "--slcan", f"can0={b}"): "'can0' given twice",
        ("--slcan", f"can0={a}", "--slcan", f"can1={a}"): "already carries bus 'can0'",
        ("--slcan", "can0"): "expected BUS=LINK",
        ("--slcan", f"can0={a}", "--slcan-pty", b): "not allowed with argument",
        ("--slcan", f"can0={a}", "--dynamixel-pty", b): "not allowed with argument",
        ("--slcan", f"can0={a}", "--zenoh"): "not allowed with argument",
    }
    for args, message in cases.items():
        r = run_args("--robot", "g1", *args)
        assert r.returncode == 2, (args, r.stderr)
        assert message in r.stderr, (args, r.stderr)
        assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
