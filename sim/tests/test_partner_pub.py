"""The example partner publisher against a plain eclipse-zenoh subscriber over loopback TCP:
the JSON messages carry the file's joints (Z up as stored, or turned Y up), consecutive seq,
stamps 1 / rate apart, loop over the file, and a bad file is refused with its name."""

from __future__ import annotations

import json
import queue
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import zenoh

from symoflow_sim import partner_pub
from symoflow_sim.zenoh_bridge import zenoh_config

SIM_DIR = Path(__file__).resolve().parents[1]
KEY = "symoflow/partner/skeleton"
RECV_TIMEOUT_S = 20.0
RUN_TIMEOUT_S = 60.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def person_file(path: Path, frames: int) -> np.ndarray:
    """A (T, 492) file whose joint j at frame t sits at (t, j, 0.01 t j) + small offsets."""
    rng = np.random.default_rng(0)
    arr = rng.normal(size=(frames, partner_pub.PROCESSED_COLUMNS)).astype(np.float32)
    t, j = np.meshgrid(np.arange(frames), np.arange(22), indexing="ij")
    arr[:, :66] = np.stack([t + 0.1, j * 0.05, 0.9 + 0.01 * t * j], axis=-1).reshape(frames, 66)
    np.save(path, arr)
    return arr[:, :66].astype(np.float64).reshape(frames, 22, 3)


def publish_and_receive(tmp_path: Path, frames: int, n_expected: int, *args: str) -> tuple[list[dict], str]:
    port = free_port()
    joints = person_file(tmp_path / "p.npy", frames)
    session = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{port}"], []))
    inbox: queue.Queue[bytes] = queue.Queue()
    sub = session.declare_subscriber(KEY, lambda s: inbox.put(s.payload.to_bytes()))
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "symoflow_sim.partner_pub", "--file", str(tmp_path / "p.npy"),
             "--connect", f"tcp/127.0.0.1:{port}", *args],
            cwd=SIM_DIR, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
        assert proc.returncode == 0, proc.stderr
        msgs = [json.loads(inbox.get(timeout=RECV_TIMEOUT_S)) for _ in range(n_expected)]
        assert inbox.empty()
    finally:
        sub.undeclare()
        session.close()
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary == {"published": n_expected, "key": KEY, "frames_in_file": frames}
    return msgs, joints


def test_publisher_streams_the_file_as_skeleton_messages_and_loops(tmp_path):
    msgs, joints = publish_and_receive(tmp_path, 5, 8, "--rate", "100", "--loop", "--count", "8")
    assert [m["seq"] for m in msgs] == list(range(8))
    for i, m in enumerate(msgs):
        assert m["up"] == "z" and "names" not in m
        got = np.array(m["joints"])
        assert got.shape == (22, 3)
        np.testing.assert_allclose(got, joints[i % 5], atol=1e-6)
        # Wall-clock stamps near 1.7e9 s resolve to ~0.2 us.
        assert abs(m["stamp_s"] - msgs[0]["stamp_s"] - i / 100) < 1e-5
    assert msgs[0]["stamp_s"] > 1e9, "wall-clock stamps"


def test_publisher_turns_the_file_y_up_and_stops_at_its_end(tmp_path):
    msgs, joints = publish_and_receive(tmp_path, 4, 4, "--rate", "200", "--up", "y", "--count", "9")
    assert [m["seq"] for m in msgs] == [0, 1, 2, 3]
    for i, m in enumerate(msgs):
        assert m["up"] == "y"
        x, y, z = joints[i][:, 0], joints[i][:, 1], joints[i][:, 2]
        np.testing.assert_allclose(np.array(m["joints"]), np.stack([x, z, -y], axis=-1), atol=1e-6)


def test_a_file_that_is_not_a_person_file_is_refused_by_name(tmp_path):
    bad = tmp_path / "wrong.npy"
    np.save(bad, np.zeros((3, 10), dtype=np.float32))
    proc = subprocess.run(
        [sys.executable, "-m", "symoflow_sim.partner_pub", "--file", str(bad),
         "--connect", "tcp/127.0.0.1:9"],
        cwd=SIM_DIR, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 2
    assert "wrong.npy" in proc.stderr and "(T, 492)" in proc.stderr
    nan = tmp_path / "nan.npy"
    arr = np.zeros((2, 492), dtype=np.float32)
    arr[1, 7] = np.nan
    np.save(nan, arr)
    with_nan = subprocess.run(
        [sys.executable, "-m", "symoflow_sim.partner_pub", "--file", str(nan),
         "--connect", "tcp/127.0.0.1:9"],
        cwd=SIM_DIR, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert with_nan.returncode == 2
    assert "frame 1, joint 2" in with_nan.stderr


def test_message_is_json_with_the_documented_fields():
    joints = np.arange(66, dtype=np.float64).reshape(22, 3) / 7
    m = json.loads(partner_pub.message(3, 1.5, "y", joints))
    assert set(m) == {"seq", "stamp_s", "up", "joints"}
    assert (m["seq"], m["stamp_s"], m["up"]) == (3, 1.5, "y")
    np.testing.assert_allclose(np.array(m["joints"]), joints, atol=1e-6)
