"""Wire protocol of the mechhw stepper controller: constants, CRC and frame codec.

Mirrors ``protocol.h`` (``PROTO_X`` there is ``X`` here; a test checks they agree).
See docs/stepper-protocol.md for the byte layouts.

Frame: ``<len u8><seq u8><payload ...><crc lo><crc hi><0x7E>`` where ``len`` is the
whole frame length (5..64) and the CRC is CRC-16/CCITT-FALSE over len, seq and
payload. Requests carry ``<cmd><args>``; responses ``<code><session><data>``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

VERSION = 2
FW_MAJOR = 1
FW_MINOR = 1

SYNC = 0x7E
MIN_FRAME = 5
MAX_FRAME = 64
CRC_INIT = 0xFFFF
CRC_POLY = 0x1021

TICK_HZ = 16_000_000  # MCU clock ticks per second
BAUD = 250_000
QUEUE_SIZE = 96
SEGMENTS_PER_FRAME = 6  # QUEUE_STEP carries 1..6 segments
MIN_INTERVAL = 64  # ticks
MISS_TICKS = 160  # ticks
WATCHDOG_DEFAULT_MS = 500
WATCHDOG_MIN_MS = 20
WATCHDOG_MAX_MS = 60000
INTERBYTE_TIMEOUT_MS = 2

CMD_IDENTIFY = 0x01
CMD_CONNECT = 0x02
CMD_STATUS = 0x03
CMD_ENABLE = 0x04
CMD_QUEUE_STEP = 0x05
CMD_SET_CLOCK = 0x06
CMD_HOME = 0x07
CMD_ESTOP = 0x08
CMD_STOP = 0x09
CMD_SET_WATCHDOG = 0x0A
CMD_SET_POSITION = 0x0B
CMD_RESET = 0x0C

RSP_OK = 0x00
RSP_NAK = 0x01
RSP_ERR_UNKNOWN = 0x02
RSP_ERR_LENGTH = 0x03
RSP_ERR_ARG = 0x04
RSP_ERR_QUEUE_FULL = 0x05
RSP_ERR_STATE = 0x06

FLAG_ENABLED = 0x01
FLAG_MOVING = 0x02
FLAG_HOMED = 0x04
FLAG_WATCHDOG = 0x08
FLAG_HOMING = 0x10
FLAG_ESTOP = 0x20
FLAG_HOME_FAILED = 0x40
FLAG_INDEX = 0x80

DIR_POSITIVE = 0
DIR_NEGATIVE = 1

RSP_NAMES = {
    RSP_OK: "ok",
    RSP_NAK: "nak",
    RSP_ERR_UNKNOWN: "unknown command",
    RSP_ERR_LENGTH: "bad length",
    RSP_ERR_ARG: "bad argument",
    RSP_ERR_QUEUE_FULL: "queue full",
    RSP_ERR_STATE: "not allowed in this state",
}

FLAG_NAMES = {
    FLAG_ENABLED: "enabled",
    FLAG_MOVING: "moving",
    FLAG_HOMED: "homed",
    FLAG_WATCHDOG: "watchdog",
    FLAG_HOMING: "homing",
    FLAG_ESTOP: "estop",
    FLAG_HOME_FAILED: "home_failed",
    FLAG_INDEX: "index",
}


def _crc_table() -> tuple[int, ...]:
    table = []
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ CRC_POLY) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return tuple(table)


_TABLE = _crc_table()


def crc16(data: bytes, crc: int = CRC_INIT) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (poly 0x1021, init 0xFFFF, MSB first, no xorout)."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


def encode_frame(seq: int, payload: bytes) -> bytes:
    """One frame: ``len, seq, payload, crc lo, crc hi, 0x7E``."""
    n = len(payload) + 5
    if n > MAX_FRAME:
        raise ValueError(f"payload of {len(payload)} bytes does not fit a {MAX_FRAME}-byte frame")
    head = bytes((n, seq & 0xFF)) + payload
    c = crc16(head)
    return head + bytes((c & 0xFF, c >> 8, SYNC))


class FrameDecoder:
    """Incremental receive-side parser that resynchronises by CRC, not by the sync byte.

    ``feed(data)`` returns the list of ``(seq, payload)`` of valid frames and counts
    damage events in ``errors`` (one per damaged frame or run of garbage).

    Frames are not byte-stuffed, so 0x7E also occurs inside data (clock bytes, CRCs).
    Hunting for the next 0x7E after damage can therefore land inside a frame, and as a
    retransmitted reply is the same bytes every time, it lands at the same place in
    every copy: the parser can stay out of step with every resend. Instead, after
    damage every later offset is tried as a frame start and the first one that holds a
    complete frame (length in range, last byte 0x7E, CRC right) is taken.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._resync = False
        self.errors = 0

    def reset(self) -> None:
        self._buf.clear()
        self._resync = False

    def _frame_at(self, i: int) -> int:
        """Length of a valid complete frame at offset i, 0 if none there, -1 if it needs more bytes."""
        buf = self._buf
        n = buf[i]
        if n < MIN_FRAME or n > MAX_FRAME:
            return 0
        if i + n > len(buf):
            return -1
        if buf[i + n - 1] != SYNC or crc16(buf[i:i + n - 3]) != (buf[i + n - 3] | (buf[i + n - 2] << 8)):
            return 0
        return n

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        out: list[tuple[int, bytes]] = []
        buf = self._buf
        buf += data
        i = 0
        while i < len(buf):
            if not self._resync:
                if buf[i] == SYNC:  # a sync where a length is expected: skipped
                    i += 1
                    continue
                n = self._frame_at(i)
                if n < 0:
                    break  # wait for the rest of this frame
                if n:
                    out.append((buf[i + 1], bytes(buf[i + 2:i + n - 3])))
                    i += n
                    continue
                self.errors += 1  # damaged frame or garbage: look for a frame at every later offset
                self._resync = True
                i += 1
                continue
            # resynchronising: the first offset that holds a complete valid frame
            found = next((j for j in range(i, len(buf)) if self._frame_at(j) > 0), None)
            if found is None:
                # offsets with a whole maximal frame behind them are ruled out; keep the rest
                i = max(i, len(buf) - MAX_FRAME + 1)
                break
            i = found
            self._resync = False
        del buf[:i]
        return out


