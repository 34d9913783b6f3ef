"""`mechhw bench`: a design's crank turned at several constant speeds on one device, measured
against the simulation; writes ``bench.csv``, ``summary.json``, PNGs and ``report.md`` into ``out``.

Per speed (one device session, runs back to back from where the crank is): telemetry at the
device file's ``telemetry_hz``; the torque the design needs at the measured phase and speed
(``Dynamics1D``) plus, with ``--cal``, the calibrated motor friction, so that measured
(``Kt I``) and predicted are both the motor's torque, reflected to the crank; their
correlation, largest deviation and its phase, binding windows (``calib.analysis``) and the
least margin to the motor's torque-speed line. A device fault (stall, overload) or Ctrl-C
stops the motor (the driver's safe stop), the report is written with every speed measured
so far and the error is raised again (exit 4). A stepper measures no torque: its speeds
are reported with the phase error only.
"""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import numpy as np

from mechhw.calib.analysis import agreement, torque_margin
from mechhw.drivers.base import DeviceConfig
from mechhw.errors import DeviceError, InputError
from mechhw.files.atomic import write_all
from mechhw.files.calibration import load_calibration
from mechhw.files.device import load_device_config

__all__ = ["BenchSpeed", "CSV_COLUMNS", "bench", "bench_command", "fastest_reliable", "write_report"]

CRUISE_SKIP_S = 0.25  # s after the start ramp (and before the stop ramp) left out: the speed loop settles
CSV_COLUMNS = ("rpm", "cycle", "phase", "torque_meas_Nm", "torque_pred_Nm", "velocity_rps", "current_A",
               "time_s", "phase_cmd", "cruise")


@dataclasses.dataclass
class BenchSpeed:
    """One speed: samples (n,) (crank rev, rev/s, N m at the crank, A) and its figures."""

    rpm: float
    time_s: np.ndarray
    phase_cmd: np.ndarray
    phase: np.ndarray  # unwrapped crank rev
    velocity_rps: np.ndarray
    torque_meas: np.ndarray  # NaN where not measured
    torque_pred: np.ndarray
    current_A: np.ndarray
    cruise: np.ndarray  # bool
    cycle: np.ndarray  # int, crank turns since the run started
    figures: dict
    error: str | None = None


def _prediction(traj, cfg, cal):
    from mechhw.design.schedule import Dynamics1D
    from mechhw.jobs.calib import motor_friction

    dyn = Dynamics1D(traj)

    def pred(phase, vel, acc):
        return dyn.torque(phase, vel, acc) + motor_friction(cfg, cal, vel)

    return pred


def _run_speed(drv, cfg, rpm, cycles, pred) -> BenchSpeed:
    from mechhw.jobs.calib import constant_from

    if cfg.kind == "stepper":  # from the index, whole turns: the run must end on the index again
        drv.home()
        start, rev = drv.telemetry().phase, float(np.ceil(cycles))
    else:
        start = drv.telemetry().phase
        v = rpm / 60.0
        rev = cycles + 2 * (v * v / (2 * cfg.max_accel) + CRUISE_SKIP_S * v) + 0.02  # ramps left out (_speed)
    sched = constant_from(rpm, rev, start, cfg)
    err = None
    samples: list = []  # kept as they come: a fault or Ctrl-C keeps everything up to it

    def keep(t, tel):
        samples.append((t, float(np.interp(t, sched.time_s, sched.phase)), tel))

    try:
        drv.run_schedule(sched, on_sample=keep)
    except DeviceError as e:
        err = e
    s = _speed(rpm, sched, samples, cfg, pred, err)
    if cfg.kind == "stepper" and err is None:
        from mechhw.calib.stepper import _at_index

        s.figures["index_ok"] = _at_index(drv)  # False: steps were missed on the way
    return s


