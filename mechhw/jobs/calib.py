"""`mechhw calib`: measure a device's zero offset, direction, ratio, backlash, torque constant
and friction against a design's known load, and write CAL.toml; apply a CAL.toml to a device.

Servo (dynamixel): constant-speed runs forward and backward at three speeds, one crank turn
each (the slowest is the slow turn); the measured current is fitted to the design's
predicted torque (``mechhw.calib.servo``). ``zero_here`` is the jog-and-set alternative:
the user has turned the crank by hand to the design's phase 0 and the encoder reading
there becomes the zero offset (the other figures are kept from the device file).
Stepper: index homing gives the zero (``calib.stepper``).
"""

from __future__ import annotations

import dataclasses
import numpy as np

from mechhw.drivers.base import DeviceConfig
from mechhw.errors import InputError
from mechhw.files.calibration import Calibration, load_calibration, now_utc, write_calibration
from mechhw.files.device import load_device_config, options_for

TWO_PI = 2.0 * np.pi

__all__ = ["apply_calibration", "calib_command", "calibrate", "check_identity", "config_identity", "device_identity", "load_calibration",
           "motor_friction"]


def config_identity(cfg: DeviceConfig) -> tuple[str, str]:
    """(device model, device id) that a device file names, before anything opens."""
    o = options_for(cfg)
    if cfg.kind == "dynamixel":
        return o.model, f"dynamixel:{o.id}"
    return "mechhw-stepper", f"stepper:{cfg.name}"


def device_identity(drv) -> tuple[str, str, str]:
    """(model, firmware version, id) read from the open device."""
    cfg = drv.config
    model, ident = config_identity(cfg)
    if cfg.kind == "dynamixel":
        fw = drv._call(lambda: drv._read("Firmware Version"))
        return model, str(int(fw)), ident
    i = drv.identity
    return model, f"{i.fw_major}.{i.fw_minor}", ident


def check_identity(cal: Calibration, cfg: DeviceConfig, firmware: str | None = None) -> None:
    """Refuse a calibration measured on another device (InputError naming the field)."""
    model, ident = config_identity(cfg)
    for field, mine, theirs in (("device_model", model, cal.device_model), ("device_id", ident, cal.device_id),
                                ("firmware_version", firmware, cal.firmware_version)):
        if mine is not None and mine != theirs:
            raise InputError(cal.source, field, f"calibration is of {theirs!r}, the device {cfg.source} is {mine!r}")


def apply_calibration(cfg: DeviceConfig, cal: Calibration) -> DeviceConfig:
    """The device config with a calibration applied (a path or a Calibration).

    Zero offset, direction and ratio replace the file's; the torque reading becomes
    ``Kt I`` (motor electromagnetic torque: ``torque_constant`` = Kt, ``torque_offset`` 0),
    so the motor's friction is on the prediction's side (``motor_friction``).
    """
    check_identity(cal, cfg)
    opts = dict(cfg.options)
    if cfg.kind == "dynamixel" and cal.torque_constant_Nm_per_A > 0:
        opts.update(torque_constant=cal.torque_constant_Nm_per_A, torque_offset=0.0)
    return dataclasses.replace(cfg, zero_offset=cal.zero_offset_deg / 360.0, direction=cal.direction,
                               ratio=cal.ratio, options=opts)


def motor_friction(cfg: DeviceConfig, cal: Calibration | None, velocity_rps) -> np.ndarray:
    """Calibrated motor friction (N m at the crank) at crank speeds (n,) rev/s; 0 without one."""
    v = np.asarray(velocity_rps, float)
    if cal is None:
        return np.zeros_like(v)
    w_motor = v * cfg.ratio * TWO_PI  # rad/s of the motor, in its own sense
    tau_m = cal.coulomb_friction_Nm * np.sign(w_motor) + cal.viscous_friction_Nm_s * w_motor
    return tau_m * cfg.ratio


def constant_from(rpm: float, rev: float, start: float, cfg: DeviceConfig):
    """Constant-speed schedule over ``rev`` crank revs (signed) from phase ``start``."""
    from mechhw.design import schedule as sc

    s = sc.constant(rpm, abs(rev), cfg.max_accel, 1.0 / cfg.telemetry_hz / 2)
    sgn = 1.0 if rev > 0 else -1.0
    return dataclasses.replace(s, phase=start + sgn * s.phase, velocity_rps=sgn * s.velocity_rps)


def servo_runs(drv, cfg: DeviceConfig, rpms, rev: float = 1.25, progress=None):
    """Forward and backward constant-speed runs; cruise samples as motor-side arrays."""
    cols = {k: [] for k in ("m", "w", "alpha", "I", "run")}
    k = 0
    for rpm in rpms:
        for sgn in (1.0, -1.0):
            start = drv.telemetry().phase
            sched = constant_from(rpm, sgn * rev, start, cfg)
            samples = drv.run_schedule(sched)
            t = np.array([s[0] for s in samples])
            tel = [s[2] for s in samples]
            ph = np.array([x.phase for x in tel])
            v = np.array([x.velocity_rps for x in tel])
            cur = np.array([np.nan if x.current_A is None else x.current_A for x in tel])
            ramp = rpm / 60.0 / cfg.max_accel + 0.25
            cruise = (t > ramp) & (t < t[-1] - ramp) & np.isfinite(cur)
            m = cfg.direction * cfg.ratio * (ph + cfg.zero_offset)  # back to the encoder's motor revs
            w = cfg.direction * cfg.ratio * v * TWO_PI
            alpha = np.gradient(w, t) if len(t) > 2 else np.zeros_like(w)
            for key, val in (("m", m), ("w", w), ("alpha", alpha), ("I", cur), ("run", np.full(len(t), k))):
                cols[key].append(val[cruise])
            k += 1
            if progress:
                progress(k, f"{rpm:g} rpm {'forward' if sgn > 0 else 'backward'}")
    return {key: np.concatenate(v) for key, v in cols.items()}


