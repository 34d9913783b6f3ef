"""The assembly file (TOML, format 1): read and validate, and write.

Every problem raises ``InputError(file, field, message)`` naming the field, e.g.
``fourbar.toml: connections[2].b: component 'coupler' has no point 'Q'``; nothing is
half-loaded. Files are in the stated units and degrees; the Assembly is in mm and
radians. Each connection kind reads and writes its own table (``mechhw.design.kinds``).
Documented in ``docs/assembly-format.md``.
"""

from __future__ import annotations

import math

import numpy as np

from mechhw.design.assembly import Assembly, Component, Marker, PointRef
from mechhw.design.kinds import DRIVER, KINDS, kind_of
from mechhw.errors import InputError
from mechhw.files.atomic import write_text
from mechhw.files.toml import dumps_toml, read_toml

FORMAT = 1

UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
CONNECTION_KEYS = {name: set(kind.keys) for name, kind in KINDS.items()}
COMPONENT_KEYS = {"name", "fixed", "points", "position", "angle", "euler", "mass", "com", "inertia"}
TOP_KEYS = {"format", "name", "units", "components", "connections", "markers", "gravity"}


class _Reader:
    """Typed field access that reports ``file: field: problem``."""

    def __init__(self, file):
        self.file = str(file)

    def fail(self, field: str, msg: str):
        raise InputError(self.file, field, msg)

    def keys(self, table: dict, allowed: set, where: str):
        for k in table:
            if k not in allowed:
                self.fail(f"{where}.{k}" if where else k, f"unknown field (expected one of: {', '.join(sorted(allowed))})")

    def table(self, d: dict, key: str, where: str) -> dict:
        v = d.get(key)
        if not isinstance(v, dict):
            self.fail(where, f"must be a table, got {_tname(v)}")
        return v

    def string(self, d: dict, key: str, where: str, default=None) -> str:
        if key not in d:
            if default is None:
                self.fail(where, "missing (required)")
            return default
        v = d[key]
        if not isinstance(v, str) or not v:
            self.fail(where, f"must be a non-empty string, got {_tname(v)}")
        return v

    def number(self, d: dict, key: str, where: str, default=None, minimum=None) -> float:
        if key not in d:
            if default is None:
                self.fail(where, "missing (required)")
            return float(default)
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(where, f"must be a finite number, got {_tname(v)}")
        if minimum is not None and v < minimum:
            self.fail(where, f"must be >= {minimum}, got {v}")
        return float(v)

    def boolean(self, d: dict, key: str, where: str, default: bool) -> bool:
        if key not in d:
            return default
        v = d[key]
        if not isinstance(v, bool):
            self.fail(where, f"must be true or false, got {_tname(v)}")
        return v

    def vector(self, d: dict, key: str, where: str, n=3, default=None, allow_2d=True, nonzero=False) -> np.ndarray:
        if key not in d:
            if default is None:
                self.fail(where, "missing (required)")
            return np.asarray(default, float)
        v = d[key]
        ok_len = isinstance(v, list) and (len(v) == n or (allow_2d and n == 3 and len(v) == 2))
        if not ok_len or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
            self.fail(where, f"must be a list of {n} numbers, got {_short(v)}")
        a = np.asarray(list(v) + [0.0] * (n - len(v)), float)
        if not np.all(np.isfinite(a)):
            self.fail(where, "must be finite numbers")
        if nonzero and np.linalg.norm(a) < 1e-12:
            self.fail(where, "zero-length vector")
        return a


    def numbers(self, d: dict, key: str, where: str) -> np.ndarray:
        """A required non-empty list of finite numbers (any length) -> (n,)."""
        if key not in d:
            self.fail(where, "missing (required)")
        v = d[key]
        if not isinstance(v, list) or not v or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
            self.fail(where, f"must be a non-empty list of numbers, got {_short(v)}")
        a = np.asarray(v, float)
        if not np.all(np.isfinite(a)):
            self.fail(where, "must be finite numbers")
        return a


def _tname(v) -> str:
    if v is None:
        return "nothing"
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "a list", dict: "a table"}.get(
        type(v), type(v).__name__
    )


