"""Motion database (paper Sec. 4.1): Poisson-disk exploration in metric space, storage, query.

For every mechanism type the database stores a sparse but covering set of parameter vectors
and the closed curves their marker traces, such that no two stored curves are closer than
``radius`` in the curve metric (Sec. 5). Exploration is the paper's recursive process, in
batches: probe uniformly in a box around accepted samples (``box`` times each parameter's
range), simulate all probes at once through the general path of every type
(``types.ParamType.simulate``: the parameter matrix into the compiled closed-form plan, no
Assembly per probe; the same for a built-in type and for a type defined in a file; the
hand-written closed forms are only the tests' oracles), describe them in one call, and
reject every probe closer than the radius to a stored curve or to an earlier accepted probe
of the same batch (vectorized lower bounds, exact indicators only for the pairs the bounds
cannot decide; the stored curves are found through a k-d tree of lower bounds plus a
linear buffer of the newest, ``disk_index``). Infeasible parameters (lock-ups, unmet rows,
broken design margins: dead points, swivels off their slot; ``ParamType.check_batch``) are
counted and skipped. Half of
every batch (and every batch when no accepted sample is left to expand) is drawn uniformly
over the whole box: the paper gives no seeding rule, and with a cap of
3000 curves the recursion alone would stay near its first seeds. After ``patience`` probes
without a single acceptance the type is *saturated*.

Units: curves in mm in the mechanism's own frame (its anchor, the crank / gear-1 axis, at the
origin), ``N_TRACE`` samples at phases k / N_TRACE revolutions. Distances are in the
metric's normalized units.

Query (Sec. 4): :func:`query` ranks the database by the metric, aligns each candidate to the
target by a similarity (``placement.align``: scale, rotation, translation, start offset),
optionally discards mechanisms whose aligned bounding box (every point of every component
over a cycle, from the solver) does not fit a gear box ``(W, H)`` mm, and returns the best k.

The file (NPZ, no pickle) is read and written by ``mechhw.files.database``.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Callable

import numpy as np

from mechhw.design import curves as cv
from mechhw.design import disk_index
from mechhw.design import mechanisms as mech
from mechhw.design import types as ty
from mechhw.design.placement import Similarity, align_batch
from mechhw.errors import MechhwError

__all__ = [
    "DEFAULT_RADIUS",
    "FORMAT",
    "N_TRACE",
    "Match",
    "MotionDatabase",
    "TypeSamples",
    "build",
    "close_pairs",
    "explore",
    "query",
    "resolve_types",
    "swept_points",
]

FORMAT = 1
KIND = "mechhw motion database"
N_TRACE = 96  # phases per stored curve
DEFAULT_RADIUS = 0.3  # metric units (default metric: similar pairs have median 0.14, gamma = 1)
DEFAULT_BOX = 0.08  # probe box half-width, fraction of each parameter's range
PROBES_PER_SAMPLE = 6
BATCH = 384  # probes per batch
GLOBAL_FRACTION = 0.5  # of every batch drawn uniformly over the whole box
#: (rad, mm) by which the exploration tightens the design margins: it checks them at its
#: N_TRACE phases only, and a transmission angle or a swivel distance can dip that much
#: between two of them; so a stored probe also passes the check at CHECK_STEPS phases
#: that synthesis and the builders apply.
CHECK_ALLOWANCE = (np.radians(0.5), 0.25)
_PAIR_CHUNK = 20000  # pairs per exact indicator evaluation (memory bound)
SHIPPED = "motion_db.npz"  # in mechhw/data


class DatabaseError(MechhwError):
    """A database file is unusable (wrong format, stale metric, missing arrays)."""

    exit_code = 2


# ----- vectorized Poisson-disk test -----------------------------------------------------------
def _norms(d: cv.Descriptors) -> tuple[np.ndarray, np.ndarray]:
    return np.sqrt((d.points**2).sum((1, 2))), np.sqrt((d.kappa**2).sum(1))


def close_pairs(a: cv.Descriptors, b: cv.Descriptors, weights, radius: float) -> np.ndarray:
    """(len(a), len(b)) bool: metric distance < radius for every pair, all at once.

    The six features and the norm gaps give a lower bound of d^2 for every pair
    (``curves.lower_bounds``, here for a whole matrix); only pairs whose bound is below
    radius^2 get the exact offset-minimized indicators (``curves.indicators`` on the gathered
    pairs, in chunks).
    """
    w = np.asarray(getattr(weights, "weights", weights), float)
    na, nb = len(a), len(b)
    out = np.zeros((na, nb), bool)
    if not na or not nb:
        return out
    if a.n != b.n:
        raise ValueError(f"descriptors with different sample counts {a.n} and {b.n}")
    r2 = float(radius) ** 2
    F = np.zeros((na, nb))
    for m in range(6):
        if w[m]:
            F += w[m] * (a.features[:, m, None] - b.features[None, :, m]) ** 2
    pa, ka = _norms(a)
    pb, kb = _norms(b)
    lb = F + w[6] * (pa[:, None] - pb[None, :]) ** 2 / a.n + w[7] * (ka[:, None] - kb[None, :]) ** 2
    ia, ib = np.nonzero(lb < r2)
    if not (w[6] or w[7]):
        out[ia, ib] = True
        return out
    for s in range(0, len(ia), _PAIR_CHUNK):
        i, j = ia[s:s + _PAIR_CHUNK], ib[s:s + _PAIR_CHUNK]
        dp, da = cv.indicators(a[i], b[j])
        out[i, j] = F[i, j] + w[6] * dp + w[7] * da < r2
    return out


def _greedy_independent(close: np.ndarray, order=None) -> np.ndarray:
    """Indices of a maximal set with no two members close, taken greedily in ``order``."""
    n = close.shape[0]
    blocked = np.zeros(n, bool)
    keep = []
    for i in (range(n) if order is None else order):
        if not blocked[i]:
            keep.append(i)
            blocked |= close[i]
    return np.array(keep, int)


# ----- exploration ------------------------------------------------------------------------------
@dataclasses.dataclass
class TypeSamples:
    """The explored samples of one type. params (B, k); curves (B, N_TRACE, 2) mm."""

    type: str
    params: np.ndarray
    curves: np.ndarray
    probes: int = 0  # parameter vectors tried
    infeasible: int = 0  # failed check / no closed trace
    rejected: int = 0  # too close to a stored curve
    seconds: float = 0.0
    saturated: bool = False
    batches: int = 0  # probe batches run
    peak_bytes: int = 0  # largest array of one rejection test (batch x buffer, or the tree's candidate pairs)
    recent_probes: int = 0  # probes of the last batches that hold the stopping rule's window (patience)
    recent_added: int = 0  # curves those batches added (0 when saturated)
    frontier: int = 0  # accepted samples the recursion has not yet probed around
    history: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2), np.int64))  # per batch:
    # probes and curves added, (batches, 2): the approach to saturation

    @property
    def accepted(self) -> int:
        return len(self.params)

    @property
    def rejection_rate(self) -> float:
        """Rejected by the metric among the feasible probes."""
        feas = self.probes - self.infeasible
        return self.rejected / feas if feas else 0.0


def _trace_curves(typ: ty.ParamType, P: np.ndarray, n_trace: int):
    """Marker curves (B, n, 2) mm at phases k/n of rows P (B, k) through the type's general
    path, and a (B,) mask of the usable ones: within bounds, assembled at every phase with
    every design margin kept (``ParamType.simulate(check=True)``, tightened by
    CHECK_ALLOWANCE), and with extent."""
    r = typ.simulate(P, n_trace, check=True, allowance=CHECK_ALLOWANCE)
    c = r.marker(typ.marker)[..., :2]
    ok = r.ok.copy()
    ext = np.where(ok, np.ptp(np.where(ok[:, None, None], c, 0.0), axis=1).max(axis=1), 0.0)
    ok &= ext > 1e-3  # mm: a marker that stands still traces no curve
    return c, ok


def explore(type_name, max_curves: int | None = 3000, radius: float = DEFAULT_RADIUS, metric=None,
            seed: int = 0, box: float = DEFAULT_BOX, probes_per_sample: int = PROBES_PER_SAMPLE,
            batch: int = BATCH, global_fraction: float = GLOBAL_FRACTION, max_probes: int | None = None, patience: int | None = None,
            n_trace: int = N_TRACE, progress: Callable[[int], None] | None = None,
            cancel: Callable[[], bool] | None = None, lower=None, upper=None, stream=(),
            index_buffer: int | None = disk_index.BUFFER, time_limit: float | None = None) -> TypeSamples:
    """Poisson-disk sampling of one type's motions in metric space (Sec. 4.1).

    ``type_name``: a built-in type's name, a registered file-defined type's name, or a
    ``types.ParamType``. Every batch holds ``probes_per_sample`` probes around each of the
    oldest unexpanded accepted samples plus a ``global_fraction`` of uniform probes over the whole box: with a
    cap on the count, a purely recursive process would only cover the neighbourhood of its
    first seeds. Stops at ``max_curves`` accepted curves (None: no cap), at ``max_probes``
    probes (default 60 per wanted curve; no limit without a cap) or when ``patience`` probes
    in a row (default 8 batches) brought nothing new: the type is then saturated.
    ``progress(n)`` is called with the number of newly accepted curves after each batch;
    ``cancel() -> True`` ends the sampling after the current batch (what was accepted is kept).
    ``lower, upper (k,)``: explore only this part of the type's box (a shard, :func:`shard_box`);
    ``stream``: extra integers for the random stream (a shard's index), empty for the whole box.
    ``index_buffer``: the rejection test keeps the stored curves in a k-d tree of lower bounds
    plus a linear buffer of at most this many of the newest (``disk_index.DiskIndex``); None
    tests every stored curve linearly. Either way the same probes are accepted.
    ``time_limit``: seconds; the sampling ends after the batch in which they ran out (not
    saturated, what was accepted is kept).
    """
    from mechhw.design import metric as metric_mod

    t0 = time.perf_counter()
    mt = ty.get(type_name)
    w = (metric or metric_mod.default_metric()).weights
    rng = np.random.default_rng([seed] + [int(x) for x in stream] + [ord(ch) for ch in mt.name])  # per type
    lo = mt.lower if lower is None else np.asarray(lower, float)
    hi = mt.upper if upper is None else np.asarray(upper, float)
    span = hi - lo
    if max_curves is None:
        max_curves, max_probes = np.inf, max_probes or np.inf
    max_probes = max_probes or 60 * max_curves
    patience = int(patience or 8 * batch)
    anchor = mt.anchor
    batches = 0
    params, curves, history = [], [], []
    stored = disk_index.DiskIndex(w, radius, index_buffer)
    frontier: list[int] = []  # accepted, not yet expanded (FIFO)
    head = 0
    probes = infeasible = rejected = 0
    since = 0
    saturated = False
    while len(params) < max_curves and probes < max_probes and not (cancel is not None and cancel()):
        n_global = batch if head >= len(frontier) else int(round(global_fraction * batch))
        P = rng.uniform(lo, hi, (n_global, mt.nparams))
        if head < len(frontier):
            k = max(1, (batch - n_global) // probes_per_sample)
            parents = np.array([params[i] for i in frontier[head:head + k]])
            head += len(parents)
            local = np.repeat(parents, probes_per_sample, axis=0)
            P = np.concatenate([local + rng.uniform(-box, box, local.shape) * span, P])
        P = np.clip(P, lo, hi)
        probes += len(P)
        batches += 1
        c, traced = _trace_curves(mt, P, n_trace)
        idx = np.flatnonzero(traced)
        infeasible += len(P) - len(idx)
        new = cut = 0
        if len(idx):
            d = cv.describe(c[traced], anchor)
            phi = stored.coords(d)  # None for the linear test
            fresh = ~stored.close_any(d, phi)
            cand = np.flatnonzero(fresh)
            keep = cand[_greedy_independent(close_pairs(d[cand], d[cand], w, radius))] if len(cand) else cand
            rejected += len(idx) - len(keep)
            cut = int(max(0, len(keep) - (max_curves - len(params))))
            if cut:  # beyond the cap: never decided, not counted as probes
                keep = keep[:-cut]
                probes -= cut
            if len(keep):
                frontier.extend(range(len(params), len(params) + len(keep)))
                params.extend(P[idx[keep]])
                curves.extend(c[traced][keep])
                stored.add(d[keep], None if phi is None else phi[keep])
                new = len(keep)
        history.append((len(P) - cut, new))
        since = 0 if new else since + len(P)
        if progress and new:
            progress(new)
        if since >= patience:
            saturated = True
            break
        if time_limit is not None and time.perf_counter() - t0 >= time_limit:
            break
    k = mt.nparams
    history = np.array(history, np.int64).reshape(-1, 2)
    # the stopping rule's window: the last batches that hold ``patience`` probes (all, if fewer)
    window = history[len(history) - 1 - np.searchsorted(np.cumsum(history[::-1, 0]), patience):]
    return TypeSamples(mt.name, np.array(params).reshape(-1, k), np.array(curves).reshape(-1, n_trace, 2),
                       probes, infeasible, rejected, time.perf_counter() - t0, saturated, batches,
                       stored.peak_bytes, int(window[:, 0].sum()), int(window[:, 1].sum()), len(frontier) - head,
                       history)


# ----- the database ------------------------------------------------------------------------------
@dataclasses.dataclass(eq=False)
class MotionDatabase:
    """Stored motions of several types.

    types (T,) names; type_index (B,) into types; params (B, kmax) mm / rad, NaN-padded to the
    longest parameter vector; curves (B, n, 2) mm in each mechanism's frame at phases k/n;
    anchors (B, 2) mm; descriptors: anchor-relative (the paper's metric); shape: the same
    curves described about their own centroid (for targets without a known anchor);
    weights (8,) the metric the radius refers to; definitions: the ``types.ParamType`` of
    every type defined in a file, by name (registered on creation, so ``mechanisms.get``
    knows them; the file stores their text, so a database is self-contained); history: per
    type the exploration's ``TypeSamples.history`` (in memory only, not written to the file).
    """

    types: tuple
    type_index: np.ndarray
    params: np.ndarray
    curves: np.ndarray
    anchors: np.ndarray
    weights: np.ndarray
    radius: float
    metric_version: int = 1
    seed: int = 0
    stats: dict = dataclasses.field(default_factory=dict)  # per type: probes, infeasible, ...
    descriptors: cv.Descriptors | None = None
    shape: cv.Descriptors | None = None
    definitions: dict = dataclasses.field(default_factory=dict)
    history: dict = dataclasses.field(default_factory=dict)  # per type: TypeSamples.history (not saved)

    def __post_init__(self):
        self.definitions = {name: ty.register(t) for name, t in self.definitions.items()}
        if self.descriptors is None or self.shape is None:
            self._describe()

    def param_type(self, name: str) -> ty.ParamType:
        """The type ``name`` of this database as a ``types.ParamType`` (the general path)."""
        return self.definitions[name] if name in self.definitions else ty.builtin(name)

    def _describe(self):
        if len(self.curves):
            self.descriptors = cv.describe(self.curves, self.anchors)
            self.shape = cv.describe(self.curves, self.curves.mean(axis=1))

    def __len__(self) -> int:
        return len(self.type_index)

    def type_of(self, i: int) -> str:
        return self.types[int(self.type_index[i])]

    def params_of(self, i: int) -> np.ndarray:
        return self.params[i, : mech.get(self.type_of(i)).nparams].copy()

    def count(self, type_name: str) -> int:
        return int(np.sum(self.type_index == self.types.index(type_name))) if type_name in self.types else 0

    def select(self, types) -> np.ndarray:
        """Indices (B',) of the stored curves of the given types."""
        unknown = [t for t in types if t not in self.types]
        if unknown:
            raise KeyError(f"types not in the database: {unknown}; it has {list(self.types)}")
        return np.flatnonzero(np.isin(self.type_index, [self.types.index(t) for t in types]))

    @staticmethod
    def from_samples(samples: list[TypeSamples], metric, radius: float, seed: int = 0,
                     definitions: dict | None = None) -> "MotionDatabase":
        """One database of the explored types; ``definitions`` the ParamTypes of the types
        defined in files (by name)."""
        samples = [s for s in samples]
        for t in (definitions or {}).values():
            ty.register(t)
        kmax = max([mech.get(s.type).nparams for s in samples] + [1])
        params = np.full((sum(s.accepted for s in samples), kmax), np.nan)
        r = 0
        for s in samples:
            params[r:r + s.accepted, : s.params.shape[1]] = s.params
            r += s.accepted
        n = samples[0].curves.shape[1] if samples else N_TRACE
        curves = np.concatenate([s.curves for s in samples]) if samples else np.zeros((0, n, 2))
        anchors = np.concatenate([np.broadcast_to(mech.get(s.type).anchor(mech.get(s.type).default)[:2],
                                                  (s.accepted, 2)) for s in samples]) if samples else np.zeros((0, 2))
        stats = {s.type: dict(probes=s.probes, infeasible=s.infeasible, rejected=s.rejected, accepted=s.accepted,
                              seconds=s.seconds, saturated=s.saturated, batches=s.batches,
                              peak_bytes=s.peak_bytes, recent_probes=s.recent_probes,
                              recent_added=s.recent_added, frontier=s.frontier) for s in samples}
        return MotionDatabase(tuple(s.type for s in samples),
                              np.repeat(np.arange(len(samples)), [s.accepted for s in samples]),
                              params, curves, anchors, np.asarray(metric.weights, float), float(radius),
                              int(getattr(metric, "version", 1)), seed, stats,
                              definitions={s.type: definitions[s.type] for s in samples
                                           if definitions and s.type in definitions},
                              history={s.type: s.history for s in samples})


# ----- building (process pool over types) -----------------------------------------------------------
def _explore_job(args):
    """Top-level (spawn-safe) worker: explore one type, report progress through a queue."""
    typ, kwargs, weights, queue = args
    from mechhw.design import metric as metric_mod

    m = metric_mod.Metric(np.asarray(weights))
    name = typ if isinstance(typ, str) else typ.name
    cb = (lambda n: queue.put((name, n))) if queue is not None else None
    return explore(typ, metric=m, progress=cb, **kwargs)


def resolve_types(types=None) -> list[ty.ParamType]:
    """The ParamTypes of ``types`` (default the 8 ``mechanisms.DATABASE_TYPES``): built-in
    names (or aliases), names of registered file-defined types, or ParamTypes (registered
    here). KeyError names an unknown type; a name given twice is refused (ValueError)."""
    out = []
    for t in (types or mech.DATABASE_TYPES):
        if isinstance(t, ty.ParamType):
            out.append(ty.register(t) if t.source else t)
        else:
            mech.get(t)  # KeyError names the known ones
            out.append(ty.get(mech.ALIASES.get(t, t)))
    names = [t.name for t in out]
    if len(set(names)) != len(names):
        raise ValueError(f"a type given twice: {', '.join(sorted({n for n in names if names.count(n) > 1}))}")
    return out


def shipped_arg(typ: ty.ParamType):
    """What a worker gets for a type: a built-in's name (rebuilt there), a file type itself."""
    return typ if typ.source else typ.name


def build(types=None, max_per_type: int = 3000, workers: int = 1, seed: int = 0, radius: float = DEFAULT_RADIUS,
          metric=None, progress: Callable[[int, str], None] | None = None, cancel: Callable[[], bool] | None = None,
          **explore_kwargs) -> MotionDatabase:
    """Explore every type (default the 8 ``mechanisms.DATABASE_TYPES``; names or
    ``types.ParamType`` s, :func:`resolve_types`) into one database.

    ``workers > 1`` explores the types in a spawn-context process pool; ``progress(n, type)``
    is called with the number of newly accepted curves of a type (of at most
    ``max_per_type * len(types)`` in all). ``cancel() -> True`` stops early: one process
    ends its current type's sampling after the current batch and explores no further types;
    with a pool the types not yet started are dropped and the running ones finish first.
    The database holds what was accepted until then.
    """
    from mechhw.design import metric as metric_mod

    typs = resolve_types(types)
    types = [t.name for t in typs]
    by_name = {t.name: t for t in typs}
    metric = metric or metric_mod.default_metric()
    kwargs = dict(max_curves=max_per_type, radius=radius, seed=seed, **explore_kwargs)
    results: dict[str, TypeSamples] = {}
    if workers <= 1 or len(types) == 1:
        for t in types:
            if cancel is not None and cancel():
                break
            results[t] = explore(by_name[t], metric=metric, progress=(lambda n, t=t: progress(n, t)) if progress else None,
                                 cancel=cancel, **kwargs)
    else:
        ctx = multiprocessing.get_context("spawn")
        mgr = ctx.Manager() if progress else None  # progress messages from the workers
        try:
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                q = mgr.Queue() if mgr else None
                futs = {pool.submit(_explore_job, (shipped_arg(by_name[t]), kwargs, metric.weights, q)): t for t in types}
                pending = set(futs)
                while pending:
                    if cancel is not None and cancel():
                        pending = {f for f in pending if not f.cancel()}
                    done = {f for f in pending if f.done()}
                    for f in done:
                        if not f.cancelled():
                            results[futs[f]] = f.result()
                    pending -= done
                    while q is not None and not q.empty():
                        t, n = q.get()
                        progress(n, t)
                    if pending:
                        time.sleep(0.05)
        finally:
            if mgr:
                mgr.shutdown()
    return MotionDatabase.from_samples([results[t] for t in types if t in results], metric, radius, seed,
                                       {t.name: t for t in typs if t.source})


# ----- mechanism extent (gear box test) ---------------------------------------------------------------
def swept_points(assemblies, steps: int = 72) -> np.ndarray:
    """World xy positions (B, steps * P, 2) mm of every point of every component over a cycle.

    Pins, link ends, gear pitch points (a gear's pitch point sweeps its pitch circle over a
    cycle, so the gear disc is covered to within r (1 - cos(pi / steps))), at ``steps``
    phases, solved by the batched solver. All assemblies must share one topology. Members
    that fail to simulate get NaN.
    """
    from mechhw.design.model import compile_batch
    from mechhw.design.solver import cycle_phases, solve
    from mechhw.design.sweep import model_points

    model = compile_batch(list(assemblies))
    res = solve(model, cycle_phases(steps), check_rank=False)
    pts = model_points(model, res.states)  # (B, T, P, 3); failed members are NaN
    flat = pts[..., :2].reshape(len(pts), -1, 2).copy()
    flat[~res.ok] = np.nan
    return flat


# ----- query ----------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Match:
    """One database mechanism placed onto the target by a similarity x -> scale R x + t.

    params (k,) in the mechanism's own frame; curve (n, 2) its traced curve placed (mm, at
    phases k/n); rms (mm): alignment residual over arc-length correspondences; extent
    (4,) placed bounding box of the whole mechanism, or None when no gear box was given.
    """

    type: str
    params: np.ndarray
    index: int
    distance: float
    similarity: Similarity  # 2-D: mechanism frame -> target (mm)
    offset: int
    rms: float
    curve: np.ndarray
    reversed: bool = False  # matched against the reversed target traversal
    extent: np.ndarray | None = None

    @property
    def angle(self) -> float:
        return self.similarity.angle


def _check_target(target) -> np.ndarray:
    x = np.asarray(target, float)
    if x.ndim != 2 or x.shape[1] != 2 or len(x) < 3:
        raise ValueError(f"target must be (m, 2) with m >= 3, got {x.shape}")
    return x


def query(db: MotionDatabase, target, k: int = 5, anchor=None, gearbox=None, metric=None, types=None,
          both_directions: bool = True, pool: int | None = None, per_type: int | None = None) -> list[Match]:
    """The k best database mechanisms for a closed target curve (m, 2) mm, best first.

    anchor (2,) mm: where the mechanism's anchor (input axis) should be; then the paper's
    anchor-relative descriptors rank the database. Without it the target is compared by
    shape only (both sides described about their own centroid). ``both_directions`` also
    matches the reversed traversal (a sketch has no direction a mechanism must keep). The
    ``pool`` best by metric (default 4k, 12k with a gear box) are candidates, aligned in
    metric order until k are found; with
    ``gearbox=(W, H)`` mm mechanisms whose placed extent is wider than W or taller than H
    are discarded. ``per_type`` keeps at most that many matches of one type (distinct
    alternatives: the metric ranks the 32 k best, then the best of each type survive).
    """
    from mechhw.design import atlas

    x = _check_target(target)
    w = np.asarray((metric.weights if metric is not None else db.weights), float)
    stored = db.descriptors if anchor is not None else db.shape
    names = None if types is None else sorted({mech.ALIASES.get(t, t) for t in types})
    sel = np.arange(len(db)) if names is None else db.select(names)
    if not len(sel):
        return []
    sub = stored if types is None else stored[sel]
    pool = int(pool or (12 if gearbox is not None else 4) * k)
    # how many to rank by the metric: k suffice unless candidates may be discarded (gear box)
    # or skipped (per_type)
    ranked = (k if gearbox is None else pool) if per_type is None else max(pool, 32 * k)
    cands = []
    dirs = (False, True) if both_directions else (False,)
    xs = np.stack([x[::-1] if rev else x for rev in dirs])  # both traversals described in one call
    qs = cv.describe(xs, np.asarray(anchor, float) if anchor is not None else xs.mean(1), n=stored.n)
    key = ("desc" if anchor is not None else "shape", None if names is None else tuple(names), w.tobytes())
    index = atlas.cached_index(db, key, sub, w)
    for j, rev in enumerate(dirs):
        idx, dist = atlas.nearest(qs[j], sub, w, k=min(ranked, len(sub)), index=index)
        cands += [(float(d), int(sel[i]), rev) for i, d in zip(idx, dist)]
    cands.sort()
    # candidates in metric order, at most per_type of a type; aligned (and, with a gear box,
    # simulated) lazily in chunks, only as far as needed to return k
    order, seen, per = [], set(), {}
    for d, i, rev in cands:
        t = db.type_of(i)
        if i in seen or (per_type is not None and per.get(t, 0) >= per_type):
            continue
        seen.add(i)
        per[t] = per.get(t, 0) + 1
        order.append((d, i, rev))
    matches: list[Match] = []
    chunk = k if gearbox is None else 2 * k
    for s in range(0, min(len(order), pool), chunk):
        items, als = order[s:s + chunk], {}
        for rev in dirs:  # one batched alignment per traversal
            js = [j for j, (_, _, r) in enumerate(items) if r == rev]
            if js:
                got = align_batch(db.curves[[items[j][1] for j in js]], x[::-1] if rev else x)
                als.update(zip(js, got))
        part = [Match(db.type_of(i), db.params_of(i), i, d, als[j].similarity, als[j].offset, als[j].rms,
                      als[j].aligned, rev) for j, (d, i, rev) in enumerate(items)]
        matches += _fit_gearbox(part, gearbox) if gearbox is not None else part
        if len(matches) >= k:
            break
    return matches[:k]


def _fit_gearbox(matches: list[Match], gearbox) -> list[Match]:
    W, H = (float(v) for v in gearbox)
    by_type: dict[str, list[int]] = {}
    for j, m in enumerate(matches):
        by_type.setdefault(m.type, []).append(j)
    for t, js in by_type.items():
        mt = mech.get(t)
        pts = swept_points([mt.build_fn(matches[j].params) for j in js])
        for j, q in zip(js, pts):
            m = matches[j]
            placed = m.similarity.apply(q)
            m.extent = np.concatenate([placed.min(0), placed.max(0)])
    keep = [m for m in matches if m.extent is not None and np.all(np.isfinite(m.extent))
            and m.extent[2] - m.extent[0] <= W and m.extent[3] - m.extent[1] <= H]
    return keep
