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


class RawClient:
    """Speaks the frame protocol directly (no driver logic) to test the firmware itself."""

    def __init__(self, port_path: str, baud: int = P.BAUD):
        import serial

        self.ser = serial.serial_for_url(port_path, baudrate=baud, timeout=0.002)
        self.dec = P.FrameDecoder()
        self.seq = 0

    def close(self):
        self.ser.close()

    def send_frame(self, frame: bytes) -> None:
        self.ser.write(frame)

    def frames(self, timeout: float = 0.2):
        """All (seq, payload) frames arriving within ``timeout`` s."""
        out = []
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            out += self.dec.feed(self.ser.read(max(1, self.ser.in_waiting)))
        return out

    def wait_reply(self, seq: int, timeout: float | None = None):
        end = time.monotonic() + (0.3 * load_factor() if timeout is None else timeout)
        while time.monotonic() < end:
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
        end = time.monotonic() + timeout
        while time.monotonic() < end:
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
    c = RawClient(sim.port)
    c.ok(P.req_connect(0x42))
    # host silence trips the firmware watchdog; on a loaded machine the gaps between a test's
    # requests grow, so the watchdog does too (the watchdog test sets its own)
    c.ok(P.req_set_watchdog(min(P.WATCHDOG_MAX_MS, int(P.WATCHDOG_DEFAULT_MS * load_factor()))))
    yield c
    c.close()
