"""The motion atlas at scale: one type explored as independent shards merged in task order, and
exact nearest-neighbour queries through a k-d tree when the atlas is large.

Shards (``explore_shard``, ``merge_shards``): a type's parameter box cut into slabs along its
first parameter, each explored with its own random stream; the merge keeps the order of the
shards, so the result never depends on which shard finished first (``jobs.atlas`` runs them
on dask.distributed). Index (``bound_coords``, ``nearest``): ``curves.lower_bounds`` is a
squared Euclidean distance in 8 coordinates per curve, so a k-d tree over them finds the
curves with the smallest bounds and every curve whose bound can still win without a pass
over the whole atlas; the survivors are evaluated exactly as in ``curves.nearest``.

Units as in ``database``: curves in mm, distances in the metric's units.
"""

from __future__ import annotations

import numpy as np

from mechhw.design import curves as cv
from mechhw.design import database
from mechhw.design import mechanisms as mech

__all__ = ["HARMONICS", "INDEX_MIN", "bound_coords", "cached_index", "explore_shard", "merge_shards", "nearest", "shard_box"]


# ----- shards -----------------------------------------------------------------------------------------
def shard_box(type_name: str, shard: int, shards: int):
    """(lower, upper) (k,) of shard ``shard`` of ``shards``: the type's box cut into equal slabs
    along its first parameter."""
    mt = mech.get(type_name)
    lo, hi = mt.lower.copy(), mt.upper.copy()
    edges = np.linspace(mt.lower[0], mt.upper[0], shards + 1)
    lo[0], hi[0] = edges[shard], edges[shard + 1]
    return lo, hi


def explore_shard(type_name: str, shard: int, shards: int, weights, **kwargs) -> database.TypeSamples:
    """Explore one shard (``explore`` on ``shard_box``, its own random stream); with
    ``shards == 1`` exactly ``explore`` of the whole type. A plain top-level function of
    plain arguments, so that process pools and cluster workers can run it."""
    from mechhw.design import metric as metric_mod

    m = metric_mod.Metric(np.asarray(weights, float))
    if shards == 1:
        return database.explore(type_name, metric=m, **kwargs)
    lo, hi = shard_box(type_name, shard, shards)
    return database.explore(type_name, metric=m, lower=lo, upper=hi, stream=(shard, shards), **kwargs)


def merge_shards(parts: list[database.TypeSamples], weights, radius: float,
                 max_curves: int | None = None) -> database.TypeSamples:
    """One type's shards merged in the given (task) order: a curve closer than ``radius`` to a
    curve of an earlier shard is dropped (counted as rejected), so the result is a Poisson-disk
    set again and depends only on the parts and their order, never on which finished first."""
    if len(parts) == 1:
        return parts[0]
    mt = mech.get(parts[0].type)
    anchor = mt.anchor(mt.default)[:2]
    kept_p, kept_c, stored = [], [], None
    extra = 0
    for s in parts:
        if not s.accepted:
            continue
        d = cv.describe(s.curves, anchor)
        keep = (np.ones(s.accepted, bool) if stored is None
                else ~database.close_pairs(d, stored, weights, radius).any(axis=1))
        extra += int((~keep).sum())
        kept_p.append(s.params[keep])
        kept_c.append(s.curves[keep])
        stored = d[keep] if stored is None else cv.Descriptors.concat([stored, d[keep]])
    k, n = parts[0].params.shape[1], parts[0].curves.shape[1]
    params = np.concatenate(kept_p) if kept_p else np.zeros((0, k))
    curves = np.concatenate(kept_c) if kept_c else np.zeros((0, n, 2))
    if max_curves is not None:
        params, curves = params[:max_curves], curves[:max_curves]
    return database.TypeSamples(parts[0].type, params, curves, sum(s.probes for s in parts),
                                sum(s.infeasible for s in parts), sum(s.rejected for s in parts) + extra,
                                sum(s.seconds for s in parts), all(s.saturated for s in parts))


# ----- exact nearest neighbours through a k-d tree of the lower-bound coordinates --------------------
INDEX_MIN = 50_000  # stored curves from which query() builds (once) and uses the k-d tree


HARMONICS = 3  # lowest harmonics of the point and curvature signals given their own coordinates


