"""Shared helpers for the stepper tests: skip rules, a raw protocol client, harness fixtures.

Tests skip only when the AVR toolchain or simavr is genuinely absent
(``toolchain_missing()``); CI installs both, so there they run.
"""

from __future__ import annotations

import time

import pytest

from mechhw.drivers.sim.stepper_sim import StepperSim, build, toolchain_missing
from mechhw.firmware import protocol as P
from tests.fakes.load import load_factor

TICK = P.TICK_HZ


def require_toolchain():
    why = toolchain_missing()
    if why:
        pytest.skip(f"stepper simulator unavailable: {why}")
    build()


class LagDeadline:
    """A real-time wait of ``seconds`` that the harness's own lag extends.

    A starved harness gives up wall time behind its clock (stats ``lag_total_s``; lags up to
    its ``catch_up_s`` it catches up by running faster). Past the wall deadline, ``expired()``
    asks the harness (on its control channel: no UART traffic) and moves the deadline on by
    the lag it gave up meanwhile plus one catch-up span, for as long as that keeps growing.
    Without a harness it is a plain wall-clock deadline.
    """

    def __init__(self, sim: StepperSim | None, seconds: float, lag_seen: list[float] | None = None):
        self.sim = sim
        self.end = time.monotonic() + seconds
        # the lag already accounted for, shared by the waits of one client
        self._seen = lag_seen if lag_seen is not None else [sim.stats()["lag_total_s"] if sim else 0.0]
        self.extended_s = 0.0

    def expired(self) -> bool:
        if time.monotonic() < self.end:
            return False
        if self.sim is None or not self.sim.alive:
            return True
        lag = self.sim.stats()["lag_total_s"]
        grown = lag - self._seen[0]
        if grown <= 0:
            return True
        self._seen[0] = lag
        more = grown + self.sim.options["catch_up_s"]
        self.end = time.monotonic() + more
        self.extended_s += more
        return False


class RawClient:
    """Speaks the frame protocol directly (no driver logic) to test the firmware itself.

    ``sim``: the harness behind the port; its reported lag extends every wait (LagDeadline)."""

    def __init__(self, port_path: str, baud: int = P.BAUD, sim: StepperSim | None = None):
        import serial

        self.ser = serial.serial_for_url(port_path, baudrate=baud, timeout=0.002)
        self.dec = P.FrameDecoder()
        self.seq = 0
        self.sim = sim
        self._lag_seen = [sim.stats()["lag_total_s"] if sim else 0.0]

    def deadline(self, seconds: float) -> LagDeadline:
        return LagDeadline(self.sim, seconds, self._lag_seen)

    def close(self):
        self.ser.close()

    def send_frame(self, frame: bytes) -> None:
        self.ser.write(frame)

    def frames(self, timeout: float = 0.2):
        """All (seq, payload) frames arriving within ``timeout`` s."""
        out = []
        end = self.deadline(timeout)
        while not end.expired():
            out += self.dec.feed(self.ser.read(max(1, self.ser.in_waiting)))
        return out

    def wait_reply(self, seq: int, timeout: float | None = None):
        end = self.deadline(0.3 * load_factor() if timeout is None else timeout)
        while not end.expired():
            for s, pl in self.dec.feed(self.ser.read(max(1, self.ser.in_waiting))):
                if s == seq and pl[0] != P.RSP_NAK:
                    return pl
        raise AssertionError(f"no reply to seq {seq}")

    def request(self, payload: bytes, timeout: float | None = None):
        """Send a new request; returns (code, session, data)."""
        self.seq = (self.seq + 1) & 0xFF
        self.ser.write(P.encode_frame(self.seq, payload))
        pl = self.wait_reply(self.seq, timeout)
        return pl[0], pl[1], bytes(pl[2:])

    def ok(self, payload: bytes) -> bytes:
        code, _, data = self.request(payload)
        assert code == P.RSP_OK, P.RSP_NAMES.get(code, code)
        return data

    def status(self) -> P.Status:
        return P.parse_status(self.ok(P.req_status()))

    def wait_idle(self, timeout: float = 10.0) -> P.Status:
        end = self.deadline(timeout)
        while not end.expired():
            st = self.status()
            if not st.has(P.FLAG_MOVING) and not st.has(P.FLAG_HOMING):
                return st
            time.sleep(0.02)
        raise AssertionError("still moving")


def wait_cycles(sim: StepperSim, cycle: int, timeout: float = 60.0) -> dict:
    """Wait until the simulated AVR has run to ``cycle``, asking the harness on its control
    channel (stdin/stdout), so the firmware sees no UART traffic meanwhile. Returns the stats."""
    end = time.monotonic() + timeout
    while True:
        s = sim.stats()
        if s["cycle"] >= cycle:
            return s
        if time.monotonic() > end:
            raise AssertionError(f"simulation stuck at cycle {s['cycle']} < {cycle}")
        time.sleep(0.005)


@pytest.fixture
def sim():
    require_toolchain()
    s = StepperSim().start()
    yield s
    s.stop()


