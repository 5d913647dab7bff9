"""Emulated Dynamixel X-series servos on one protocol 2.0 bus.

`XSeriesServo` is one control table with the servo's own rules (read-only and EEPROM areas,
goal clamped to the position limits, Bus_Watchdog); `DynamixelBusEmulator` answers the
instructions of a controller for all servos of the bus and counts what it saw. Physics is
not in here: the robot (`robot.py`) reads goals and writes present values through the
servo's accessors, so this module is testable on bytes alone.

Bus_Watchdog (address 98, units of 20 ms) follows the X-series e-manual: it runs while torque
is on; when no packet addressed to the servo arrived within the period, the register reads
0xFF (-1), the goal is frozen at the present position (torque stays on, the joint holds), and
goal writes fail with a data-range error until Bus_Watchdog is written 0.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from . import protocol as p

TABLE_SIZE = 147
MODEL_XM430_W350 = 1020
FIRMWARE_VERSION = 48
TICKS_PER_TURN = 4096
CENTRE_TICK = 2048
WATCHDOG_UNIT_S = 0.020
WATCHDOG_TRIPPED = 0xFF
VELOCITY_UNIT_RAD_S = 0.229 * 2.0 * 3.141592653589793 / 60.0
CURRENT_UNIT_A = 0.00269

# Control table addresses (X-series, protocol 2.0).
MODEL_NUMBER = 0
FIRMWARE = 6
ID = 7
BAUD = 8
RETURN_DELAY = 9
OPERATING_MODE = 11
HOMING_OFFSET = 20
CURRENT_LIMIT = 38
VELOCITY_LIMIT = 44
MAX_POSITION_LIMIT = 48
MIN_POSITION_LIMIT = 52
SHUTDOWN = 63
RAM_START = 64
TORQUE_ENABLE = 64
STATUS_RETURN_LEVEL = 68
HARDWARE_ERROR_STATUS = 70
BUS_WATCHDOG = 98
GOAL_CURRENT = 102
GOAL_VELOCITY = 104
PROFILE_ACCELERATION = 108
PROFILE_VELOCITY = 112
GOAL_POSITION = 116
READ_ONLY_START = 120  # Realtime_Tick onwards: measured values
REALTIME_TICK = 120
MOVING = 122
PRESENT_CURRENT = 126
PRESENT_VELOCITY = 128
PRESENT_POSITION = 132
PRESENT_INPUT_VOLTAGE = 144
PRESENT_TEMPERATURE = 146

POSITION_MODES = (3, 4, 5)


class XSeriesServo:
    """One X-series control table (XM430-W350 defaults) and its write rules."""

    def __init__(self, servo_id: int, min_tick: int = 0, max_tick: int = 4095) -> None:
        self.table = bytearray(TABLE_SIZE)
        self.id = servo_id
        self._set(MODEL_NUMBER, 2, MODEL_XM430_W350)
        self.table[FIRMWARE] = FIRMWARE_VERSION
        self.table[ID] = servo_id
        self.table[BAUD] = 1
        self.table[RETURN_DELAY] = 0  # the sidecar answers at once; 250 us default on hardware
        self.table[OPERATING_MODE] = 3
        self._set(CURRENT_LIMIT, 2, 1193)
        self._set(VELOCITY_LIMIT, 4, 200)
        self._set(MAX_POSITION_LIMIT, 4, max_tick)
        self._set(MIN_POSITION_LIMIT, 4, min_tick)
        self.table[SHUTDOWN] = 0x34
        self.table[STATUS_RETURN_LEVEL] = 2
        self._set(PRESENT_INPUT_VOLTAGE, 2, 120)
        self.table[PRESENT_TEMPERATURE] = 35
        self._set(GOAL_POSITION, 4, CENTRE_TICK)
        self._set(PRESENT_POSITION, 4, CENTRE_TICK)
        self.last_packet_s = 0.0
        self.goals_clamped = 0
        self.goals_refused = 0
        self.watchdog_trips = 0

    # Register access --------------------------------------------------------------------
    def _set(self, addr: int, size: int, value: int) -> None:
        fmt = {1: "<B", 2: "<H", 4: "<I"}[size]
        struct.pack_into(fmt, self.table, addr, value & ((1 << (8 * size)) - 1))

    def _get(self, addr: int, size: int, signed: bool = False) -> int:
        fmt = {1: "<b", 2: "<h", 4: "<i"}[size] if signed else {1: "<B", 2: "<H", 4: "<I"}[size]
        return struct.unpack_from(fmt, self.table, addr)[0]

    @property
    def torque_on(self) -> bool:
        return self.table[TORQUE_ENABLE] == 1

    @property
    def operating_mode(self) -> int:
        return self.table[OPERATING_MODE]

    @property
    def goal_ticks(self) -> int:
        return self._get(GOAL_POSITION, 4, signed=True)

    @property
    def present_ticks(self) -> int:
        return self._get(PRESENT_POSITION, 4, signed=True)

    @property
    def watchdog_tripped(self) -> bool:
        return self.table[BUS_WATCHDOG] == WATCHDOG_TRIPPED

    @property
    def hardware_error(self) -> int:
        return self.table[HARDWARE_ERROR_STATUS]

    def set_hardware_error(self, bits: int) -> None:
        """Raises hardware-error bits; like the real servo, torque goes off."""
        self.table[HARDWARE_ERROR_STATUS] = bits & 0xFF
        if bits:
            self.table[TORQUE_ENABLE] = 0

    def set_present(self, ticks: int, velocity_units: int, current_units: int, tick_ms: int) -> None:
        self._set(PRESENT_POSITION, 4, ticks)
        self._set(PRESENT_VELOCITY, 4, velocity_units)
        self._set(PRESENT_CURRENT, 2, current_units)
        self._set(REALTIME_TICK, 2, tick_ms % 32768)
        self.table[MOVING] = 1 if abs(velocity_units) > 1 else 0

    def status_error(self, error: int = 0) -> int:
        return error | (p.ALERT if self.hardware_error else 0)

    # Instructions -----------------------------------------------------------------------
    def read(self, addr: int, length: int) -> tuple[int, bytes]:
        if length == 0 or addr + length > TABLE_SIZE:
            return p.ERR_DATA_LENGTH, b""
        return 0, bytes(self.table[addr : addr + length])

    def write(self, addr: int, data: bytes) -> int:
        """Writes `data` at `addr` with the servo's rules; returns the status error (0 = ok)."""
        end = addr + len(data)
        if not data or end > TABLE_SIZE:
            return p.ERR_DATA_LENGTH
        if addr <= FIRMWARE:
            return p.ERR_ACCESS
        if end > READ_ONLY_START or addr <= HARDWARE_ERROR_STATUS < end:
            return p.ERR_ACCESS
        if addr < RAM_START and self.torque_on:
            return p.ERR_ACCESS
        touches_goal = addr <= GOAL_POSITION and GOAL_POSITION + 4 <= end
        if touches_goal and self.watchdog_tripped:
            self.goals_refused += 1
            return p.ERR_DATA_RANGE
        if addr <= BUS_WATCHDOG < end:
            if self.watchdog_tripped and data[BUS_WATCHDOG - addr] != 0:
                return p.ERR_DATA_RANGE
        if addr <= TORQUE_ENABLE < end and data[TORQUE_ENABLE - addr] == 1 and self.hardware_error:
            return p.ERR_RESULT_FAIL
        if addr <= ID < end:
            # Re-addressing would move the servo on the bus map; the sidecar's map is fixed.
            return p.ERR_ACCESS
        self.table[addr:end] = data
        if touches_goal:
            lo = self._get(MIN_POSITION_LIMIT, 4, signed=True)
            hi = self._get(MAX_POSITION_LIMIT, 4, signed=True)
            g = self.goal_ticks
            if g < lo or g > hi:
                self.goals_clamped += 1
                self._set(GOAL_POSITION, 4, min(max(g, lo), hi))
        return 0

    def feed_watchdog(self, now_s: float) -> None:
        self.last_packet_s = now_s

    def tick_watchdog(self, now_s: float) -> bool:
        """Trips the watchdog if the period passed without a packet; True when it tripped now."""
        units = self.table[BUS_WATCHDOG]
        if units == 0 or units == WATCHDOG_TRIPPED or not self.torque_on:
            return False
        if now_s - self.last_packet_s > units * WATCHDOG_UNIT_S:
            self.table[BUS_WATCHDOG] = WATCHDOG_TRIPPED
            self._set(GOAL_POSITION, 4, self.present_ticks)
            self.watchdog_trips += 1
            return True
        return False


