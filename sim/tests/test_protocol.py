"""The framing and servo rules on bytes alone (no pty, no physics)."""

from __future__ import annotations

import random
import struct

from symoflow_sim import protocol as p
from symoflow_sim.servo import (
    BUS_WATCHDOG,
    GOAL_POSITION,
    MODEL_NUMBER,
    OPERATING_MODE,
    PRESENT_POSITION,
    TORQUE_ENABLE,
    DynamixelBusEmulator,
    XSeriesServo,
)


def test_crc_check_value_and_ping_vector():
    assert p.crc16(b"123456789") == 0xFEE8
    assert p.encode(1, p.PING, b"") == bytes.fromhex("FFFFFD0001030001194E")


def test_stuffing_round_trips_random_bodies_rich_in_ff_fd():
    rng = random.Random(7)
    for _ in range(2000):
        body = bytes(rng.choice([0xFF, 0xFD, 0x00]) for _ in range(rng.randrange(1, 24)))
        stuffed = p.stuff(body)
        # Every FF FF FD on the wire is followed by the stuffed FD.
        for i in range(len(stuffed) - 2):
            if stuffed[i : i + 3] == b"\xff\xff\xfd":
                assert stuffed[i + 3 : i + 4] == b"\xfd", (body.hex(), stuffed.hex())
        assert p.unstuff(stuffed) == body


def test_decoder_skips_garbage_joins_split_packets_and_counts_bad_crc():
    d = p.Decoder()
    ping = p.encode(3, p.PING, b"")
    bad = bytearray(p.encode(4, p.PING, b""))
    bad[-2] ^= 1
    stream = b"\x00\x12" + ping + bytes(bad) + p.encode(5, p.WRITE, b"\x74\x00\xff\xff\xfd\x00")
    got = []
    for k in range(0, len(stream), 3):
        got += d.feed(stream[k : k + 3])
    assert [(i.packet_id, i.instruction) for i in got] == [(3, p.PING), (5, p.WRITE)]
    assert got[1].params == b"\x74\x00\xff\xff\xfd\x00"
    assert d.crc_errors == 1
    assert d.discarded_bytes == 2


def _status(reply: bytes) -> tuple[int, int, bytes]:
    ins = p.Decoder().feed(reply)
    assert len(ins) == 1 and ins[0].instruction == p.STATUS
    return ins[0].packet_id, ins[0].params[0], ins[0].params[1:]


def test_servo_rules():
    s = XSeriesServo(1, min_tick=1000, max_tick=3000)
    assert s.write(MODEL_NUMBER, b"\x00\x00") == p.ERR_ACCESS
    assert s.write(PRESENT_POSITION, b"\x00\x00\x00\x00") == p.ERR_ACCESS
    assert s.write(TORQUE_ENABLE, b"\x01") == 0
    # EEPROM is locked while torque is on.
    assert s.write(OPERATING_MODE, b"\x04") == p.ERR_ACCESS
    assert s.write(GOAL_POSITION, struct.pack("<i", 4000)) == 0
    assert s.goal_ticks == 3000 and s.goals_clamped == 1
    assert s.write(BUS_WATCHDOG, b"\x01") == 0
    s.feed_watchdog(10.0)
    assert not s.tick_watchdog(10.019)
    assert s.tick_watchdog(10.021)
    assert s.goal_ticks == s.present_ticks
    assert s.write(GOAL_POSITION, struct.pack("<i", 2000)) == p.ERR_DATA_RANGE
    assert s.write(BUS_WATCHDOG, b"\x00") == 0
    assert s.write(GOAL_POSITION, struct.pack("<i", 2000)) == 0


def test_bus_sync_read_answers_in_request_order_and_sync_write_is_the_clock():
    bus = DynamixelBusEmulator([XSeriesServo(i) for i in (1, 2, 3)])
    params = struct.pack("<HH", GOAL_POSITION, 4) + b"".join(
        bytes([i]) + struct.pack("<i", 2000 + i) for i in (3, 1)
    )
    replies, clock = bus.handle(p.Instruction(p.BROADCAST_ID, p.SYNC_WRITE, params), 0.0)
    assert replies == [] and clock
    req = struct.pack("<HH", GOAL_POSITION, 4) + bytes([3, 1, 2])
    replies, clock = bus.handle(p.Instruction(p.BROADCAST_ID, p.SYNC_READ, req), 0.0)
    assert not clock
    got = [_status(r) for r in replies]
    assert [(i, e) for i, e, _ in got] == [(3, 0), (1, 0), (2, 0)]
    assert [struct.unpack("<i", d)[0] for _, _, d in got] == [2003, 2001, 2048]
    # A silent servo ends the chain, as the controller times out on it.
    req = struct.pack("<HH", GOAL_POSITION, 4) + bytes([1, 9, 2])
    replies, _ = bus.handle(p.Instruction(p.BROADCAST_ID, p.SYNC_READ, req), 0.0)
    assert len(replies) == 1 and bus.counters.unknown_id == 1