def _speed(rpm, sched, samples, cfg, pred, err=None) -> BenchSpeed:
    t = np.array([s[0] for s in samples], float)
    cmd = np.array([s[1] for s in samples], float)
    tel = [s[2] for s in samples]
    ph = np.array([x.phase for x in tel], float)
    v = np.array([x.velocity_rps for x in tel], float)
    tq = np.array([np.nan if x.torque_Nm is None else x.torque_Nm for x in tel], float)
    cur = np.array([np.nan if x.current_A is None else x.current_A for x in tel], float)
    acc = np.interp(t, sched.time_s, np.gradient(sched.velocity_rps, sched.time_s)) if len(t) else t
    tp = pred(ph, v, acc) if len(t) else t
    ramp = rpm / 60.0 / cfg.max_accel + CRUISE_SKIP_S
    cruise = (t > ramp) & (t < sched.time_s[-1] - ramp) if len(t) else np.zeros(0, bool)
    first = ph[cruise][0] if cruise.any() else 0.0
    cyc = np.floor(ph - first).astype(int) if len(t) else np.zeros(0, int)  # turns since the cruise began
    return BenchSpeed(rpm, t, cmd, ph, v, tq, tp, cur, cruise, cyc, {}, None if err is None else str(err))


def _figures(s: BenchSpeed, limits, threshold) -> dict:
    m = s.cruise
    f: dict = {"rpm": s.rpm, "samples": int(len(s.time_s)), "cruise_samples": int(m.sum())}
    if len(s.time_s) > 1:
        f["telemetry_hz"] = float((len(s.time_s) - 1) / (s.time_s[-1] - s.time_s[0]))
    if m.any():
        err = (s.phase[m] - s.phase_cmd[m]) * 360.0
        f.update(speed_meas_rps=float(np.mean(s.velocity_rps[m])), phase_rms_deg=float(np.sqrt(np.mean(err**2))),
                 phase_max_deg=float(np.max(np.abs(err))))
        if np.isfinite(s.torque_meas[m]).sum() >= 10:
            a = agreement(s.phase[m], s.torque_meas[m], s.torque_pred[m], threshold, cycle=s.cycle[m])
            flips = _load_reversals(s.phase[m], s.torque_pred[m], float(np.sign(np.mean(s.velocity_rps[m]))))
            f.update(correlation=a.correlation, rms_Nm=a.rms_Nm, offset_Nm=a.offset_Nm, max_dev_Nm=a.max_dev_Nm,
                     max_dev_phase_deg=a.max_dev_phase * 360.0, binding_threshold_Nm=a.threshold_Nm,
                     bindings=[{"phase_deg": b.phase * 360.0, "width_deg": b.width * 360.0,
                                "excess_Nm": b.excess_Nm, "peak_Nm": b.peak_Nm,
                                "after_load_reversal": _after(b, flips)} for b in a.bindings])
            if limits is not None:
                mm, frac = torque_margin(s.torque_meas[m], s.velocity_rps[m], limits.stall_torque_Nm, limits.no_load_rps)
                f.update(margin_Nm=mm, margin_fraction=frac)
    if s.error:
        f["stopped"] = s.error
    return f


REVERSAL_WINDOW = 40.0 / 360.0  # rev of crank travel after the load changes sign


def _load_reversals(phase, pred, direction: float) -> np.ndarray:
    """Crank phases (k,) rev where the predicted torque (n,) changes sign, over one turn."""
    from mechhw.calib.analysis import binned

    c, p = binned(phase, pred)
    ok = np.isfinite(p)
    c, p = c[ok], p[ok]
    flip = np.flatnonzero(np.sign(p) != np.sign(np.roll(p, 1 if direction >= 0 else -1)))
    return c[flip]


def _after(b, flips) -> bool:
    """True when a binding window starts within REVERSAL_WINDOW after a load reversal: the crank
    crossing a backlash gap there shows up the same way (see docs/bench.md)."""
    start = b.phase - b.width / 2
    return bool(any(((start - f) % 1.0) <= REVERSAL_WINDOW or ((f - start) % 1.0) <= 1.0 / 72 for f in flips))


