"""Laser-cut outlines per physical layer: ``layers.svg`` and ``layers.dxf`` (paper Sec. 6.4).

Each layer of the mechanism (``layer_0``, ``layer_1``, ...) and each support wall
(``wall_NAME``) is one SVG group / DXF layer holding the closed outlines (outer contours
and holes) of its plates at the given placement (phase 0). The layers are laid side by
side along x, ``SPACING`` mm apart, so each is a sheet to cut; pins and caps are not
cut. Units mm; the SVG's y axis points up like the design's (flipped on writing).
"""

from __future__ import annotations

import re

import numpy as np

from mechhw.fab import solids
from mechhw.fab.parts import PartSet

SPACING = 10.0  # mm between layer sheets


def layer_name(part) -> str | None:
    """The cutting layer of a part, or None for parts that are not cut (pins, caps)."""
    if part.section is None:
        return None
    if part.kind == "wall":
        return "wall_" + re.sub(r"[^A-Za-z0-9_-]+", "_", part.name.split(":", 1)[-1])
    return f"layer_{part.layer}"


def layer_outlines(parts: PartSet, place: np.ndarray) -> dict[str, list[tuple[str, np.ndarray]]]:
    """Layer name -> [(part name, closed contour (k, 2) mm in the sheet)], sheets side by side.

    place: (P, 4, 4) placements of the parts (their planar part is used).
    """
    raw: dict[str, list[tuple[str, np.ndarray]]] = {}
    for part, M in zip(parts.parts, place):
        name = layer_name(part)
        if name is None:
            continue
        for poly in solids.section_polygons(part.section):
            raw.setdefault(name, []).append((part.name, poly @ M[:2, :2].T + M[:2, 3]))
    order = sorted(raw, key=lambda n: (not n.startswith("layer_"), int(n[6:]) if n.startswith("layer_") else 0, n))
    out: dict[str, list[tuple[str, np.ndarray]]] = {}
    x = 0.0
    for name in order:
        allp = np.concatenate([p for _, p in raw[name]])
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        shift = np.array([x - lo[0], -lo[1]])
        out[name] = [(pn, p + shift) for pn, p in raw[name]]
        x += hi[0] - lo[0] + SPACING
    return out


def layers_svg(parts: PartSet, place: np.ndarray) -> str:
    """SVG text of the cutting sheets (see :func:`mechhw.files.cutting.sheets_svg`)."""
    from mechhw.files.cutting import sheets_svg

    return sheets_svg(layer_outlines(parts, place))


def layers_dxf(parts: PartSet, place: np.ndarray) -> str:
    """DXF text of the cutting sheets (see :func:`mechhw.files.cutting.sheets_dxf`)."""
    from mechhw.files.cutting import sheets_dxf

    return sheets_dxf(layer_outlines(parts, place))
