"""Target curve files for synthesis: CSV (x, y[, phase]) or one shape of an SVG.

A target is a closed curve in mm: ``points (m, 2)``, the last point joining the first (a
repeated first point at the end is dropped). ``phases (m,)`` in revolutions of the input,
when given, ask for timing (point j reached at phase j, up to a common shift).

CSV: a header line naming the columns (``x``, ``y``, optional ``phase``; others ignored),
then one point per line; ``#`` starts a comment.

SVG (read with svgelements): every ``transform`` (nested groups included), every path
command (``M L H V C S Q T A Z``, absolute and relative) and the basic shapes (rect,
circle, ellipse, polygon, polyline, line) are honoured; hidden elements and ``<defs>`` are
skipped. The curve is the first ``<path>`` in document order (else the first other
shape), its first subpath; :attr:`Target.path` says which element was taken and how many
the file holds. Units: when the root ``<svg>`` gives its width in a physical unit (mm, cm,
in, pt, pc, q), user units are converted through the ``viewBox`` to mm; otherwise one
user unit is one mm. The y axis is flipped (SVG y points down, ours up). Curved segments
are sampled densely (``CURVE_SAMPLES`` points each), then the outline is resampled to
``SVG_POINTS`` points evenly spaced in arc length.

Every problem raises ``mechhw.errors.InputError(file, field, message)``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import re
import xml.etree.ElementTree as ET

import numpy as np

from mechhw.errors import InputError
from mechhw.files.toml import read_text

__all__ = ["MAX_POINTS", "MIN_POINTS", "SVG_POINTS", "Target", "load_target", "parse_csv", "parse_svg",
           "parse_svg_path", "validate"]

MIN_POINTS = 6
CURVE_SAMPLES = 128  # points per curved SVG segment (its end point included)
SVG_POINTS = 64  # an SVG outline is resampled to this many arc-length points
MAX_POINTS = 128  # longer CSV inputs are subsampled evenly (phases kept)
_MM_PER = {"mm": 1.0, "cm": 10.0, "q": 0.25, "in": 25.4, "pt": 25.4 / 72, "pc": 25.4 / 6}
_PATH_CHARS = re.compile(r"[\s,MmLlHhVvCcSsQqTtAaZz0-9eE.+-]*")


@dataclasses.dataclass
class Target:
    """A closed target curve: points (m, 2) mm, phases (m,) rev or None, where it came from.

    ``path``: for an SVG, the element taken (e.g. ``"<path id='leg'>, 1 of 3 shapes"``).
    """

    points: np.ndarray
    phases: np.ndarray | None = None
    source: str = "<target>"
    path: str | None = None

    @property
    def timing(self) -> bool:
        return self.phases is not None

    @property
    def span(self) -> float:
        """Largest extent along x or y (mm)."""
        return float(np.max(np.ptp(self.points, axis=0)))


def validate(points, phases=None, source: str = "<target>") -> Target:
    """Check a closed curve (m, 2) mm and return it as a Target (InputError naming the problem)."""
    x = np.asarray(points, float)
    if x.ndim != 2 or x.shape[1] != 2:
        raise InputError(source, "points", f"expected (m, 2) coordinates, got shape {x.shape}")
    if not np.isfinite(x).all():
        bad = int(np.flatnonzero(~np.isfinite(x).all(axis=1))[0])
        raise InputError(source, f"point {bad + 1}", "not a finite number (NaN or inf)")
    ph = None if phases is None else np.asarray(phases, float)
    if ph is not None and not np.isfinite(ph).all():
        raise InputError(source, "phase", "not a finite number (NaN or inf)")
    if len(x) > 1 and np.allclose(x[0], x[-1], rtol=0, atol=1e-12 * max(1.0, np.abs(x).max())):
        x = x[:-1]  # an explicitly closed polygon
        ph = None if ph is None else ph[:-1]
    if len(x) < MIN_POINTS:
        raise InputError(source, "points", f"a closed curve needs at least {MIN_POINTS} points, got {len(x)}")
    seg = np.linalg.norm(np.roll(x, -1, axis=0) - x, axis=1)
    area = 0.5 * np.sum(x[:, 0] * np.roll(x[:, 1], -1) - np.roll(x[:, 0], -1) * x[:, 1])
    scale = max(1.0, float(np.abs(x).max()))
    if seg.sum() <= 1e-9 * scale and abs(area) <= 1e-12 * scale**2:
        raise InputError(source, "points", "the curve has zero length and zero area (all points coincide)")
    if len(x) > MAX_POINTS:
        keep = np.linspace(0, len(x), MAX_POINTS, endpoint=False).astype(int)
        x = x[keep]
        ph = None if ph is None else ph[keep]
    return Target(x, ph, source)


def parse_csv(text: str, source: str = "<csv>") -> Target:
    """A Target from CSV text with a header naming columns x, y (optional phase)."""
    lines = [ln.split("#", 1)[0] for ln in text.splitlines()]
    rows = list(csv.reader(io.StringIO("\n".join(ln for ln in lines if ln.strip()))))
    if not rows:
        raise InputError(source, "header", "empty file: expected a header line with columns x,y[,phase]")
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in ("x", "y") if c not in header]
    if missing:
        raise InputError(source, "header", f"missing column(s) {', '.join(missing)} (header: {','.join(header)})")
    cols = {c: header.index(c) for c in ("x", "y", "phase") if c in header}
    data = np.empty((len(rows) - 1, len(cols)))
    for i, row in enumerate(rows[1:]):
        for j, (name, k) in enumerate(cols.items()):
            try:
                data[i, j] = float(row[k])
            except (IndexError, ValueError):
                val = row[k].strip() if k < len(row) else ""
                raise InputError(source, f"line {i + 2}, column {name}",
                                 f"expected a number, got {val!r}") from None
    names = list(cols)
    pts = data[:, [names.index("x"), names.index("y")]]
    ph = data[:, names.index("phase")] if "phase" in cols else None
    return validate(pts, ph, source)


# ----- SVG ------------------------------------------------------------------------------------
def _outline(path, source: str) -> np.ndarray:
    """Vertices (n, 2) of the first subpath of an svgelements Path, in its (transformed) units:
    line ends exactly, curved segments sampled at CURVE_SAMPLES points."""
    import svgelements as se

    pts: list[np.ndarray] = []
    t = np.linspace(0.0, 1.0, CURVE_SAMPLES + 1)[1:]
    for seg in path:
        if isinstance(seg, se.Move):
            if pts:
                break  # only the first subpath
            pts.append(np.array([[seg.end.x, seg.end.y]], float))
        elif isinstance(seg, se.Close):
            break
        elif isinstance(seg, se.Line):
            pts.append(np.array([[seg.end.x, seg.end.y]], float))
        else:
            pts.append(np.asarray(seg.npoint(t), float))
    if not pts:
        raise InputError(source, "path d", "no points in the path")
    return np.vstack(pts)


def parse_svg_path(d: str, source: str = "<svg>") -> np.ndarray:
    """Vertices (n, 2) of the first subpath of an SVG path ``d`` string, in SVG coordinates
    (no transform, no y flip)."""
    import svgelements as se

    if not d.strip() or not _PATH_CHARS.fullmatch(d):
        raise InputError(source, "path d", "not an SVG path (unexpected characters)")
    if not d.lstrip()[:1] in ("M", "m"):
        raise InputError(source, "path d", "a path must start with a move-to (M or m)")
    try:
        path = se.Path(d)
    except (ValueError, IndexError) as e:
        raise InputError(source, "path d", f"malformed path data: {e}") from None
    return _outline(path, source)


def _mm_per_unit(root: ET.Element, width_px: float) -> float:
    """mm per svgelements unit: from the root's physical width, else 1 (user units are mm)."""
    m = re.fullmatch(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-zA-Z]*)\s*", root.get("width", ""))
    if not m or m.group(2).lower() not in _MM_PER or not width_px:
        return 1.0
    return float(m.group(1)) * _MM_PER[m.group(2).lower()] / float(width_px)


