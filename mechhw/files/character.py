"""The character file (TOML, ``format = 1``): read and validate into a ``design.character.Character``.

Lengths in the file's ``units`` (default mm), angles in degrees, masses in kg. Every problem
raises ``InputError(file, field, message)`` naming the field, e.g.
``man.toml: actuations[1].point: part 'shin' has no point 'heel'``; nothing is half-loaded.
Curve and mesh files are found relative to the character file. Documented, with an example of
every field, in ``docs/character-format.md``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mechhw.design.assembly import Pin, PointRef
from mechhw.design.character import Actuation, Character, GearBox, Part
from mechhw.errors import InputError
from mechhw.files.assembly import UNITS_TO_MM, _Reader
from mechhw.files.toml import read_toml

FORMAT = 1
TOP_KEYS = {"format", "name", "units", "body", "parts", "pins", "actuations", "input", "gearbox", "gears",
            "synthesis", "print", "supports"}
PART_KEYS = {"name", "outline", "mesh", "thickness", "mass", "points"}
ACT_KEYS = {"name", "point", "attach", "curve", "curve_file", "phases", "types", "offset", "angle", "scale", "gearbox"}


def load_character(path) -> Character:
    """Read a character TOML file (InputError naming the field on any problem)."""
    return character_from_dict(read_toml(path), str(path), base=Path(path).parent)


def character_from_dict(data: dict, file: str = "<character>", base: Path | None = None) -> Character:
    """Validate the tables of a character file into a Character (lengths mm)."""
    r = _Reader(file)
    base = Path(base or ".")
    r.keys(data, TOP_KEYS, "")
    fmt = data.get("format")
    if fmt != FORMAT:
        r.fail("format", f"must be {FORMAT} (this mechhw reads character format {FORMAT}), got {fmt!r}")
    units = r.string(data, "units", "units", "mm")
    if units not in UNITS_TO_MM:
        r.fail("units", f"must be one of {', '.join(UNITS_TO_MM)}, got {units!r}")
    k = UNITS_TO_MM[units]
    name = r.string(data, "name", "name", Path(file).stem)
    parts = [_part(r, t, f"parts[{i}]", k, base) for i, t in enumerate(_list(r, data, "parts", True))]
    seen = set()
    for i, p in enumerate(parts):
        if p.name in seen:
            r.fail(f"parts[{i}].name", f"a part named {p.name!r} exists already")
        seen.add(p.name)
    pins = []
    for i, t in enumerate(_list(r, data, "pins", False)):
        w = f"pins[{i}]"
        r.keys(t, {"a", "b"}, w)
        pins.append(Pin(_ref(r, t, "a", f"{w}.a"), _ref(r, t, "b", f"{w}.b")))
    acts = [_actuation(r, t, f"actuations[{i}]", k, base) for i, t in enumerate(_list(r, data, "actuations", True))]
    names = [a.name for a in acts]
    for i, n in enumerate(names):
        if names.index(n) != i:
            r.fail(f"actuations[{i}].name", f"an actuation named {n!r} exists already")
    inp = r.table(data, "input", "input")
    r.keys(inp, {"position", "teeth"}, "input")
    position = r.vector(inp, "position", "input.position", n=2) * k
    teeth = r.number(inp, "teeth", "input.teeth", 20, minimum=10)
    if teeth != int(teeth):
        r.fail("input.teeth", f"must be an integer, got {teeth}")
    box = _gearbox(r, data, "gearbox", k) if "gearbox" in data else None
    gears = r.table(data, "gears", "gears") if "gears" in data else {}
    r.keys(gears, {"module", "face_width"}, "gears")
    syn = r.table(data, "synthesis", "synthesis") if "synthesis" in data else {}
    r.keys(syn, {"time_limit"}, "synthesis")
    supports_walls(data, file)
    profile = None
    if "print" in data:
        from mechhw.files.print_profile import print_profile_from_dict

        profile = print_profile_from_dict(r.table(data, "print", "print"), file, where="print", require_format=False)
    min_module = getattr(profile, "min_module", 1.0)
    module = r.number(gears, "module", "gears.module", max(1.5, min_module))
    if module < min_module:
        r.fail("gears.module", f"{module} mm is under the print profile's min_module {min_module} mm")
    ch = Character(name, parts, pins, r.string(data, "body", "body"), acts, position, box, module, int(teeth),
                   r.number(gears, "face_width", "gears.face_width", 5.0, minimum=1.0), profile,
                   r.number(syn, "time_limit", "synthesis.time_limit", 4.0, minimum=0.5), file)
    from mechhw.design.character import attach_curve, chains

    for k, chain in enumerate(chains(ch)):  # the structural checks and the reach name their field too
        attach_curve(ch, k, chain)
    return ch


def load_supports(path) -> list[int] | None:
    """The ``[supports]`` table's wall slots of a character file, or None (chosen automatically)."""
    return supports_walls(read_toml(path), str(path))


