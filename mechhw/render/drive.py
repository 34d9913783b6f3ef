"""Figures of `mechhw drive` and `mechhw bench` (Agg, no pyplot state), as PNG bytes."""

from __future__ import annotations

import numpy as np

from mechhw.render.figure import figure, png

__all__ = ["bench_plot", "run_plot"]


def run_plot(res) -> bytes:
    """PNG of one run (a ``jobs.drive.DriveResult``): commanded and measured phase (with
    the error), predicted and measured torque, against time."""
    fig = figure(figsize=(7, 6), dpi=100)
    a1, a2 = fig.subplots(2, 1, sharex=True)
    a1.plot(res.schedule.time_s, res.schedule.phase, "-", color="0.6", lw=3, label="schedule")
    a1.plot(res.time_s, res.phase_cmd, "--", label="commanded")
    a1.plot(res.time_s, res.phase_meas, "-", lw=1, label="measured")
    a1.set_ylabel("crank phase [rev]")
    ax = a1.twinx()
    ax.plot(res.time_s, res.phase_error_deg, color="C3", lw=0.8, alpha=0.7)
    ax.set_ylabel("error [deg]", color="C3")
    a1.legend(loc="upper left", fontsize=8)
    a1.set_title(f"{res.device}: {res.schedule.kind} schedule")
    a2.plot(res.time_s, res.torque_pred, label="predicted (simulation at the measured motion)")
    if np.isfinite(res.torque_meas).any():
        a2.plot(res.time_s, res.torque_meas, lw=1, label="measured")
    a2.set_xlabel("time [s]")
    a2.set_ylabel("crank torque [N m]")
    a2.legend(loc="upper left", fontsize=8)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    return png(fig)


def bench_plot(device: str, rpms, preds, meas) -> bytes:
    """PNG: measured against predicted crank torque (N m), one colour per speed.

    ``rpms`` (k,); ``preds``, ``meas``: k arrays of the cruise samples of each run.
    """
    fig = figure(figsize=(7, 4.5), dpi=100)
    ax = fig.subplots()
    for rpm, p, m in zip(rpms, preds, meas):
        ax.plot(p, m, ".", ms=2, label=f"{rpm:g} rpm")
    lo = min(np.nanmin(p) for p in preds)
    hi = max(np.nanmax(p) for p in preds)
    ax.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="measured = predicted")
    ax.set_xlabel("predicted crank torque [N m]")
    ax.set_ylabel("measured crank torque [N m]")
    ax.set_title(f"{device}: bench torque against the simulation")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return png(fig)
