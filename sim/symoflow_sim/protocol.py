"""Dynamixel protocol 2.0 framing: CRC-16, byte stuffing, instruction parsing, status encoding.

Pure functions over bytes; the servo logic lives in `servo.py`. Packet layout:
`FF FF FD 00 | ID | LEN_L LEN_H | INST | params | CRC_L CRC_H`, LEN = len(INST + params + CRC),
CRC-16 (poly 0x8005, init 0, not reflected) over everything before the CRC, and `FF FF FD`
inside the body sent as `FF FF FD FD`.
"""

from __future__ import annotations

from dataclasses import dataclass

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_BODY_LEN = 1024

PING = 0x01
READ = 0x02
WRITE = 0x03
REG_WRITE = 0x04
ACTION = 0x05
FACTORY_RESET = 0x06
REBOOT = 0x08
CLEAR = 0x10
STATUS = 0x55
SYNC_READ = 0x82
SYNC_WRITE = 0x83
FAST_SYNC_READ = 0x8A
BULK_READ = 0x92
BULK_WRITE = 0x93

# Status error byte values (bits 0-6) and the hardware alert flag (bit 7).
ERR_RESULT_FAIL = 0x01
ERR_INSTRUCTION = 0x02
ERR_CRC = 0x03
ERR_DATA_RANGE = 0x04
ERR_DATA_LENGTH = 0x05
ERR_DATA_LIMIT = 0x06
ERR_ACCESS = 0x07
ALERT = 0x80


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x8005) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16/BUYPASS of `data` (the protocol's checksum)."""
    for b in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Inserts an FD after every `FF FF FD` of the body (INST + params)."""
    out = bytearray()
    run = 0  # how far into FF FF FD the tail of `out` is
    for b in body:
        out.append(b)
        if run == 2 and b == 0xFD:
            out.append(0xFD)
            run = 0
        elif b == 0xFF:
            run = 2 if run >= 1 else 1
        else:
            run = 0
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Removes the FD inserted after each `FF FF FD`."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd" and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 1
        i += 1
    return bytes(out)


def encode(packet_id: int, instruction: int, params: bytes) -> bytes:
    """A complete packet (instruction or status) with stuffing and CRC."""
    body = stuff(bytes([instruction]) + params)
    length = len(body) + 2
    head = HEADER + bytes([packet_id, length & 0xFF, length >> 8])
    frame = head + body
    crc = crc16(frame)
    return frame + bytes([crc & 0xFF, crc >> 8])


def encode_status(servo_id: int, error: int, params: bytes = b"") -> bytes:
    """A status packet: INST 0x55, the error byte, then the parameters."""
    return encode(servo_id, STATUS, bytes([error]) + params)


@dataclass(frozen=True)
class Instruction:
    """One decoded instruction packet (params unstuffed)."""

    packet_id: int
    instruction: int
    params: bytes


@dataclass
class Decoder:
    """Incremental packet decoder: feed bytes, collect instructions; counts CRC errors.

    Garbage before a header is skipped; a packet with a bad CRC is dropped and counted (a real
    servo answers nothing to it, as the peer cannot know whom it addressed).
    """

    buffer: bytearray
    crc_errors: int = 0
    discarded_bytes: int = 0
    oversized: int = 0

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.crc_errors = 0
        self.discarded_bytes = 0
        self.oversized = 0

    def feed(self, data: bytes) -> list[Instruction]:
        self.buffer.extend(data)
        out: list[Instruction] = []
        while True:
            start = self.buffer.find(HEADER)
            if start < 0:
                # Keep a possible partial header at the tail.
                keep = 3 if len(self.buffer) >= 3 else len(self.buffer)
                self.discarded_bytes += len(self.buffer) - keep
                del self.buffer[: len(self.buffer) - keep]
                return out
            if start > 0:
                self.discarded_bytes += start
                del self.buffer[:start]
            if len(self.buffer) < 7:
                return out
            length = self.buffer[5] | (self.buffer[6] << 8)
            if length < 3 or length > MAX_BODY_LEN:
                self.oversized += 1
                del self.buffer[:1]
                continue
            total = 7 + length
            if len(self.buffer) < total:
                return out
            frame = bytes(self.buffer[:total])
            del self.buffer[:total]
            want = frame[-2] | (frame[-1] << 8)
            if crc16(frame[:-2]) != want:
                self.crc_errors += 1
                continue
            body = unstuff(frame[7:-2])
            out.append(Instruction(frame[4], body[0], body[1:]))


def u16(b: bytes, at: int = 0) -> int:
    return b[at] | (b[at + 1] << 8)