def _short(v) -> str:
    s = repr(v)
    return s if len(s) < 40 else s[:37] + "..."


def load_assembly(path) -> Assembly:
    """Read an assembly TOML (format 1) into an Assembly in millimetres and radians."""
    data = read_toml(path)
    return assembly_from_dict(data, str(path))


def assembly_from_dict(data: dict, file: str = "<assembly>") -> Assembly:
    r = _Reader(file)
    r.keys(data, TOP_KEYS, "")
    fmt = data.get("format")
    if fmt != 1 or isinstance(fmt, bool):
        r.fail("format", f"must be 1 (got {_short(fmt)})")
    name = r.string(data, "name", "name")
    units = r.string(data, "units", "units")
    if units not in UNITS_TO_MM:
        r.fail("units", f"unknown unit '{units}' (use one of: {', '.join(UNITS_TO_MM)})")
    k = UNITS_TO_MM[units]

    comps_raw = data.get("components")
    if not isinstance(comps_raw, list) or not comps_raw:
        r.fail("components", "missing: at least one [[components]] table is required")
    components: list[Component] = []
    names: dict[str, Component] = {}
    for i, c in enumerate(comps_raw):
        w = f"components[{i}]"
        if not isinstance(c, dict):
            r.fail(w, "must be a table")
        r.keys(c, COMPONENT_KEYS, w)
        cname = r.string(c, "name", f"{w}.name")
        if "." in cname:
            r.fail(f"{w}.name", f"'{cname}': names may not contain '.'")
        if cname in names:
            r.fail(f"{w}.name", f"duplicate component name '{cname}'")
        pts_raw = c.get("points", {})
        if not isinstance(pts_raw, dict):
            r.fail(f"{w}.points", f"must be a table of name = [x, y, z], got {_tname(pts_raw)}")
        points = {pn: r.vector(pts_raw, pn, f"{w}.points.{pn}") * k for pn in pts_raw}
        if "angle" in c and "euler" in c:
            r.fail(f"{w}.angle", "give either angle or euler, not both")
        if "euler" in c:
            euler = np.deg2rad(r.vector(c, "euler", f"{w}.euler", allow_2d=False))
        else:
            euler = np.array([0.0, 0.0, math.radians(r.number(c, "angle", f"{w}.angle", 0.0))])
        inertia = None
        if "inertia" in c:
            if isinstance(c["inertia"], list):
                inertia = r.vector(c, "inertia", f"{w}.inertia", allow_2d=False) * k * k
                if np.any(inertia < 0):
                    r.fail(f"{w}.inertia", "moments of inertia must be >= 0")
            else:
                inertia = np.array([0.0, 0.0, r.number(c, "inertia", f"{w}.inertia", minimum=0.0) * k * k])
        comp = Component(
            name=cname,
            points=points,
            position=r.vector(c, "position", f"{w}.position", default=[0, 0, 0]) * k,
            euler=euler,
            mass=r.number(c, "mass", f"{w}.mass", 0.0, minimum=0.0),
            com=(r.vector(c, "com", f"{w}.com") * k) if "com" in c else None,
            inertia=inertia,
            fixed=r.boolean(c, "fixed", f"{w}.fixed", False),
        )
        names[cname] = comp
        components.append(comp)

    def point_ref(d, key, where) -> PointRef:
        s = r.string(d, key, where)
        if s.count(".") != 1:
            r.fail(where, f"'{s}' must be 'component.point'")
        cn, pn = s.split(".")
        if cn not in names:
            r.fail(where, f"unknown component '{cn}'")
        if pn not in names[cn].points:
            r.fail(where, f"component '{cn}' has no point '{pn}'")
        return PointRef(cn, pn)

    def comp_ref(d, key, where) -> str:
        s = r.string(d, key, where)
        if s not in names:
            r.fail(where, f"unknown component '{s}'")
        return s

    conns_raw = data.get("connections", [])
    if not isinstance(conns_raw, list):
        r.fail("connections", "must be a list of [[connections]] tables")
    connections = []
    for i, c in enumerate(conns_raw):
        w = f"connections[{i}]"
        if not isinstance(c, dict):
            r.fail(w, "must be a table")
        kind = r.string(c, "type", f"{w}.type")
        if kind not in CONNECTION_KEYS:
            r.fail(f"{w}.type", f"unknown connection type '{kind}' (use one of: {', '.join(CONNECTION_KEYS)})")
        entry = KINDS[kind]
        r.keys(c, entry.keys, w)
        conn = entry.read(r, c, w, point_ref, comp_ref)
        joined = entry.components(conn)
        if len(joined) == 2 and joined[0] == joined[1]:
            r.fail(f"{w}.b", f"connects component '{joined[0]}' to itself")
        connections.append(conn)
    if not any(kind_of(c) is DRIVER for c in connections):
        r.fail("connections", "no input driver: add a [[connections]] with type = \"driver\"")

    markers_raw = data.get("markers", [])
    if not isinstance(markers_raw, list):
        r.fail("markers", "must be a list of [[markers]] tables")
    markers = []
    seen = set()
    for i, mk in enumerate(markers_raw):
        w = f"markers[{i}]"
        if not isinstance(mk, dict):
            r.fail(w, "must be a table")
        r.keys(mk, {"name", "point"}, w)
        mname = r.string(mk, "name", f"{w}.name")
        if mname in seen:
            r.fail(f"{w}.name", f"duplicate marker name '{mname}'")
        seen.add(mname)
        markers.append(Marker(mname, point_ref(mk, "point", f"{w}.point")))

    gravity = np.zeros(3)
    if "gravity" in data:
        g = r.table(data, "gravity", "gravity")
        r.keys(g, {"vector"}, "gravity")
        gravity = r.vector(g, "vector", "gravity.vector")
    return Assembly(name=name, components=components, connections=connections, markers=markers, gravity=gravity)


