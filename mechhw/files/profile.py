"""Phase-profile CSV (paper Sec. 4.3): samples of a non-circular pair's output phase against its input.

Columns ``alpha1,alpha2`` (revolutions in [0, 1]; the older names ``input,output`` are read
too). ``(0, 0)`` and ``(1, 1)`` are implied. Errors name the file and the column.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from mechhw.design.gears.noncircular import PhaseProfile
from mechhw.errors import InputError, ProfileError

_COLUMNS = (("alpha1", "alpha2"), ("input", "output"))


def read_profile_samples(path) -> tuple[np.ndarray, np.ndarray]:
    """The samples (alpha1 (n,), alpha2 (n,)) of a phase-profile CSV, revolutions."""
    path = Path(path)
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as e:
        raise InputError(path, "", f"cannot read: {e.strerror}") from None
    except (UnicodeDecodeError, csv.Error) as e:
        raise InputError(path, "", f"not a CSV file: {e}") from None
    header = {k.strip() for k in rows[0] if k} if rows else set()
    cols = next((c for c in _COLUMNS if set(c) <= header), None)
    if cols is None:
        raise InputError(path, "alpha1,alpha2", "a phase profile needs the columns alpha1,alpha2 (revolutions)")
    rows = [{k.strip(): v for k, v in r.items() if k} for r in rows]
    out = []
    for col in cols:
        try:
            out.append(np.array([float(r[col]) for r in rows]))
        except (ValueError, TypeError):
            bad = next(i for i, r in enumerate(rows) if not _is_float(r[col]))
            raise InputError(path, col, f"row {bad + 2}: not a number: {rows[bad][col]!r}") from None
    return out[0], out[1]


def load_profile(path) -> PhaseProfile:
    """A phase profile from its CSV; InputError naming file and column if it is not strictly increasing."""
    a, b = read_profile_samples(path)
    try:
        return PhaseProfile(a, b)
    except ProfileError as e:
        raise InputError(path, e.constraint, e.message) from None


def profile_csv(alpha1, alpha2) -> str:
    """The CSV text of profile samples (rev)."""
    lines = ["alpha1,alpha2"] + [f"{a:.9g},{b:.9g}" for a, b in zip(np.ravel(alpha1), np.ravel(alpha2))]
    return "\n".join(lines) + "\n"


def _is_float(v) -> bool:
    try:
        float(v)
        return True
    except (TypeError, ValueError):
        return False
