"""Device files (``configs/devices/*.toml``, docs/drive.md): read and validate.

``load_device_config(path)`` reads the file through the one TOML reader, checks every
top-level field (type, range, required) and the kind's ``[options]`` (parsed by that
driver's ``parse_options`` into its frozen options dataclass), and returns a
``drivers.base.DeviceConfig``. Every error is an InputError naming the file and the
field (``options.<key>`` inside the options table); nothing is opened or written.
"""

from __future__ import annotations

import math
import os

from mechhw.drivers import DRIVERS, driver_class
from mechhw.drivers.base import DeviceConfig
from mechhw.errors import InputError

FORMAT = 1

# field -> (types, required); defaults are DeviceConfig's
_FIELDS: dict[str, tuple[tuple[type, ...], bool]] = {
    "format": ((int,), True),
    "name": ((str,), True),
    "kind": ((str,), True),
    "port": ((str,), True),
    "baud": ((int,), True),
    "ratio": ((int, float), False),
    "direction": ((int,), False),
    "zero_offset": ((int, float), False),
    "max_rpm": ((int, float), False),
    "max_accel": ((int, float), False),
    "telemetry_hz": ((int, float), False),
    "options": ((dict,), False),
    "sim": ((dict,), False),
}
_FLOATS = ("ratio", "zero_offset", "max_rpm", "max_accel", "telemetry_hz")


def _type_name(types) -> str:
    return " or ".join({"int": "integer", "float": "number", "str": "string", "dict": "table"}[t.__name__] for t in types)


def config_from_dict(data: dict, source: str = "<config>") -> DeviceConfig:
    """Validate a parsed device table into a DeviceConfig (raises InputError naming the field)."""
    for key in data:
        if key not in _FIELDS:
            raise InputError(source, key, f"unknown field; known: {', '.join(_FIELDS)}")
    for key, (types, required) in _FIELDS.items():
        if key not in data:
            if required:
                raise InputError(source, key, "missing")
            continue
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, types):
            raise InputError(source, key, f"must be {_type_name(types)}, got {v!r}")
        if isinstance(v, float) and not math.isfinite(v):
            raise InputError(source, key, f"must be finite, got {v!r}")
    if data["format"] != FORMAT:
        raise InputError(source, "format", f"unsupported format {data['format']} (this mechhw reads format {FORMAT})")
    if data["kind"] not in DRIVERS:
        raise InputError(source, "kind", f"unknown device kind {data['kind']!r}; known: {', '.join(DRIVERS)}")
    if not data["name"].strip():
        raise InputError(source, "name", "must not be empty")
    if not data["port"]:
        raise InputError(source, "port", "must be a serial device path, a pyserial URL or \"sim\"")
    if data["baud"] <= 0:
        raise InputError(source, "baud", f"must be > 0, got {data['baud']}")
    if "ratio" in data and data["ratio"] <= 0:
        raise InputError(source, "ratio", f"must be > 0 motor revs per crank rev (use direction = -1 to reverse), "
                                          f"got {data['ratio']}")
    if "direction" in data and data["direction"] not in (1, -1):
        raise InputError(source, "direction", f"must be 1 or -1, got {data['direction']}")
    for key in ("max_rpm", "max_accel", "telemetry_hz"):
        if key in data and data[key] <= 0:
            raise InputError(source, key, f"must be > 0, got {data[key]}")
    if "sim" in data:
        from mechhw.files.calibration import check_sim_table

        data = {**data, "sim": check_sim_table(data["sim"], data["kind"], source)}
    kw = {k: (float(v) if k in _FLOATS else v) for k, v in data.items() if k != "format"}
    cfg = DeviceConfig(source=str(source), **kw)
    options_for(cfg)  # the kind's options, checked now (named errors before anything opens)
    return cfg


def options_for(cfg: DeviceConfig):
    """The typed options of ``cfg`` (that kind's frozen dataclass; InputError naming the key)."""
    return driver_class(cfg.kind, cfg.source).parse_options(cfg.options, cfg.source)


def load_device_config(path) -> DeviceConfig:
    """Read and validate a device file (``configs/devices/*.toml``)."""
    from mechhw.files.toml import read_toml

    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(path, "", "device file not found")
    try:
        data = read_toml(path)
    except InputError as e:
        # the reader's wording for a syntax error; a device file keeps its own
        raise InputError(path, "", e.message.replace("TOML syntax error", "not valid TOML", 1)) from None
    return config_from_dict(data, path)


__all__ = ["FORMAT", "config_from_dict", "load_device_config", "options_for"]
