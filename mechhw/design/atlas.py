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
from mechhw.design import disk_index
from mechhw.design import types as ty

__all__ = ["HARMONICS", "INDEX_MIN", "bound_coords", "cached_index", "explore_shard", "merge_shards", "nearest", "shard_box"]


MERGE_CHUNK = 2048  # curves of a shard tested at once against the earlier shards' (memory bound)


# ----- shards -----------------------------------------------------------------------------------------
def shard_box(type_name, shard: int, shards: int):
    """(lower, upper) (k,) of shard ``shard`` of ``shards``: the type's box cut into equal slabs
    along its first parameter. ``type_name``: a name or a ``types.ParamType``."""
    mt = ty.get(type_name)
    lo, hi = mt.lower.copy(), mt.upper.copy()
    edges = np.linspace(mt.lower[0], mt.upper[0], shards + 1)
    lo[0], hi[0] = edges[shard], edges[shard + 1]
    return lo, hi


def explore_shard(type_name, shard: int, shards: int, weights, **kwargs) -> database.TypeSamples:
    """Explore one shard (``explore`` on ``shard_box``, its own random stream); with
    ``shards == 1`` exactly ``explore`` of the whole type. A plain top-level function of
    plain arguments (a built-in type's name, or a file-defined ``types.ParamType`` itself,
    which the worker needs not know), so that process pools and cluster workers can run it."""
    from mechhw.design import metric as metric_mod

    m = metric_mod.Metric(np.asarray(weights, float))
    if shards == 1:
        return database.explore(type_name, metric=m, **kwargs)
    lo, hi = shard_box(type_name, shard, shards)
    return database.explore(type_name, metric=m, lower=lo, upper=hi, stream=(shard, shards), **kwargs)


