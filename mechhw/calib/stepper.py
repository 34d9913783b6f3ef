"""Stepper calibration: crank zero from the index sensor, direction and ratio checked at it.

The stepper homes on its index (``CrankDriver.home``): the index is crank zero, and the
device file's ``zero_offset`` (crank rev) places the design's phase 0 from there. It then
turns one crank revolution forward and one back: the index sensor must be active at both
ends (``flags`` of the telemetry), or the ratio, direction or steps per revolution of the
device file are wrong. An open-loop stepper measures no current, so CAL.toml records
``torque_constant_Nm_per_A = 0`` and zero friction and backlash (not measured).
"""

from __future__ import annotations

from mechhw.errors import DeviceError
from mechhw.files.calibration import Calibration, now_utc


def _at_index(drv) -> bool:
    return "index" in str(drv.telemetry().extra.get("flags", "")).split("|")


def calibrate_stepper(cfg, progress=None, clock=None, design=None) -> Calibration:
    """Home on the index, check one turn each way ends on it; the Calibration of ``cfg``.

    ``clock`` is passed to ``open_device``, which refuses one for a stepper: its firmware
    runs under simavr in real time. ``design`` (a design file): what a simulated stepper
    turns (its MuJoCo model, with ``[sim] pull_out_torque_Nm``); None: an unloaded crank."""
    from mechhw.jobs.calib import device_identity
    from mechhw.jobs.drive import open_device

    o_index = cfg.options.get("index", False)
    if not o_index:
        raise DeviceError(cfg.name, "stepper calibration homes on the index sensor: set options.index = true")
    with open_device(cfg, design=design, clock=clock) as drv:
        ident = device_identity(drv)
        drv.enable()
        drv.home()
        home = drv.telemetry().phase
        v = min(cfg.max_rpm, 30.0) / 60.0
        checks = []
        for k, target in enumerate((home + 1.0, home)):
            drv.move_to(target - cfg.zero_offset, v)
            checks.append(_at_index(drv))
            if progress:
                progress(k + 1, "one turn " + ("forward" if k == 0 else "back"))
        drv.disable()
    if not all(checks):
        raise DeviceError(cfg.name, "after one commanded crank turn the index sensor is not active: check ratio, "
                                    "direction, steps_per_rev and microsteps of the device file (or missed steps)")
    return Calibration(zero_offset_deg=cfg.zero_offset * 360.0, direction=cfg.direction, ratio=cfg.ratio,
                       backlash_deg=0.0, torque_constant_Nm_per_A=0.0, coulomb_friction_Nm=0.0,
                       viscous_friction_Nm_s=0.0, device_model=ident[0], firmware_version=ident[1],
                       device_id=ident[2], date=now_utc())