def bound_coords(d: cv.Descriptors, weights, harmonics: int = HARMONICS) -> np.ndarray:
    """(B, 6 + 2h + 2 + h + 2) coordinates whose squared Euclidean distance is a lower bound of
    the squared metric distance, at least as tight as ``curves.lower_bounds``.

    A cyclic shift multiplies every Fourier coefficient by a unit phase, so for the point
    signal z = x + iy (DFT Z, n samples) min_l sum_k |z_k - z'_(k+l)|^2 >= 1/n sum_f
    (|Z_f| - |Z'_f|)^2; the frequencies beyond the ``h`` lowest (both signs) and 0 are
    bounded together by the gap of their energies. Likewise for the curvature (real rfft).
    With no harmonics split off this is ``curves.lower_bounds``; ``harmonics=0`` splits off
    the mean (f = 0) only.
    """
    w = np.asarray(weights, float)
    n = d.n
    spec, norm2 = d._spectra()
    f = np.r_[0, np.arange(1, harmonics + 1), -np.arange(1, harmonics + 1)] % n
    Z = np.empty((len(d), len(f)))
    for s in range(0, len(d), 100_000):  # the complex DFT of 100 k curves at a time (memory)
        p = d.points[s:s + 100_000]
        Z[s:s + 100_000] = np.abs(np.fft.fft(p[..., 0] + 1j * p[..., 1], axis=1)[:, f])
    z_rest = np.sqrt(np.maximum(n * norm2[0] - (Z**2).sum(1), 0.0))
    kf = np.arange(harmonics + 1)
    mult = np.where((kf == 0) | (2 * kf == n), 1.0, 2.0)
    K = np.abs(spec[2][:, kf]) * np.sqrt(mult)
    k_rest = np.sqrt(np.maximum(n * norm2[1] - (K**2).sum(1), 0.0))
    cz, ck = np.sqrt(w[6]) / n, np.sqrt(w[7] / n)
    return np.column_stack([d.features * np.sqrt(w[:6]), cz * Z, cz * z_rest, ck * K, ck * k_rest])


def cached_index(db, key, sub: cv.Descriptors, w):
    """The k-d tree of ``sub`` for this (descriptor set, types, metric), built on first use;
    None for atlases below INDEX_MIN curves (the linear bound pass is as fast there)."""
    if len(sub) < INDEX_MIN:
        return None
    cache = db.__dict__.setdefault("_index", {})
    if key not in cache:
        from scipy.spatial import cKDTree

        cache[key] = cKDTree(bound_coords(sub, w), balanced_tree=False, compact_nodes=False)
    return cache[key]


def nearest(query: cv.Descriptors, db: cv.Descriptors, weights, k: int = 5, index=None, candidates: int = 256):
    """``curves.nearest`` (exact top k, best first), through ``index`` (a k-d tree of
    :func:`bound_coords` of db) when given: the ``candidates`` smallest lower bounds come from
    the tree, then every curve whose bound can still beat the k-th distance (a ball query)
    instead of a pass over the whole atlas. Same result as ``curves.nearest``."""
    if index is None:
        return cv.nearest(query, db, weights, k=k, candidates=candidates)
    w = np.asarray(weights, float)
    query, db = cv._common(query, db)
    k = min(int(k), len(db))
    phi = bound_coords(query, w, (index.m - 10) // 3)[0]  # the tree's harmonics: 10 + 3h coordinates
    m = min(len(db), max(k, int(candidates)))
    first = np.atleast_1d(index.query(phi, k=m)[1])
    d2 = cv._exact_sq(query, db, w, first)
    kth = np.partition(d2, k - 1)[k - 1]
    # every curve with bound <= kth (slack for the rounding of the tree's distances)
    ball = np.asarray(index.query_ball_point(phi, np.sqrt(kth) * (1 + 1e-9) + 1e-12), int)
    rest = np.setdiff1d(ball, first)
    if len(rest) > cv._EXACT_BUDGET:  # loose bound: sift with the float32 path and its error bound
        f2, err = cv._fast_sq(query, db, w, rest)
        kth = min(kth, np.partition(np.concatenate([d2, f2 + err]), k - 1)[k - 1])
        rest = rest[f2 - err <= kth]
    idx, d2 = np.concatenate([first, rest]), np.concatenate([d2, cv._exact_sq(query, db, w, rest)])
    order = np.lexsort((idx, d2))[:k]  # ties broken by index: deterministic
    return idx[order], np.sqrt(d2[order])
