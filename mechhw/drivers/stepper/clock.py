"""Clock sync of the stepper controller: the MCU clock against host time (Klipper style).

Used to place queued steps at host times and to detect clock jumps (a reset controller).
"""

from __future__ import annotations

import numpy as np

from mechhw.firmware import protocol as P


class ClockSync:
    """Linear fit ``mcu_ticks = offset + freq * (host_s - t0)`` over recent samples.

    Samples are (host time at the midpoint of the request, 32-bit MCU clock of the
    reply); the MCU clock is unwrapped to 64 bits here. ``max_jump_s`` bounds how
    far a new sample may sit from the prediction before it is a fault.
    """

    def __init__(self, nominal_hz: float = P.TICK_HZ, window: int = 24, max_jump_s: float = 0.25):
        self.nominal_hz = float(nominal_hz)
        self.window = window
        self.max_jump_s = max_jump_s
        self.t: list[float] = []
        self.c: list[int] = []
        self._last_raw: int | None = None
        self._wraps = 0
        self.t0 = 0.0
        self.offset = 0.0
        self.freq = self.nominal_hz

    def unwrap(self, raw: int) -> int:
        if self._last_raw is not None and raw < self._last_raw and self._last_raw - raw > 0x80000000:
            self._wraps += 1
        self._last_raw = raw
        return raw + (self._wraps << 32)

    def residual_s(self, host_s: float, raw: int) -> float:
        """Seconds by which a new sample misses the current prediction (no update)."""
        if not self.c:
            return 0.0
        wraps = self._wraps
        if self._last_raw is not None and raw < self._last_raw and self._last_raw - raw > 0x80000000:
            wraps += 1
        c = raw + (wraps << 32)
        return (c - self.mcu_at(host_s)) / self.freq

    def add(self, host_s: float, raw: int) -> int:
        c = self.unwrap(raw)
        self.t.append(host_s)
        self.c.append(c)
        if len(self.t) > self.window:
            del self.t[0], self.c[0]
        t = np.asarray(self.t)
        cc = np.asarray(self.c, dtype=np.float64)
        self.t0 = float(t[0])
        if len(t) >= 4 and t[-1] - t[0] > 0.2:
            f, off = np.polyfit(t - self.t0, cc - cc[0], 1)
            # a crystal is within a few hundred ppm of nominal: guard against noise
            self.freq = float(np.clip(f, self.nominal_hz * 0.995, self.nominal_hz * 1.005))
            self.offset = float(cc[0] + np.mean((cc - cc[0]) - self.freq * (t - self.t0)))
        else:
            self.freq = self.nominal_hz
            self.offset = float(np.mean(cc - self.freq * (t - self.t0)))
        return c

    def mcu_at(self, host_s: float) -> float:
        """Unwrapped MCU ticks at host time ``host_s`` (monotonic seconds)."""
        return self.offset + self.freq * (host_s - self.t0)

    def host_at(self, mcu: float) -> float:
        return self.t0 + (mcu - self.offset) / self.freq
