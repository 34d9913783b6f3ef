"""Step planning: a schedule (time, crank phase) -> microstep times -> firmware segments.

``step_times`` finds where a piecewise-linear position crosses half-integers;
``compress`` fits those times with ``(dir, interval, count, add)`` QUEUE_STEP segments
within a time tolerance. Pure numpy, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mechhw.firmware import protocol as P


def step_times(t: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times and directions of the microsteps that follow a piecewise-linear position.

    t : (n,) s, increasing; u : (n,) target position in microsteps (float).
    The position held is ``floor(u + 0.5)``; a step happens where ``u`` crosses a
    half-integer. Returns ``times (m,) s`` and ``dirs (m,) int8`` (+1 / -1).
    """
    t = np.asarray(t, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    s = np.floor(u + 0.5).astype(np.int64)
    ds = np.diff(s)
    n = np.abs(ds)
    total = int(n.sum())
    if total == 0:
        return np.zeros(0), np.zeros(0, dtype=np.int8)
    seg = np.repeat(np.arange(len(ds)), n)
    first = np.cumsum(n) - n
    k = np.arange(total) - np.repeat(first, n)  # 0.. n_i-1 inside each schedule interval
    sign = np.sign(ds)[seg]
    h = s[seg] + sign * (k + 0.5)  # the half-integer crossed
    ua, ub = u[seg], u[seg + 1]
    frac = (h - ua) / (ub - ua)
    times = t[seg] + np.clip(frac, 0.0, 1.0) * (t[seg + 1] - t[seg])
    return times, sign.astype(np.int8)


@dataclass(frozen=True)
class Segment:
    """One QUEUE_STEP: ``count`` steps, step i ``interval + i*add`` ticks after the previous."""

    direction: int  # +1 / -1
    interval: int  # ticks
    count: int
    add: int  # ticks per step
    end: int  # ticks (relative to the run's clock base) of the last step, exact

    def times(self, start: int) -> np.ndarray:
        k = np.arange(self.count, dtype=np.int64)
        return start + (k + 1) * self.interval + self.add * k * (k + 1) // 2


def _seg_times(prev: int, interval: int, add: int, c: int) -> np.ndarray:
    k = np.arange(c, dtype=np.int64)
    return prev + (k + 1) * interval + add * k * (k + 1) // 2


def compress(ticks: np.ndarray, dirs: np.ndarray, prev: int = 0, tol: int = 400,
             min_interval: int = P.MIN_INTERVAL) -> list[Segment]:
    """Greedy fit of step times (ticks, int64, non-decreasing) into segments.

    Each step lands within ``tol`` ticks of its target (25 us at 16 MHz by default),
    except where targets closer than ``min_interval`` are pushed apart. ``prev`` is
    the tick the first interval counts from (the SET_CLOCK base).
    """
    ticks = np.asarray(ticks, dtype=np.int64)
    dirs = np.asarray(dirs)
    n = len(ticks)
    if n == 0:
        return []
    # enforce the firmware's minimum interval (a no-op for feasible schedules)
    idx = np.arange(n, dtype=np.int64) * min_interval
    ticks = np.maximum.accumulate(np.maximum(ticks, prev + min_interval) - idx) + idx
    # runs of equal direction
    brk = np.flatnonzero(np.diff(dirs) != 0) + 1
    starts = np.concatenate(([0], brk))
    ends = np.concatenate((brk, [n]))
    segs: list[Segment] = []
    for a, b in zip(starts, ends):
        d = int(dirs[a])
        i = int(a)
        while i < b:
            def fit(c: int):
                """Least-squares (interval, add) for the next c steps, rounded; None if off."""
                y = (ticks[i:i + c] - prev).astype(np.float64)
                if c == 1:
                    interval, add = int(y[0]), 0
                else:
                    k = np.arange(c, dtype=np.float64)
                    x1, x2 = k + 1, k * (k + 1) / 2
                    a11, a12, a22 = x1 @ x1, x1 @ x2, x2 @ x2
                    b1, b2 = x1 @ y, x2 @ y
                    det = a11 * a22 - a12 * a12
                    add = int(round((a11 * b2 - a12 * b1) / det))
                    interval = int(round((b1 - a12 * add) / a11))
                if not -32768 <= add <= 32767 or interval < min_interval or interval > 0x7FFFFFFF:
                    return None
                last = interval + add * (c - 1)
                if last < min_interval or last > 0x7FFFFFFF:
                    return None
                g = _seg_times(prev, interval, add, c)
                if np.max(np.abs(g - ticks[i:i + c])) > tol:
                    return None
                return interval, add, g

            limit = min(int(b) - i, 65535)
            good_c, good = 1, fit(1)
            c = 2
            bad_c = None
            while c <= limit:
                r = fit(c)
                if r is None:
                    bad_c = c
                    break
                good_c, good = c, r
                c *= 2
            if bad_c is None and good_c < limit:
                r = fit(limit)
                if r is not None:
                    good_c, good = limit, r
                else:
                    bad_c = limit
            if bad_c is not None:
                lo, hi = good_c, bad_c
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    r = fit(mid)
                    if r is None:
                        hi = mid
                    else:
                        lo, good_c, good = mid, mid, r
            if good is None:  # a single step always fits unless it is closer than min_interval
                good = (max(int(ticks[i] - prev), min_interval), 0, _seg_times(prev, max(int(ticks[i] - prev), min_interval), 0, 1))
            interval, add, g = good
            end = int(g[-1])
            segs.append(Segment(d, interval, good_c, add, end))
            prev = end
            i += good_c
    return segs
