"""Pictures of a built design: the parts over one cycle (GIF) and the layer stack at phase 0 (PNG).

Parts are drawn from their 2-D sections (``Part.section``, the plate outline in the print
frame) placed by their 3x4 placements, seen along the motion plane's normal, coloured by
layer; pins, caps and shafts are drawn as dots. Lengths mm.
"""

from __future__ import annotations

import io

import numpy as np

from mechhw.render.figure import figure, png, rgba

__all__ = ["parts_gif", "layers_png", "part_polygons"]


def part_polygons(parts) -> list[list[np.ndarray]]:
    """Closed outlines (k, 2) mm in the print frame of every part (empty for pins and caps)."""
    out = []
    for p in parts.parts:
        if p.section is None:
            out.append([])
            continue
        out.append([np.asarray(c, float) for c in p.section.to_polygons() if len(c) >= 3])
    return out


def _placed(polys: list[np.ndarray], M: np.ndarray) -> list[np.ndarray]:
    """Outlines (k, 2) moved by the placement M (4, 4), projected on xy."""
    return [c @ M[:2, :2].T + M[:2, 3] for c in polys]


def _extent(polys, place: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pts = [place[..., :2, 3].reshape(-1, 2)]
    for t in range(0, len(place), max(1, len(place) // 12)):
        for i, pl in enumerate(polys):
            pts += _placed(pl, place[t, i])
    allp = np.vstack(pts)
    return allp.min(0), allp.max(0)


def _draw(ax, plist, polys, M: np.ndarray, lo, hi, title: str) -> None:
    from matplotlib.collections import PolyCollection

    pad = 0.05 * float((hi - lo).max()) + 2.0
    ax.clear()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=9)
    order = np.argsort([M[i, 2, 3] for i in range(len(plist))], kind="stable")  # bottom first
    verts, faces, dots = [], [], []
    for i in order:
        p = plist[i]
        if not polys[i]:
            dots.append(M[i, :2, 3])
            continue
        colour = (0.7, 0.7, 0.7, 0.6) if p.layer is None else (*_rgb(p.layer), 0.55)
        for r in _placed(polys[i], M[i]):
            area = 0.5 * np.sum(r[:, 0] * np.roll(r[:, 1], -1) - np.roll(r[:, 0], -1) * r[:, 1])
            verts.append(r)
            faces.append((1.0, 1.0, 1.0, 1.0) if area < 0 else colour)  # holes drawn white over their part
    ax.add_collection(PolyCollection(verts, facecolors=faces, edgecolors="0.2", linewidths=0.5), autolim=False)
    if dots:
        d = np.array(dots)
        ax.plot(d[:, 0], d[:, 1], ".", color="0.15", ms=3)


def _rgb(k: int) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    return to_rgb(f"C{k % 10}")


def parts_gif(parts, phases: np.ndarray, place: np.ndarray, name: str, frames: int = 36, fps: int = 12) -> bytes:
    """GIF bytes of the parts over one cycle: ``place`` (T, P, 4, 4) mm at ``phases`` (T,) rev,
    ``frames`` of them evenly spaced."""
    from PIL import Image

    polys = part_polygons(parts)
    lo, hi = _extent(polys, place)
    ks = np.linspace(0, len(phases), min(frames, len(phases)), endpoint=False).astype(int)
    fig = figure(figsize=(5, 4.5), dpi=80)
    ax = fig.subplots()
    images = []
    for k in ks:
        _draw(ax, parts.parts, polys, place[k], lo, hi, f"{name}  t = {phases[k]:.2f}")
        images.append(Image.fromarray(rgba(fig)[..., :3]))
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=int(round(1000 / fps)),
                   loop=0)
    return buf.getvalue()


def layers_png(parts, place0: np.ndarray, name: str) -> bytes:
    """PNG bytes: one panel per layer (and one for the walls) of the parts at phase 0, ``place0`` (P, 4, 4)."""
    polys = part_polygons(parts)
    lo, hi = _extent(polys, place0[None])
    m = len(parts.layer_thickness)
    walls = [i for i, p in enumerate(parts.parts) if p.kind == "wall"]
    panels = [(f"layer {k}", [i for i, p in enumerate(parts.parts) if p.layer == k]) for k in range(m)]
    if walls:
        panels.append(("support walls", walls))
    cols = min(4, len(panels))
    rows = -(-len(panels) // cols)
    fig = figure(figsize=(3 * cols, 3 * rows), dpi=80)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax, (title, idx) in zip(axes, panels):
        _draw(ax, [parts.parts[i] for i in idx], [polys[i] for i in idx], place0[idx], lo, hi, f"{name}: {title}")
    for ax in axes[len(panels):]:
        ax.set_axis_off()
    return png(fig)
