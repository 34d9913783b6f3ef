"""Tracing a mechanism's marker and pairing its curve with a target (paper Sec. 4.2), and the
small dense numerics of the optimizer (the trust-region run, variable scales and bounds).

Distances of target points to a closed traced curve, and the three correspondences the
optimizer alternates with: equal arc length (with the best start offset and direction),
each target point's closest point, and the best common phase shift of a timed target.
Curves are (n, d) mm sampled at phases k/n of the input; phases are in revolutions.
"""

from __future__ import annotations

import contextlib
import ctypes
import sys
from typing import Callable

import numpy as np
from scipy.optimize import least_squares

from mechhw.design.assembly import Assembly
from mechhw.design.model import compile_assembly
from mechhw.design.solver import cycle_phases, solve
from mechhw.errors import AssemblyError, MechhwError

N_DENSE = 720  # phases of the traced curve for the reported errors
N_CORR = 240  # phases of the traced curve for the correspondence steps


class Infeasible(MechhwError):
    """Parameters whose mechanism does not assemble or move over a whole cycle."""

    exit_code = 3


def trace(build: Callable[[np.ndarray], Assembly], p, marker: str = "P", phases=None, steps: int = N_DENSE):
    """The marker path (T, 3) mm of ``build(p)`` at ``phases`` (default k/steps); AssemblyError
    if it does not move over them."""
    model = compile_assembly(build(np.asarray(p, float)))
    t = cycle_phases(steps) if phases is None else np.asarray(phases, float)
    order = np.argsort(t, kind="stable")
    res = solve(model, t[order], check_rank=False)
    tr = res.member(0)
    out = np.empty((len(t), 3))
    out[order] = tr.markers[:, model.marker_names.index(marker)]
    return out


def _segment_projection(curve: np.ndarray, pts: np.ndarray):
    """Closest points of pts (m, d) on the closed polyline curve (n, d): (distance (m,), segment
    index (m,), fraction (m,)), all pairs at once."""
    a = curve
    e = np.roll(curve, -1, axis=0) - a  # (n, d)
    ee = np.maximum((e * e).sum(1), 1e-300)
    w = pts[:, None, :] - a[None]  # (m, n, d)
    u = np.clip((w * e[None]).sum(-1) / ee[None], 0.0, 1.0)
    d2 = ((w - u[..., None] * e[None]) ** 2).sum(-1)
    k = np.argmin(d2, axis=1)
    rows = np.arange(len(pts))
    return np.sqrt(d2[rows, k]), k, u[rows, k]


def curve_distance(target, curve) -> np.ndarray:
    """Distance (m,) mm from each target point (m, d) to the closed polyline curve (n, d)."""
    return _segment_projection(np.asarray(curve, float), np.asarray(target, float))[0]


