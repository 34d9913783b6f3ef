"""Clock sync of the stepper controller: the MCU clock against host time (Klipper style).

Used to place queued steps at host times and to tell a controller whose clock went back (a
reset one, or another device) from one whose clock only fell behind the prediction while
running on (a starved simulator, a stalled host): the first is a fault, the second re-anchors
the fit (``check``, ``reanchor``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mechhw.firmware import protocol as P


@dataclasses.dataclass(frozen=True)
class ClockCheck:
    """How a new clock sample sits against the prediction.

    ``kind``: ``"ok"`` (within ``max_jump_s`` plus the sample's own uncertainty),
    ``"behind"`` (later than that, but the clock ran on from the last sample: a starved
    simulator, a stalled host), ``"ahead"`` (the clock ran faster than time, or restarted
    near 0 from above 2^31 ticks, which reads as a wrap) or ``"backwards"`` (below the last
    sample: restarted). ``miss_s``: sample minus prediction, s; ``since_last_s``: MCU seconds
    from the last sample (negative when backwards).
    """

    kind: str
    miss_s: float
    since_last_s: float

    @property
    def fault(self) -> bool:
        return self.kind in ("ahead", "backwards")


class ClockSync:
    """Linear fit ``mcu_ticks = offset + freq * (host_s - t0)`` over recent samples.

    Samples are (host time at the midpoint of the request, 32-bit MCU clock of the
    reply); the MCU clock is unwrapped to 64 bits here (at most one wrap, 268 s at
    16 MHz, between samples). ``max_jump_s`` bounds how far a new sample may sit from
    the prediction before ``check`` calls it more than noise. ``reanchors`` and
    ``reanchored_s`` count the re-anchorings and the lag (s) they absorbed.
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
        self.reanchors = 0
        self.reanchored_s = 0.0

    def unwrap(self, raw: int) -> int:
        if self._last_raw is not None and raw < self._last_raw and self._last_raw - raw > 0x80000000:
            self._wraps += 1
        self._last_raw = raw
        return raw + (self._wraps << 32)

    def _peek(self, raw: int) -> int:
        """``raw`` unwrapped as ``unwrap`` would, without committing it."""
        wraps = self._wraps
        if self._last_raw is not None and raw < self._last_raw and self._last_raw - raw > 0x80000000:
            wraps += 1
        return raw + (wraps << 32)

    def residual_s(self, host_s: float, raw: int) -> float:
        """Seconds by which a new sample misses the current prediction (no update)."""
        if not self.c:
            return 0.0
        return (self._peek(raw) - self.mcu_at(host_s)) / self.freq

    def check(self, host_s: float, raw: int, slack_s: float = 0.0) -> ClockCheck:
        """Classify a new sample (no update). ``slack_s``: the sample's own uncertainty, s
        (the request's round trip: the reply's clock was read somewhere within it)."""
        if len(self.c) < 2:
            return ClockCheck("ok", 0.0, 0.0)
        c = self._peek(raw)
        miss = (c - self.mcu_at(host_s)) / self.freq
        since = (c - self.c[-1]) / self.freq
        tol = self.max_jump_s + slack_s
        if since < 0:
            kind = "backwards"
        elif miss > tol:
            kind = "ahead"
        elif miss < -tol:
            kind = "behind"
        else:
            kind = "ok"
        return ClockCheck(kind, miss, since)

    def reanchor(self, host_s: float, raw: int) -> int:
        """Drop the fit and start it again from this sample (a clock that fell behind while
        running on); the unwrapping carries on. Returns the unwrapped tick."""
        lag = -self.residual_s(host_s, raw)
        self.t.clear()
        self.c.clear()
        self.reanchors += 1
        self.reanchored_s += max(0.0, lag)
        return self.add(host_s, raw)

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
