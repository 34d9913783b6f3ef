"""Bench tests and calibration against the simulation's prediction (the numbers; the
runs and the report files are ``mechhw.jobs.bench``).

A run (``mechhw.jobs.drive.drive``) gives, per sample, the measured crank phase, speed and torque
and the torque the simulation predicts at that phase and speed. From the cruise part of
runs at several speeds:

* speed: measured mean speed against the commanded one;
* phase: RMS tracking error;
* torque: least squares ``tau_meas = g * tau_pred + b``. ``g`` is the scale error of the
  device's torque constant (1 when calibrated), ``b`` the constant part: the drive's own
  friction plus any offset. ``calibrated_torque_options`` turns the fit into the options
  that make the device report the load itself: A' = A / g, B' = (B - b) / g.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mechhw.drivers.base import DeviceConfig
from mechhw.drivers.dynamixel.options import parse_options


@dataclasses.dataclass
class TorqueFit:
    gain: float  # measured per predicted
    offset_Nm: float  # measured at zero predicted load: friction + offset
    r: float  # correlation of measured and predicted
    rms_Nm: float  # residual after the fit
    samples: int


def cruise(res, skip_s: float = 0.5) -> np.ndarray:
    """Mask (n,) of the samples of a run (``.time_s`` (n,) s) away from the start and stop ramps."""
    t = res.time_s
    return (t > skip_s) & (t < t[-1] - skip_s) if len(t) else np.zeros(0, bool)


def fit_torque(pred, meas) -> TorqueFit:
    """Least squares meas = gain * pred + offset over finite samples (needs a varying load)."""
    pred, meas = np.asarray(pred, float), np.asarray(meas, float)
    ok = np.isfinite(pred) & np.isfinite(meas)
    pred, meas = pred[ok], meas[ok]
    if len(pred) < 10 or np.std(pred) < 1e-9:
        raise ValueError("a torque fit needs at least 10 samples of a varying predicted load")
    A = np.column_stack([pred, np.ones_like(pred)])
    (g, b), *_ = np.linalg.lstsq(A, meas, rcond=None)
    resid = meas - (g * pred + b)
    r = float(np.corrcoef(pred, meas)[0, 1])
    return TorqueFit(float(g), float(b), r, float(np.sqrt(np.mean(resid**2))), int(len(pred)))


def calibrated_torque_options(cfg: DeviceConfig, fit: TorqueFit) -> dict:
    """``torque_constant`` and ``torque_offset`` that make the device read the load itself."""
    if not fit.gain > 0:
        raise ValueError(f"the measured torque does not follow the prediction (gain {fit.gain:.3g})")
    o = parse_options(cfg.options, cfg.source)
    a, b = o.torque_constant, o.torque_offset
    # at the motor: tau_m = A I + B reads g * (load) + b at the crank, with crank = ratio * motor
    return {"torque_constant": a / fit.gain, "torque_offset": (b - fit.offset_Nm / cfg.ratio) / fit.gain}


@dataclasses.dataclass
class BenchRow:
    rpm: float
    speed_cmd_rps: float
    speed_meas_rps: float
    phase_rms_deg: float
    phase_max_deg: float
    torque: TorqueFit | None


def bench_row(res, rpm: float) -> BenchRow | None:
    """Speed, phase and torque figures of one constant-speed run's cruise; None without one."""
    m = cruise(res)
    if not m.any():
        return None
    err = res.phase_error_deg[m]
    try:
        tf = fit_torque(res.torque_pred[m], res.torque_meas[m])
    except ValueError:
        tf = None
    return BenchRow(rpm, rpm / 60.0, float(np.mean(res.velocity_rps[m])), float(np.sqrt(np.mean(err**2))),
                    float(np.abs(err).max()), tf)


def format_rows(rows: list[BenchRow]) -> str:
    lines = ["rpm  speed cmd/meas [rev/s]  phase RMS/max [deg]  torque gain  offset [N m]  r"]
    for r in rows:
        t = r.torque
        tq = "   (no torque reading)" if t is None else f"  {t.gain:10.3f}  {t.offset_Nm:12.4f}  {t.r:.3f}"
        lines.append(f"{r.rpm:4g}  {r.speed_cmd_rps:.4f} / {r.speed_meas_rps:.4f}      "
                     f"{r.phase_rms_deg:7.3f} / {r.phase_max_deg:7.3f}{tq}")
    return "\n".join(lines)
