"""Bench report pictures: torque against crank phase per speed, and the torque-speed plane."""

from __future__ import annotations

import numpy as np

from mechhw.render.figure import figure, png

__all__ = ["torque_phase_png", "torque_speed_png"]


def torque_phase_png(title: str, phase, meas, pred, bindings=(), bins: int = 72) -> bytes:
    """PNG: predicted torque as a line, measured as a band (min-max per 5 deg bin, and mean).

    ``phase`` (n,) crank rev, ``meas``/``pred`` (n,) N m at the crank; ``bindings``:
    objects with ``.phase`` and ``.width`` (rev), shaded.
    """
    ph = np.asarray(phase, float) % 1.0
    meas, pred = np.asarray(meas, float), np.asarray(pred, float)
    fig = figure(figsize=(7, 4), dpi=100)
    ax = fig.subplots()
    k = np.floor(ph * bins).astype(int) % bins
    c = (np.arange(bins) + 0.5) / bins * 360.0
    lo = np.full(bins, np.nan)
    hi = np.full(bins, np.nan)
    mean = np.full(bins, np.nan)
    ok = np.isfinite(meas)
    for j in np.unique(k[ok]):
        v = meas[ok & (k == j)]
        lo[j], hi[j], mean[j] = v.min(), v.max(), v.mean()
    ax.fill_between(c, lo, hi, color="tab:orange", alpha=0.35, lw=0, label="measured (min-max per 5 deg)")
    ax.plot(c, mean, color="tab:orange", lw=1.0, label="measured mean")
    order = np.argsort(ph)
    ax.plot(ph[order] * 360.0, pred[order], color="k", lw=1.2, label="predicted")
    for b in bindings:
        a = (b.phase - b.width / 2) * 360.0
        ax.axvspan(a, a + b.width * 360.0, color="tab:red", alpha=0.15, label="binding")
    ax.set_xlim(0, 360)
    ax.set_xlabel("crank phase [deg]")
    ax.set_ylabel("crank torque [N m]")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return png(fig)


def torque_speed_png(title: str, stall_Nm: float, no_load_rps: float, points) -> bytes:
    """PNG: the motor's line ``stall (1 - v / no_load)`` and the operating points.

    ``points``: (label, speed (n,) rev/s, torque (n,) N m) per speed, plotted as |v|, |tau|.
    """
    fig = figure(figsize=(6, 4), dpi=100)
    ax = fig.subplots()
    v = np.linspace(0.0, no_load_rps, 50)
    ax.plot(v * 60.0, stall_Nm * (1 - v / no_load_rps), "k-", lw=1.2, label="motor torque-speed line")
    for label, sp, tq in points:
        ax.plot(np.abs(sp) * 60.0, np.abs(tq), ".", ms=2, label=label)
    ax.set_xlabel("crank speed [rpm]")
    ax.set_ylabel("|crank torque| [N m]")
    ax.set_xlim(0, None)
    ax.set_ylim(0, None)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return png(fig)
