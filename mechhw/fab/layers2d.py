"""Laser-cut outlines per physical layer: ``layers.svg`` and ``layers.dxf`` (paper Sec. 6.4).

Each layer of the mechanism (``layer_0``, ``layer_1``, ...) and each support wall
(``wall_NAME``) is one SVG group / DXF layer holding the closed outlines (outer contours
and holes) of its plates at the given placement (phase 0). The layers are laid side by
side along x, ``SPACING`` mm apart, so each is a sheet to cut; pins and caps are not
cut. Units mm; the SVG's y axis points up like the design's (flipped on writing).
"""

from __future__ import annotations

import io
import re
from xml.sax.saxutils import quoteattr

import numpy as np

from mechhw.errors import require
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
    """SVG text: one Inkscape layer group per cutting layer, one closed <polygon> per contour (mm)."""
    sheets = layer_outlines(parts, place)
    allp = np.concatenate([p for v in sheets.values() for _, p in v]) if sheets else np.zeros((1, 2))
    W = float(allp[:, 0].max()) + 2 * SPACING
    H = float(allp[:, 1].max()) + 2 * SPACING
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<svg xmlns="http://www.w3.org/2000/svg" xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape" '
           f'width="{W:.3f}mm" height="{H:.3f}mm" viewBox="0 0 {W:.3f} {H:.3f}">']
    for name, polys in sheets.items():
        out.append(f'  <g id="{name}" inkscape:label="{name}" inkscape:groupmode="layer">')
        for pn, p in polys:
            pts = " ".join(f"{x + SPACING:.4f},{H - SPACING - y:.4f}" for x, y in p)
            out.append(f'    <polygon data-part={quoteattr(pn)} points="{pts}" fill="none" stroke="#ff0000" '
                       'stroke-width="0.1"/>')
        out.append("  </g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


def layers_dxf(parts: PartSet, place: np.ndarray) -> str:
    """DXF (R2010, units mm) text: one DXF layer per cutting layer, one closed LWPOLYLINE per contour."""
    ezdxf = require("ezdxf", "fab")
    from ezdxf import units

    doc = ezdxf.new("R2010")
    doc.units = units.MM
    msp = doc.modelspace()
    for k, (name, polys) in enumerate(layer_outlines(parts, place).items()):
        doc.layers.add(name, color=1 + k % 255)
        for _, p in polys:
            msp.add_lwpolyline([tuple(map(float, v)) for v in p], close=True, dxfattribs={"layer": name})
    buf = io.StringIO()
    doc.write(buf)
    return buf.getvalue()
