"""The Python JointState codecs on hand-derived byte vectors (the same ones the Rust codec is
tested on, derived again from the layout, not copied from its output), and the sidecar's zenoh
bridge driven by a plain eclipse-zenoh peer over loopback TCP, lock-step."""

from __future__ import annotations

import math
import queue
import socket

import pytest
import zenoh

from symoflow_sim import jointstate as js
from symoflow_sim.zenoh_bridge import compact_key, ros_key, zenoh_config

# Every command delivered, so the counts below are exact.
BLOCK = zenoh.CongestionControl.BLOCK

# stamp {1, 2}; frame_id ""; name ["a"]; position [1.0]; velocity []; effort [].
SMALL = bytes.fromhex(
    "00010000" "01000000" "02000000" "01000000" "00000000" "01000000"
    "02000000" "61000000" "01000000" "000000000000f03f" "00000000" "00000000")
# stamp {1_700_000_000, 250_000_000}; frame_id "base"; name ["j1"]; position [0.5];
# effort [-2.0]: the position count ends at body offset 36, so 4 pad bytes precede the f64.
PADDED = bytes.fromhex(
    "00010000" "00f15365" "80b2e60e" "05000000" "62617365" "00000000" "01000000"
    "03000000" "6a310000" "01000000" "00000000" "000000000000e03f" "00000000"
    "01000000" "00000000000000c0")

OP3_JOINTS = 20
SETTLE_ROUNDS = 150  # x 5 steps x 2 ms = 1.5 s of physics
RECV_TIMEOUT_S = 2.0
# Measured 0.047 rad worst for goals up to 0.3 rad after 1.5 s (the steady error of kp 21.1
# against gravity; the position servo has no integral term).
SETTLED_TOLERANCE_RAD = 0.08


def test_cdr_vectors_decode_and_encode():
    m = js.decode_cdr(SMALL)
    assert (m.sec, m.nanosec, m.frame_id, m.name, m.position) == (1, 2, "", ["a"], [1.0])
    assert js.encode_cdr(m) == SMALL
    p = js.decode_cdr(PADDED)
    assert (p.sec, p.nanosec, p.frame_id, p.name) == (1_700_000_000, 250_000_000, "base", ["j1"])
    assert (p.position, p.velocity, p.effort) == ([0.5], [], [-2.0])
    assert js.encode_cdr(p) == PADDED
    for cut in range(len(PADDED)):
        with pytest.raises((js.CodecError, UnicodeDecodeError)):
            js.decode_cdr(PADDED[:cut])


def test_compact_names_once_and_fnv():
    assert js.names_id([]) == 0x811C9DC5
    m = js.JointState(sec=1, nanosec=500_000_000, name=["a", "b"], position=[1.0, -0.5],
                      effort=[0.25, 2.0])
    full = js.encode_compact(m, 7, with_names=True)
    assert full[:12] == b"SYJS\x01\x0b\x02\x00\x07\x00\x00\x00"
    assert full[12:20] == (1_500_000_000).to_bytes(8, "little")
    bare = js.encode_compact(m, 8, with_names=False)
    assert len(bare) == 24 + 16
    dec = js.CompactDecoder()
    with pytest.raises(js.CodecError):
        dec.decode(bare)
    assert dec.decode(full) == (7, m)
    assert dec.decode(bare) == (8, m)


