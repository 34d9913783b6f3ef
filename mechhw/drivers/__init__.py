"""Motor drivers that turn the input crank (see base.CrankDriver).

``open_driver(config_or_path)`` picks the driver class by the device file's ``kind``
from a name -> (module, class) table and imports it only then, so the optional
hardware libraries are needed only by the kind in use. Device files are read by
``mechhw.files.device``; the drivers import nothing from ``mechhw.design``: what a
simulated device turns comes in as a plant or load callable (``sim/plant.py``).
"""

from __future__ import annotations

import importlib

from mechhw.drivers.base import CrankDriver, DeviceConfig
from mechhw.errors import InputError

DRIVERS: dict[str, tuple[str, str]] = {
    "dynamixel": ("mechhw.drivers.dynamixel", "DynamixelDriver"),
    "stepper": ("mechhw.drivers.stepper", "StepperDriver"),
}


def driver_class(kind: str, source: str = "<config>") -> type[CrankDriver]:
    """The CrankDriver subclass for ``kind`` (imported now)."""
    try:
        module, cls = DRIVERS[kind]
    except KeyError:
        raise InputError(source, "kind", f"unknown device kind {kind!r}; known: {', '.join(DRIVERS)}") from None
    return getattr(importlib.import_module(module), cls)


def open_driver(config_or_path, **kw) -> CrankDriver:
    """Open the driver for a DeviceConfig or a device-file path (the port is opened now).

    Keywords go to the driver: ``plant=`` (a simulated Dynamixel's crank: a
    ``sim.plant.CrankPlant`` or a ``load(phase_rev, speed_rps)`` callable),
    ``move_profile=`` (the stepper's rest-to-rest move, see ``stepper.MoveProfile``),
    ``clock=`` (the Dynamixel's clock: ``base.WallClock`` by default, ``base.VirtualClock``
    to run a simulated one in simulated time).
    """
    if isinstance(config_or_path, DeviceConfig):
        cfg = config_or_path
    else:
        from mechhw.files.device import load_device_config

        cfg = load_device_config(config_or_path)
    return driver_class(cfg.kind, cfg.source)(cfg, **kw)


def __getattr__(name):  # device-file reading lives in mechhw.files.device; the old names still work
    if name in ("config_from_dict", "load_device_config"):
        from mechhw.files import device

        return getattr(device, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["CrankDriver", "DeviceConfig", "DRIVERS", "driver_class", "open_driver"]
