"""World points and outlines of every component over a cycle, from solved states.

The one place that turns states (x, y, z, gamma, beta, alpha) into world coordinates:
markers, centres of mass, drawings, swept areas, collision tests and supports all go
through :func:`world_points`. Lengths mm, angles rad. A state's rotation is
``R = Rx(gamma) Ry(beta) Rz(alpha)`` (``constraints.Spatial.rotations``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mechhw.design.constraints import Spatial


def _lead(local: np.ndarray, ndim: int) -> np.ndarray:
    """Local points (B, K, 3) -> (B, 1, ..., K, 3) against states with ``ndim`` axes."""
    extra = ndim - 3
    return local.reshape(local.shape[:1] + (1,) * extra + local.shape[1:]) if extra > 0 else local


def rotations(states: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., N, 3, 3) of plain states (..., N, 6)."""
    return Spatial.rotations(states)[0]


def world_points(states: np.ndarray, comp: np.ndarray, local: np.ndarray, planar: bool = False,
                 R: np.ndarray | None = None) -> np.ndarray:
    """World positions (B, ..., K, 3) mm of local points on components.

    states (B, ..., N, 6) plain states; comp (K,) component of each point; local (B, K, 3)
    mm, or (K, 3) shared by every member. ``planar``: every state has gamma = beta = 0, so
    only the rotation about z is applied (exact there, and cheaper). ``R`` (B, ..., N, 3, 3):
    the states' rotations if already known.
    """
    comp = np.asarray(comp, int)
    local = np.asarray(local, float)
    if local.ndim == 2:
        local = np.broadcast_to(local, (states.shape[0],) + local.shape)
    if not len(comp):
        return np.zeros(states.shape[:-2] + (0, 3))
    S = states[..., comp, :]
    x = _lead(local, states.ndim)
    if planar and R is None:
        c, s = np.cos(S[..., 5]), np.sin(S[..., 5])
        return np.stack([S[..., 0] + c * x[..., 0] - s * x[..., 1], S[..., 1] + s * x[..., 0] + c * x[..., 1],
                         S[..., 2] + x[..., 2]], -1)
    Rk = rotations(S) if R is None else R[..., comp, :, :]
    return S[..., :3] + np.einsum("...ij,...j->...i", Rk, np.broadcast_to(x, Rk.shape[:-1]))


def model_points(model, states: np.ndarray, params=None) -> np.ndarray:
    """World positions (B, ..., P, 3) mm of every referenced point of ``model``
    (``model.point_names`` order) from states (B, ..., N, 6); ``params`` default model's."""
    p = params if params is not None else model.params
    return world_points(states, model.point_comp, p.points, model.planar)


def marker_points(model, states: np.ndarray, params=None) -> np.ndarray:
    """World positions (B, ..., M, 3) mm of the markers from states (B, ..., N, 6)."""
    p = params if params is not None else model.params
    mp = model.marker_point
    return world_points(states, model.point_comp[mp], p.points[:, mp], model.planar)


def centres_of_mass(model, states: np.ndarray, R: np.ndarray | None = None) -> np.ndarray:
    """World centres of mass (B, ..., N, 3) mm of every component from states (B, ..., N, 6)."""
    return world_points(states, np.arange(model.n_comp), model.params.com, R=R)


def _cross(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def outline_local(points: np.ndarray) -> np.ndarray:
    """Convex outline (h, 2) in the local xy plane of one component's points (n, 3), mm.

    Counter-clockwise, no repeated first vertex; collinear points give their two ends, one
    point gives itself, none gives (0, 2).
    """
    xy = np.unique(np.asarray(points, float)[:, :2], axis=0)  # sorted by x, then y
    if len(xy) < 3:
        return xy

    def half(pts):
        out: list[np.ndarray] = []
        for q in pts:
            while len(out) >= 2 and _cross(out[-1] - out[-2], q - out[-2]) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(xy), half(xy[::-1])
    hull = np.array(lower[:-1] + upper[:-1])
    return hull


@dataclasses.dataclass
class Sweep:
    """Every referenced point of an assembly over a cycle, grouped by component.

    ``points`` (T, P, 3) mm in ``model.point_names`` order; ``point_comp`` (P,) component
    of each; ``names`` the component names (N,).
    """

    names: list[str]
    points: np.ndarray
    point_comp: np.ndarray
    phases: np.ndarray  # (T,) revolutions
    outlines_local: list[np.ndarray]  # per component (h_i, 2), local xy, CCW
    states: np.ndarray  # (T, N, 6)

    def component(self, name_or_index) -> np.ndarray:
        """World positions (T, n_i, 3) mm of one component's referenced points."""
        i = self.names.index(name_or_index) if isinstance(name_or_index, str) else int(name_or_index)
        return self.points[:, self.point_comp == i]

    def outline(self, name_or_index) -> np.ndarray:
        """World xy outline (T, h_i, 2) mm of one component at every phase (its local convex
        outline carried by the component's pose)."""
        i = self.names.index(name_or_index) if isinstance(name_or_index, str) else int(name_or_index)
        loc = self.outlines_local[i]
        local3 = np.concatenate([loc, np.zeros((len(loc), 1))], 1)
        w = world_points(self.states[None], np.full(len(loc), i), local3[None])[0]
        return w[..., :2]

    def extent(self) -> np.ndarray:
        """Bounding box (4,) = (xmin, ymin, xmax, ymax) mm of every point over the cycle."""
        xy = self.points[..., :2].reshape(-1, 2)
        return np.concatenate([xy.min(0), xy.max(0)])


def sweep(traj) -> Sweep:
    """The :class:`Sweep` of a solved trajectory (``solver.Trajectory``, batch member)."""
    m = traj.model
    pts = model_points(m, traj.states[None], m.params.take([0]))[0]
    local = m.params.points[0]
    outlines = [outline_local(local[m.point_comp == i]) for i in range(m.n_comp)]
    return Sweep(list(m.comp_names), pts, m.point_comp.copy(), np.asarray(traj.phases, float), outlines,
                 traj.states)
