"""`mechhw drive`: turn a design's crank with a motor at phases derived from its simulation.

The design is simulated once (states, torque model M, M', G); a schedule is planned from
it (constant rpm, a timing profile, or torque-limited); the device streams it and the
log records what the motor did. The result compares the measurement with the
prediction: phase tracking error, and the torque the simulation predicts at the measured
motion against the torque the device measured.

This module is where the design meets the drivers: ``open_device`` hands a simulated
servo the design's MuJoCo world (``export.world_for_design``), never the design's own
prediction, and the stepper its rest-to-rest move (the design's trapezoid,
``move_profile``) and, simulated, the design's MuJoCo model (``sim.stepper_crank``), so the
drivers never import the design.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np

from mechhw.design import schedule as sc
from mechhw.design.solver import Trajectory, simulate
from mechhw.drivers import open_driver, transport
from mechhw.drivers.base import CrankDriver, DeviceConfig
from mechhw.drivers.sim.plant import LoadTorque
from mechhw.errors import InputError
from mechhw.files.assembly import load_assembly
from mechhw.files.device import load_device_config, options_for

from mechhw.design.gears.noncircular import PhaseProfile
from mechhw.files.profile import load_profile  # the phase-profile CSV reader (alpha1,alpha2 or input,output)

__all__ = ["DriveResult", "drive", "load_profile", "motor_limits", "move_profile", "open_device",
           "plan", "sim_load", "write_plot"]


@dataclasses.dataclass
class DriveResult:
    """One run: per sample (n,) time s, phases crank rev, speed rev/s, torques N m at the crank."""

    device: str
    schedule: sc.Schedule
    time_s: np.ndarray  # (n,) samples of the run
    phase_cmd: np.ndarray
    phase_meas: np.ndarray
    velocity_rps: np.ndarray
    torque_meas: np.ndarray  # NaN where the device does not measure torque
    torque_pred: np.ndarray  # the simulation's torque at the measured phase and speed
    log: Path | None

    @property
    def phase_error_deg(self) -> np.ndarray:
        return (self.phase_meas - self.phase_cmd) * 360.0

    def phase_averaged_residual(self, bins: int = 36) -> float:
        """RMS (N m) of measured minus predicted torque, each averaged over the cycles in
        ``bins`` crank-phase bins: the velocity loop's zero-mean ripple averages out, a
        modelling error that repeats every cycle does not. NaN without torque samples."""
        ok = np.isfinite(self.torque_meas)
        if not ok.any():
            return float("nan")
        b = np.floor((self.phase_meas[ok] % 1.0) * bins).astype(int) % bins
        n = np.bincount(b, None, bins)
        d = np.bincount(b, self.torque_meas[ok] - self.torque_pred[ok], bins)
        seen = n > 0
        return float(np.sqrt(np.mean((d[seen] / n[seen]) ** 2)))

    def summary(self) -> str:
        err = self.phase_error_deg
        tq = np.isfinite(self.torque_meas)
        parts = [f"{self.device}: {self.schedule.kind} schedule, {self.schedule.phase[-1]:.2f} rev in "
                 f"{self.time_s[-1] if len(self.time_s) else 0:.2f} s, {len(self.time_s)} samples",
                 f"phase error RMS {np.sqrt(np.mean(err**2)):.3f} deg, max {np.abs(err).max():.3f} deg"]
        if tq.any():
            d = self.torque_meas[tq] - self.torque_pred[tq]
            parts.append(f"torque measured - predicted RMS {np.sqrt(np.mean(d**2)):.4f} N m, "
                         f"{self.phase_averaged_residual():.4f} N m averaged over cycles by phase "
                         f"(predicted peak {np.abs(self.torque_pred).max():.4f} N m)")
        if self.log:
            parts.append(f"log {self.log}")
        return "; ".join(parts)


def motor_limits(cfg: DeviceConfig) -> sc.MotorLimits:
    """The motor's torque-speed line at the crank, from the device file.

    ``options.stall_torque_Nm`` / ``options.no_load_rpm`` (at the motor shaft) override the
    model's datasheet values (Dynamixel) or are required (stepper: its pull-out torque and
    top speed).
    """
    o = options_for(cfg)
    stall, nl, inertia = o.stall_torque_Nm, o.no_load_rpm, o.inertia_kgm2
    if cfg.kind == "dynamixel":
        from mechhw.drivers.dynamixel.table import model_by_name

        spec = model_by_name(o.model).spec
        stall = spec.stall_torque_Nm if stall is None else stall
        nl = spec.no_load_rpm if nl is None else nl
        inertia = spec.rotor_inertia * spec.gear_ratio**2 if inertia is None else inertia
    if stall is None or nl is None:
        raise InputError(cfg.source, "options.stall_torque_Nm",
                         "a torque-limited schedule needs the motor's stall_torque_Nm and no_load_rpm")
    r = cfg.ratio  # motor revolutions per crank revolution
    return sc.MotorLimits(stall_torque_Nm=float(stall) * r, no_load_rps=float(nl) / 60.0 / r,
                          max_rps=cfg.max_rpm / 60.0, inertia_kgm2=float(inertia or 0.0) * r * r,
                          friction_Nm=float(o.friction_Nm or 0.0) * r, max_accel_rps2=cfg.max_accel)


def plan(traj: Trajectory, cfg: DeviceConfig, kind: str, rpm: float | None, cycles: float,
         profile: PhaseProfile | None = None) -> sc.Schedule:
    """The schedule of a run: ``kind`` constant, timing or torque-limited; ``rpm`` crank."""
    dt = 1.0 / cfg.telemetry_hz / 2
    rpm = rpm if rpm is not None else min(30.0, cfg.max_rpm)
    if rpm > cfg.max_rpm:
        raise InputError(cfg.source, "max_rpm", f"--rpm {rpm:g} is above the device's max_rpm {cfg.max_rpm:g}")
    if kind == "constant":
        return sc.constant(rpm, cycles, cfg.max_accel, dt, traj)
    if kind == "timing":
        if profile is None:
            raise InputError("--profile", "", "the timing schedule needs --profile FILE (columns input,output)")
        return sc.timing(profile, rpm, cycles, cfg.max_accel, dt, traj)
    if kind == "torque-limited":
        return sc.torque_limited(traj, motor_limits(cfg), cycles, dt=dt)
    raise InputError("--schedule", "", f"unknown schedule '{kind}' (constant, timing, torque-limited)")


def read_torque_csv(path) -> LoadTorque:
    """A speed-independent load from a ``phase,torque_Nm`` CSV (``mechhw simulate``'s torque.csv)."""
    from mechhw.drivers.sim.motor import load_from_table

    phase, torque = [], []
    try:
        with open(path, newline="") as f:
            rows = csv.DictReader(f)
            if not rows.fieldnames or "phase" not in rows.fieldnames or "torque_Nm" not in rows.fieldnames:
                raise InputError(path, "torque_Nm", f"needs columns 'phase' and 'torque_Nm', has {rows.fieldnames}")
            for k, r in enumerate(rows, start=2):
                try:
                    phase.append(float(r["phase"]))
                    torque.append(float(r["torque_Nm"]))
                except (TypeError, ValueError):
                    raise InputError(path, "torque_Nm", f"line {k}: not a number") from None
        return load_from_table(phase, torque)
    except OSError as e:
        raise InputError(path, "", f"cannot read: {e.strerror}") from None
    except ValueError as e:
        raise InputError(path, "torque_Nm", str(e)) from None


def sim_load(path, source: str = "--load"):
    """A simulated crank from a file: a torque CSV (``LoadTorque``), or a design TOML (its
    MuJoCo world, ``export.world_for_design``)."""
    p = Path(path)
    if source not in ("--load", "<load>", "<config>") and not p.is_absolute():
        cand = Path(source).resolve().parent / p
        if cand.exists():
            p = cand
    if not p.exists():
        raise InputError(source, "load", f"file not found: {path}")
    if p.suffix.lower() == ".csv":
        return read_torque_csv(p)
    if p.suffix.lower() == ".toml":
        from mechhw.jobs.export import world_for_design

        return world_for_design(p)  # the design as its MuJoCo model, not its own prediction
    raise InputError(source, "load", f"{path}: expected a torque .csv (phase,torque_Nm) or a design .toml")


def move_profile(distance_rev: float, v_max_rps: float, accel_rps2: float, dt: float = 0.005):
    """The design's rest-to-rest trapezoid (``schedule.constant``) over a signed distance.

    Returns ``t (n,) s`` and ``x (n,) rev`` from 0 to ``distance_rev``.
    """
    if distance_rev == 0:
        return np.zeros(1), np.zeros(1)
    s = sc.constant(v_max_rps * 60.0, abs(distance_rev), accel_rps2, dt)
    return s.time_s, np.sign(distance_rev) * s.phase


def open_device(cfg: DeviceConfig, design=None, clock=None) -> CrankDriver:
    """Open the driver of ``cfg`` with what the design gives it.

    A simulated Dynamixel turns ``options.load`` if the device file names one (``sim_load``),
    else ``design`` (a design file or an Assembly) exported to MuJoCo
    (``export.world_for_design``: an independent physics world; MissingExtra without
    mujoco), else an unloaded crank; a stepper gets the design's rest-to-rest move and, simulated with ``[sim]
    pull_out_torque_Nm``, turns ``design``'s MuJoCo model (``sim.stepper_crank``).
    ``clock`` (a Dynamixel only; a stepper refuses one, ValueError): the driver's clock, e.g.
    ``drivers.base.VirtualClock`` to run a simulated one in simulated time.
    """
    kw: dict = {} if clock is None else {"clock": clock}
    if cfg.kind == "stepper" and clock is not None:
        raise ValueError(f"{cfg.name}: the stepper's firmware runs under simavr in real time; it takes no clock")
    if cfg.kind == "stepper":
        kw["move_profile"] = move_profile
        if transport.is_sim(cfg.port) and design is not None and cfg.sim.get("pull_out_torque_Nm"):
            from mechhw.jobs.sim import stepper_crank

            # the motor turns the design's MuJoCo model (the harness reads the MJCF as it starts)
            with stepper_crank(design, options_for(cfg).sim_crank_start) as crank:
                return open_driver(cfg, plant=crank, **kw)
    if cfg.kind == "dynamixel" and transport.is_sim(cfg.port):
        o = options_for(cfg)
        if o.load is not None:
            kw["plant"] = sim_load(o.load, cfg.source)
        elif design is not None:
            from mechhw.jobs.export import world_for_design

            # [sim] friction is the motor's (the servo applies it); the world takes the mechanism's
            kw["plant"] = world_for_design(design, {k: v for k, v in cfg.sim.items()
                                                    if k in ("backlash_deg", "binding", "torque_noise_Nm", "seed")})
    return open_driver(cfg, **kw)


def drive(design, device, rpm: float | None = None, kind: str = "constant", cycles: float = 1.0,
          log=None, profile=None, cal=None, clock=None) -> DriveResult:
    """Simulate ``design`` (an assembly TOML), plan a schedule and run it on ``device``.

    A simulated device (``port = "sim"``) without its own load turns the design's MuJoCo
    model (``open_device``), so the whole loop runs without hardware. ``clock``: the servo driver's
    clock (default the wall clock; ``drivers.base.VirtualClock`` runs a simulated one in
    simulated time, see ``open_device``).
    """
    design = Path(design)
    cfg = device if isinstance(device, DeviceConfig) else load_device_config(device)
    if cal is not None:  # CAL.toml (mechhw calib): applied, and its motor friction joins the prediction
        from mechhw.jobs.calib import apply_calibration, load_calibration

        cal = load_calibration(cal)
        cfg = apply_calibration(cfg, cal)
    traj = simulate(load_assembly(design), steps=360)
    prof = load_profile(profile) if isinstance(profile, (str, Path)) else profile
    schedule = plan(traj, cfg, kind, rpm, cycles, prof)
    log = Path(log) if log else None
    if log:
        log.parent.mkdir(parents=True, exist_ok=True)
    with open_device(cfg, design, clock=clock) as drv:
        drv.enable()
        samples = drv.run_schedule(schedule, log)
    t = np.array([s[0] for s in samples])
    cmd = np.array([s[1] for s in samples])
    tel = [s[2] for s in samples]
    meas = np.array([x.phase for x in tel])
    vel = np.array([x.velocity_rps for x in tel])
    tq = np.array([np.nan if x.torque_Nm is None else x.torque_Nm for x in tel])
    # the measured phase and speed; the acceleration the schedule commands at that time
    # (differentiating measured speed twice would mostly amplify its noise)
    acc_cmd = np.gradient(schedule.velocity_rps, schedule.time_s)
    acc = np.interp(t, schedule.time_s, acc_cmd)
    pred = sc.Dynamics1D(traj).torque(meas, vel, acc)
    if cal is not None:
        from mechhw.jobs.calib import motor_friction

        pred = pred + motor_friction(cfg, cal, vel)
    return DriveResult(cfg.name, schedule, t, cmd, meas, vel, tq, pred, log)


def write_plot(res: DriveResult, path) -> None:
    """The run's picture (``render.drive.run_plot``) written atomically to ``path`` (PNG)."""
    from mechhw.files.atomic import write_bytes
    from mechhw.render.drive import run_plot

    write_bytes(path, run_plot(res))