# ----- writing ------------------------------------------------------------------------------------
def _floats(v) -> list[float]:
    return [float(x) for x in np.asarray(v, dtype=float).ravel()]


def _check_numbers(obj, where: str) -> None:
    """ValueError naming the field of the first NaN anywhere in the tables ``obj``."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            _check_numbers(v, f"{where}.{k}" if where else k)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            _check_numbers(v, f"{where}[{i}]")
    elif isinstance(obj, float) and math.isnan(obj):
        raise ValueError(f"cannot write NaN into an assembly file ({where})")


def _component_table(c: Component) -> dict:
    out: dict = {"name": c.name}
    if c.fixed:
        out["fixed"] = True
    if np.any(c.position != 0):
        out["position"] = _floats(c.position)
    g, b, a = c.euler
    if g != 0 or b != 0:
        out["euler"] = _floats(np.degrees(c.euler))
    elif a != 0:
        out["angle"] = math.degrees(float(a))
    out["points"] = {k: _floats(v) for k, v in c.points.items()}
    if c.mass:
        out["mass"] = float(c.mass)
    if c.com is not None:
        out["com"] = _floats(c.com)
    if c.inertia is not None:
        out["inertia"] = _floats(c.inertia)
    return out


def assembly_to_dict(assembly: Assembly) -> dict:
    """The assembly file's tables for ``assembly`` (mm, degrees, kg, m/s^2)."""
    data: dict = {"format": FORMAT, "name": assembly.name, "units": "mm",
                  "components": [_component_table(c) for c in assembly.components]}
    data["connections"] = [kind_of(c).write(c, k) for k, c in enumerate(assembly.connections)]
    if assembly.markers:
        data["markers"] = [{"name": m.name, "point": str(m.point)} for m in assembly.markers]
    if np.any(assembly.gravity != 0):
        data["gravity"] = {"vector": _floats(assembly.gravity)}
    _check_numbers(data, "")
    return data


def dump_assembly(assembly: Assembly) -> str:
    """The assembly file text for ``assembly``: ``load_assembly`` reads it back exactly,
    up to the degree <-> radian conversion of angles."""
    return dumps_toml(assembly_to_dict(assembly))


def write_assembly(assembly: Assembly, path) -> None:
    """Write ``dump_assembly(assembly)`` to ``path`` atomically (UTF-8)."""
    write_text(path, dump_assembly(assembly))


save_assembly = write_assembly
