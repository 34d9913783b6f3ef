"""The mechanism-type file (TOML, format 1): an assembly drawing plus what varies.

The file is an assembly file (``docs/assembly-format.md``) with two more tables, ``[type]``
(``name``, optional ``marker``, ``description``, and the design margins
``min_transmission`` deg, ``min_slot`` and ``slot_end`` in the file's units) and
``[parameters]``: one sub-table
per parameter, in the order of the parameter vector, each with exactly one kind key
(``x``, ``y``, ``radius``, ``angle``, ``length``, ``along``, ``left``, ``ratio``), its
references, ``bounds = [low, high]`` and an optional ``doc``. Lengths are in the file's
units, angles in degrees; the ParamType is in mm and radians. Documented in
``docs/mechanism-types.md``. Every problem raises ``InputError(file, field, message)``.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from mechhw.design.types import ParamType, Parameter
from mechhw.errors import AssemblyError, InputError
from mechhw.files.assembly import UNITS_TO_MM, assembly_from_dict
from mechhw.files.toml import read_text

_POINT_KINDS = ("x", "y", "radius", "angle", "along", "left")
_KINDS = _POINT_KINDS + ("length", "ratio")
_EXTRA = {"x": {"scale"}, "y": {"scale"}, "radius": {"about"}, "angle": {"about"}, "along": {"frame"},
          "left": {"frame"}, "length": set(), "ratio": set()}


def load_type(path) -> ParamType:
    """Read a mechanism-type TOML into a :class:`ParamType` (mm, rad); its ``source`` is the
    file's text (what a motion database stores to rebuild it)."""
    return type_from_text(read_text(path), str(path))


def type_from_text(text: str, file: str = "<mechanism type>") -> ParamType:
    """A mechanism-type TOML text (a file's content) as a :class:`ParamType`; InputError naming ``file``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(file, "", f"TOML syntax error: {e}") from None
    return type_from_dict(data, file, source=text)


_MARGINS = {"min_transmission": "deg", "min_slot": "length", "slot_end": "length"}


def type_from_dict(data: dict, file: str = "<mechanism type>", source: str = "") -> ParamType:
    data = dict(data)
    tdef = data.pop("type", None)
    params = data.pop("parameters", None)
    if not isinstance(tdef, dict):
        raise InputError(file, "type", "missing table [type] (name, optional marker and description)")
    if not isinstance(params, dict) or not params:
        raise InputError(file, "parameters", "missing table [parameters] (one sub-table per parameter)")
    allowed = ("description", "marker", "name") + tuple(_MARGINS)
    for k in tdef:
        if k not in allowed:
            raise InputError(file, f"type.{k}", f"unknown field (expected one of: {', '.join(sorted(allowed))})")
    name = tdef.get("name")
    if not isinstance(name, str) or not name:
        raise InputError(file, "type.name", "must be a non-empty string")
    marker = tdef.get("marker")
    if marker is not None and not isinstance(marker, str):
        raise InputError(file, "type.marker", "must be a marker name")
    asm = assembly_from_dict(data, file)
    mm = UNITS_TO_MM[data["units"]]
    out = [_parameter(file, pname, spec, mm) for pname, spec in params.items()]
    margins = {}
    for k, unit in _MARGINS.items():
        if k in tdef:
            v = tdef[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (
                    unit == "deg" and v >= 90):
                raise InputError(file, f"type.{k}", "must be a number >= 0" + (" and < 90 (degrees)" if unit == "deg" else ""))
            margins[k] = math.radians(v) if unit == "deg" else v * mm
    try:
        return ParamType(name, asm, out, marker=marker, description=str(tdef.get("description", "")), source=source,
                         **margins)
    except AssemblyError as e:
        raise InputError(file, "parameters", str(e)) from None


def _parameter(file: str, pname: str, spec, mm: float) -> Parameter:
    where = f"parameters.{pname}"

    def fail(field, msg):
        raise InputError(file, f"{where}.{field}" if field else where, msg)

    if not isinstance(spec, dict):
        fail("", "must be a table")
    kinds = [k for k in spec if k in _KINDS]
    if len(kinds) != 1:
        fail("", f"needs exactly one of: {', '.join(_KINDS)}")
    kind = kinds[0]
    allowed = {kind, "bounds", "doc"} | _EXTRA[kind]
    for k in spec:
        if k not in allowed:
            fail(k, f"unknown field for a {kind} parameter (expected one of: {', '.join(sorted(allowed))})")

    def point(v, field):
        if not isinstance(v, str) or v.count(".") != 1 or not all(v.split(".")):
            fail(field, f"must be a point 'component.point', got {v!r}")
        return v

    def pair(field, check):
        v = spec.get(field)
        if not isinstance(v, list) or len(v) != 2:
            fail(field, "must be a list of two names")
        return [check(x, field) for x in v]

    scale, refs = 1.0, ()
    if kind == "length":
        base, target = pair("length", point)
        refs, target_point = (base,), target
    elif kind == "ratio":
        a, b = pair("ratio", lambda x, f: x if isinstance(x, str) and x else fail(f, "must be component names"))
        target_point = f"{a}/{b}"
    else:
        target_point = point(spec[kind], kind)
        if kind in ("radius", "angle"):
            if "about" not in spec:
                fail("about", "missing (required): the centre point")
            refs = (point(spec["about"], "about"),)
        elif kind in ("along", "left"):
            if "frame" not in spec:
                fail("frame", "missing (required): two points of the component")
            refs = tuple(pair("frame", point))
        elif "scale" in spec:
            s = spec["scale"]
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or s == 0:
                fail("scale", "must be a non-zero number")
            scale = float(s)
    b = spec.get("bounds")
    if (not isinstance(b, list) or len(b) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in b)
            or not all(math.isfinite(x) for x in b) or b[0] > b[1]):
        fail("bounds", f"must be [low, high] with low <= high, got {b!r}")
    unit = math.pi / 180.0 if kind == "angle" else (1.0 if kind == "ratio" else mm)
    doc = spec.get("doc", "")
    if not isinstance(doc, str):
        fail("doc", "must be a string")
    return Parameter(pname, kind, target_point, refs, b[0] * unit, b[1] * unit, scale, doc)


def find_type(name) -> ParamType:
    """A type by file path (``*.toml``), or by the name of a built-in or registered type."""
    from mechhw.design.types import get

    if isinstance(name, Path) or str(name).endswith(".toml"):
        return load_type(name)
    return get(str(name))