def bench(design, device, rpms=(5.0, 10.0, 20.0, 40.0), cycles: float = 2.0, out=None, cal=None,
          threshold_Nm: float | None = None, progress=None, clock=None) -> list[BenchSpeed]:
    """Runs at each crank rpm on one device session; the report goes to ``out`` (if given).

    ``clock``: the servo driver's clock (default the wall clock); a
    ``drivers.base.VirtualClock`` with ``port = "sim"`` runs the whole bench in simulated
    time (a stepper refuses one: simavr runs in real time).
    """
    from mechhw.design.solver import simulate
    from mechhw.files.assembly import load_assembly
    from mechhw.jobs.calib import apply_calibration
    from mechhw.jobs.drive import motor_limits, open_device

    cfg = device if isinstance(device, DeviceConfig) else load_device_config(device)
    calib = None
    if cal is not None:
        calib = load_calibration(cal)
        cfg = apply_calibration(cfg, calib)
    rpms = [float(r) for r in rpms]
    for r in rpms:
        if not 0 < r <= cfg.max_rpm:
            raise InputError("--rpm", "", f"{r:g} rpm is outside 0 < rpm <= the device's max_rpm {cfg.max_rpm:g}")
    if cycles <= 0:
        raise InputError("--cycles", "", f"must be > 0, got {cycles}")
    traj = simulate(load_assembly(design), steps=360)
    pred = _prediction(traj, cfg, calib)
    try:
        limits = motor_limits(cfg)
    except InputError:
        limits = None
    speeds: list[BenchSpeed] = []
    failure: BaseException | None = None
    with open_device(cfg, design, clock=clock) as drv:
        if calib is not None:
            from mechhw.jobs.calib import check_identity, device_identity

            check_identity(calib, cfg, device_identity(drv)[1])
        drv.enable()
        for k, rpm in enumerate(rpms):
            try:
                s = _run_speed(drv, cfg, rpm, cycles, pred)
            except KeyboardInterrupt as e:  # between runs: nothing moving, keep what we have
                failure = e
                break
            s.figures = {**_figures(s, limits, threshold_Nm), **s.figures}
            speeds.append(s)
            if s.figures.get("index_ok") is False:  # stepper: missed steps, stop ramping up
                break
            if progress:
                progress(k + 1, f"{rpm:g} rpm")
            if s.error:
                failure = DeviceError(cfg.name, f"bench stopped at {rpm:g} rpm: {s.error}")
                break
    if out is not None:
        write_report(Path(out), cfg, design, cal, speeds, limits)
    return speeds if failure is None else _raise(failure)


def fastest_reliable(speeds: list[BenchSpeed]) -> float | None:
    """Stepper: the fastest rpm whose run ended on the index (no missed steps), or None."""
    ok = [s.rpm for s in speeds if s.figures.get("index_ok")]
    return max(ok) if ok else None


def _raise(failure: BaseException):
    raise failure


def _csv(speeds: list[BenchSpeed]) -> bytes:
    buf = io.StringIO()
    buf.write(",".join(CSV_COLUMNS) + "\n")
    for s in speeds:
        cols = [np.full(len(s.time_s), s.rpm), s.cycle, s.phase % 1.0, s.torque_meas, s.torque_pred, s.velocity_rps,
                s.current_A, s.time_s, s.phase_cmd, s.cruise.astype(int)]
        for row in zip(*cols):
            buf.write(",".join("" if isinstance(x, float) and not np.isfinite(x) else f"{x:.6g}" for x in
                               (float(v) for v in row)) + "\n")
    return buf.getvalue().encode()


