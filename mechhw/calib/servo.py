"""Servo calibration from constant-speed runs against the design's known load (numbers only).

Model, at the motor shaft (SI; angles in revolutions unless named ``_deg``):

* crank phase ``c = d m / r - z`` from the encoder's motor turns ``m``: direction ``d``
  (+1/-1), ratio ``r`` (motor revs per crank rev), zero offset ``z`` (crank rev);
* backlash ``b`` (crank rev): the crank lags the encoder by ``b/2`` on the side the motor
  pushes, ``c_true = c - b/2 sign(P)``, with ``P(c, w_c)`` the design's load at the crank
  (N m, positive opposes positive rotation);
* torque: ``Kt I = d P(c_true) / r + coulomb sign(w) + viscous w + J alpha`` with ``I`` the
  motor current (A), ``w`` the motor speed (rad/s), ``alpha`` its acceleration (rad/s^2).

``fit_servo`` finds ``d`` and a first ``z`` by circular cross-correlation of the measured
current with the predicted torque over the cycle, then ``z``, ``b`` and ``r`` by least
squares with the linear terms (1/Kt, friction, inertia) solved exactly at each step.
Samples right after the load changes sign are left out: there the crank is crossing the
backlash gap and follows neither side.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

TWO_PI = 2.0 * math.pi
BINS = 360
SETTLE_REV = 40.0 / 360.0  # crank travel after a sign change of the load left out of the fit
DIRECTION_MARGIN = 0.01  # correlation the other direction must win by

#: load(crank_phase (n,) rev, crank_speed (n,) rev/s) -> (n,) N m at the crank
Load = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclasses.dataclass(frozen=True)
class ServoFit:
    """Calibration figures (units in the names; at the motor shaft) and fit quality."""

    zero_offset_deg: float
    direction: int
    ratio: float
    backlash_deg: float
    torque_constant_Nm_per_A: float
    coulomb_friction_Nm: float
    viscous_friction_Nm_s: float
    inertia_kgm2: float
    correlation: float  # current against the fitted model
    rms_A: float
    samples: int


def _xcorr_shift(meas_bins: np.ndarray, pred_bins: np.ndarray) -> tuple[float, float]:
    """Circular shift (rev) maximizing corr(meas(c), pred(c - shift)) and that correlation."""
    a = meas_bins - meas_bins.mean()
    p = pred_bins - pred_bins.mean()
    cc = np.fft.irfft(np.fft.rfft(a) * np.conj(np.fft.rfft(p)), n=len(a))
    cc /= max(np.linalg.norm(a) * np.linalg.norm(p), 1e-300)
    k = int(np.argmax(cc))
    # parabolic refinement of the peak between bins
    y0, y1, y2 = cc[k - 1], cc[k], cc[(k + 1) % len(cc)]
    den = y0 - 2 * y1 + y2
    frac = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    return ((k + frac) / len(a) + 0.5) % 1.0 - 0.5, float(y1)


def _binned(c: np.ndarray, y: np.ndarray, bins: int = BINS) -> np.ndarray | None:
    """Mean of y (n,) per crank-phase bin of c (n,) rev; None when a bin is empty."""
    k = np.floor((c % 1.0) * bins).astype(int) % bins
    n = np.bincount(k, minlength=bins)
    if (n == 0).mean() > 0.2:
        return None
    s = np.bincount(k, weights=y, minlength=bins)
    out = np.where(n > 0, s / np.maximum(n, 1), np.nan)
    idx = np.arange(bins)
    ok = n > 0
    return np.interp(idx, idx[ok], out[ok], period=bins)


def coarse(m, I, run, load: Load, ratio0: float, speed_rps, direction0: int = 1) -> tuple[int, float, float, float]:
    """Direction, ratio and zero offset (crank rev) by cross-correlation: (d, r, z, corr).

    ``m`` (n,) motor revs, ``I`` (n,) A, ``run`` (n,) run index (each run's mean current is
    removed: friction differs between runs), ``speed_rps`` a typical crank speed for the
    template. Ratios within 10 % of ``ratio0`` are tried. A load that is its own mirror
    image up to a shift (a weighted crank's cosine) cannot tell the direction: then, and
    whenever the other direction is not better by ``DIRECTION_MARGIN`` in correlation,
    ``direction0`` (the device file's) is kept.
    """
    I = np.asarray(I, float).copy()
    for k in np.unique(run):
        I[run == k] -= I[run == k].mean()
    phases = (np.arange(BINS) + 0.5) / BINS
    best = {1: (1, ratio0, 0.0, -np.inf), -1: (-1, ratio0, 0.0, -np.inf)}
    for r in ratio0 * np.linspace(0.9, 1.1, 41):
        for d in (1, -1):
            meas = _binned(d * m / r, I)
            if meas is None:
                continue
            pred = d * load(phases, np.full(BINS, speed_rps)) / r
            z, cc = _xcorr_shift(meas, pred)
            if cc > best[d][3]:
                best[d] = (d, float(r), z, cc)
    keep, other = best[direction0], best[-direction0]
    if not np.isfinite(keep[3]) and not np.isfinite(other[3]):
        raise ValueError("the runs do not cover the crank's cycle: cannot correlate current with the load")
    return other if other[3] > keep[3] + DIRECTION_MARGIN else keep


def _design(m, w, alpha, load: Load, d, r, z, b):
    """Regressors (n, 4): d P(c_true)/r, sign(w), w, alpha; and the load sign (n,)."""
    c = d * m / r - z
    wc = d * w / TWO_PI / r
    s = np.sign(load(c, wc))
    P = load(c - 0.5 * b * s, wc)
    return np.column_stack([d * P / r, np.sign(w), w, alpha]), s


def settled(m, w, load: Load, d, r, z) -> np.ndarray:
    """Mask (n,): the load has kept its sign over the last ``SETTLE_REV`` of crank travel."""
    c = d * m / r - z
    wc = d * w / TWO_PI / r
    s = np.sign(load(c, wc))
    ok = s != 0
    back = np.sign(wc)
    for frac in np.linspace(0.1, 1.0, 10):
        ok &= np.sign(load(c - back * frac * SETTLE_REV, wc)) == s
    return ok


def fit_servo(m, w, alpha, I, run, load: Load, ratio0: float = 1.0, direction0: int = 1) -> ServoFit:
    """Calibrate from cruise samples of constant-speed runs in both directions.

    ``m`` (n,) motor revs from the encoder, ``w`` (n,) motor rad/s, ``alpha`` (n,) motor
    rad/s^2, ``I`` (n,) A, ``run`` (n,) int run index; ``load`` the design's crank load.
    Needs runs at two or more speeds (coulomb against viscous) covering the cycle.
    """
    from scipy.optimize import least_squares

    m, w, alpha, I = (np.asarray(x, float) for x in (m, w, alpha, I))
    run = np.asarray(run)
    if len(np.unique(np.round(np.abs(w[np.abs(w) > 0]), 1))) < 2 and len(np.unique(run)) < 2:
        raise ValueError("calibration needs runs at two or more speeds")
    speed = float(np.median(np.abs(w))) / TWO_PI / ratio0
    d, r0, z0, _ = coarse(m, I, run, load, ratio0, speed, direction0)
    # settled for any zero offset within 2 deg of the first guess (the fit moves it)
    keep = settled(m, w, load, d, r0, z0) & settled(m, w, load, d, r0, z0 + 2.0 / 360)
    keep &= settled(m, w, load, d, r0, z0 - 2.0 / 360)
    if keep.sum() < 50:
        raise ValueError("too few samples away from the load's sign changes")
    mk, wk, ak, Ik = m[keep], w[keep], alpha[keep], I[keep]

    def solve(x):
        z, b, r = x[0], abs(x[1]), x[2]
        A, _ = _design(mk, wk, ak, load, d, r, z, b)
        coef, *_ = np.linalg.lstsq(A, Ik, rcond=None)
        return Ik - A @ coef, coef

    scale = np.array([1 / 360.0, 0.1 / 360.0, 1e-3 * r0])
    best = None
    for b0 in (0.25, 1.0, 3.0):  # deg: a few starts, the backlash term is not convex far out
        sol = least_squares(lambda x: solve(x)[0], x0=np.array([z0, b0 / 360.0, r0]), x_scale=scale,
                            method="lm", xtol=1e-12, ftol=1e-12)
        if best is None or sol.cost < best.cost:
            best = sol
    z, b, r = best.x[0], abs(best.x[1]), best.x[2]
    resid, coef = solve(best.x)
    a, e_c, e_v, e_j = coef
    if not a > 0:
        raise ValueError("the measured current does not follow the design's load (no positive torque constant)")
    kt = 1.0 / a
    model = Ik - resid
    corr = float(np.corrcoef(model, Ik)[0, 1]) if np.std(model) > 0 else 0.0
    return ServoFit(zero_offset_deg=float(((z + 0.5) % 1.0 - 0.5) * 360.0), direction=int(d), ratio=float(r),
                    backlash_deg=float(b * 360.0), torque_constant_Nm_per_A=float(kt),
                    coulomb_friction_Nm=float(e_c * kt), viscous_friction_Nm_s=float(e_v * kt),
                    inertia_kgm2=float(e_j * kt), correlation=corr, rms_A=float(np.sqrt(np.mean(resid**2))),
                    samples=int(keep.sum()))
