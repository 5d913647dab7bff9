"""`sensor_msgs/msg/JointState` on the wire, written from the specs (not from the Rust code):

CDR (XCDR1, little-endian, as ROS 2 / zenoh-bridge-ros2dds carry it): encapsulation header
`00 01 00 00`; then, aligned from the first byte after the header (each primitive to its own
size, f64 to 8; an empty sequence has no element padding): stamp.sec i32, stamp.nanosec u32,
frame_id (u32 length incl. NUL, bytes, NUL), name (u32 count, strings), position / velocity /
effort (u32 count, f64 values).

Compact (symoflow, version 1, little-endian, unpadded): `SYJS`, version u8, flags u8 (1 names,
2 position, 4 velocity, 8 effort), count u16, seq u32, stamp i64 ns, names id u32 (FNV-1a 32
over each name + NUL), names as u8 length + UTF-8 (when flag 1), then f32 values per flag.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

CDR_LE = b"\x00\x01\x00\x00"
MAGIC = b"SYJS"
VERSION = 1
F_NAMES, F_POS, F_VEL, F_EFF = 1, 2, 4, 8


class CodecError(ValueError):
    """A payload that is not a valid JointState."""


@dataclass
class JointState:
    sec: int = 0
    nanosec: int = 0
    frame_id: str = ""
    name: list[str] = field(default_factory=list)
    position: list[float] = field(default_factory=list)
    velocity: list[float] = field(default_factory=list)
    effort: list[float] = field(default_factory=list)

    def check(self) -> None:
        n = len(self.name)
        for label, values in (("position", self.position), ("velocity", self.velocity),
                              ("effort", self.effort)):
            if values and len(values) != n:
                raise CodecError(f"{label}: {len(values)} values for {n} names")
            if not all(math.isfinite(v) for v in values):
                raise CodecError(f"{label}: non-finite value")


# CDR -------------------------------------------------------------------------------------
class _CdrReader:
    def __init__(self, body: bytes) -> None:
        self.b = body
        self.o = 0

    def _align(self, n: int) -> None:
        self.o += (-self.o) % n

    def _take(self, n: int) -> bytes:
        if self.o + n > len(self.b):
            raise CodecError(f"truncated at body offset {self.o}: need {n} bytes")
        out = self.b[self.o:self.o + n]
        self.o += n
        return out

    def u32(self) -> int:
        self._align(4)
        return struct.unpack("<I", self._take(4))[0]

    def i32(self) -> int:
        self._align(4)
        return struct.unpack("<i", self._take(4))[0]

    def string(self) -> str:
        n = self.u32()
        if n == 0:
            return ""
        raw = self._take(n)
        if raw[-1] != 0:
            raise CodecError("string without its NUL")
        return raw[:-1].decode("utf-8")

    def doubles(self) -> list[float]:
        n = self.u32()
        if n * 8 > len(self.b) - self.o:
            raise CodecError(f"sequence of {n} doubles cannot fit")
        if n == 0:
            return []
        self._align(8)
        return list(struct.unpack(f"<{n}d", self._take(8 * n)))


def decode_cdr(payload: bytes) -> JointState:
    if payload[:2] != CDR_LE[:2]:
        raise CodecError(f"not CDR_LE: header {payload[:4].hex(' ')}")
    r = _CdrReader(payload[4:])
    m = JointState(sec=r.i32(), nanosec=r.u32(), frame_id=r.string())
    count = r.u32()
    if count * 4 > len(r.b) - r.o:
        raise CodecError(f"{count} names cannot fit")
    m.name = [r.string() for _ in range(count)]
    m.position, m.velocity, m.effort = r.doubles(), r.doubles(), r.doubles()
    m.check()
    return m


def encode_cdr(m: JointState) -> bytes:
    m.check()
    out = bytearray(CDR_LE)

    def align(n: int) -> None:
        out.extend(b"\x00" * ((-(len(out) - 4)) % n))

    def u32(v: int) -> None:
        align(4)
        out.extend(struct.pack("<I", v))

    def string(s: str) -> None:
        raw = s.encode("utf-8")
        u32(len(raw) + 1)
        out.extend(raw + b"\x00")

    align(4)
    out.extend(struct.pack("<iI", m.sec, m.nanosec))
    string(m.frame_id)
    u32(len(m.name))
    for s in m.name:
        string(s)
    for values in (m.position, m.velocity, m.effort):
        u32(len(values))
        if values:
            align(8)
            out.extend(struct.pack(f"<{len(values)}d", *values))
    return bytes(out)


# Compact ---------------------------------------------------------------------------------
def names_id(names: list[str]) -> int:
    h = 0x811C9DC5
    for s in names:
        for b in s.encode("utf-8") + b"\x00":
            h = ((h ^ b) * 0x01000193) & 0xFFFFFFFF
    return h


@dataclass
class CompactDecoder:
    """Keeps the names a stream sent last, for the messages that refer to them by id."""

    names: list[str] | None = None

    def decode(self, payload: bytes) -> tuple[int, JointState]:
        if len(payload) < 24 or payload[:4] != MAGIC:
            raise CodecError("not a compact JointState")
        version, flags, n, seq, stamp_ns, nid = struct.unpack_from("<BBHIqI", payload, 4)
        if version != VERSION or flags & ~0xF:
            raise CodecError(f"compact version {version} flags {flags:#x} not supported")
        o = 24
        if flags & F_NAMES:
            names = []
            for _ in range(n):
                if o >= len(payload):
                    raise CodecError("truncated names")
                ln = payload[o]
                names.append(payload[o + 1:o + 1 + ln].decode("utf-8"))
                o += 1 + ln
            self.names = names
        elif self.names is not None and len(self.names) == n and names_id(self.names) == nid:
            names = list(self.names)
        else:
            raise CodecError(f"names id {nid:#010x} not seen yet")
        vectors = []
        for flag in (F_POS, F_VEL, F_EFF):
            if flags & flag:
                if o + 4 * n > len(payload):
                    raise CodecError("truncated values")
                vectors.append([float(v) for v in struct.unpack_from(f"<{n}f", payload, o)])
                o += 4 * n
            else:
                vectors.append([])
        if o != len(payload):
            raise CodecError(f"{len(payload) - o} trailing bytes")
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        m = JointState(sec=sec, nanosec=nsec, name=names, position=vectors[0],
                       velocity=vectors[1], effort=vectors[2])
        m.check()
        return seq, m


def encode_compact(m: JointState, seq: int, with_names: bool = True) -> bytes:
    m.check()
    flags = F_NAMES if with_names else 0
    for flag, values in ((F_POS, m.position), (F_VEL, m.velocity), (F_EFF, m.effort)):
        if values:
            flags |= flag
    stamp_ns = m.sec * 1_000_000_000 + m.nanosec
    out = bytearray(MAGIC)
    out += struct.pack("<BBHIqI", VERSION, flags, len(m.name), seq & 0xFFFFFFFF, stamp_ns,
                       names_id(m.name))
    if with_names:
        for s in m.name:
            raw = s.encode("utf-8")
            out += bytes([len(raw)]) + raw
    for values in (m.position, m.velocity, m.effort):
        if values:
            out += struct.pack(f"<{len(values)}f", *values)
    return bytes(out)


def decode_any(payload: bytes, compact: CompactDecoder) -> tuple[str, JointState]:
    """Tells the encodings apart by their first bytes."""
    if payload[:4] == MAGIC:
        return "compact", compact.decode(payload)[1]
    return "cdr", decode_cdr(payload)
