"""Figures and animations: PNG and GIF bytes, frame count and timing as asked, drawn off-screen."""

import io
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from mechhw.design.solver import simulate
from mechhw.files.assembly import load_assembly
from mechhw.render.animation import cycle_gif
from mechhw.render.trace import component_segments, trace_png

FOURBAR = Path(__file__).resolve().parents[2] / "mechhw" / "examples" / "fourbar.toml"


def test_gif_has_the_frames_and_timing_asked_for():
    tr = simulate(load_assembly(FOURBAR), steps=48)
    gif = cycle_gif(tr, frames=12, fps=10)
    im = Image.open(io.BytesIO(gif))
    assert im.format == "GIF" and im.n_frames == 12 and im.info["duration"] == 100 and im.info["loop"] == 0


def test_rendering_never_loads_pyplot():
    """Agg figures only: no pyplot state (checked in a fresh interpreter)."""
    code = ("import sys; from mechhw.design.solver import simulate; from mechhw.files.assembly import load_assembly; "
            "from mechhw.render.animation import cycle_gif; from mechhw.render.trace import trace_png; "
            f"tr = simulate(load_assembly({str(FOURBAR)!r}), steps=8); trace_png(tr); cycle_gif(tr, frames=2); "
            "print('matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "False", out.stdout + out.stderr


def test_trace_png_and_segments_are_the_drawn_pose():
    tr = simulate(load_assembly(FOURBAR), steps=8)
    png = trace_png(tr)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and Image.open(io.BytesIO(png)).size == (660, 550)
    segs = component_segments(tr, 0)
    # at phase 0 every component sits where the file draws it (the drawn pose is phase 0)
    asm = load_assembly(FOURBAR)
    for c, seg in zip(asm.components, segs):
        want = np.array([p[:2] for p in c.points.values()])
        np.testing.assert_allclose(np.sort(seg, axis=0), np.sort(want, axis=0), atol=1e-6)