def merge_shards(parts: list[database.TypeSamples], weights, radius: float,
                 max_curves: int | None = None, chunk: int = MERGE_CHUNK) -> database.TypeSamples:
    """One type's shards merged in the given (task) order: a curve closer than ``radius`` to a
    curve of an earlier shard is dropped (counted as rejected), so the result is a Poisson-disk
    set again and depends only on the parts and their order, never on which finished first.

    The kept curves go into a ``disk_index.DiskIndex`` (the exploration's rejection test, which
    decides exactly as ``database.close_pairs``), a shard's curves tested ``chunk`` at a time:
    a shard's own curves are already a radius apart, so only earlier shards are asked.
    """
    if len(parts) == 1:
        return parts[0]
    anchor = ty.get(parts[0].type).anchor
    kept_p, kept_c = [], []
    stored = disk_index.DiskIndex(weights, radius)
    extra = 0
    for s in parts:
        if not s.accepted:
            continue
        d = cv.describe(s.curves, anchor)
        keep = np.ones(s.accepted, bool)
        if len(stored):
            for a in range(0, s.accepted, chunk):
                keep[a:a + chunk] = ~stored.close_any(d[a:a + chunk])
        extra += int((~keep).sum())
        kept_p.append(s.params[keep])
        kept_c.append(s.curves[keep])
        stored.add(d[keep])
    k, n = parts[0].params.shape[1], parts[0].curves.shape[1]
    params = np.concatenate(kept_p) if kept_p else np.zeros((0, k))
    curves = np.concatenate(kept_c) if kept_c else np.zeros((0, n, 2))
    if max_curves is not None:
        params, curves = params[:max_curves], curves[:max_curves]
    return database.TypeSamples(parts[0].type, params, curves, sum(s.probes for s in parts),
                                sum(s.infeasible for s in parts), sum(s.rejected for s in parts) + extra,
                                sum(s.seconds for s in parts), all(s.saturated for s in parts),
                                sum(s.batches for s in parts), max(s.peak_bytes for s in parts),
                                sum(s.recent_probes for s in parts), sum(s.recent_added for s in parts),
                                sum(s.frontier for s in parts), np.concatenate([s.history for s in parts]))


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
    the mean (f = 0) only. Computed 100 k curves at a time; d's spectra are not cached (a
    memory-mapped atlas keeps only these coordinates in memory).
    """
    w = np.asarray(weights, float)
    n = d.n
    f = np.r_[0, np.arange(1, harmonics + 1), -np.arange(1, harmonics + 1)] % n
    kf = np.arange(harmonics + 1)
    mult = np.sqrt(np.where((kf == 0) | (2 * kf == n), 1.0, 2.0))
    cz, ck = np.sqrt(w[6]) / n, np.sqrt(w[7] / n)
    out = np.empty((len(d), 6 + len(f) + 2 + len(kf)))
    for s in range(0, len(d), 100_000):
        part = d[s:s + 100_000]
        p = part.points
        Z = np.abs(np.fft.fft(p[..., 0] + 1j * p[..., 1], axis=1)[:, f])
        norm_z, norm_k = (p**2).sum((1, 2)), (part.kappa**2).sum(1)
        K = np.abs(np.fft.rfft(part.kappa, axis=1)[:, kf]) * mult
        z_rest = np.sqrt(np.maximum(n * norm_z - (Z**2).sum(1), 0.0))
        k_rest = np.sqrt(np.maximum(n * norm_k - (K**2).sum(1), 0.0))
        out[s:s + len(part)] = np.column_stack([part.features * np.sqrt(w[:6]), cz * Z, cz * z_rest,
                                                ck * K, ck * k_rest])
    return out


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


def nearest(query: cv.Descriptors, db: cv.Descriptors, weights, k: int = 5, index=None,
            candidates: tuple = (32, 256)):
    """``curves.nearest`` (exact top k (k,) indices and distances, best first), through ``index``
    (a k-d tree of :func:`bound_coords` of db) when given.

    Best first: the tree gives the ``candidates[0]`` smallest lower bounds, they are evaluated
    exactly, and while the largest bound taken is still below the k-th exact distance found,
    the next count of ``candidates`` is taken (only the new ones evaluated); after the last, a
    ball query gives every curve whose bound can still beat the k-th distance. Many new ones
    at once are first sifted by the float32 path and its error bound. Every curve left out has
    a bound, hence a distance, above the k-th: same result as ``curves.nearest``. Only the
    rows evaluated are read from db (a memory-mapped atlas stays on disk).
    """
    if index is None:
        return cv.nearest(query, db, weights, k=k)
    w = np.asarray(weights, float)
    query, db = cv._common(query, db)
    k = min(int(k), len(db))
    phi = bound_coords(query, w, (index.m - 10) // 3)[0]  # the tree's harmonics: 10 + 3h coordinates
    counts = [min(len(db), max(k, int(c))) for c in np.atleast_1d(candidates)]
    done = np.zeros(0, np.intp)
    idx, d2 = np.zeros(0, np.intp), np.zeros(0)
    kth = np.inf
    for r in range(len(counts) + 1):
        if r < len(counts):
            lb, got = index.query(phi, k=counts[r])
            lb, got = np.atleast_1d(lb), np.atleast_1d(got)
        else:  # every curve with bound <= kth (slack for the rounding of the tree's distances)
            got = np.asarray(index.query_ball_point(phi, np.sqrt(kth) * (1 + 1e-9) + 1e-12), np.intp)
        new = np.setdiff1d(got, done)
        done = np.union1d(done, new)
        if len(new) > cv._EXACT_BUDGET:  # loose bounds: sift with float32 and its error bound
            f2, err = cv._fast_sq(query, db, w, new)
            kth = min(kth, np.partition(np.concatenate([d2, f2 + err]), k - 1)[k - 1])
            new = new[f2 - err <= kth]
        idx, d2 = np.concatenate([idx, new]), np.concatenate([d2, cv._exact_sq(query, db, w, new)])
        kth = np.partition(d2, k - 1)[k - 1]
        # every curve not taken has a bound >= lb[-1]: done once that exceeds the k-th distance
        if r == len(counts) or counts[r] >= len(db) or lb[-1] ** 2 > kth * (1 + 1e-9) + 1e-12:
            break
    order = np.lexsort((idx, d2))[:k]  # ties broken by index: deterministic
    return idx[order], np.sqrt(d2[order])