def calibrate(device, design=None, out=None, rpms=(12.0, 24.0, 36.0), zero_here: bool = False,
              progress=None, clock=None) -> Calibration:
    """Calibrate ``device`` (a device file or DeviceConfig); write ``out`` (CAL.toml) atomically.

    ``clock``: the servo driver's clock (``now()`` s, ``sleep(s)``; default the wall clock).
    A ``drivers.base.VirtualClock`` with ``port = "sim"`` runs driver and simulated servo in
    simulated time: no waiting, and the same figures on an idle or a busy host. A stepper
    (firmware under simavr) always runs on the wall clock and refuses one.
    """
    from mechhw.jobs.drive import open_device

    cfg = device if isinstance(device, DeviceConfig) else load_device_config(device)
    if cfg.kind == "stepper":
        from mechhw.calib.stepper import calibrate_stepper

        cal = calibrate_stepper(cfg, progress=progress, clock=clock, design=design)
    else:
        if design is None and not zero_here:
            raise InputError("--design", "", "a servo is calibrated against a design's known load: give --design")
        rpms = [r for r in rpms if r <= cfg.max_rpm] or [cfg.max_rpm / 3, cfg.max_rpm * 2 / 3, cfg.max_rpm]
        traj = None
        if design is not None:
            from mechhw.design.solver import simulate
            from mechhw.files.assembly import load_assembly

            traj = simulate(load_assembly(design), steps=360)
        with open_device(cfg, design, clock=clock) as drv:
            ident = device_identity(drv)
            drv.enable()
            if zero_here:
                cal = _zero_here(drv, cfg, ident)
            else:
                cal = _servo(drv, cfg, traj, rpms, ident, progress)
    if out is not None:
        write_calibration(out, cal)
        cal = dataclasses.replace(cal, source=str(out))
    return cal


def _zero_here(drv, cfg, ident) -> Calibration:
    ph = drv.telemetry().phase
    z = cfg.zero_offset + ph  # the reading here should be 0: crank = d m / r - z
    o = options_for(cfg)
    return Calibration(zero_offset_deg=float(((z + 0.5) % 1.0 - 0.5) * 360.0), direction=cfg.direction,
                       ratio=cfg.ratio, backlash_deg=0.0, torque_constant_Nm_per_A=float(o.torque_constant),
                       coulomb_friction_Nm=float(o.friction_Nm or 0.0), viscous_friction_Nm_s=0.0,
                       device_model=ident[0], firmware_version=ident[1], device_id=ident[2], date=now_utc())


def _servo(drv, cfg, traj, rpms, ident, progress) -> Calibration:
    from mechhw.calib.servo import fit_servo
    from mechhw.design.schedule import Dynamics1D

    dyn = Dynamics1D(traj)

    def load(c, wc):
        c, wc = np.broadcast_arrays(np.asarray(c, float), np.asarray(wc, float))
        return dyn.torque(c, wc, np.zeros_like(c))

    data = servo_runs(drv, cfg, rpms, progress=progress)
    try:
        f = fit_servo(data["m"], data["w"], data["alpha"], data["I"], data["run"], load, ratio0=cfg.ratio,
                      direction0=cfg.direction)
    except ValueError as e:
        from mechhw.errors import DeviceError

        raise DeviceError(cfg.name, f"calibration failed: {e}") from None
    return Calibration(zero_offset_deg=f.zero_offset_deg, direction=f.direction, ratio=f.ratio,
                       backlash_deg=f.backlash_deg, torque_constant_Nm_per_A=f.torque_constant_Nm_per_A,
                       coulomb_friction_Nm=f.coulomb_friction_Nm, viscous_friction_Nm_s=f.viscous_friction_Nm_s,
                       device_model=ident[0], firmware_version=ident[1], device_id=ident[2], date=now_utc())


def summary(cal: Calibration) -> str:
    return (f"zero offset {cal.zero_offset_deg:.3f} deg, direction {cal.direction:+d}, ratio {cal.ratio:.4f}, "
            f"backlash {cal.backlash_deg:.3f} deg, Kt {cal.torque_constant_Nm_per_A:.4f} N m/A, "
            f"coulomb {cal.coulomb_friction_Nm:.4f} N m, viscous {cal.viscous_friction_Nm_s:.5f} N m s/rad "
            f"({cal.device_model} fw {cal.firmware_version} {cal.device_id})")


def calib_command(device, design, out, rpms, zero_here: bool = False, say=print) -> int:
    """`mechhw calib`: a progress bar of the runs on stderr, the figures on stdout."""
    from mechhw.progress import bar

    cfg = device if isinstance(device, DeviceConfig) else load_device_config(device)
    if cfg.kind == "dynamixel" and design is None and not zero_here:
        raise InputError("--design", "", "a servo is calibrated against a design's known load: give --design")
    with bar(2 * len(rpms), "calib") as b:
        cal = calibrate(cfg, design, out, rpms, zero_here=zero_here, progress=lambda k, what: b.update(1, what))
    say(summary(cal))
    say(f"wrote {out}")
    return 0