def test_keys_follow_the_bridge_mapping():
    assert ros_key("/", "/joint_states") == "joint_states"
    assert ros_key("/bot1", "/joint_command") == "bot1/joint_command"
    assert compact_key("/bot1", "/joint_states") == "symoflow/bot1/joint_states"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_plain_zenoh_peer_drives_op3_through_the_bridge(sidecar_factory):
    port = free_port()
    sc = sidecar_factory("--lock-step", "--zenoh", "--zenoh-listen", f"tcp/127.0.0.1:{port}")
    session = zenoh.open(zenoh_config([], [f"tcp/127.0.0.1:{port}"]))
    inbox: queue.Queue[bytes] = queue.Queue()
    sub = session.declare_subscriber("joint_states", lambda s: inbox.put(s.payload.to_bytes()))
    pub_cdr = session.declare_publisher("joint_command", congestion_control=BLOCK)
    pub_compact = session.declare_publisher("symoflow/joint_command",
                                            congestion_control=BLOCK)
    try:
        first = js.decode_cdr(inbox.get(timeout=RECV_TIMEOUT_S))
        assert len(first.name) == OP3_JOINTS and "l_el" in first.name
        goals = {n: 0.3 * math.sin(k) for k, n in enumerate(first.name)}
        cmd = js.JointState(name=list(goals), position=list(goals.values()))
        last = first
        for r in range(SETTLE_ROUNDS):
            # Alternate the encodings: the bridge takes both.
            if r % 2:
                pub_compact.put(js.encode_compact(cmd, r, with_names=True))
            else:
                pub_cdr.put(js.encode_cdr(cmd))
            last = js.decode_cdr(inbox.get(timeout=RECV_TIMEOUT_S))
            while not inbox.empty():
                last = js.decode_cdr(inbox.get_nowait())
        worst = max(abs(q - goals[n]) for n, q in zip(last.name, last.position))
        assert worst < SETTLED_TOLERANCE_RAD, worst
        pub_cdr.put(js.encode_cdr(js.JointState(name=list(goals))))  # torque off
        inbox.get(timeout=RECV_TIMEOUT_S)
    finally:
        sub.undeclare()
        session.close()
    rep = sc.stop()
    z = rep["zenoh"]
    assert z["commands_cdr"] == SETTLE_ROUNDS // 2 + 1
    assert z["commands_compact"] == SETTLE_ROUNDS // 2
    assert z["decode_errors"] == 0 and z["unknown_joints"] == 0
    assert z["release_commands"] == 1
    assert rep["physics_steps"] >= (SETTLE_ROUNDS + 1) * 5
    assert rep["limit_violations"] == 0
    assert all(not j["torque_on"] for j in rep["joints"].values())


def test_real_time_bridge_publishes_at_its_rate_and_reaches_a_goal(sidecar_factory):
    port = free_port()
    sc = sidecar_factory("--zenoh", "--zenoh-listen", f"tcp/127.0.0.1:{port}",
                         "--zenoh-feedback-encoding", "compact")
    session = zenoh.open(zenoh_config([], [f"tcp/127.0.0.1:{port}"]))
    inbox: queue.Queue[bytes] = queue.Queue()
    sub = session.declare_subscriber("symoflow/joint_states",
                                     lambda s: inbox.put(s.payload.to_bytes()))
    pub = session.declare_publisher("joint_command", congestion_control=BLOCK)
    dec = js.CompactDecoder()
    try:
        cmd = js.JointState(name=["l_el"], position=[0.4])
        err = None
        # Feedback comes at 100 Hz of wall time whether or not commands do; physics follows
        # the wall clock, so the elbow gets there within some hundreds of messages.
        for _ in range(600):
            pub.put(js.encode_cdr(cmd))
            try:
                _, m = dec.decode(inbox.get(timeout=RECV_TIMEOUT_S))
            except js.CodecError:
                continue  # joined between two names-carrying messages
            err = abs(m.position[m.name.index("l_el")] - 0.4)
            if err < 0.01:
                break
        assert err is not None and err < 0.01, err
    finally:
        sub.undeclare()
        session.close()
    rep = sc.stop()
    assert rep["mode"] == "real_time"
    assert rep["zenoh"]["feedback_published"] >= 10
    assert rep["zenoh"]["commands_cdr"] >= 1
    assert rep["joints"]["l_el"]["torque_on"] is True
    assert not rep["joints"]["r_el"]["torque_on"]
