"""Where each part is over the cycle: 3x4 placements from trajectory states, and ``motion.csv``."""

from __future__ import annotations

import io

import numpy as np

from mechhw.fab.parts import PartSet

MOTION_COLUMNS = ["phase", "part"] + [f"m{i}{j}" for i in range(3) for j in range(4)]


def pose_matrices(states: np.ndarray) -> np.ndarray:
    """Homogeneous poses (..., 4, 4) from component states (..., 6): (x, y, z) mm, R = Rx(g) Ry(b) Rz(a)."""
    s = np.asarray(states, float)
    g, b, a = s[..., 3], s[..., 4], s[..., 5]
    cg, sg, cb, sb, ca, sa = np.cos(g), np.sin(g), np.cos(b), np.sin(b), np.cos(a), np.sin(a)
    out = np.zeros(s.shape[:-1] + (4, 4))
    # rows of Rx(g) @ Ry(b) @ Rz(a), written out
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = cb * ca, -cb * sa, sb
    out[..., 1, 0] = sg * sb * ca + cg * sa
    out[..., 1, 1] = -sg * sb * sa + cg * ca
    out[..., 1, 2] = -sg * cb
    out[..., 2, 0] = -cg * sb * ca + sg * sa
    out[..., 2, 1] = cg * sb * sa + sg * ca
    out[..., 2, 2] = cg * cb
    out[..., :3, 3] = s[..., :3]
    out[..., 3, 3] = 1.0
    return out


def placements(parts: PartSet, comp_names: list[str], states: np.ndarray) -> np.ndarray:
    """Placement (T, P, 4, 4) of every part's print frame in the world, mm.

    comp_names: the trajectory's component order; states: (T, N, 6) in that order.
    """
    states = np.asarray(states, float)
    T = states.shape[0]
    poses = pose_matrices(states)  # (T, N, 4, 4)
    local = np.stack([p.local for p in parts.parts])  # (P, 4, 4)
    idx = np.array([comp_names.index(p.component) if p.component is not None else -1 for p in parts.parts])
    base = np.broadcast_to(np.eye(4), (T, len(idx), 4, 4)).copy()
    moving = idx >= 0
    base[:, moving] = poses[:, idx[moving]]
    return base @ local[None]


def motion_csv(parts: PartSet, phases: np.ndarray, place: np.ndarray) -> str:
    """The ``motion.csv`` text: one row per (phase, part), the row-major 3x4 placement in mm.

    phases: (T,) input revolutions; place: (T, P, 4, 4) from ``placements``.
    """
    T, P = place.shape[:2]
    names = np.array(parts.names(), dtype=object)
    flat = place[:, :, :3, :].reshape(T * P, 12)
    ph = np.repeat(np.asarray(phases, float), P)
    buf = io.StringIO()
    buf.write(",".join(MOTION_COLUMNS) + "\n")
    row = "%.6f,%s," + ",".join(["%.6f"] * 12) + "\n"
    for t, name, m in zip(ph, np.tile(names, T), flat.tolist()):
        buf.write(row % (t, name, *m))
    return buf.getvalue()


def read_motion_csv(text: str) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Parse ``motion.csv`` text back: phases (T,), part names (P,), placements (T, P, 4, 4)."""
    lines = text.strip("\n").split("\n")
    if lines[0].split(",") != MOTION_COLUMNS:
        raise ValueError(f"motion.csv: header must be {','.join(MOTION_COLUMNS)}")
    rows = [ln.split(",") for ln in lines[1:]]
    phases, names = [], []
    for r in rows:
        if not phases or float(r[0]) != phases[-1]:
            phases.append(float(r[0]))
        if len(phases) == 1:
            names.append(r[1])
    vals = np.array([[float(x) for x in r[2:]] for r in rows]).reshape(len(phases), len(names), 3, 4)
    out = np.zeros((len(phases), len(names), 4, 4))
    out[:, :, :3, :] = vals
    out[:, :, 3, 3] = 1.0
    return np.array(phases), names, out