@pytest.fixture
def raw(sim):
    c = RawClient(sim.port, sim=sim)
    c.ok(P.req_connect(0x42))
    # host silence trips the firmware watchdog; on a loaded machine the gaps between a test's
    # requests grow, so the watchdog does too (the watchdog test sets its own)
    c.ok(P.req_set_watchdog(min(P.WATCHDOG_MAX_MS, int(P.WATCHDOG_DEFAULT_MS * load_factor()))))
    yield c
    c.close()


class FakeTime:
    """An injected host clock for the stepper driver and link modules (``monotonic``,
    ``sleep``): time moves only when ``sleep`` or ``advance`` moves it."""

    def __init__(self, t0: float = 1000.0):
        self.now = float(t0)

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.advance(max(0.0, seconds))

    def advance(self, seconds: float) -> None:
        self.now += seconds


class FakeController:
    """A pyserial-like port that answers the frame protocol as the firmware would, on an
    injected host clock, with a scripted MCU clock: ``mcu = clock0 + TICK * (host - lag_s)``
    (32 bits) after ``restart()`` counted again from 0. Each exchange takes ``rtt_s`` of host
    time. Queued segments play from the SET_CLOCK base (or from the request when none is set)
    and the reported position counts the steps whose tick has passed."""

    def __init__(self, clock: FakeTime, clock0: int = 0x10000000, rtt_s: float = 0.002):
        self.clock = clock
        self.clock0 = clock0
        self.rtt_s = rtt_s
        self.lag_s = 0.0
        self._t_ref = clock.now
        self._dec = P.FrameDecoder()
        self._out = bytearray()
        self.session = 0
        self.enabled = False
        self.timeout = 0.002
        self._base: int | None = None  # unwrapped tick of the next chain start
        self._steps: list[tuple[int, int]] = []  # (unwrapped tick, +1/-1)
        self._chain_end: int | None = None
        self.position = 0

    # ----- the scripted clock -----------------------------------------------------------------
    def mcu(self) -> int:
        """Unwrapped MCU ticks now."""
        return int(self.clock0 + round(TICK * (self.clock.now - self._t_ref - self.lag_s)))

    def restart(self) -> None:
        """The clock starts again from 0 (a reboot that kept the session: another device)."""
        self.clock0, self._t_ref, self.lag_s = 0, self.clock.now, 0.0

    # ----- pyserial surface ---------------------------------------------------------------------
    @property
    def in_waiting(self) -> int:
        return len(self._out)

    def read(self, n: int = 1) -> bytes:
        out = bytes(self._out[:n])
        del self._out[:n]
        return out

    def reset_input_buffer(self) -> None:
        self._out.clear()

    def close(self) -> None:
        pass

    def write(self, data: bytes) -> int:
        self.clock.advance(self.rtt_s / 2)
        for seq, pl in self._dec.feed(bytes(data)):
            self._out += P.encode_frame(seq, self._answer(pl))
        self.clock.advance(self.rtt_s / 2)
        return len(data)

    # ----- the firmware ---------------------------------------------------------------------------
    def _played(self, now: int) -> tuple[int, bool]:
        done = sum(d for t, d in self._steps if t <= now)
        moving = any(t > now for t, _ in self._steps)
        return done, moving

    def _answer(self, pl: bytes) -> bytes:
        import struct

        cmd, args = pl[0], pl[1:]
        now = self.mcu()
        ok = bytes((P.RSP_OK, self.session))
        if cmd == P.CMD_IDENTIFY:
            return ok + struct.pack("<BBBIBIBIH", P.VERSION, P.FW_MAJOR, P.FW_MINOR, P.TICK_HZ, P.QUEUE_SIZE,
                                    P.BAUD, 1, now & 0xFFFFFFFF, 1)
        if cmd == P.CMD_CONNECT:
            self.session = args[0]
            return bytes((P.RSP_OK, self.session))
        if cmd == P.CMD_ENABLE:
            self.enabled = bool(args[0])
            return ok
        if cmd == P.CMD_SET_CLOCK:
            (raw,) = struct.unpack("<I", args)
            delta = (raw - now) & 0xFFFFFFFF  # the 32-bit tick, nearest to now
            self._base = now + (delta - (1 << 32) if delta >= 1 << 31 else delta)
            return ok + bytes((P.QUEUE_SIZE - 1,))
        if cmd == P.CMD_QUEUE_STEP:
            t = self._base if self._base is not None else (self._chain_end or now)
            self._base = None
            for k in range(len(args) // 9):
                d, iv, n, add = struct.unpack("<BIHh", args[9 * k:9 * k + 9])
                for _ in range(n):
                    t += iv
                    self._steps.append((t, 1 if d == P.DIR_POSITIVE else -1))
                    iv += add
            self._chain_end = t
            return ok + bytes((P.QUEUE_SIZE - 1,))
        if cmd == P.CMD_STATUS:
            done, moving = self._played(now)
            flags = (P.FLAG_ENABLED if self.enabled else 0) | (P.FLAG_MOVING if moving else 0)
            return ok + struct.pack("<BBiIHHH", flags, P.QUEUE_SIZE - 1, self.position + done, now & 0xFFFFFFFF,
                                    0, 0, 0)
        if cmd in (P.CMD_SET_WATCHDOG, P.CMD_STOP, P.CMD_ESTOP, P.CMD_SET_POSITION):
            return ok
        return bytes((P.RSP_ERR_UNKNOWN, self.session))