def parse_svg(text: str, source: str = "<svg>") -> Target:
    """A Target from SVG text: the first path (else shape), transforms and units applied, y up."""
    import svgelements as se

    from mechhw.design.curves import resample

    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise InputError(source, f"line {e.position[0]}", f"not valid SVG/XML: {e}") from None
    for el in root.iter():
        if el.tag.rsplit("}", 1)[-1] == "path" and not _PATH_CHARS.fullmatch(el.get("d", "")):
            raise InputError(source, "path d", "not an SVG path (unexpected characters)")
    try:
        svg = se.SVG.parse(io.StringIO(text), reify=True)
    except (ValueError, IndexError, TypeError) as e:
        raise InputError(source, "", f"cannot read the SVG: {e}") from None
    shapes = [e for e in svg.elements() if isinstance(e, se.Shape) and not isinstance(e, se.SVG)]
    paths = [e for e in shapes if isinstance(e, se.Path)]
    if not shapes:
        raise InputError(source, "path", "no <path d=...> or shape element in the SVG")
    chosen = paths[0] if paths else shapes[0]
    tag = type(chosen).__name__.lower()
    el_id = chosen.values.get("id") if chosen.values else None
    where = f"<{tag}{f' id={el_id!r}' if el_id else ''}>"
    path = se.Path(chosen)
    path.reify()  # a shape keeps a transform it cannot bake in (e.g. a skewed circle)
    raw = _outline(path, source)
    raw = raw * _mm_per_unit(root, getattr(svg, "width", 0.0)) * np.array([1.0, -1.0])
    closed = np.vstack([raw, raw[:1]])
    if not np.isfinite(raw).all() or np.linalg.norm(np.diff(closed, axis=0), axis=1).sum() <= 1e-9 * max(
            1.0, float(np.abs(raw).max())):
        raise InputError(source, "points", f"{where} has zero length (all its points coincide)")
    n_shapes = len(shapes)
    note = where + (f", the first of {n_shapes} shapes ({len(paths)} paths)" if n_shapes > 1 else "")
    t = validate(resample(raw, SVG_POINTS), None, source)
    return Target(t.points, None, source, note)


def load_target(path) -> Target:
    """A Target from a ``.csv`` or ``.svg`` file (by extension; anything else is read as CSV)."""
    if str(path).lower().endswith(".svg"):
        return parse_svg(read_text(path), str(path))
    return parse_csv(read_text(path), str(path))
