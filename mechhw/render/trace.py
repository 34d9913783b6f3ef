"""Pictures of a simulated assembly: its links at one phase and the paths its markers trace."""

from __future__ import annotations

import numpy as np

from mechhw.design.sweep import model_points
from mechhw.render.figure import figure, png

__all__ = ["component_segments", "draw_assembly", "trace_png"]


def component_segments(tr, k: int = 0) -> list[np.ndarray]:
    """Per component, its points in world xy (n_i, 2) mm at phase index k of trajectory ``tr``."""
    m = tr.model
    w = model_points(m, tr.states[k][None])[0, :, :2]  # (P, 2)
    return [w[m.point_comp == i] for i in range(m.n_comp)]


def draw_segments(ax, segs: list[np.ndarray], fixed: set, lw: float = 2.5, ms: float = 4, color="0.35") -> None:
    """Fixed components as black triangles, moving ones as polygons through their points."""
    for i, pts in enumerate(segs):
        if not len(pts):
            continue
        if i in fixed:
            ax.plot(pts[:, 0], pts[:, 1], "k^", ms=ms + 3)
            continue
        poly = np.vstack([pts, pts[:1]]) if len(pts) > 2 else pts
        ax.plot(poly[:, 0], poly[:, 1], "-o", color=color, lw=lw, ms=ms, alpha=0.8)


def draw_assembly(ax, tr, k: int) -> None:
    """Draw trajectory ``tr``'s components at phase index k (xy projection) into ``ax``."""
    draw_segments(ax, component_segments(tr, k), set(tr.model.fixed_comps.tolist()))


def trace_png(tr, title: str | None = None) -> bytes:
    """The marker curves over the cycle and the assembly drawn at phase 0, as PNG bytes."""
    fig = figure(figsize=(6, 5), dpi=110)
    ax = fig.subplots()
    draw_assembly(ax, tr, 0)
    for j, name in enumerate(tr.model.marker_names):
        c = tr.markers[:, j]
        ax.plot(np.r_[c[:, 0], c[:1, 0]], np.r_[c[:, 1], c[:1, 1]], lw=1.6, label=f"marker {name}")
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title or f"{tr.model.name}: marker paths, assembly at phase 0")
    if tr.model.marker_names:
        ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    return png(fig)