@dataclass
class BusCounters:
    """What the bus saw, for the sidecar's report."""

    packets: int = 0
    replies: int = 0
    by_instruction: dict[str, int] = field(default_factory=dict)
    unknown_id: int = 0
    unsupported: int = 0
    write_errors: int = 0
    sync_goal_writes: int = 0


_NAMES = {
    p.PING: "ping",
    p.READ: "read",
    p.WRITE: "write",
    p.REG_WRITE: "reg_write",
    p.ACTION: "action",
    p.REBOOT: "reboot",
    p.SYNC_READ: "sync_read",
    p.SYNC_WRITE: "sync_write",
    p.BULK_READ: "bulk_read",
    p.BULK_WRITE: "bulk_write",
}


class DynamixelBusEmulator:
    """All servos of one bus: turns instruction packets into status packets."""

    def __init__(self, servos: list[XSeriesServo]) -> None:
        self.servos = {s.id: s for s in servos}
        self.counters = BusCounters()
        self._registered: dict[int, tuple[int, bytes]] = {}

    def _reply(self, servo: XSeriesServo, error: int, params: bytes = b"") -> list[bytes]:
        level = servo.table[STATUS_RETURN_LEVEL]
        return [p.encode_status(servo.id, servo.status_error(error), params)] if level >= 1 else []

    def handle(self, ins: p.Instruction, now_s: float) -> tuple[list[bytes], bool]:
        """Answers one instruction. Returns the status packets to send and whether it was a
        sync write that set goal positions (the lock-step clock)."""
        c = self.counters
        c.packets += 1
        name = _NAMES.get(ins.instruction, f"0x{ins.instruction:02x}")
        c.by_instruction[name] = c.by_instruction.get(name, 0) + 1
        replies, goal_sync = self._dispatch(ins, now_s)
        c.replies += len(replies)
        return replies, goal_sync

    def _addressed(self, ids: list[int], now_s: float) -> None:
        for i in ids:
            s = self.servos.get(i)
            if s is not None:
                s.feed_watchdog(now_s)

    def _dispatch(self, ins: p.Instruction, now_s: float) -> tuple[list[bytes], bool]:
        inst, pid = ins.instruction, ins.packet_id
        broadcast = pid == p.BROADCAST_ID
        if inst == p.PING:
            ids = sorted(self.servos) if broadcast else [pid]
            self._addressed(ids, now_s)
            out = []
            for i in ids:
                s = self.servos.get(i)
                if s is None:
                    self.counters.unknown_id += 1
                    continue
                model = struct.pack("<HB", s._get(MODEL_NUMBER, 2), s.table[FIRMWARE])
                out.append(p.encode_status(i, s.status_error(), model))
            return out, False
        if inst in (p.SYNC_WRITE, p.SYNC_READ, p.BULK_READ, p.BULK_WRITE):
            return self._group(ins, now_s)
        s = self.servos.get(pid)
        if broadcast:
            # Broadcast write / action / reboot: every servo obeys, nobody answers.
            for srv in self.servos.values():
                srv.feed_watchdog(now_s)
                self._single(srv, ins)
            return [], False
        if s is None:
            self.counters.unknown_id += 1
            return [], False
        s.feed_watchdog(now_s)
        return self._single(s, ins), False

    def _single(self, s: XSeriesServo, ins: p.Instruction) -> list[bytes]:
        inst, prm = ins.instruction, ins.params
        if inst == p.READ:
            if len(prm) != 4:
                return self._reply(s, p.ERR_DATA_LENGTH)
            err, data = s.read(p.u16(prm, 0), p.u16(prm, 2))
            # Status_Return_Level 0 still answers reads (only ping and reads, per the manual).
            return [p.encode_status(s.id, s.status_error(err), data)]
        if inst in (p.WRITE, p.REG_WRITE):
            if len(prm) < 3:
                return self._reply(s, p.ERR_DATA_LENGTH)
            addr = p.u16(prm, 0)
            if inst == p.REG_WRITE:
                self._registered[s.id] = (addr, prm[2:])
                return self._reply(s, 0) if s.table[STATUS_RETURN_LEVEL] >= 2 else []
            err = s.write(addr, prm[2:])
            if err:
                self.counters.write_errors += 1
            return self._reply(s, err) if s.table[STATUS_RETURN_LEVEL] >= 2 else []
        if inst == p.ACTION:
            pending = self._registered.pop(s.id, None)
            if pending is not None:
                s.write(*pending)
            return self._reply(s, 0) if s.table[STATUS_RETURN_LEVEL] >= 2 else []
        if inst == p.REBOOT:
            s.table[TORQUE_ENABLE] = 0
            s.table[HARDWARE_ERROR_STATUS] = 0
            s.table[BUS_WATCHDOG] = 0
            return self._reply(s, 0)
        self.counters.unsupported += 1
        return self._reply(s, p.ERR_INSTRUCTION)

    def _group(self, ins: p.Instruction, now_s: float) -> tuple[list[bytes], bool]:
        inst, prm = ins.instruction, ins.params
        if ins.packet_id != p.BROADCAST_ID:
            self.counters.unsupported += 1
            return [], False
        if inst == p.SYNC_READ:
            if len(prm) < 5:
                return [], False
            addr, length = p.u16(prm, 0), p.u16(prm, 2)
            ids = list(prm[4:])
            self._addressed(ids, now_s)
            out = []
            for i in ids:
                s = self.servos.get(i)
                if s is None:
                    # A missing servo stays silent; the controller times out on it.
                    self.counters.unknown_id += 1
                    break
                err, data = s.read(addr, length)
                out.append(p.encode_status(i, s.status_error(err), data))
            return out, False
        if inst == p.SYNC_WRITE:
            if len(prm) < 5:
                return [], False
            addr, length = p.u16(prm, 0), p.u16(prm, 2)
            chunk = 1 + length
            body = prm[4:]
            if length == 0 or len(body) % chunk:
                self.counters.write_errors += 1
                return [], False
            goal = addr <= GOAL_POSITION and GOAL_POSITION + 4 <= addr + length
            for k in range(0, len(body), chunk):
                i = body[k]
                s = self.servos.get(i)
                if s is None:
                    self.counters.unknown_id += 1
                    continue
                s.feed_watchdog(now_s)
                if s.write(addr, body[k + 1 : k + chunk]):
                    self.counters.write_errors += 1
            if goal:
                self.counters.sync_goal_writes += 1
            return [], goal
        if inst == p.BULK_READ:
            out = []
            for k in range(0, len(prm) - 4, 5):
                i, addr, length = prm[k], p.u16(prm, k + 1), p.u16(prm, k + 3)
                s = self.servos.get(i)
                if s is None:
                    self.counters.unknown_id += 1
                    break
                s.feed_watchdog(now_s)
                err, data = s.read(addr, length)
                out.append(p.encode_status(i, s.status_error(err), data))
            return out, False
        # BULK_WRITE: [id addr(2) len(2) data]...
        k = 0
        while k + 5 <= len(prm):
            i, addr, length = prm[k], p.u16(prm, k + 1), p.u16(prm, k + 3)
            data = prm[k + 5 : k + 5 + length]
            k += 5 + length
            s = self.servos.get(i)
            if s is None:
                self.counters.unknown_id += 1
                continue
            s.feed_watchdog(now_s)
            if s.write(addr, data):
                self.counters.write_errors += 1
        return [], False