def interp_closed(curve: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """Points of the closed curve sampled at k/n, at arbitrary phases (...,) (linear)."""
    n = len(curve)
    x = np.mod(phases, 1.0) * n
    k = np.floor(x).astype(int) % n
    f = (x - np.floor(x))[..., None]
    return (1 - f) * curve[k] + f * curve[(k + 1) % n]


def _arc_fraction(c: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    return cum / max(seg.sum(), 1e-300)


def arc_correspondence(curve: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Phases (m,) pairing target points with the densely traced curve (n, d) at phases k/n:
    equal arc-length fractions, the best of all n start offsets and both directions."""
    n = len(curve)
    s_curve = _arc_fraction(curve)  # increasing in phase
    tau = _arc_fraction(target)
    s_ext = np.concatenate([s_curve, [1.0]])
    ph_ext = np.arange(n + 1) / n
    best, best_cost = None, np.inf
    for direction in (1.0, -1.0):
        arc = np.mod(direction * tau[None, :] + s_curve[:, None], 1.0)  # (n offsets, m)
        ph = np.interp(arc, s_ext, ph_ext)
        cost = ((interp_closed(curve, ph) - target[None]) ** 2).sum((1, 2))
        j = int(np.argmin(cost))
        if cost[j] < best_cost:
            best, best_cost = ph[j], cost[j]
    return best


def closest_correspondence(curve: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Phases (m,) of each target point's closest point on the traced curve (n, d) at k/n."""
    _, k, u = _segment_projection(curve, target)
    return np.mod((k + u) / len(curve), 1.0)


def best_shift(curve: np.ndarray, target: np.ndarray, phases: np.ndarray) -> float:
    """Phase shift (rev) minimizing sum |curve(phases + shift) - target|^2 over a grid of k/n,
    refined parabolically."""
    n = len(curve)
    sh = np.arange(n) / n
    cost = ((interp_closed(curve, phases[None, :] + sh[:, None]) - target[None]) ** 2).sum((1, 2))
    j = int(np.argmin(cost))
    c0, c1, c2 = cost[j - 1], cost[j], cost[(j + 1) % n]
    den = c0 - 2 * c1 + c2
    frac = 0.5 * (c0 - c2) / den if den > 0 else 0.0
    return float(np.mod(sh[j] + np.clip(frac, -0.5, 0.5) / n, 1.0))


def _trf(prob, theta_start, D, zlo, zhi, base, best, scale_F, maxiter, stop, report):
    """scipy least_squares (bounded trust region) on the scaled residuals of Eq. 2; ``stop()``
    ends it (time limit or cancel), ``report()`` is called after each evaluation."""
    norm = np.sqrt(prob.m * scale_F)  # residuals in units of the span, like F / span^2
    cache = {}
    last = {}

    def evaluate(z):
        key = z.tobytes()
        if key not in cache:
            th = theta_start + D * z
            if "r" in last and stop():  # out of time: a zero Jacobian ends the trust-region run
                return last["r"] / norm, np.zeros_like(last["J"])
            try:
                r, J = prob.residuals(th, base)
                f = 0.5 * float(r @ r) / prob.m
                if f < best["F"]:
                    best["F"], best["theta"] = f, th.copy()
                last["r"], last["J"] = r, J
                report()
                cache.clear()
                cache[key] = (r / norm, J * D / norm)
            except (AssemblyError, Infeasible, np.linalg.LinAlgError):
                if "r" not in last:
                    raise
                # not assemblable: a residual far worse than the last one makes the trust region shrink
                cache[key] = (last["r"] * 1e3 / norm, last["J"] * D / norm)
        return cache[key]

    eps = 1e-12 * np.maximum(1.0, np.abs(np.where(np.isfinite(zlo), zlo, 0.0)))
    z0 = np.clip(np.zeros(len(D)), np.where(np.isfinite(zlo), zlo + eps, zlo), np.where(np.isfinite(zhi), zhi - eps, zhi))
    return least_squares(lambda z: evaluate(z)[0], z0, jac=lambda z: evaluate(z)[1], bounds=(zlo, zhi),
                         method="trf", x_scale=1.0, max_nfev=maxiter, ftol=1e-12, xtol=1e-12, gtol=1e-12)


def _placement_scales(dim: int, span: float) -> np.ndarray:
    if dim == 2:
        return np.array([0.05, 0.05, 0.05 * span, 0.05 * span])
    return np.array([0.05, 0.05, 0.05, 0.05] + [0.05 * span] * 3)


def _placement_bounds(v: np.ndarray, dim: int):
    """Placement variables are free except log(scale), kept within a factor 20 of its start."""
    lo = np.full(len(v), -np.inf)
    hi = np.full(len(v), np.inf)
    lo[0], hi[0] = v[0] - np.log(20.0), v[0] + np.log(20.0)
    return lo, hi


_BLAS_SYMBOLS = ("openblas_set_num_threads", "openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                 "scipy_openblas_set_num_threads64_")


class _PhdrInfo(ctypes.Structure):
    """The head of glibc's ``struct dl_phdr_info``: enough for the loaded object's name."""

    _fields_ = [("addr", ctypes.c_void_p), ("name", ctypes.c_char_p), ("phdr", ctypes.c_void_p),
                ("phnum", ctypes.c_uint16)]


def _loaded_openblas() -> list[str]:
    """Paths of the OpenBLAS libraries loaded in this process, from the dynamic loader
    (``dl_iterate_phdr``); empty where there is none or no such call (not Linux)."""
    names: list[str] = []

    def visit(info, size, data):
        name = info.contents.name
        if name and b"openblas" in name.lower():
            names.append(name.decode(errors="replace"))
        return 0

    try:
        callback = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(_PhdrInfo), ctypes.c_size_t, ctypes.c_void_p)(visit)
        ctypes.CDLL(None).dl_iterate_phdr(callback, None)
    except (OSError, AttributeError):
        return []
    return sorted(set(names))


def _openblas_setters() -> list:
    """(set, get) thread-count functions of every OpenBLAS loaded in this process."""
    out = []
    for path in _loaded_openblas():
        try:
            lib = ctypes.CDLL(path)  # already loaded: the same handle, nothing is read
        except OSError:
            continue
        for name in _BLAS_SYMBOLS:
            getter = name.replace("set_", "get_")
            if hasattr(lib, name) and hasattr(lib, getter):
                out.append((getattr(lib, name), getattr(lib, getter)))
                break
    return out


@contextlib.contextmanager
def single_thread_blas():
    """Run the block with OpenBLAS on one thread, then restore its thread counts.

    The optimizer's matrices are tens of rows: LAPACK's threads only wait on each other,
    and on a loaded machine a 64 x 45 SVD took 26 ms with 2 threads against 1.7 ms with
    one. Affects the whole process while it runs; a no-op where no OpenBLAS is found.
    """
    setters = _openblas_setters() if sys.platform.startswith("linux") else []
    old = [get() for _, get in setters]
    for set_, _ in setters:
        set_(1)
    try:
        yield
    finally:
        for (set_, _), n in zip(setters, old):
            set_(n)
