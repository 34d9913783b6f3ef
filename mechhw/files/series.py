"""Series outputs as CSV text: marker paths and driver torque over a cycle."""

from __future__ import annotations

import numpy as np

__all__ = ["csv_text", "markers_csv", "torque_csv"]


def csv_text(cols, data) -> str:
    """A header row and one row per line of ``data`` (R, C), 12 significant digits, |v| < 1e-12 as 0."""
    data = np.asarray(data, float)
    lines = [",".join(cols)]
    lines += [",".join(f"{v:.12g}" if abs(v) >= 1e-12 else "0" for v in row) for row in data]
    return "\n".join(lines) + "\n"


def markers_csv(tr) -> str:
    """markers.csv: phase (rev) then x, y, z (mm) of each marker, one row per phase."""
    cols = ["phase"] + [f"{n}_{a}" for n in tr.model.marker_names for a in "xyz"]
    return csv_text(cols, np.column_stack([tr.phases, tr.markers.reshape(len(tr.phases), -1)]))


def torque_csv(phases, torque) -> str:
    """torque.csv: phase (rev), driver torque (N m), one row per phase; phases (T,), torque (T,)."""
    return csv_text(["phase", "torque_Nm"], np.column_stack([phases, torque]))
