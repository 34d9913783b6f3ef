"""Curve-metric weights learnt from labelled pairs (paper Sec. 5.2), and their files.

The metric is ``d(c_i, c_j)^2 = sum_m A_m D_m`` with ``D`` the eight squared entries of the
difference vector (``curves.squared_differences``: six features, d_pos^2, d_angle^2) and
``A >= 0`` diagonal. Training solves the paper's problem (7)-(8)::

    min_A   sum_{(i,j) in S} D_ij . A  +  k_reg sum_m A_m
    s.t.    ||f_k - f_l||_A >= gamma   for (k, l) in D,      A >= 0

with SLSQP and analytic Jacobians. ``||.||_A >= gamma`` is imposed as ``D_kl . A >= gamma^2``
(same feasible set, linear, so the Jacobian is the constant matrix of squared differences).

The pairs and metric files (JSON, format 1, docs/metric.md) are read and written by
``mechhw.files.metric``. ``default_metric()`` is the metric shipped in the package
(``mechhw/data/metric.json``), trained on ``mechhw/data/metric_pairs.json``, which
``make_training_pairs()`` regenerates exactly.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from importlib import resources

import numpy as np
from scipy.optimize import minimize

from mechhw.design import curves as cv
from mechhw.errors import MechhwError

__all__ = [
    "CLASSES",
    "FAMILIES",
    "NAMES",
    "FitResult",
    "Metric",
    "PairSet",
    "TrainingError",
    "classify",
    "default_metric",
    "family_curve",
    "fit_weights",
    "make_training_pairs",
    "pair_terms",
    "propose_pairs",
    "random_curves",
    "retrain",
    "to_reconfirm",
    "train",
]

NAMES = cv.FEATURE_NAMES + cv.INDICATOR_NAMES  # the 8 weights, in order
CLASSES = ("similar", "probably similar", "probably different", "different")
THRESHOLDS = (0.5, 0.75, 1.0)  # class bounds as fractions of gamma, see classify()
FORMAT = 1
DEFAULT_K_REG = 1e-3


class TrainingError(MechhwError):
    """The labelled pairs admit no metric (e.g. a 'dissimilar' pair of identical curves)."""

    exit_code = 2


# ----- the metric ------------------------------------------------------------------
@dataclass(frozen=True)
class Metric:
    """Diagonal curve metric: weights (8,) >= 0 over ``NAMES``; gamma, k_reg as trained.

    ``version`` counts retrainings (the database can store it to notice a stale metric);
    ``n_samples`` is the resampling count the weights were trained with; ``info`` holds the
    training summary written to the file.
    """

    weights: np.ndarray
    gamma: float = 1.0
    k_reg: float = DEFAULT_K_REG
    version: int = 1
    n_samples: int = cv.N_SAMPLES
    names: tuple = NAMES
    info: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        w = np.asarray(self.weights, dtype=float).reshape(-1)
        if w.shape != (len(NAMES),) or not np.isfinite(w).all() or (w < 0).any():
            raise ValueError(f"weights must be {len(NAMES)} finite values >= 0, got {w}")
        object.__setattr__(self, "weights", w)


def default_metric() -> Metric:
    """The metric shipped in the package (``mechhw/data/metric.json``, package data)."""
    d = json.loads((resources.files("mechhw") / "data" / "metric.json").read_text())
    return Metric(np.asarray(d["weights"], float), gamma=float(d["gamma"]), k_reg=float(d["k_reg"]),
                  version=int(d["version"]), n_samples=int(d["n_samples"]), info=dict(d.get("info", {})))




# ----- labelled pairs ---------------------------------------------------------------------
@dataclass
class PairSet:
    """Labelled curve pairs: curves[i] (m_i, 2) with anchors (C, 2); pairs (P, 2) int; similar (P,) bool."""

    curves: list
    anchors: np.ndarray
    pairs: np.ndarray
    similar: np.ndarray
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.pairs)

    def add(self, curve_a, anchor_a, curve_b, anchor_b, similar: bool) -> "PairSet":
        """A new PairSet with one more labelled pair (the interactive loop's 'flag' action)."""
        c = len(self.curves)
        return PairSet(self.curves + [np.asarray(curve_a, float), np.asarray(curve_b, float)],
                       np.vstack([self.anchors, [anchor_a, anchor_b]]),
                       np.vstack([self.pairs, [[c, c + 1]]]), np.append(self.similar, bool(similar)),
                       dict(self.meta))

    def drop(self, indices) -> "PairSet":
        """A new PairSet without the given pairs (the loop's 'dismiss' action); curves kept."""
        keep = np.setdiff1d(np.arange(len(self)), np.asarray(indices, int))
        return PairSet(self.curves, self.anchors, self.pairs[keep], self.similar[keep], dict(self.meta))




def describe_all(curves, anchors, n: int = cv.N_SAMPLES) -> cv.Descriptors:
    """Descriptors of curves with differing vertex counts, in input order (grouped by count)."""
    counts = np.array([len(c) for c in curves])
    order, parts = [], []
    for m in np.unique(counts):  # one batched call per distinct vertex count
        idx = np.flatnonzero(counts == m)
        parts.append(cv.describe(np.stack([curves[i] for i in idx]), anchors[idx], n))
        order.append(idx)
    desc = cv.Descriptors.concat(parts)
    return desc[np.argsort(np.concatenate(order), kind="stable")]


def pair_terms(pairs: PairSet, n: int = cv.N_SAMPLES) -> np.ndarray:
    """Squared difference vectors of every labelled pair, (P, 8) (see curves.squared_differences)."""
    desc = describe_all(pairs.curves, pairs.anchors, n)
    return cv.squared_differences(desc[pairs.pairs[:, 0]], desc[pairs.pairs[:, 1]])


# ----- training (Sec. 5.2) ----------------------------------------------------------------
@dataclass(frozen=True)
class FitResult:
    """Solution of (7)-(8): weights (8,), objective value, worst constraint slack, SLSQP facts."""

    weights: np.ndarray
    objective: float
    min_margin: float  # min over dissimilar pairs of ||.||_A - gamma (>= -tol when solved)
    iterations: int
    seconds: float
    message: str


def fit_weights(similar_terms, dissimilar_terms, gamma: float = 1.0,
                k_reg: float = DEFAULT_K_REG) -> FitResult:
    """Solve (7)-(8) by SLSQP with analytic Jacobians.

    similar_terms (S, m), dissimilar_terms (D, m): squared difference vectors (m = 8 for
    curves). Returns :class:`FitResult`. Raises TrainingError when a dissimilar pair has
    all-zero differences (no weights can separate it) or D is empty.
    """
    S = np.asarray(similar_terms, float).reshape(-1, np.shape(dissimilar_terms)[-1])
    D = np.asarray(dissimilar_terms, float)
    if D.ndim != 2 or len(D) == 0:
        raise TrainingError("training needs at least one dissimilar pair (else A = 0 is optimal)")
    sums = D.sum(axis=1)
    dead = np.flatnonzero(~(D.max(axis=1) > 1e-14))
    if dead.size:
        raise TrainingError(f"dissimilar pair(s) {dead.tolist()[:10]} have identical features: "
                            "no metric can put them gamma apart")
    m = D.shape[1]
    g2 = float(gamma) ** 2
    c = S.sum(axis=0) + float(k_reg)  # the objective is linear in A: c . A
    x0 = np.full(m, 1.02 * g2 / sums.min())  # uniform weights scaled to satisfy every constraint
    scale = 1.0 / float(c @ x0)  # objective ~1 at the start: SLSQP's ftol is absolute
    t0 = time.perf_counter()
    res = minimize(
        lambda a: scale * float(c @ a), x0, jac=lambda a: scale * c, method="SLSQP",
        bounds=[(0.0, None)] * m,
        constraints=[{"type": "ineq", "fun": lambda a: (D @ a - g2) / g2, "jac": lambda a: D / g2}],
        options={"maxiter": 500, "ftol": 1e-12},
    )
    seconds = time.perf_counter() - t0
    w = np.maximum(res.x, 0.0)
    w[w < 1e-10 * w.max()] = 0.0  # SLSQP leaves ~1e-13 crumbs on the inactive bounds
    margin = float(np.sqrt(np.maximum(D @ w, 0.0)).min() - gamma)
    if not res.success and margin < -1e-6 * gamma:
        raise TrainingError(f"SLSQP failed: {res.message} (worst constraint {margin:+.3g})")
    return FitResult(w, float(c @ w), margin, int(res.nit), seconds, str(res.message))


def train(pairs: PairSet, gamma: float = 1.0, k_reg: float = DEFAULT_K_REG,
          n: int = cv.N_SAMPLES, version: int = 1) -> Metric:
    """Metric weights from labelled curve pairs (paper Sec. 5.2), with a training summary."""
    T = pair_terms(pairs, n)
    fit = fit_weights(T[pairs.similar], T[~pairs.similar], gamma, k_reg)
    d = np.sqrt(T @ fit.weights)
    ds, dd = d[pairs.similar], d[~pairs.similar]
    info = {
        "pairs": int(len(pairs)), "similar": int(pairs.similar.sum()),
        "dissimilar": int((~pairs.similar).sum()),
        "similar_below_gamma": float((ds < gamma).mean()) if ds.size else None,
        "similar_distance_median": float(np.median(ds)) if ds.size else None,
        "dissimilar_distance_min": float(dd.min()),
        "objective": fit.objective, "slsqp_iterations": fit.iterations,
        "slsqp_seconds": round(fit.seconds, 5), "slsqp_message": fit.message,
    }
    info.update({k: v for k, v in pairs.meta.items() if k in ("generator", "source")})
    return Metric(fit.weights, float(gamma), float(k_reg), int(version), int(n), NAMES, info)


def retrain(metric: Metric, pairs: PairSet) -> Metric:
    """Re-solve (7)-(8) on the updated pair lists, keeping gamma, k_reg and n; version + 1."""
    new = train(pairs, metric.gamma, metric.k_reg, metric.n_samples, metric.version + 1)
    return replace(new, info={**new.info, "retrained_from_version": metric.version})


# ----- interactive-loop helpers (the GUI drives these) -----------------------------------
def classify(distance, gamma: float = 1.0):
    """Similarity class of a metric distance: one of ``CLASSES``, by thresholds on d / gamma.

    d < 0.5 gamma 'similar', < 0.75 gamma 'probably similar', < gamma 'probably different',
    else 'different' (trained dissimilar pairs sit at >= gamma). Scalar in, str out; array
    in, array of str out.
    """
    d = np.asarray(distance, float)
    k = np.searchsorted(np.asarray(THRESHOLDS) * gamma, d, side="right")
    return CLASSES[int(k)] if d.ndim == 0 else np.asarray(CLASSES)[k]


def propose_pairs(curves, rng: np.random.Generator, k: int, exclude=()) -> np.ndarray:
    """k distinct unordered index pairs (i < j) drawn uniformly from len(curves) curves, (k, 2).

    ``exclude``: pairs (any order) not to propose again. Returns fewer rows when fewer
    pairs remain.
    """
    c = len(curves) if hasattr(curves, "__len__") else int(curves)
    i, j = np.triu_indices(c, 1)
    code = i * c + j
    ex = np.asarray(exclude, int).reshape(-1, 2)
    if ex.size:
        code_ex = np.minimum(ex[:, 0], ex[:, 1]) * c + np.maximum(ex[:, 0], ex[:, 1])
        keep = ~np.isin(code, code_ex)
        i, j = i[keep], j[keep]
    pick = rng.choice(len(i), size=min(int(k), len(i)), replace=False)
    return np.column_stack([i[pick], j[pick]])


def to_reconfirm(metric: Metric, pairs: PairSet) -> np.ndarray:
    """Indices of labelled pairs whose current distance falls in the two uncertain classes."""
    d = np.sqrt(pair_terms(pairs, metric.n_samples) @ metric.weights)
    lo, hi = THRESHOLDS[0] * metric.gamma, THRESHOLDS[2] * metric.gamma
    return np.flatnonzero((d >= lo) & (d < hi))


# ----- synthetic curve families (training set, tests, the GUI's random curves) ------------
FAMILIES = ("ellipse", "figure_eight", "teardrop", "kidney", "crescent")


def family_curve(family: str, shape: float, t) -> np.ndarray:
    """Closed curve of a named family at phase t (m,) in [0, 2 pi), counter-clockwise, (m, 2).

    shape in [0, 1] is the family's one shape parameter: ellipse axis ratio 0.25..0.95;
    figure-eight (lemniscate of Gerono) height 0.4..1.2; teardrop sharpness exponent 0.5..3.5;
    kidney limacon r = b + cos(theta), b 1.9..1.05 (more dimpled as shape grows); crescent
    arc span 60..216 deg. Size ~2 across, centred near the origin, dimensionless.
    """
    t = np.asarray(t, float)
    s = float(np.clip(shape, 0.0, 1.0))
    if family == "ellipse":
        r = 0.25 + 0.7 * s
        return np.column_stack([np.cos(t), r * np.sin(t)])
    if family == "figure_eight":
        h = 0.4 + 0.8 * s
        return np.column_stack([np.cos(t), h * np.sin(t) * np.cos(t)])
    if family == "teardrop":
        m = 0.5 + 3.0 * s
        return np.column_stack([np.cos(t), np.sin(t) * np.abs(np.sin(t / 2)) ** m])
    if family == "kidney":
        b = 1.9 - 0.85 * s
        r = (b + np.cos(t)) / (b + 1.0)
        return np.column_stack([r * np.cos(t) - 0.3, r * np.sin(t)])
    if family == "crescent":
        span = np.deg2rad(60.0 + 156.0 * s)
        u = t / (2 * np.pi)  # 0..1: outer arc forward on [0, 1/2), inner arc back on [1/2, 1)
        fwd = u < 0.5
        v = np.where(fwd, 2 * u, 2 - 2 * u)  # position along the arc 0..1
        half = 0.25 * np.sin(np.pi * v)  # half thickness, pointed tips
        radius = 1.0 + np.where(fwd, half, -half)
        ang = -span / 2 + span * v
        return np.column_stack([radius * np.sin(ang), 1.0 - radius * np.cos(ang)])
    raise ValueError(f"unknown curve family {family!r}; known: {', '.join(FAMILIES)}")


def _instance(rng, family, shape, anchor_r, anchor_phi, m):
    """One world-space curve of a family: random start, timing warp, similarity, noise."""
    u = np.arange(m) / m * 2 * np.pi
    t = u + rng.uniform(0, 2 * np.pi) + rng.uniform(0, 0.35) * np.sin(u + rng.uniform(0, 6.3))
    local = family_curve(family, shape, t % (2 * np.pi))
    centre = family_curve(family, shape, np.linspace(0, 2 * np.pi, 512, endpoint=False)).mean(axis=0)
    anchor = centre + anchor_r * np.array([np.cos(anchor_phi), np.sin(anchor_phi)])
    local = local + rng.normal(0.0, 0.004, local.shape)
    rot = rng.uniform(0, 2 * np.pi)
    R = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
    scale, shift = rng.uniform(10.0, 40.0), rng.uniform(-60.0, 60.0, 2)  # mm
    return scale * local @ R.T + shift, scale * R @ anchor + shift


def random_curves(rng: np.random.Generator, k: int, m: int = 48):
    """k random synthetic curves (the GUI's 'nine random curves'): (list of (m, 2), anchors (k, 2), tags)."""
    out, anchors, tags = [], [], []
    for _ in range(int(k)):  # a handful of curves: the loop is over curves, not points
        fam = FAMILIES[rng.integers(len(FAMILIES))]
        p = dict(family=fam, shape=rng.uniform(), anchor_r=rng.uniform(0.0, 2.5),
                 anchor_phi=rng.uniform(0, 2 * np.pi))
        c, a = _instance(rng, fam, p["shape"], p["anchor_r"], p["anchor_phi"], m)
        out.append(c)
        anchors.append(a)
        tags.append(p)
    return out, np.asarray(anchors), tags


def make_training_pairs(seed: int = 0, n_similar: int = 70, n_dissimilar: int = 70,
                        m: int = 44) -> PairSet:
    """Deterministic synthetic labelled pairs (the shipped set is ``seed=0``), docs/metric.md.

    Similar: same family, shape within +-0.03, anchor placement within ~5 %/0.1 rad, each
    curve with its own similarity transform, start point, timing warp and noise.
    Dissimilar, in turn: (a) another family; (b) the same family with the shape parameter
    >= 0.45 apart; (c) the same shape with the anchor moved (angle >= 70 deg or radius
    >= 0.9 apart).
    """
    rng = np.random.default_rng(seed)
    curves, anchors, tags, pairs, labels = [], [], [], [], []

    def params():
        return dict(family=FAMILIES[rng.integers(len(FAMILIES))], shape=float(rng.uniform()),
                    anchor_r=float(rng.uniform(0.0, 2.5)), anchor_phi=float(rng.uniform(0, 2 * np.pi)))

    def emit(p, q, similar):
        for par in (p, q):
            c, a = _instance(rng, par["family"], par["shape"], par["anchor_r"], par["anchor_phi"], m)
            curves.append(c)
            anchors.append(a)
            tags.append({k: (round(v, 4) if isinstance(v, float) else v) for k, v in par.items()})
        pairs.append([len(curves) - 2, len(curves) - 1])
        labels.append(similar)

    for _ in range(n_similar):
        p = params()
        q = dict(p, shape=float(np.clip(p["shape"] + rng.uniform(-0.03, 0.03), 0, 1)),
                 anchor_r=float(max(p["anchor_r"] * (1 + rng.uniform(-0.05, 0.05)), 0.0)),
                 anchor_phi=float(p["anchor_phi"] + rng.uniform(-0.1, 0.1)))
        emit(p, q, True)
    for k in range(n_dissimilar):
        p = params()
        kind = k % 4  # a, a, b, c: half of them across families
        if kind < 2:
            others = [f for f in FAMILIES if f != p["family"]]
            q = dict(params(), family=others[rng.integers(len(others))])
        elif kind == 2:
            s = p["shape"]
            far = rng.uniform(0.0, s - 0.45) if s >= 0.5 else rng.uniform(s + 0.45, 1.0)
            q = dict(p, shape=float(far))
        else:
            p["anchor_r"] = float(rng.uniform(1.0, 2.5))
            if rng.uniform() < 0.5:
                q = dict(p, anchor_phi=float(p["anchor_phi"] + rng.choice([-1, 1]) * rng.uniform(1.22, np.pi)))
            else:
                q = dict(p, anchor_r=float(max(p["anchor_r"] - rng.uniform(0.9, 1.0), 0.0)))
        emit(p, q, False)
    meta = {"description": "synthetic labelled curve pairs for the mechhw curve metric (docs/metric.md)",
            "unit": "mm", "generator": f"mechhw.design.metric.make_training_pairs(seed={seed})",
            "tags": tags}
    return PairSet(curves, np.asarray(anchors), np.asarray(pairs, int), np.asarray(labels, bool), meta)