# ----- request payloads --------------------------------------------------------------------
def req_identify() -> bytes:
    return bytes((CMD_IDENTIFY,))


def req_connect(session: int) -> bytes:
    return struct.pack("<BB", CMD_CONNECT, session)


def req_status() -> bytes:
    return bytes((CMD_STATUS,))


def req_enable(on: bool) -> bytes:
    return struct.pack("<BB", CMD_ENABLE, 1 if on else 0)


def req_queue_step(direction: int, interval: int, count: int, add: int) -> bytes:
    """direction: DIR_POSITIVE/DIR_NEGATIVE; interval in ticks; count steps; add ticks/step."""
    return struct.pack("<BBIHh", CMD_QUEUE_STEP, direction, interval, count, add)


def req_queue_steps(segments) -> bytes:
    """One QUEUE_STEP with 1..SEGMENTS_PER_FRAME ``(direction, interval, count, add)``, queued all or none."""
    segments = list(segments)
    if not 1 <= len(segments) <= SEGMENTS_PER_FRAME:
        raise ValueError(f"a QUEUE_STEP frame carries 1..{SEGMENTS_PER_FRAME} segments, got {len(segments)}")
    return bytes((CMD_QUEUE_STEP,)) + b"".join(struct.pack("<BIHh", *s) for s in segments)


def req_set_clock(clock: int) -> bytes:
    return struct.pack("<BI", CMD_SET_CLOCK, clock & 0xFFFFFFFF)


def req_home(direction: int, interval: int, max_steps: int) -> bytes:
    return struct.pack("<BBII", CMD_HOME, direction, interval, max_steps)


def req_estop() -> bytes:
    return bytes((CMD_ESTOP,))


def req_stop() -> bytes:
    return bytes((CMD_STOP,))


def req_set_watchdog(ms: int) -> bytes:
    return struct.pack("<BH", CMD_SET_WATCHDOG, ms)


def req_set_position(position: int) -> bytes:
    return struct.pack("<Bi", CMD_SET_POSITION, position)


def req_reset() -> bytes:
    return bytes((CMD_RESET,))


# ----- response data -------------------------------------------------------------------------
@dataclass(frozen=True)
class Identify:
    proto: int
    fw_major: int
    fw_minor: int
    tick_hz: int
    queue_size: int
    baud: int
    reset_cause: int  # MCUSR at boot: 1 power-on, 2 external, 4 brown-out, 8 watchdog
    clock: int  # ticks
    frames: int  # valid frames received since boot


def parse_identify(data: bytes) -> Identify:
    return Identify(*struct.unpack("<BBBIBIBIH", data))


@dataclass(frozen=True)
class Status:
    flags: int
    queue_free: int
    position: int  # microsteps
    clock: int  # ticks (u32) at which position was sampled
    missed: int  # u16, wraps
    underruns: int  # u16, wraps
    rx_errors: int  # u16, wraps

    def has(self, flag: int) -> bool:
        return bool(self.flags & flag)

    def flag_names(self) -> tuple[str, ...]:
        return tuple(name for bit, name in FLAG_NAMES.items() if self.flags & bit)


def parse_status(data: bytes) -> Status:
    return Status(*struct.unpack("<BBiIHHH", data))
