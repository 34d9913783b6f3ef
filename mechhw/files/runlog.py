"""The run log of ``CrankDriver.run_schedule``: a CSV flushed row by row.

Columns ``time_s,phase_cmd,phase_meas,velocity_rps,torque_Nm`` (s, crank revolutions,
revolutions per second, N m), then the device's extra columns. Flushed after every row so
that a fault leaves everything measured up to it on disk.
"""

from __future__ import annotations

import csv
from typing import TYPE_CHECKING, Any, Iterable

if TYPE_CHECKING:
    from mechhw.drivers.base import Telemetry

LOG_COLUMNS = ("time_s", "phase_cmd", "phase_meas", "velocity_rps", "torque_Nm")


class RunLog:
    """CSV run log, flushed row by row so a fault leaves everything up to it on disk.

    Columns: ``time_s,phase_cmd,phase_meas,velocity_rps,torque_Nm`` then the
    device-specific ``extra`` names given at construction.
    """

    def __init__(self, path, extra: Iterable[str] = ()):
        self.path = path
        self.extra = tuple(extra)
        self._f = open(path, "w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(LOG_COLUMNS + self.extra)
        self._f.flush()

    def write(self, t: float, phase_cmd: float, sample: "Telemetry") -> None:
        tq = "" if sample.torque_Nm is None else f"{sample.torque_Nm:.6g}"
        row = [f"{t:.6f}", f"{phase_cmd:.6f}", f"{sample.phase:.6f}", f"{sample.velocity_rps:.6g}", tq]
        row += [_fmt(sample.extra.get(k)) for k in self.extra]
        self._w.writerow(row)
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)
