"""Gear output files: pitch.csv, gears.svg and gears.json of a non-circular pair (docs/gears.md).

Only text is built here; the job writes it with ``mechhw.files.atomic.write_all``.
"""

from __future__ import annotations

import json

import numpy as np

PITCH_ROWS = 720


def pitch_csv(alpha, r1, f, r2) -> str:
    """pitch.csv text: columns alpha,r1,f,r2 (alpha and f in rev, radii mm), one row per sample."""
    rows = np.stack([np.ravel(alpha), np.ravel(r1), np.ravel(f), np.ravel(r2)], -1)
    return "alpha,r1,f,r2\n" + "".join(f"{a:.6f},{x:.6f},{b:.9f},{y:.6f}\n" for a, x, b, y in rows)


def _path(xy: np.ndarray) -> str:
    pts = " L ".join(f"{x:.4f},{y:.4f}" for x, y in xy)
    return f"M {pts} Z"


def gears_svg(outline1: np.ndarray, outline2: np.ndarray, center2, pitch1=None, pitch2=None, title: str = "") -> str:
    """gears.svg text: two outlines (n, 2) in mm, gear 1 about the origin and gear 2 about ``center2``,
    y up, with their pitch curves dashed and a mark at each axis. 1 SVG user unit = 1 mm."""
    c2 = np.asarray(center2, float)[:2]
    o2 = outline2 + c2
    allp = np.vstack([outline1, o2])
    lo, hi = allp.min(0) - 5, allp.max(0) + 5
    w, h = hi - lo
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:.3f}mm" height="{h:.3f}mm" '
             f'viewBox="{lo[0]:.3f} {-hi[1]:.3f} {w:.3f} {h:.3f}">']
    if title:
        parts.append(f"<title>{title}</title>")
    parts.append('<g transform="scale(1,-1)" fill="none" stroke-width="0.2">')
    parts.append(f'<path id="gear1" d="{_path(outline1)}" stroke="#1f77b4"/>')
    parts.append(f'<path id="gear2" d="{_path(o2)}" stroke="#d62728"/>')
    for k, p in enumerate((pitch1, pitch2)):
        if p is not None:
            p = p + (c2 if k else 0)
            parts.append(f'<path id="pitch{k + 1}" d="{_path(p)}" stroke="#888" stroke-dasharray="1,1"/>')
    for c in ((0.0, 0.0), c2):
        parts.append(f'<circle cx="{c[0]:.4f}" cy="{c[1]:.4f}" r="1" stroke="#000"/>')
    parts.append("</g></svg>")
    return "\n".join(parts) + "\n"


def gears_json(info: dict) -> str:
    """gears.json text (sorted keys, 2-space indent; NaN/inf are not allowed)."""
    return json.dumps(info, indent=2, sort_keys=True, allow_nan=False) + "\n"
