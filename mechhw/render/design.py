"""Pictures of a designed character: design.png (phase 0, targets and traced curves) and cycle.gif."""

from __future__ import annotations

import io

import numpy as np

from mechhw.render.figure import figure, png, rgba
from mechhw.render.trace import component_segments, draw_segments

__all__ = ["cycle_gif", "design_png"]


def _outlines(design, tr, k: int) -> list[np.ndarray]:
    """World outlines (n_i, 2) mm of the character's parts at phase index k."""
    names = tr.model.comp_names
    out = []
    for part in design.character.parts:
        s = tr.states[k, names.index(part.name)]
        c, sn = np.cos(s[5]), np.sin(s[5])
        o = part.outline
        out.append(np.stack([c * o[:, 0] - sn * o[:, 1] + s[0], sn * o[:, 0] + c * o[:, 1] + s[1]], 1))
    return out


def _gear_circles(design, tr, k: int):
    names = tr.model.comp_names
    for g in design.gears:
        if g["name"] in names:
            s = tr.states[k, names.index(g["name"])]
            r = g.get("radius") or g["module"] * g["teeth"] / 2
            yield s[:2], r, s[5], g.get("role", "")


def _draw(ax, design, tr, k: int, targets: bool, lw=2.0) -> None:
    parts = {p.name for p in design.character.parts}
    names = tr.model.comp_names
    segs = component_segments(tr, k)
    gears = {g["name"] for g in design.gears}
    mech = [s if names[i] not in parts and names[i] not in gears else np.zeros((0, 2)) for i, s in enumerate(segs)]
    for o in _outlines(design, tr, k):
        ax.fill(o[:, 0], o[:, 1], color="#f2c98a", alpha=0.55, lw=1.0, ec="#8a5a1c")
    th = np.linspace(0, 2 * np.pi, 49)
    for c, r, a, role in _gear_circles(design, tr, k):
        col = {"input": "C3", "timing": "C4"}.get(role, "C0")
        ax.plot(c[0] + r * np.cos(th), c[1] + r * np.sin(th), color=col, lw=0.8, alpha=0.7)
        ax.plot([c[0], c[0] + r * np.cos(a)], [c[1], c[1] + r * np.sin(a)], color=col, lw=0.8, alpha=0.7)
    draw_segments(ax, mech, set(tr.model.fixed_comps.tolist()), lw=lw, ms=3, color="0.3")
    for j, cd in enumerate(design.curves):
        x = tr.markers[:, j]
        if targets:
            t = np.vstack([cd.actuation.curve, cd.actuation.curve[:1]])
            ax.plot(t[:, 0], t[:, 1], "--", color=f"C{j + 1}", lw=1.2, label=f"{cd.actuation.name} target")
            b = cd.gearbox
            ax.add_patch(_rect(b, f"C{j + 1}"))
        ax.plot(x[:, 0], x[:, 1], color=f"C{j + 1}", lw=1.6, alpha=0.8,
                label=f"{cd.actuation.name}: {cd.type} ({cd.rms:.1f} mm rms)" if targets else None)
        ax.plot(*x[k, :2], "o", color=f"C{j + 1}", ms=4)


def _rect(box, color):
    from matplotlib.patches import Rectangle

    return Rectangle(tuple(box.lo), box.size[0], box.size[1], fill=False, ls=":", lw=0.8, ec=color)


def _limits(design, tr, frames) -> tuple[np.ndarray, np.ndarray]:
    pts = [tr.markers[..., :2].reshape(-1, 2)]
    for k in frames:
        pts += _outlines(design, tr, k) + [s for s in component_segments(tr, k) if len(s)]
    pts += [np.array([c + r, c - r]) for c, r, _, _ in _gear_circles(design, tr, 0)]
    p = np.vstack(pts)
    return p.min(0), p.max(0)


def design_png(design, tr) -> bytes:
    """The character and its mechanisms at phase 0, every target (dashed) and traced curve, as PNG."""
    fig = figure(figsize=(7.5, 7), dpi=110)
    ax = fig.subplots()
    _draw(ax, design, tr, 0, True)
    lo, hi = _limits(design, tr, [0])
    pad = 0.05 * (hi - lo).max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(f"{design.character.name}: {len(design.curves)} mechanisms, {len(design.gears)} gears, phase 0")
    ax.legend(fontsize=6, loc="best", framealpha=0.6)
    return png(fig)


def cycle_gif(design, tr, frames: int = 30, fps: int = 12) -> bytes:
    """GIF bytes of one input cycle: the character, its mechanisms and gears moving."""
    from PIL import Image

    ks = np.linspace(0, len(tr.phases), frames, endpoint=False).astype(int)
    lo, hi = _limits(design, tr, ks)
    pad = 0.05 * (hi - lo).max()
    fig = figure(figsize=(5, 5), dpi=72)
    ax = fig.subplots()
    images = []
    for k in ks:
        ax.clear()
        _draw(ax, design, tr, int(k), False, lw=1.5)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.set_title(f"{design.character.name}  t = {tr.phases[k]:.2f}", fontsize=9)
        images.append(Image.fromarray(rgba(fig)[..., :3]))
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    return buf.getvalue()
