"""Typed ``[options]`` of a device file: one frozen dataclass per driver kind.

Each driver declares its options as a frozen dataclass whose fields carry the defaults;
``parse(cls, table, source)`` checks the table once (unknown key, wrong type: an
InputError naming the file and ``options.<key>``) and returns the instance. Field types
are read from the annotations: ``int``, ``float`` (an int is accepted), ``str``, ``bool``,
each optionally ``| None`` (the default then means "derived", see the field's comment).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, TypeVar

from mechhw.errors import InputError

O = TypeVar("O")

_ACCEPT: dict[Any, tuple[type, ...]] = {int: (int,), float: (int, float), str: (str,), bool: (bool,)}


def _base(hint):
    """The field's type without ``| None``."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    return args[0] if args else hint


def _accepted(hint) -> tuple[type, ...]:
    return _ACCEPT[_base(hint)]


@dataclasses.dataclass(frozen=True)
class MotorLine:
    """Options every kind takes: the motor's torque-speed line for torque-limited schedules.

    At the motor shaft: ``stall_torque_Nm`` (N m), ``no_load_rpm``, ``inertia_kgm2``
    (rotor and gearbox, kg m^2), ``friction_Nm`` (Coulomb, N m). None = the model's
    datasheet value where the driver knows one (Dynamixel), else not given.
    """

    stall_torque_Nm: float | None = None
    no_load_rpm: float | None = None
    inertia_kgm2: float | None = None
    friction_Nm: float | None = None

    def check(self, source: str) -> None:
        for key in ("stall_torque_Nm", "no_load_rpm"):
            v = getattr(self, key)
            if v is not None and not v > 0:
                raise InputError(source, f"options.{key}", f"must be > 0, got {v}")
        for key in ("inertia_kgm2", "friction_Nm"):
            v = getattr(self, key)
            if v is not None and v < 0:
                raise InputError(source, f"options.{key}", f"must not be negative, got {v}")


def parse(cls: type[O], table: dict | None, source: str) -> O:
    """``table`` (the device file's ``[options]``) as an instance of the dataclass ``cls``."""
    table = dict(table or {})
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    for key, value in table.items():
        if key not in fields:
            raise InputError(source, f"options.{key}", f"unknown option; known: {', '.join(sorted(fields))}")
        types = _accepted(hints[key])
        if (isinstance(value, bool) and bool not in types) or not isinstance(value, types):
            raise InputError(source, f"options.{key}",
                             f"must be {' or '.join(t.__name__ for t in types)}, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError(source, f"options.{key}", f"must be finite, got {value!r}")
    kw = {k: (float(v) if _base(hints[k]) is float else v) for k, v in table.items()}
    opts = cls(**kw)
    check = getattr(opts, "check", None)
    if check is not None:
        check(source)
    return opts