def supports_walls(data: dict, file: str = "<character>") -> list[int] | None:
    """``[supports] walls``: ``"auto"`` (None) or a list of slot numbers (0: below the layer
    stack, k: between layers k-1 and k, the layer count: above it). Whether a slot exists is
    known after layering; ``mechhw build`` checks it there."""
    r = _Reader(file)
    if "supports" not in data:
        return None
    t = r.table(data, "supports", "supports")
    r.keys(t, {"walls"}, "supports")
    v = t.get("walls", "auto")
    if v == "auto":
        return None
    if not isinstance(v, list) or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v):
        r.fail("supports.walls", f'must be "auto" or a list of slot numbers >= 0, got {v!r}'[:120])
    return sorted(set(v))


def _gearbox(r: _Reader, d: dict, w: str, k: float) -> GearBox:
    g = r.table(d, "gearbox", w)
    r.keys(g, {"center", "size"}, w)
    size = r.vector(g, "size", f"{w}.size", n=2) * k
    if np.any(size <= 0):
        r.fail(f"{w}.size", f"width and height must be > 0, got {size.tolist()}")
    return GearBox(r.vector(g, "center", f"{w}.center", n=2) * k, size)


def _list(r: _Reader, d: dict, key: str, required: bool) -> list:
    v = d.get(key)
    if v is None:
        if required:
            r.fail(key, "missing (required): an array of tables [[" + key + "]]")
        return []
    if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
        r.fail(key, f"must be an array of tables [[{key}]]")
    return v


def _ref(r: _Reader, t: dict, key: str, where: str) -> PointRef:
    s = r.string(t, key, where)
    if s.count(".") != 1 or not all(s.split(".")):
        r.fail(where, f"must be 'part.point', got {s!r}")
    c, p = s.split(".")
    return PointRef(c, p)


def _points(r: _Reader, v, where: str, k: float, closed_min: int) -> np.ndarray:
    if not isinstance(v, list) or len(v) < closed_min:
        r.fail(where, f"must be a list of at least {closed_min} [x, y] pairs")
    out = np.empty((len(v), 2))
    for i, p in enumerate(v):
        if (not isinstance(p, list) or len(p) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float))
                                                          for x in p)):
            r.fail(f"{where}[{i}]", f"must be [x, y], got {p!r}"[:80])
        out[i] = p
    if not np.all(np.isfinite(out)):
        r.fail(where, "must be finite numbers")
    return out * k


def _part(r: _Reader, t: dict, w: str, k: float, base: Path) -> Part:
    r.keys(t, PART_KEYS, w)
    name = r.string(t, "name", f"{w}.name")
    if "." in name:
        r.fail(f"{w}.name", f"must not contain '.', got {name!r}")
    pts = r.table(t, "points", f"{w}.points") if "points" in t else {}
    points = {pn: r.vector(pts, pn, f"{w}.points.{pn}", n=2) * k for pn in pts}
    mesh = t.get("mesh")
    thickness = None
    if ("outline" in t) == (mesh is not None):
        r.fail(f"{w}.outline", "give exactly one of outline (a polygon) or mesh (a file)")
    if mesh is not None:
        mpath = base / r.string(t, "mesh", f"{w}.mesh")
        outline, thickness = _mesh_outline(mpath, f"{w}.mesh", r)
        outline = outline * k
        thickness *= k
    else:
        outline = _points(r, t["outline"], f"{w}.outline", k, 3)
    x, y = outline[:, 0], outline[:, 1]
    if abs(0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) < 1e-9:
        r.fail(f"{w}.outline", "encloses no area")
    thickness = r.number(t, "thickness", f"{w}.thickness", thickness or 3.0 * 1.0, minimum=0.1) * (
        k if "thickness" in t else 1.0)
    mass = r.number(t, "mass", f"{w}.mass", -1.0) if "mass" in t else None
    if mass is not None and mass <= 0:
        r.fail(f"{w}.mass", f"must be > 0 kg, got {mass}")
    return Part(name, outline, points, thickness, mass, str(mesh) if mesh else None)


