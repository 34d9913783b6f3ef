"""Matplotlib figures rendered off-screen (Agg, no pyplot state) and turned into PNG bytes."""

from __future__ import annotations

import io

__all__ = ["figure", "png", "rgba"]


def figure(**kw):
    """A new Agg-backed Figure (kwargs as ``matplotlib.figure.Figure``)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def png(fig) -> bytes:
    """The figure as PNG bytes, laid out tight."""
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def rgba(fig):
    """The figure drawn as an RGBA image (H, W, 4) uint8."""
    import numpy as np

    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba()).copy()
