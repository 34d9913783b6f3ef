"""Dynamixel Protocol 2.0 packet codec: CRC-16, byte stuffing, framing. No I/O.

Packet: ``FF FF FD 00 | ID | LEN_L LEN_H | INST | params | CRC_L CRC_H`` with
``LEN = len(stuffed INST..params) + 2``. Status packets use INST ``0x55`` and put the
error byte first among the params. Stuffing inserts ``FD`` after every ``FF FF FD``
inside INST..params; the CRC covers the stuffed bytes. Shared by the simulator, the
fault injectors and the tests; the driver itself speaks through dynamixel-sdk and takes
from here only the error names and the decoding of what it reads (signed items, the
unwrapped position counter).
"""

from __future__ import annotations

import dataclasses

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC

# instructions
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
FAST_BULK_READ = 0x9A

# status error byte (low 7 bits) and the alert bit
ERR_RESULT_FAIL = 1
ERR_INSTRUCTION = 2
ERR_CRC = 3
ERR_DATA_RANGE = 4
ERR_DATA_LENGTH = 5
ERR_DATA_LIMIT = 6
ERR_ACCESS = 7
ERR_ALERT = 0x80

ERROR_NAMES = {
    ERR_RESULT_FAIL: "result fail",
    ERR_INSTRUCTION: "instruction error",
    ERR_CRC: "CRC error",
    ERR_DATA_RANGE: "data range error",
    ERR_DATA_LENGTH: "data length error",
    ERR_DATA_LIMIT: "data limit error",
    ERR_ACCESS: "access error",
}


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x8005) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return table


_TABLE = _crc_table()


def crc16(data: bytes | bytearray, crc: int = 0) -> int:
    """CRC-16/BUYPASS: poly 0x8005, init 0, MSB first, no reflection, no final xor."""
    for b in data:
        crc = ((crc << 8) ^ _TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert ``FD`` after every ``FF FF FD`` in INST..params (header not included).

    The pattern is looked for across the reserved-byte boundary too: the header ends
    ``FD 00``, so only runs inside ``body`` can form the pattern.
    """
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Inverse of :func:`stuff`: drop the ``FD`` that follows each ``FF FF FD``."""
    out = bytearray()
    i = 0
    n = len(body)
    while i < n:
        b = body[i]
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF and i + 1 < n and body[i + 1] == 0xFD:
            i += 1  # skip the stuffed byte
        i += 1
    return bytes(out)


def build(dxl_id: int, inst: int, params: bytes = b"") -> bytes:
    """A complete instruction packet (stuffed, with CRC)."""
    body = stuff(bytes([inst]) + bytes(params))
    n = len(body) + 2
    head = HEADER + bytes([dxl_id & 0xFF, n & 0xFF, n >> 8])
    pkt = head + body
    c = crc16(pkt)
    return pkt + bytes([c & 0xFF, c >> 8])


def build_status(dxl_id: int, error: int, params: bytes = b"") -> bytes:
    """A complete status packet: INST 0x55, error byte, params."""
    return build(dxl_id, STATUS, bytes([error & 0xFF]) + bytes(params))


@dataclasses.dataclass(frozen=True)
class Packet:
    """A decoded packet: ``params`` is unstuffed; for status packets ``params[0]`` is ERR."""

    dxl_id: int
    inst: int
    params: bytes
    crc_ok: bool = True

    @property
    def error(self) -> int:
        return self.params[0] if self.inst == STATUS and self.params else 0

    @property
    def data(self) -> bytes:
        return self.params[1:] if self.inst == STATUS else self.params


class Deframer:
    """Incremental packet finder for a byte stream (resynchronises on garbage).

    ``feed(bytes)`` returns the complete packets found so far, including ones whose CRC
    failed (``crc_ok=False``) so a servo can answer with a CRC error.
    """

    MAX_LEN = 1024

    def __init__(self):
        self.buf = bytearray()

    def feed(self, data: bytes) -> list[Packet]:
        self.buf += data
        out: list[Packet] = []
        while True:
            i = self.buf.find(b"\xff\xff\xfd")
            if i < 0:
                # keep a possible partial header at the end
                keep = 2 if self.buf.endswith(b"\xff\xff") else (1 if self.buf.endswith(b"\xff") else 0)
                del self.buf[: len(self.buf) - keep]
                return out
            if i:
                del self.buf[:i]
            if len(self.buf) < 7:
                return out
            if self.buf[3] != 0x00:  # FF FF FD FD is stuffing, not a header
                del self.buf[:3]
                continue
            n = self.buf[5] | (self.buf[6] << 8)
            if n < 3 or n > self.MAX_LEN:
                del self.buf[:3]
                continue
            total = 7 + n
            if len(self.buf) < total:
                return out
            raw = bytes(self.buf[:total])
            del self.buf[:total]
            crc_ok = crc16(raw[:-2]) == (raw[-2] | (raw[-1] << 8))
            body = unstuff(raw[7:-2])
            out.append(Packet(raw[4], body[0], body[1:], crc_ok))


def decode(raw: bytes) -> Packet:
    """Decode exactly one complete packet (raises ValueError otherwise)."""
    d = Deframer()
    pkts = d.feed(raw)
    if len(pkts) != 1 or d.buf:
        raise ValueError(f"not exactly one packet: {raw.hex(' ')}")
    return pkts[0]


def u16(v: int) -> bytes:
    return int(v & 0xFFFF).to_bytes(2, "little")


def u32(v: int) -> bytes:
    return int(v & 0xFFFFFFFF).to_bytes(4, "little")


def signed32(v: int) -> int:
    v &= 0xFFFFFFFF
    return v - (1 << 32) if v & 0x80000000 else v


def signed16(v: int) -> int:
    v &= 0xFFFF
    return v - (1 << 16) if v & 0x8000 else v


class PositionUnwrapper:
    """Continuous output-shaft position (ticks) from the servo's 32-bit counter.

    ``update(raw)`` adds the signed 32-bit difference to the running total. After a
    REBOOT the counter restarts within one turn: ``rebase(raw)`` keeps the total
    continuous by taking the difference modulo one turn (the shaft cannot have moved
    more than half a turn while the servo rebooted).
    """

    def __init__(self, per_rev: int = 4096):
        self.per_rev = per_rev
        self.last: int | None = None
        self.total = 0

    def update(self, raw: int) -> int:
        raw = signed32(raw)
        if self.last is None:
            self.total = raw
        else:
            self.total += signed32(raw - self.last)
        self.last = raw
        return self.total

    def rebase(self, raw: int) -> int:
        raw = signed32(raw)
        if self.last is None:
            return self.update(raw)
        half = self.per_rev // 2
        d = (raw - self.total + half) % self.per_rev - half
        self.total += d
        self.last = raw
        return self.total
