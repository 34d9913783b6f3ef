"""How loaded this machine is now, to scale real-time timeouts in tests (never assertions).

Tests that run against real time (simavr, ptys, the in-process servo simulator answering
the stock SDK) give their timeouts, retries and leads ``load_factor()`` times the idle
value; what they assert (counts, positions, exact registers) stays exact.
"""

from __future__ import annotations

import os


def load_factor(cap: float = 8.0) -> float:
    """Runnable processes per CPU (the larger of the last minute's average and right now),
    at least 1, at most ``cap``."""
    try:
        load = os.getloadavg()[0]
    except OSError:  # pragma: no cover - not available on this platform
        return 1.0
    try:
        with open("/proc/loadavg") as f:  # "0.50 0.40 0.30 3/250 1234": 3 runnable now (this one included)
            load = max(load, float(f.read().split()[3].split("/")[0]) - 1)
    except (OSError, ValueError, IndexError):
        pass
    return min(cap, max(1.0, load / (os.cpu_count() or 1)))
