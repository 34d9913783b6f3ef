"""A GIF of one cycle: the assembly moving and the marker paths it traces (Agg frames, Pillow)."""

from __future__ import annotations

import io

import numpy as np

from mechhw.render.figure import figure, rgba
from mechhw.render.trace import component_segments, draw_segments

__all__ = ["cycle_gif"]


def cycle_gif(tr, frames: int = 36, fps: int = 12) -> bytes:
    """GIF bytes of ``frames`` evenly spaced phases of trajectory ``tr``, looping, at ``fps``."""
    from PIL import Image

    T = len(tr.phases)
    ks = np.linspace(0, T, frames, endpoint=False).astype(int)
    segs = [component_segments(tr, k) for k in ks]
    allpts = np.vstack([np.vstack([s for s in f if len(s)]) for f in segs] + [tr.markers[..., :2].reshape(-1, 2)])
    lo, hi = allpts.min(0), allpts.max(0)
    pad = 0.08 * (hi - lo).max() + 1.0
    fixed = set(tr.model.fixed_comps.tolist())
    fig = figure(figsize=(4.5, 4), dpi=80)
    ax = fig.subplots()
    images = []
    for n, k in enumerate(ks):
        ax.clear()
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_title(f"{tr.model.name}  t = {tr.phases[k]:.2f}")
        for j in range(tr.markers.shape[1]):
            c = tr.markers[:, j]
            ax.plot(c[:, 0], c[:, 1], lw=1, color=f"C{j}", alpha=0.6)
            ax.plot(*c[k, :2], "o", color=f"C{j}")
        draw_segments(ax, segs[n], fixed, lw=2, ms=3, color="0.3")
        images.append(Image.fromarray(rgba(fig)[..., :3]))
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=int(round(1000 / fps)),
                   loop=0)
    return buf.getvalue()
