"""Collision-free layering of planar assemblies (paper Sec. 6.2).

Two halves:

- :func:`solve` assigns every component a layer index so that colliding components sit in
  different layers and no component lies between the layers of a pin that passes through
  it; with the fewest layers (searched upward from a proven lower bound, the largest
  clique of the "must differ" graph, each smaller count refuted by SAT), and among those
  the least total pin length ``sum |layer(a) - layer(b)|``, proven optimal by RC2 MaxSAT
  over a weighted CNF (``method="rc2"``), or by iterated SAT with a totalizer bound
  (``method="lsu"``, which can stop on a conflict budget and then says ``optimal=False``).
  Layers are order-encoded (:mod:`mechhw.design.layer_cnf`): one variable per
  "layer(i) >= k", so "not equal", "not between" and ``|la - lb|`` are all short
  clauses; redundant parity clauses (a pin of length j has ends of equal layer parity
  iff j is even) and hard units for pins whose ends must differ speed up the proof.
- :func:`collision_sets` finds, from a solved trajectory, the pairs whose outlines ever
  overlap in the motion plane over the cycle and the components each pin passes through;
  :func:`layer_z` places the layers; :func:`planar_collisions` checks a layered design in
  3-D at every sampled phase (a non-planar one can still collide).

python-sat and shapely are optional: imported on first use (extra ``sat``).
Lengths mm, phases in revolutions of the input.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from mechhw.design.layer_cnf import Encoding  # the CNF; re-exported as layering.Encoding
from mechhw.errors import LayeringInfeasible, require

EXTRA = "sat"  # the extra that holds python-sat and shapely


# ----- the abstract instance ------------------------------------------------------------------
@dataclasses.dataclass
class Instance:
    """Components, pairs that may not share a layer, and pins with the components they cross.

    ``collide`` (E, 2) int; ``pin_a``, ``pin_b`` (Q,) int; ``crosses[q]`` the component
    indices pin q passes through (never its own two).
    """

    names: list[str]
    collide: np.ndarray
    pin_a: np.ndarray
    pin_b: np.ndarray
    crosses: list[np.ndarray]

    @classmethod
    def from_names(cls, names, collide=(), pins=()) -> "Instance":
        """From names: ``collide`` [(a, b)], ``pins`` [(a, b, [crossed names])]."""
        ix = {n: i for i, n in enumerate(names)}
        col = np.array([[ix[a], ix[b]] for a, b in collide], int).reshape(-1, 2)
        pa = np.array([ix[p[0]] for p in pins], int)
        pb = np.array([ix[p[1]] for p in pins], int)
        cr = [np.array([ix[c] for c in p[2]], int) for p in pins]
        return cls(list(names), col, pa, pb, cr)

    @property
    def n(self) -> int:
        return len(self.names)

    def triples(self) -> np.ndarray:
        """(K, 3) int rows (a, b, c): component c may not lie between a and b."""
        rows = [(a, b, c) for a, b, cs in zip(self.pin_a, self.pin_b, self.crosses) for c in cs]
        return np.array(rows, int).reshape(-1, 3)

    def differ_edges(self) -> np.ndarray:
        """(E', 2) int: every pair forced to different layers (collisions, and a crossed
        component against both ends of its pin), each once, smaller index first."""
        t = self.triples()
        e = np.concatenate([self.collide, t[:, [0, 2]], t[:, [1, 2]]])
        e = np.sort(e, 1)
        e = e[e[:, 0] != e[:, 1]]
        return np.unique(e, axis=0)


@dataclasses.dataclass
class Result:
    """A layer assignment: ``layers`` (n,) int from 0; ``count`` layers; ``pin_length``."""

    names: list[str]
    layers: np.ndarray
    count: int
    pin_length: int
    optimal: bool  # count proven minimal and pin length proven minimal at that count
    seconds: float
    lower_bound: int  # the clique bound the count search started from
    method: str

    def as_dict(self) -> dict:
        return {"layers": {n: int(v) for n, v in zip(self.names, self.layers)}, "count": int(self.count),
                "pin_length": int(self.pin_length), "optimal": bool(self.optimal),
                "seconds": round(float(self.seconds), 6)}


def check(inst: Instance, layers: np.ndarray) -> list[str]:
    """Every constraint ``layers`` (n,) breaks, as messages (empty: a valid assignment)."""
    L = np.asarray(layers, int)
    bad = [f"{inst.names[a]} and {inst.names[b]} collide but share layer {L[a]}"
           for a, b in inst.collide if L[a] == L[b]]
    for a, b, c in inst.triples():
        lo, hi = min(L[a], L[b]), max(L[a], L[b])
        if lo <= L[c] <= hi:
            bad.append(f"{inst.names[c]} (layer {L[c]}) lies between the pin {inst.names[a]}-{inst.names[b]}")
    return bad


def pin_length(inst: Instance, layers: np.ndarray) -> int:
    """Total pin length ``sum |layer(a) - layer(b)|`` in layer steps."""
    L = np.asarray(layers, int)
    return int(np.abs(L[inst.pin_a] - L[inst.pin_b]).sum())


# ----- lower bound: largest clique --------------------------------------------------------------
def max_clique(n: int, edges: np.ndarray) -> list[int]:
    """A largest clique of the graph on n vertices with ``edges`` (E, 2): Bron-Kerbosch with
    Tomita pivoting on integer bitsets (exact; fast for the sparse graphs of layering)."""
    adj = [0] * n
    for a, b in np.asarray(edges, int).reshape(-1, 2):
        if a != b:
            adj[a] |= 1 << int(b)
            adj[b] |= 1 << int(a)
    best: list[int] = [0] if n else []

    def bits(x: int):
        while x:
            low = x & -x
            yield low.bit_length() - 1
            x ^= low

    def expand(r: list[int], p: int, x: int) -> None:
        nonlocal best
        if not p and not x:
            if len(r) > len(best):
                best = list(r)
            return
        if len(r) + bin(p).count("1") <= len(best):
            return
        u = max(bits(p | x), key=lambda v: bin(p & adj[v]).count("1"))
        for v in list(bits(p & ~adj[u])):
            expand(r + [v], p & adj[v], x & adj[v])
            p &= ~(1 << v)
            x |= 1 << v

    expand([], (1 << n) - 1, 0)
    return best


# ----- solving -----------------------------------------------------------------------------------
SAT_SOLVER = "cadical195"


def _encode(inst: Instance, m: int) -> Encoding:
    enc = Encoding(inst, m)
    edges = inst.differ_edges()
    enc.harden_unit_lengths(edges)
    if inst.n:
        deg = np.bincount(edges.ravel(), minlength=inst.n) if len(edges) else np.zeros(inst.n, int)
        enc.break_reversal(int(np.argmax(deg)))
    return enc


def feasible(inst: Instance, m: int, solver: str = SAT_SOLVER):
    """Layers (n,) of some valid m-layer assignment, or None when none exists (proven)."""
    Solver = require("pysat.solvers", EXTRA).Solver
    enc = _encode(inst, m)
    with Solver(name=solver, bootstrap_with=enc.hard()) as s:
        return enc.decode(s.get_model()) if s.solve() else None


def min_count(inst: Instance, lower: int | None = None, solver: str = SAT_SOLVER) -> tuple[int, np.ndarray, int]:
    """The least feasible layer count, a witness (n,) and the clique bound it started from.

    Counts from the clique bound upward; every smaller count is refuted by SAT. More than
    n layers never help (any valid assignment keeps its order relations when the used
    layers are renumbered 0, 1, ...), so UNSAT at n proves the instance infeasible.
    """
    n = inst.n
    if n == 0:
        return 0, np.zeros(0, int), 0
    lb = len(max_clique(n, inst.differ_edges())) if lower is None else int(lower)
    for m in range(max(lb, 1), n + 1):
        sol = feasible(inst, m, solver)
        if sol is not None:
            return m, sol, lb
    raise LayeringInfeasible(n, "a pin crosses components so that every order puts one between its ends")


def min_pin_length_rc2(inst: Instance, m: int) -> tuple[np.ndarray, int]:
    """Least-pin-length m-layer assignment (n,) and its cost, proven by RC2 MaxSAT."""
    formula = require("pysat.formula", EXTRA)
    rc2 = require("pysat.examples.rc2", EXTRA)
    enc = _encode(inst, m)
    w = formula.WCNF()
    w.extend(enc.hard())
    for lit in enc.soft.tolist():
        w.append([lit], weight=1)
    with rc2.RC2(w, solver="g4", adapt=True, exhaust=True, minz=True) as opt:
        model = opt.compute()
        if model is None:
            raise LayeringInfeasible(inst.n, f"{m} layers")
        L = enc.decode(model)
        cost = pin_length(inst, L)
        if cost != opt.cost + enc.offset:  # the encoding's own count must be the geometric one
            raise AssertionError(f"RC2 cost {opt.cost} + {enc.offset} but the assignment's pin length is {cost}")
    return L, cost


def min_pin_length_lsu(inst: Instance, m: int, budget: int | None = None,
                       solver: str = "glucose4") -> tuple[np.ndarray, int, bool]:
    """Least-pin-length m-layer assignment by iterated SAT: find one, then demand a smaller
    total through a totalizer over the distance literals until UNSAT.

    ``budget``: conflicts per SAT call; when one runs out the best found so far is returned
    with ``proven=False``. Returns (layers (n,), cost, proven).
    """
    Solver = require("pysat.solvers", EXTRA).Solver
    card = require("pysat.card", EXTRA)
    enc = _encode(inst, m)
    with Solver(name=solver, bootstrap_with=enc.hard()) as s:
        if not s.solve():
            raise LayeringInfeasible(inst.n, f"{m} layers")
        best = enc.decode(s.get_model())
        cost = pin_length(inst, best)
        if cost == 0:
            return best, 0, True
        tot = card.ITotalizer(lits=enc.e.ravel().tolist(), ubound=cost, top_id=enc.top)
        s.append_formula(tot.cnf.clauses)
        try:
            while cost > 0:
                if budget is not None:
                    s.conf_budget(budget)
                    ok = s.solve_limited(assumptions=[-tot.rhs[cost - 1]])
                else:
                    ok = s.solve(assumptions=[-tot.rhs[cost - 1]])
                if ok is None:
                    return best, cost, False
                if not ok:
                    break
                best = enc.decode(s.get_model())
                cost = pin_length(inst, best)
        finally:
            tot.delete()
    return best, cost, True


def solve(inst: Instance, method: str = "rc2", budget: int | None = None, clock=time.perf_counter) -> Result:
    """Fewest layers, then least total pin length at that count (see the module doc)."""
    t0 = clock()
    m, witness, lb = min_count(inst)
    if m == 0:
        return Result(inst.names, witness, 0, 0, True, clock() - t0, 0, method)
    if method == "rc2":
        L, cost = min_pin_length_rc2(inst, m)
        proven = True
    elif method == "lsu":
        L, cost, proven = min_pin_length_lsu(inst, m, budget)
    else:
        raise ValueError(f"unknown method {method!r}: rc2 or lsu")
    return Result(inst.names, L, m, cost, proven, clock() - t0, lb, method)


# ----- collision sets from a solved cycle ------------------------------------------------------
@dataclasses.dataclass
class Collisions:
    """What overlaps over a cycle, among the layered (non-ground) components.

    ``names`` the layered components; ``hits`` (H, 3) int rows (phase index, i, j), i < j,
    every sampled phase at which outlines i and j (padded, see :func:`collision_sets`)
    overlap; ``pins`` [(a, b, crosses (k,) int)] for pins between two layered components;
    ``pin_hits`` (G, 3) rows (phase index, pin index, crossed component);
    ``shafts`` [(name, component index, world xy (2,))] pins to the ground and fixed
    shafts (``Fixed`` with a free phase: the axis through the component's origin);
    ``phases`` (T,) revolutions; ``pad`` (n,) mm the between-samples pad of each outline.
    """

    names: list[str]
    hits: np.ndarray
    pins: list
    pin_hits: np.ndarray
    shafts: list
    phases: np.ndarray
    pad: np.ndarray
    comp: np.ndarray  # (n,) index of each layered component in the model

    def pairs(self) -> np.ndarray:
        """(E, 2) int: each colliding pair once."""
        return np.unique(self.hits[:, 1:], axis=0) if len(self.hits) else np.zeros((0, 2), int)

    def instance(self) -> Instance:
        """The abstract layering instance of these collision sets."""
        return Instance(list(self.names), self.pairs(), np.array([p[0] for p in self.pins], int),
                        np.array([p[1] for p in self.pins], int), [p[2] for p in self.pins])


def _polygons(xy: np.ndarray, counts: np.ndarray):
    """shapely polygons from stacked vertices (G, H, 2), ring k using ``counts[k]`` rows."""
    shapely = require("shapely", EXTRA)
    G = xy.shape[0]
    ring = np.repeat(np.tile(np.arange(len(counts)), G) + np.repeat(np.arange(G) * len(counts), len(counts)),
                     np.tile(counts, G))
    rings = shapely.linearrings(xy.reshape(-1, 2), indices=ring)
    return shapely.polygons(rings)


def collision_sets(traj, outlines: list[np.ndarray], clearance: float = 0.5, pin_radius: float = 1.5,
                   meshing=None, pins=None) -> Collisions:
    """Pairs whose outlines overlap at some phase of ``traj``, and what each pin crosses.

    ``traj`` a solved ``solver.Trajectory`` (T phases); ``outlines`` per model component
    (h_i, 2) mm local xy (``outlines.component_outlines``). Ground (fully fixed) components
    are not layered. ``meshing`` pairs of names never reported (gear pairs: handled by the
    gear constraints); ``pins`` [(comp a, point a, comp b, point b)] names, default every
    ``Pin`` of the model. Outlines are grown by ``clearance / 2`` and by half the largest
    distance any of their vertices moves between two consecutive samples: if each point's
    path between samples is no longer than that chord (true to first order in the step),
    any overlap between samples shows at the nearest sample. Pins are discs of
    ``pin_radius`` grown the same way.
    """
    shapely = require("shapely", EXTRA)
    from mechhw.design.sweep import world_points

    model = traj.model
    T = len(traj.phases)
    ground = set(int(c) for c in model.fixed_comps)
    comp = np.array([i for i in range(model.n_comp) if i not in ground], int)
    names = [model.comp_names[i] for i in comp]
    n = len(comp)
    counts = np.array([len(outlines[i]) for i in comp], int)
    owner = np.repeat(comp, counts)
    V = np.concatenate([np.asarray(outlines[i], float) for i in comp]) if n else np.zeros((0, 2))
    V3 = np.concatenate([V, np.zeros((len(V), 1))], 1)
    W = world_points(traj.states[None], owner, V3[None], planar=model.planar)[0]  # (T, H, 3)
    # consecutive samples only: a gear at a non-integer ratio is not back at its start pose after one
    # input revolution, so the last-to-first 'step' is no step of the motion
    step = np.linalg.norm(np.diff(W, axis=0), axis=-1).max(0) if T > 1 else np.zeros(len(V))
    pad = np.zeros(n)
    np.maximum.at(pad, np.repeat(np.arange(n), counts), step)
    grow = 0.5 * pad + 0.5 * clearance
    lo, hi = W[..., 0].min(), W[..., 0].max()
    shift = (hi - lo) + 4 * (grow.max(initial=0) + pin_radius) + 1.0  # phases side by side in x
    xy = W[..., :2].copy()
    xy[..., 0] += shift * np.arange(T)[:, None]
    polys = shapely.buffer(_polygons(xy, counts), np.tile(grow, T), quad_segs=4)
    tree = shapely.STRtree(polys)
    qi, qj = tree.query(polys, predicate="intersects")
    keep = qi < qj
    ti, i, j = qi[keep] // n, qi[keep] % n, qj[keep] % n
    if not np.all(qj[keep] // n == ti):
        raise AssertionError("phase tiles overlap: shift too small")
    skip = set()
    for a, b in meshing or []:
        if a in names and b in names:
            ia, ib = names.index(a), names.index(b)
            skip |= {(ia, ib), (ib, ia)}
    if skip:
        ok = np.array([(p, q) not in skip for p, q in zip(i.tolist(), j.tolist())], bool)
        ti, i, j = ti[ok], i[ok], j[ok]
    hits = np.stack([ti, i, j], 1).astype(int).reshape(-1, 3)

    local = {name: model.params.points[0, k] for k, name in enumerate(model.point_names)}
    if pins is None:
        pins = [tuple(model.point_names[model.pin_a[k]].split(".", 1)) + tuple(model.point_names[model.pin_b[k]].split(".", 1))
                for k in range(len(model.pin_a))]
    ix = {nm: k for k, nm in enumerate(names)}
    cidx = {nm: k for k, nm in enumerate(model.comp_names)}
    layered, shafts, pin_pts, pin_comp = [], [], [], []
    for ca, pa, cb, pb in pins:
        if ca in ix and cb in ix:
            layered.append((ix[ca], ix[cb]))
            pin_pts.append(local[f"{ca}.{pa}"])
            pin_comp.append(cidx[ca])
        elif (ca in ix) != (cb in ix):
            c, p = (ca, pa) if ca in ix else (cb, pb)
            wxy = world_points(traj.states[:1][None], [cidx[c]], local[f"{c}.{p}"][None, None])[0, 0, 0, :2]
            shafts.append((f"{ca}.{pa}-{cb}.{pb}", ix[c], wxy))
    for k in np.flatnonzero(model.fx_free_phase):  # a fixed shaft the component turns on
        ci = int(model.fx_comp[k])
        if model.comp_names[ci] in ix:
            shafts.append((f"shaft {model.comp_names[ci]}", ix[model.comp_names[ci]], traj.states[0, ci, :2].copy()))
    crosses = [np.zeros(0, int) for _ in layered]
    pin_hits = np.zeros((0, 3), int)
    if layered:
        P = world_points(traj.states[None], np.array(pin_comp), np.array(pin_pts)[None], planar=model.planar)[0]
        pstep = np.linalg.norm(np.diff(P, axis=0), axis=-1).max(0) if T > 1 else np.zeros(len(layered))
        pxy = P[..., :2].copy()
        pxy[..., 0] += shift * np.arange(T)[:, None]
        discs = shapely.buffer(shapely.points(pxy.reshape(-1, 2)), np.tile(pin_radius + 0.5 * pstep, T), quad_segs=4)
        di, dj = tree.query(discs, predicate="intersects")
        tq, q, c = di // len(layered), di % len(layered), dj % n
        ends = np.array(layered, int)
        ok = (c != ends[q, 0]) & (c != ends[q, 1]) & (dj // n == tq)
        pin_hits = np.stack([tq[ok], q[ok], c[ok]], 1).astype(int).reshape(-1, 3)
        for k in range(len(layered)):
            crosses[k] = np.unique(pin_hits[pin_hits[:, 1] == k, 2])
    pin_list = [(a, b, cr) for (a, b), cr in zip(layered, crosses)]
    return Collisions(names, hits, pin_list, pin_hits, shafts, np.asarray(traj.phases, float), pad, comp)


# ----- placing the layers and checking the result -----------------------------------------------
def layer_z(layers: np.ndarray, thickness: np.ndarray, gap: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Centre z (n,) mm of every component and the thickness (m,) mm of every layer.

    A layer is as thick as its thickest component (``thickness`` (n,) mm); layers are
    stacked from z = 0 upward in index order, ``gap`` mm apart; each component sits at
    its layer's centre.
    """
    L = np.asarray(layers, int)
    t = np.asarray(thickness, float)
    m = int(L.max()) + 1 if len(L) else 0
    tl = np.zeros(m)
    np.maximum.at(tl, L, t)
    base = np.concatenate([[0.0], np.cumsum(tl + gap)[:-1]]) if m else np.zeros(0)
    return base[L] + tl[L] / 2, tl


@dataclasses.dataclass
class Clash:
    """Two layered parts that still meet in 3-D at a phase (``what``: "parts" or "pin")."""

    a: str
    b: str
    phase: float
    what: str

    def __str__(self) -> str:
        if self.what == "pin":
            return f"pin {self.a} passes through {self.b} at phase {self.phase:.4f}"
        return f"{self.a} and {self.b} collide at phase {self.phase:.4f}"


def planar_collisions(col: Collisions, traj, outlines: list[np.ndarray], z: np.ndarray,
                      thickness: np.ndarray, tol: float = 1e-9) -> list[Clash]:
    """Pairs (and pins) that still meet once every component i is offset to z[i] (n,) mm.

    A component's z-extent at a phase is the span of its outline's world z (non-zero only
    for a non-planar motion) plus its offset, +- half its thickness (n,) mm; two parts clash
    where their padded outlines overlap in the plane and their z-extents overlap by more
    than ``tol``; a pin clashes with a part it crosses whose z-extent enters the open span
    between the pin's two ends. The first phase of each clashing pair is reported.
    """
    from mechhw.design.sweep import world_points

    model = traj.model
    zlo = np.zeros((len(traj.phases), len(col.comp)))
    zhi = np.zeros_like(zlo)
    for k, ci in enumerate(col.comp):
        v = np.asarray(outlines[ci], float)
        w = world_points(traj.states[None], np.full(len(v), ci), np.concatenate([v, np.zeros((len(v), 1))], 1)[None],
                         planar=model.planar)[0, :, :, 2]
        zlo[:, k] = w.min(1) + z[k] - thickness[k] / 2
        zhi[:, k] = w.max(1) + z[k] + thickness[k] / 2
    out: list[Clash] = []
    h = col.hits
    if len(h):
        t, i, j = h[:, 0], h[:, 1], h[:, 2]
        meet = np.minimum(zhi[t, i], zhi[t, j]) - np.maximum(zlo[t, i], zlo[t, j]) > tol
        seen = set()
        for tt, a, b in h[meet][np.argsort(h[meet][:, 0], kind="stable")].tolist():
            if (a, b) not in seen:
                seen.add((a, b))
                out.append(Clash(col.names[a], col.names[b], float(col.phases[tt]), "parts"))
    g = col.pin_hits
    if len(g):
        ends = np.array([(a, b) for a, b, _ in col.pins], int)
        t, q, c = g[:, 0], g[:, 1], g[:, 2]
        za, zb = z[ends[q, 0]], z[ends[q, 1]]
        lo, hi = np.minimum(za, zb), np.maximum(za, zb)
        meet = (np.minimum(zhi[t, c], hi) - np.maximum(zlo[t, c], lo)) > tol
        seen = set()
        for tt, qq, cc in g[meet][np.argsort(g[meet][:, 0], kind="stable")].tolist():
            if (qq, cc) not in seen:
                seen.add((qq, cc))
                a, b = ends[qq]
                out.append(Clash(f"{col.names[a]}-{col.names[b]}", col.names[cc], float(col.phases[tt]), "pin"))
    return out
