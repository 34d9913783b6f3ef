"""Measured against predicted crank torque over the cycle: agreement, deviation, binding,
and the margin to the motor's torque-speed line (numbers only; the runs are mechhw.jobs.bench).

Inputs are the cruise samples of one constant-speed run: crank phase (n,) rev (unwrapped or
not), measured and predicted torque (n,) N m at the crank, crank speed (n,) rev/s.
"""

from __future__ import annotations

import dataclasses

import numpy as np

BINS = 72  # 5 deg phase bins


@dataclasses.dataclass(frozen=True)
class Binding:
    """A phase window (rev) where measured exceeds predicted torque by ``excess_Nm`` (mean)."""

    phase: float  # centre, rev in [0, 1)
    width: float  # rev
    excess_Nm: float
    peak_Nm: float


@dataclasses.dataclass(frozen=True)
class Agreement:
    """One speed's comparison (torques N m at the crank, phases rev)."""

    correlation: float
    rms_Nm: float  # of measured - predicted
    offset_Nm: float  # median of measured - predicted
    max_dev_Nm: float  # largest |binned residual - offset|
    max_dev_phase: float
    bindings: tuple[Binding, ...]
    threshold_Nm: float


def binned(phase, y, bins: int = BINS) -> tuple[np.ndarray, np.ndarray]:
    """Bin centres (bins,) rev and the mean of y (n,) per crank-phase bin (NaN if empty)."""
    k = np.floor((np.asarray(phase) % 1.0) * bins).astype(int) % bins
    n = np.bincount(k, minlength=bins)
    s = np.bincount(k, weights=np.asarray(y, float), minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, s / n, np.nan)
    return (np.arange(bins) + 0.5) / bins, mean


def find_bindings(centres, excess, threshold: float) -> tuple[Binding, ...]:
    """Runs of consecutive bins (wrapping) whose excess (bins,) N m is above ``threshold``."""
    hot = np.isfinite(excess) & (excess > threshold)
    if not hot.any():
        return ()
    n = len(hot)
    if hot.all():
        return (Binding(0.5, 1.0, float(np.nanmean(excess)), float(np.nanmax(excess))),)
    start = int(np.flatnonzero(~hot)[0])  # walk from a cold bin so windows do not split at 0
    out, run = [], []
    for j in range(1, n + 1):
        i = (start + j) % n
        if hot[i]:
            run.append(i)
        elif run:
            out.append(run)
            run = []
    if run:
        out.append(run)
    res = []
    w = 1.0 / n
    for r in out:
        e = excess[r]
        # centre: excess-weighted mean phase, unwrapped along the run
        ph = centres[r[0]] + w * np.arange(len(r))
        c = float(np.sum(ph * e) / np.sum(e)) % 1.0
        res.append(Binding(c, len(r) * w, float(np.mean(e)), float(np.max(e))))
    return tuple(res)


def repeatable(phase, res, cycle, bins: int = BINS) -> tuple[np.ndarray, np.ndarray]:
    """Bin centres (bins,) rev and, per bin, the least over cycles of the cycle's mean
    residual: what every turn shows (a binding), not what one turn did once (a transient).
    ``cycle`` (n,) int: the turn of each sample."""
    cyc = np.asarray(cycle)
    per = []
    for c in np.unique(cyc):
        per.append(binned(phase[cyc == c], res[cyc == c], bins)[1])
    per = np.array(per)
    with np.errstate(all="ignore"):
        return (np.arange(bins) + 0.5) / bins, np.where(np.isfinite(per).any(0), np.nanmin(
            np.where(np.isfinite(per), per, np.inf), axis=0), np.nan)


def agreement(phase, meas, pred, threshold_Nm: float | None = None, bins: int = BINS, cycle=None) -> Agreement:
    """Correlation, deviation and binding windows of measured against predicted torque.

    The residual ``meas - pred`` is binned over the cycle; its median is the constant part
    (an uncalibrated offset). Binding is flagged where the binned residual, in every turn
    (``cycle`` (n,) int, see ``repeatable``), exceeds the median by more than
    ``threshold_Nm`` (default: 5 times the residual's robust spread within bins, and at
    least 2 % of the predicted range).
    """
    phase, meas, pred = (np.asarray(x, float) for x in (phase, meas, pred))
    ok = np.isfinite(meas) & np.isfinite(pred)
    phase, meas, pred = phase[ok], meas[ok], pred[ok]
    cycle = np.zeros(len(phase), int) if cycle is None else np.asarray(cycle)[ok]
    if len(meas) < 10:
        raise ValueError("fewer than 10 torque samples")
    res = meas - pred
    offset = float(np.median(res))
    corr = float(np.corrcoef(meas, pred)[0, 1]) if np.std(meas) > 0 and np.std(pred) > 0 else 0.0
    c, rb = binned(phase, res, bins)
    dev = rb - offset
    j = int(np.nanargmax(np.abs(dev)))
    if threshold_Nm is None:
        k = np.floor((phase % 1.0) * bins).astype(int) % bins
        spread = np.median(np.abs(res - rb[k])) * 1.4826
        threshold_Nm = max(5.0 * spread, 0.02 * float(np.ptp(pred)), 1e-4)
    _, rep = repeatable(phase, res, cycle, bins)
    return Agreement(corr, float(np.sqrt(np.mean(res**2))), offset, float(abs(dev[j])), float(c[j]),
                     find_bindings(c, rep - offset, threshold_Nm), float(threshold_Nm))


def torque_margin(torque_Nm, velocity_rps, stall_Nm: float, no_load_rps: float) -> tuple[float, float]:
    """Least margin (N m) of |torque| (n,) below the line stall * (1 - |v| / no_load) at speeds
    (n,) rev/s, and that margin as a fraction of stall: (margin_Nm, fraction)."""
    t, v = np.abs(np.asarray(torque_Nm, float)), np.abs(np.asarray(velocity_rps, float))
    ok = np.isfinite(t) & np.isfinite(v)
    line = stall_Nm * np.clip(1.0 - v[ok] / no_load_rps, 0.0, None)
    m = float(np.min(line - t[ok])) if ok.any() else float("nan")
    return m, m / stall_Nm