def write_report(out: Path, cfg: DeviceConfig, design, cal, speeds: list[BenchSpeed], limits) -> list[Path]:
    """``bench.csv``, ``summary.json``, ``torque_<rpm>rpm.png``, ``torque_speed.png``, ``report.md``."""
    from mechhw.render.bench import torque_phase_png, torque_speed_png

    files: dict = {out / "bench.csv": _csv(speeds)}
    summary = {"device": cfg.name, "design": str(design), "calibration": None if cal is None else str(cal),
               "speeds": [s.figures for s in speeds]}
    if cfg.kind == "stepper":
        summary["fastest_reliable_rpm"] = fastest_reliable(speeds)
    files[out / "summary.json"] = json.dumps(summary, indent=2).encode()
    md = [f"# Bench: {Path(str(design)).name} on {cfg.name}", "",
          f"Calibration: {cal if cal is not None else 'none (torques read with the device file constants)'}", "",
          "| rpm | samples | Hz | speed [rpm] | phase RMS [deg] | correlation | RMS [N m] | largest deviation [N m] "
          "at [deg] | binding | margin [N m] |", "|---|---|---|---|---|---|---|---|---|---|"]
    points = []
    for s in speeds:
        f = s.figures

        def g(key, fmt):
            return format(f[key], fmt) if key in f else "-"

        bind = "; ".join(f"{b['phase_deg']:.0f} deg (+{b['excess_Nm']:.3f} N m over {b['width_deg']:.0f} deg"
                         + (", just after a load reversal" if b["after_load_reversal"] else "") + ")"
                         for b in f.get("bindings", [])) or ("none" if "bindings" in f else "-")
        spd = format(f["speed_meas_rps"] * 60.0, ".2f") if "speed_meas_rps" in f else "-"
        dev = f"{g('max_dev_Nm', '.4f')} at {g('max_dev_phase_deg', '.0f')}"
        md.append(f"| {s.rpm:g} | {f['samples']} | {g('telemetry_hz', '.0f')} | {spd} | {g('phase_rms_deg', '.3f')} | "
                  f"{g('correlation', '.3f')} | {g('rms_Nm', '.4f')} | {dev} | {bind} | {g('margin_Nm', '.3f')} |")
        if s.error:
            md.append(f"\nStopped at {s.rpm:g} rpm: {s.error}\n")
        m = s.cruise
        if np.isfinite(s.torque_meas[m]).sum() >= 10:
            name = f"torque_{s.rpm:g}rpm.png"
            from mechhw.calib.analysis import Binding

            bl = [Binding(b["phase_deg"] / 360.0, b["width_deg"] / 360.0, b["excess_Nm"], b["peak_Nm"])
                  for b in f.get("bindings", [])]
            files[out / name] = torque_phase_png(f"{cfg.name}, {s.rpm:g} rpm: crank torque against phase",
                                                 s.phase[m], s.torque_meas[m], s.torque_pred[m], bl)
            points.append((f"{s.rpm:g} rpm", s.velocity_rps[m], s.torque_meas[m]))
    if cfg.kind == "stepper":
        fast = fastest_reliable(speeds)
        md.append("")
        md.append("Stepper (no torque measurement): fastest reliable speed "
                  + (f"{fast:g} rpm" if fast is not None else "none of the speeds")
                  + ("; steps were missed at " + ", ".join(f"{s.rpm:g}" for s in speeds
                                                           if s.figures.get("index_ok") is False) + " rpm"
                     if any(s.figures.get("index_ok") is False for s in speeds) else "")
                  + " (checked at the index after each run).")
    md.append("")
    for s in speeds:
        name = f"torque_{s.rpm:g}rpm.png"
        if out / name in files:
            md.append(f"![{s.rpm:g} rpm]({name})")
    if limits is not None and points:
        files[out / "torque_speed.png"] = torque_speed_png(f"{cfg.name}: operating points", limits.stall_torque_Nm,
                                                           limits.no_load_rps, points)
        md.append("![torque-speed plane](torque_speed.png)")
    files[out / "report.md"] = ("\n".join(md) + "\n").encode()
    out.mkdir(parents=True, exist_ok=True)
    return write_all(files)


def bench_command(design, device, rpms, cycles: float, out, cal=None, threshold_Nm=None, say=print) -> int:
    """`mechhw bench`: inputs checked first (nothing starts on bad input), a progress bar per
    speed on stderr, one line per speed and the report path on stdout."""
    from mechhw.jobs.calib import apply_calibration
    from mechhw.progress import bar

    cfg = device if isinstance(device, DeviceConfig) else load_device_config(device)
    if cal is not None:
        apply_calibration(cfg, load_calibration(cal))
    for r in rpms:
        if not 0 < r <= cfg.max_rpm:
            raise InputError("--rpm", "", f"{r:g} rpm is outside 0 < rpm <= the device's max_rpm {cfg.max_rpm:g}")
    try:
        with bar(len(rpms), "bench") as b:
            speeds = bench(design, cfg, rpms, cycles, out, cal=cal, threshold_Nm=threshold_Nm,
                           progress=lambda k, what: b.update(1, what))
    finally:
        if out is not None and (Path(out) / "report.md").exists():
            say(f"report: {Path(out) / 'report.md'}")
    for s in speeds:
        f = s.figures
        line = f"{s.rpm:g} rpm: {f['samples']} samples"
        if "correlation" in f:
            line += (f", correlation {f['correlation']:.3f}, largest deviation {f['max_dev_Nm']:.4f} N m at "
                     f"{f['max_dev_phase_deg']:.0f} deg")
            for bd in f["bindings"]:
                line += f"; BINDING at {bd['phase_deg']:.0f} deg (+{bd['excess_Nm']:.3f} N m)"
                if bd["after_load_reversal"]:
                    line += " just after a load reversal"
        if "index_ok" in f:
            line += ", index ok" if f["index_ok"] else ", STEPS MISSED (not on the index)"
        say(line)
    if cfg.kind == "stepper":
        say(f"fastest reliable speed: {fastest_reliable(speeds)} rpm")
    return 0
