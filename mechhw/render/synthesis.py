"""The synthesis picture: target points over the traced curves of the candidates."""

from __future__ import annotations

import numpy as np

from mechhw.render.figure import figure, png
from mechhw.render.trace import draw_assembly

__all__ = ["match_png"]


def match_png(res, target_points, assembly=None, tr=None) -> bytes:
    """PNG bytes: target points (m, 2) mm over each candidate's traced curve (best bold) and,
    if given, the best placed ``assembly`` drawn from its trajectory ``tr`` at phase index 0
    (xy projection, gears with their pitch circles)."""
    fig = figure(figsize=(6.4, 5.2), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    if assembly is not None and tr is not None:
        draw_assembly(ax, tr, 0)
        a = np.linspace(0, 2 * np.pi, 73)
        for c in assembly.components:
            if "pitch" in c.points and "O" in c.points:
                o = tr.state(c.name)[0, :2]
                r = float(np.linalg.norm(c.points["pitch"] - c.points["O"]))
                ax.plot(o[0] + r * np.cos(a), o[1] + r * np.sin(a), color="0.45", lw=1.0)
    for k, c in reversed(list(enumerate(res.candidates))):
        curve = c.result.curve if c.result is not None else c.match.curve
        cc = np.vstack([curve, curve[:1]])
        best = k == 0
        ax.plot(cc[:, 0], cc[:, 1], lw=2.2 if best else 1.0, alpha=1.0 if best else 0.6, zorder=3 if best else 2,
                label=f"{'best: ' if best else ''}{c.type} (rms {c.rms:.2f} mm)")
    t = np.asarray(target_points)
    ax.plot(*np.vstack([t, t[:1]]).T, ":", color="crimson", lw=0.8, zorder=4)
    ax.plot(t[:, 0], t[:, 1], "o", color="crimson", ms=4, zorder=5, label="target")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title("synthesized mechanisms: traced curves vs target")
    ax.legend(fontsize=7, loc="best")
    return png(fig)
