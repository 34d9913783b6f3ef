"""Laser-cutting sheet formats: SVG and DXF text from per-layer outlines (mm).

``sheets`` is ``{layer name: [(part name, closed contour (k, 2) mm), ...]}``, as
:func:`mechhw.fab.layers2d.layer_outlines` lays them out side by side. One SVG group
(an Inkscape layer) / one DXF layer per entry; the SVG's y axis is flipped so it points up
like the design's.
"""

from __future__ import annotations

import io
from xml.sax.saxutils import quoteattr

import numpy as np

from mechhw.errors import require

MARGIN = 10.0  # mm around the sheets in the SVG


def sheets_svg(sheets: dict) -> str:
    """SVG text: one Inkscape layer group per cutting layer, one closed <polygon> per contour (mm)."""
    allp = np.concatenate([p for v in sheets.values() for _, p in v]) if sheets else np.zeros((1, 2))
    W = float(allp[:, 0].max()) + 2 * MARGIN
    H = float(allp[:, 1].max()) + 2 * MARGIN
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<svg xmlns="http://www.w3.org/2000/svg" xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape" '
           f'width="{W:.3f}mm" height="{H:.3f}mm" viewBox="0 0 {W:.3f} {H:.3f}">']
    for name, polys in sheets.items():
        out.append(f'  <g id="{name}" inkscape:label="{name}" inkscape:groupmode="layer">')
        for pn, p in polys:
            pts = " ".join(f"{x + MARGIN:.4f},{H - MARGIN - y:.4f}" for x, y in p)
            out.append(f'    <polygon data-part={quoteattr(pn)} points="{pts}" fill="none" stroke="#ff0000" '
                       'stroke-width="0.1"/>')
        out.append("  </g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


def sheets_dxf(sheets: dict) -> str:
    """DXF (R2010, units mm) text: one DXF layer per cutting layer, one closed LWPOLYLINE per contour."""
    ezdxf = require("ezdxf", "fab")
    from ezdxf import units

    doc = ezdxf.new("R2010")
    doc.units = units.MM
    msp = doc.modelspace()
    for k, (name, polys) in enumerate(sheets.items()):
        doc.layers.add(name, color=1 + k % 255)
        for _, p in polys:
            msp.add_lwpolyline([tuple(map(float, v)) for v in p], close=True, dxfattribs={"layer": name})
    buf = io.StringIO()
    doc.write(buf)
    return buf.getvalue()