def _mesh_outline(path: Path, where: str, r: _Reader):
    """Outline (h, 2) of a mesh's vertices projected on xy (convex hull) and its z thickness, file units."""
    from scipy.spatial import ConvexHull

    from mechhw.errors import require

    trimesh = require("trimesh", "fab")
    if not path.exists():
        r.fail(where, f"no such file: {path}")
    try:
        mesh = trimesh.load(str(path), force="mesh")
        v = np.asarray(mesh.vertices, float)
        hull = ConvexHull(v[:, :2])
    except Exception as e:  # noqa: BLE001 - any reader failure is the file's problem
        r.fail(where, f"cannot read {path.name} as a mesh: {e}")
    return v[hull.vertices, :2], float(np.ptp(v[:, 2]))


def _actuation(r: _Reader, t: dict, w: str, k: float, base: Path) -> Actuation:
    from mechhw.design import mechanisms as mech

    r.keys(t, ACT_KEYS, w)
    name = r.string(t, "name", f"{w}.name")
    point = _ref(r, t, "point", f"{w}.point")
    attach = _ref(r, t, "attach", f"{w}.attach") if "attach" in t else point
    if ("curve" in t) == ("curve_file" in t):
        r.fail(f"{w}.curve", "give exactly one of curve (inline [x, y] points) or curve_file (CSV or SVG)")
    phases = None
    if "curve" in t:
        from mechhw.files.target import validate

        pts = _points(r, t["curve"], f"{w}.curve", k, 6)
        if "phases" in t:
            phases = r.numbers(t, "phases", f"{w}.phases")
            if len(phases) != len(pts):
                r.fail(f"{w}.phases", f"must have one phase per curve point ({len(pts)}), got {len(phases)}")
        try:
            tg = validate(pts, phases, f"{r.file}: {w}.curve")
        except InputError as e:
            r.fail(f"{w}.curve", e.message)
    else:
        from mechhw.files.target import load_target

        if "phases" in t:
            r.fail(f"{w}.phases", "timing of a curve_file goes in the file (CSV column phase)")
        tg = load_target(base / r.string(t, "curve_file", f"{w}.curve_file"))
        tg.points = tg.points * k
    pts, phases = tg.points, tg.phases
    scale = r.number(t, "scale", f"{w}.scale", 1.0)
    if scale <= 0:
        r.fail(f"{w}.scale", f"must be > 0, got {scale}")
    ang = math.radians(r.number(t, "angle", f"{w}.angle", 0.0))
    c, s = math.cos(ang), math.sin(ang)
    off = r.vector(t, "offset", f"{w}.offset", n=2, default=[0.0, 0.0]) * k
    pts = scale * pts @ np.array([[c, s], [-s, c]]) + off
    types = None
    if "types" in t:
        v = t["types"]
        if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
            r.fail(f"{w}.types", "must be a non-empty list of mechanism type names")
        for x in v:
            full = mech.ALIASES.get(x, x)
            if full not in mech.DATABASE_TYPES:
                r.fail(f"{w}.types", f"unknown or non-geared mechanism type {x!r}; use: {', '.join(mech.DATABASE_TYPES)}")
        types = tuple(mech.ALIASES.get(x, x) for x in v)
    box = _gearbox(r, t, f"{w}.gearbox", k) if "gearbox" in t else None
    return Actuation(name, point, attach, pts, phases, types, box)
