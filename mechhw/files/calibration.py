"""Calibration files (CAL.toml, written by ``mechhw calib``) and a device file's ``[sim]`` table.

CAL.toml holds what calibration measured on one device, at the motor shaft (SI):
``zero_offset_deg`` (crank degrees to add to the encoder's crank reading), ``direction``
(+1/-1), ``ratio`` (motor revs per crank rev), ``backlash_deg`` (crank degrees of lost
motion), ``torque_constant_Nm_per_A``, ``coulomb_friction_Nm``, ``viscous_friction_Nm_s``
(N m per rad/s of the motor shaft; a stepper records 0 for what it cannot measure), and the identity it was measured on: ``date``,
``device_model``, ``firmware_version``, ``device_id``. ``apply_calibration`` refuses a file
of another identity (InputError, exit 2).
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import os

from mechhw.errors import InputError

FORMAT = 1

#: [sim] keys of a device file: name -> (kinds that take it, minimum)
SIM_KEYS = {
    "zero_offset_deg": (("dynamixel", "stepper"), None),
    "backlash_deg": (("dynamixel",), 0.0),
    "torque_constant_Nm_per_A": (("dynamixel",), 1e-9),
    "coulomb_friction_Nm": (("dynamixel",), 0.0),
    "viscous_friction_Nm_s": (("dynamixel",), 0.0),
    "torque_noise_Nm": (("dynamixel",), 0.0),
    "seed": (("dynamixel",), 0),
    "pull_out_torque_Nm": (("stepper",), 1e-9),
}


def check_sim_table(table: dict, kind: str, source: str) -> dict:
    """A device file's ``[sim]`` table, checked (InputError naming ``sim.<key>``)."""
    out = {}
    for key, v in table.items():
        if key == "binding":
            if kind != "dynamixel" or not isinstance(v, list):
                raise InputError(source, "sim.binding", "a list of {phase, width, torque_Nm} tables (dynamixel)")
            rows = []
            for k, b in enumerate(v):
                ok = isinstance(b, dict) and set(b) == {"phase", "width", "torque_Nm"} and all(
                    isinstance(b[n], (int, float)) and not isinstance(b[n], bool) and math.isfinite(b[n]) for n in b)
                if not ok or not (b["width"] > 0 and b["torque_Nm"] >= 0):
                    raise InputError(source, f"sim.binding[{k}]",
                                     "needs phase (rev), width > 0 (rev) and torque_Nm >= 0 (N m)")
                rows.append({n: float(b[n]) for n in ("phase", "width", "torque_Nm")})
            out[key] = rows
            continue
        if key not in SIM_KEYS:
            raise InputError(source, f"sim.{key}", f"unknown; known: binding, {', '.join(SIM_KEYS)}")
        kinds, lo = SIM_KEYS[key]
        if kind not in kinds:
            raise InputError(source, f"sim.{key}", f"not simulated for a {kind} device")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(source, f"sim.{key}", f"must be a number, got {v!r}")
        if lo is not None and v < lo:
            raise InputError(source, f"sim.{key}", f"must be >= {lo:g}, got {v}")
        out[key] = int(v) if key == "seed" else float(v)
    return out


@dataclasses.dataclass(frozen=True)
class Calibration:
    """What ``mechhw calib`` measured (see the module docstring for units)."""

    zero_offset_deg: float
    direction: int
    ratio: float
    backlash_deg: float
    torque_constant_Nm_per_A: float
    coulomb_friction_Nm: float
    viscous_friction_Nm_s: float
    device_model: str
    firmware_version: str
    device_id: str
    date: str = ""
    source: str = "<calibration>"

    def identity(self) -> tuple[str, str, str]:
        return (self.device_model, self.firmware_version, self.device_id)


_NUM = ("zero_offset_deg", "ratio", "backlash_deg", "torque_constant_Nm_per_A", "coulomb_friction_Nm",
        "viscous_friction_Nm_s")
_STR = ("device_model", "firmware_version", "device_id", "date")


def calibration_text(cal: Calibration) -> str:
    """CAL.toml text of ``cal``."""
    from mechhw.files.toml import dumps_toml

    data = {"format": FORMAT, **{k: getattr(cal, k) for k in _STR}, "direction": int(cal.direction),
            **{k: float(getattr(cal, k)) for k in _NUM}}
    return "# mechhw calib: motor-shaft SI units (see docs/calibration.md)\n" + dumps_toml(data)


def write_calibration(path, cal: Calibration) -> None:
    """Write CAL.toml atomically (all or nothing)."""
    from mechhw.files.atomic import write_text

    write_text(path, calibration_text(cal))


def load_calibration(path) -> Calibration:
    """Read and check CAL.toml (InputError naming the file and the field)."""
    from mechhw.files.toml import read_toml

    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(path, "", "calibration file not found")
    data = read_toml(path)
    if data.get("format") != FORMAT:
        raise InputError(path, "format", f"must be {FORMAT}, got {data.get('format')!r}")
    kw = {}
    for k in _NUM:
        v = data.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(path, k, f"must be a number, got {v!r}")
        kw[k] = float(v)
    for k in _STR:
        v = data.get(k, "" if k == "date" else None)
        if not isinstance(v, str):
            raise InputError(path, k, f"must be a string, got {v!r}")
        kw[k] = v
    if data.get("direction") not in (1, -1):
        raise InputError(path, "direction", f"must be 1 or -1, got {data.get('direction')!r}")
    if kw["ratio"] <= 0:
        raise InputError(path, "ratio", f"must be > 0, got {kw['ratio']}")
    for k in ("torque_constant_Nm_per_A", "backlash_deg", "coulomb_friction_Nm", "viscous_friction_Nm_s"):
        if kw[k] < 0:
            raise InputError(path, k, f"must be >= 0, got {kw[k]}")
    known = set(_NUM) | set(_STR) | {"format", "direction"}
    for k in data:
        if k not in known:
            raise InputError(path, k, "unknown field")
    return Calibration(direction=int(data["direction"]), source=path, **kw)


def now_utc() -> str:
    return datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat()


__all__ = ["Calibration", "SIM_KEYS", "calibration_text", "check_sim_table", "load_calibration", "now_utc",
           "write_calibration"]
