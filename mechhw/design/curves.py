"""Closed motion curves: resampling, features and distance (paper Sec. 5.1).

A curve is a closed polygon ``(n, 2)`` (or ``(n, 3)``, projected onto its best-fit plane) in
any length unit; the last vertex connects back to the first. Every curve belongs to the
mechanism that traces it through the mechanism's *anchor* (a fixed point of its frame, e.g.
the crank axis), because the metric must see where the curve lies relative to the mechanism.

Pipeline (all batched over curves, no per-curve Python loops):

``describe(curves, anchors)`` resamples with constant arc-length strides (timing discarded),
moves the anchor to the origin, rotates into the principal (PCA) frame, scales by
``1 / l_max`` and returns :class:`Descriptors`: the six features ``f1..f6`` plus the
normalized points and discrete curvatures the pairwise indicators ``d_pos`` and ``d_angle``
need. ``distances(query, db, A)`` evaluates ``||f_q - f_j||_A`` against every stored curve,
the two indicators minimized over all cyclic start offsets at once.

Conventions (the paper leaves them open; docs/metric.md discusses each):

* The principal frame is a proper rotation (no reflection): ``v_min`` is ``v_max`` turned by
  +90 degrees, and ``v_max`` points from the anchor towards the curve's centroid (third
  moment breaks the tie when the centroid sits on the anchor).
* ``f2`` is the signed area, positive for counter-clockwise traversal (the printed
  ``1/2 sum c_j x c_(j-1)`` is the same up to a global sign, which no distance sees).
* ``f5`` (printed garbled as ``arcsin(||d|| x ||v_max||)``) is ``arcsin(d_hat x v_max)``: the
  angle, in [-pi/2, pi/2] rad, between the principal axis and the anchor-to-centroid line.
* The centroid is the vertex mean of the arc-length resampled curve (the wire's centroid).
* Traversal direction is kept, as in the paper: a curve and its reverse are different.
* ``d_pos`` and ``d_angle`` are each minimized over their own offset, as printed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from mechhw.errors import MechhwError

__all__ = [
    "FEATURE_NAMES",
    "INDICATOR_NAMES",
    "N_SAMPLES",
    "DegenerateCurve",
    "Descriptors",
    "curvature",
    "describe",
    "distance",
    "distances",
    "features",
    "indicators",
    "lower_bounds",
    "nearest",
    "normalize",
    "project_to_plane",
    "resample",
    "self_intersections",
    "squared_differences",
    "within",
]

FEATURE_NAMES = (
    "length",
    "area",
    "ellipticity",
    "anchor_distance",
    "orientation",
    "self_intersections",
)
INDICATOR_NAMES = ("d_pos", "d_angle")
N_SAMPLES = 64  # points per resampled curve, unless the caller asks otherwise

# Turning angles near 180 deg (cusps, loops smaller than the stride, a slider tracing a
# segment back and forth) make 2 tan(theta/2) blow up, and there its value is a sampling
# artifact: two samplings of the same cusp gave d_angle^2 ~ 500 uncapped. |kappa| is capped
# at 4 (theta ~ 127 deg), which keeps it monotone in theta and bounded.
_KAPPA_CAP = 4.0
_CHUNK = 128  # curves per block in the O(n^2) self-intersection test (memory bound)
_ISOTROPIC = 1e-9  # relative eigenvalue gap below which PCA has no principal direction
# Crossings exactly through vertices (symmetric curves sampled on their double point) are
# made generic by a fixed 1e-9 jitter of the normalized points; edge pairs closer than
# 1e-6 rad to parallel never count, so the jitter cannot create crossings between
# overlapping collinear edges.
_JITTER = 1e-9
_PARALLEL = 1e-6
_EXACT_BUDGET = 1024  # exact (FFT) evaluations before nearest/within sift with float32 GEMM


class DegenerateCurve(MechhwError, ValueError):
    """A curve has no extent (zero length or all points on one spot): no features exist."""

    exit_code = 3

    def __init__(self, indices, reason: str):
        self.indices = [int(i) for i in np.atleast_1d(indices)]
        shown = ", ".join(map(str, self.indices[:10])) + (" ..." if len(self.indices) > 10 else "")
        super().__init__(f"degenerate curve(s) [{shown}]: {reason}")


# ----- geometry helpers -------------------------------------------------------------------
def _cross(a, b):
    """z of the 2-D cross product, broadcast over leading axes; a, b (..., 2)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _as_batch(curves) -> tuple[np.ndarray, bool]:
    """(B, n, d) float array and whether the input was a single (n, d) curve."""
    c = np.asarray(curves, dtype=float)
    single = c.ndim == 2
    c = c[None] if single else c
    if c.ndim != 3 or c.shape[-1] not in (2, 3) or c.shape[1] < 3:
        raise ValueError(f"curves must be (n, 2|3) or (B, n, 2|3) with n >= 3, got {np.shape(curves)}")
    return c, single


def resample(curves, n: int = N_SAMPLES) -> np.ndarray:
    """Resample closed polygons with n constant arc-length strides, starting at vertex 0.

    curves : (m, d) or (B, m, d) float, any unit; the polygon closes from the last vertex
    back to the first. Returns (n, d) or (B, n, d) in the same unit. Timing (the spacing of
    the input vertices) is discarded.
    """
    c, single = _as_batch(curves)
    B, m, d = c.shape
    closed = np.concatenate([c, c[:, :1]], axis=1)  # (B, m+1, d)
    seg = np.linalg.norm(np.diff(closed, axis=1), axis=-1)  # (B, m)
    cum = np.concatenate([np.zeros((B, 1)), np.cumsum(seg, axis=1)], axis=1)  # (B, m+1)
    total = cum[:, -1]
    bad = ~(total > 0) | ~np.isfinite(total)
    if bad.any():
        raise DegenerateCurve(np.flatnonzero(bad), "zero or non-finite length")
    # One searchsorted for all rows: row b's normalized arc lengths live in [2b, 2b+1].
    rows = 2.0 * np.arange(B)[:, None]
    frac = cum / total[:, None]
    targets = np.arange(n) / n
    idx = np.searchsorted((frac + rows).ravel(), (targets + rows).ravel(), side="right")
    idx = idx.reshape(B, n) - 1 - (m + 1) * np.arange(B)[:, None]
    idx = np.clip(idx, 0, m - 1)
    s = targets[None] * total[:, None]  # arc length of each sample (B, n)
    start = np.take_along_axis(cum, idx, axis=1)
    length = np.take_along_axis(seg, idx, axis=1)
    w = np.divide(s - start, length, out=np.zeros_like(s), where=length > 0)
    p0 = np.take_along_axis(closed, idx[..., None], axis=1)
    p1 = np.take_along_axis(closed, idx[..., None] + 1, axis=1)
    out = p0 + w[..., None] * (p1 - p0)
    return out[0] if single else out


def project_to_plane(curves, anchors=None):
    """Project 3-D curves (and anchors) onto each curve's best-fit plane (least squares).

    curves : (n, 3) or (B, n, 3); anchors : (3,) or (B, 3), default the origin.
    Returns (points (..., n, 2), anchors (..., 2), basis (..., 2, 3)): in-plane coordinates
    about the curve centroid and the two orthonormal in-plane axes. The anchor keeps only
    its in-plane component. The plane normal (axis0 x axis1) is oriented to make a positive
    dot product with (1e-12, 1e-6, 1) (i.e. +z, then +y, then +x on ties), so that a curve
    drawn in the xy plane keeps its handedness.
    """
    c, single = _as_batch(curves)
    if c.shape[-1] != 3:
        raise ValueError(f"project_to_plane needs 3-D curves, got {c.shape}")
    a = np.zeros((c.shape[0], 3)) if anchors is None else np.broadcast_to(
        np.asarray(anchors, float), (c.shape[0], 3))
    mean = c.mean(axis=1)
    _, _, vt = np.linalg.svd(c - mean[:, None], full_matrices=False)  # (B, 3, 3)
    basis = vt[:, :2].copy()
    normal = np.cross(basis[:, 0], basis[:, 1])
    flip = normal @ np.array([1e-12, 1e-6, 1.0]) < 0
    basis[flip, 1] *= -1.0
    pts = np.einsum("bnk,bjk->bnj", c - mean[:, None], basis)
    anc = np.einsum("bk,bjk->bj", a - mean, basis)
    if single:
        return pts[0], anc[0], basis[0]
    return pts, anc, basis


# ----- normalization and features ---------------------------------------------------------
class Normalized(NamedTuple):
    """Curves in the metric's normalized frame (anchor at origin, PCA axes, 1/l_max)."""

    points: np.ndarray  # (B, n, 2) dimensionless
    l_max: np.ndarray  # (B,) extent along v_max, input unit
    l_min: np.ndarray  # (B,) extent along v_min, input unit
    rotation: np.ndarray  # (B, 2, 2) rows v_max, v_min in input coordinates


def normalize(curves, anchors=None, n: int = N_SAMPLES) -> Normalized:
    """Resample, put the anchor at the origin, rotate to the PCA frame and scale by 1/l_max.

    curves : (m, 2|3) or (B, m, 2|3) any unit; anchors : (2|3,) or (B, 2|3), default origin.
    3-D input is first projected onto its best-fit plane. Returns :class:`Normalized`
    with a batch axis even for a single curve.
    """
    c, _ = _as_batch(curves)
    B, _, dim = c.shape
    a = np.zeros((B, dim)) if anchors is None else np.asarray(anchors, float)
    a = np.broadcast_to(a.reshape(-1, dim) if a.ndim == 1 else a, (B, dim))
    if dim == 3:
        c, a, _ = project_to_plane(c, a)
    p = resample(c, n) - a[:, None, :]  # anchor at the origin
    com = p.mean(axis=1)
    r = p - com[:, None]
    sxx, syy = (r[..., 0] ** 2).mean(1), (r[..., 1] ** 2).mean(1)
    sxy = (r[..., 0] * r[..., 1]).mean(1)
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # major axis of the 2x2 covariance
    v = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    # An isotropic covariance (circle, regular polygon) has no principal axis: rounding
    # noise would pick one at random. Take the anchor-to-centroid line there instead.
    aniso = np.hypot(sxx - syy, 2.0 * sxy) / np.maximum(sxx + syy, 1e-300)
    com_len = np.linalg.norm(com, axis=1)
    tie = (aniso < _ISOTROPIC) & (com_len > 1e-9 * np.sqrt(sxx + syy))
    v[tie] = com[tie] / com_len[tie, None]
    along = np.einsum("bk,bk->b", com, v)
    skew = (np.einsum("bnk,bk->bn", r, v) ** 3).sum(1)
    spread = np.sqrt(sxx + syy)
    sign = np.where(np.abs(along) > 1e-9 * spread, np.sign(along), np.where(skew < 0, -1.0, 1.0))
    v = v * sign[:, None]
    rot = np.stack([v, np.stack([-v[:, 1], v[:, 0]], axis=-1)], axis=1)  # (B, 2, 2), det +1
    local = np.einsum("bnk,bjk->bnj", p, rot)
    l_max = np.ptp(local[..., 0], axis=1)
    l_min = np.ptp(local[..., 1], axis=1)
    bad = ~(l_max > 1e-12 * np.abs(local).max(axis=(1, 2)))
    if bad.any():
        raise DegenerateCurve(np.flatnonzero(bad), "no extent along the principal direction")
    return Normalized(local / l_max[:, None, None], l_max, l_min, rot)


def curvature(points) -> np.ndarray:
    """Discrete curvature 2 (t_k x t_(k+1)) / (1 + t_k . t_(k+1)) at every vertex (Bergou 2010).

    points : (n, 2) or (B, n, 2), closed. Returns (n,) or (B, n), dimensionless (integrated
    curvature = 2 tan(turning angle / 2), so it is invariant to scale), clipped to
    [-4, 4] (turning angles beyond ~127 deg: cusps and sub-stride loops, see ``_KAPPA_CAP``).
    """
    p = np.asarray(points, float)
    e_in = p - np.roll(p, 1, axis=-2)  # edge arriving at vertex k
    norm = np.linalg.norm(e_in, axis=-1, keepdims=True)
    t_in = e_in / np.maximum(norm, 1e-300)
    t_out = np.roll(t_in, -1, axis=-2)  # edge leaving vertex k
    cos = np.einsum("...k,...k->...", t_in, t_out)
    kappa = 2.0 * _cross(t_in, t_out) / np.maximum(1.0 + cos, 1e-12)
    return np.clip(kappa, -_KAPPA_CAP, _KAPPA_CAP)


def self_intersections(points) -> np.ndarray:
    """Number of crossings between non-neighbouring edges of closed polygons.

    points : (n, 2) or (B, n, 2). Returns () or (B,) int. Edges are half-open [p_i, p_i+1),
    the points get a fixed 1e-9 relative jitter so a crossing exactly through vertices counts
    once; (nearly) parallel edge pairs never count, so a segment traced back and forth has 0.
    """
    p = np.asarray(points, float)
    single = p.ndim == 2
    p = p[None] if single else p
    B, n, _ = p.shape
    pairs = np.triu(np.ones((n, n), dtype=bool), 2)  # edge i, edge j > i + 1
    pairs[0, n - 1] = False  # first and last edge are neighbours too
    ext = np.abs(p - p.mean(axis=1, keepdims=True)).max(axis=(1, 2))
    jitter = np.random.default_rng(20130721).uniform(-1.0, 1.0, (n, 2)) * _JITTER
    out = np.zeros(B, dtype=int)
    for s in range(0, B, _CHUNK):  # blocks of curves, vectorized inside: bounds memory only
        q = p[s : s + _CHUNK] + jitter * ext[s : s + _CHUNK, None, None]
        x, y = q[..., 0], q[..., 1]
        ex, ey = np.roll(x, -1, axis=1) - x, np.roll(y, -1, axis=1) - y
        x0, x1 = np.minimum(x, x + ex), np.maximum(x, x + ex)
        y0, y1 = np.minimum(y, y + ey), np.maximum(y, y + ey)
        # Bounding-box overlap of every edge pair first: few pairs survive to the exact test.
        ov = x1[:, :, None] >= x0[:, None, :]
        ov &= x1[:, None, :] >= x0[:, :, None]
        ov &= y1[:, :, None] >= y0[:, None, :]
        ov &= y1[:, None, :] >= y0[:, :, None]
        ov &= pairs
        b, i, j = np.nonzero(ov)
        exi, eyi, exj, eyj = ex[b, i], ey[b, i], ex[b, j], ey[b, j]
        wx, wy = x[b, j] - x[b, i], y[b, j] - y[b, i]
        den = exi * eyj - eyi * exj
        sg = np.where(den < 0, -1.0, 1.0)
        den, sn, un = den * sg, (wx * eyj - wy * exj) * sg, (wx * eyi - wy * exi) * sg
        scale = np.hypot(exi, eyi) * np.hypot(exj, eyj)
        hit = (den > _PARALLEL * scale) & (sn >= 0) & (sn < den) & (un >= 0) & (un < den)
        out[s : s + _CHUNK] = np.bincount(b[hit], minlength=len(q))
    return out[0] if single else out


def _features_from(norm: Normalized) -> np.ndarray:
    """f1..f6 (B, 6) from normalized curves, see :func:`features`."""
    c = norm.points
    e = np.roll(c, -1, axis=1) - c
    length = np.linalg.norm(e, axis=-1).sum(1)
    area = 0.5 * _cross(c, np.roll(c, -1, axis=1)).sum(1)  # CCW positive
    ellipticity = norm.l_min / norm.l_max
    com = c.mean(axis=1)
    dist = np.linalg.norm(com, axis=1)  # |d|, d = anchor (origin) - centroid
    # d_hat x v_max with v_max = (1, 0) in this frame is -d_y/|d| = com_y/|com|.
    sin = np.divide(com[:, 1], dist, out=np.zeros_like(dist), where=dist > 1e-12)
    orientation = np.arcsin(np.clip(sin, -1.0, 1.0))
    crossings = self_intersections(c).astype(float)
    return np.stack([length, area, ellipticity, dist, orientation, crossings], axis=1)


def features(curves, anchors=None, n: int = N_SAMPLES) -> np.ndarray:
    """The six curve features of paper Sec. 5.1 in the normalized frame.

    curves : (m, 2|3) or (B, m, 2|3); anchors : (B, 2|3) or (2|3,), default origin.
    Returns (B, 6) (or (6,) for one curve): length [1/l_max], signed area [1/l_max^2],
    ellipticity l_min/l_max, anchor distance [1/l_max], relative orientation [rad],
    self-intersection count.
    """
    single = np.asarray(curves).ndim == 2
    f = _features_from(normalize(curves, anchors, n))
    return f[0] if single else f


# ----- descriptors and distances ----------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Descriptors:
    """What the metric stores per curve: features, normalized points and curvatures.

    features (B, 6); points (B, n, 2) normalized; kappa (B, n); l_max (B,) input unit;
    rotation (B, 2, 2) rows v_max, v_min. ``to_arrays``/``from_arrays`` round-trip through
    NPZ; FFT spectra and the fast-query matrix are derived lazily and cached.
    """

    features: np.ndarray
    points: np.ndarray
    kappa: np.ndarray
    l_max: np.ndarray
    rotation: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return self.features.shape[0]

    @property
    def n(self) -> int:
        """Points per resampled curve."""
        return self.points.shape[1]

    def __getitem__(self, key) -> "Descriptors":
        """A subset (int, slice, index or boolean array); always keeps the batch axis."""
        if isinstance(key, (int, np.integer)):
            key = slice(int(key), int(key) + 1 or None)
        return Descriptors(self.features[key], self.points[key], self.kappa[key],
                           self.l_max[key], self.rotation[key])

    @staticmethod
    def concat(parts) -> "Descriptors":
        """Stack several Descriptors with the same n into one (derived caches carried over).

        Growing a database one accepted sample at a time stays O(B) copying per step: the
        spectra and the float32 query matrix are concatenated, not recomputed, when every
        part has them (``_spectra()`` / ``_fast()`` called once on each part).
        """
        parts = list(parts)
        out = Descriptors(*(np.concatenate([getattr(p, k) for p in parts])
                            for k in ("features", "points", "kappa", "l_max", "rotation")))
        for key, axis in (("spec", 1), ("norm2", 1), ("fast", 1)):
            if all(key in p._cache for p in parts):
                out._cache[key] = np.concatenate([p._cache[key] for p in parts], axis=axis)
        return out

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """Plain arrays for ``np.savez`` (no pickle)."""
        return {prefix + k: getattr(self, k) for k in ("features", "points", "kappa", "l_max", "rotation")}

    @staticmethod
    def from_arrays(arrays, prefix: str = "") -> "Descriptors":
        """Inverse of :meth:`to_arrays` (accepts an ``np.load`` result)."""
        return Descriptors(*(np.asarray(arrays[prefix + k], float)
                             for k in ("features", "points", "kappa", "l_max", "rotation")))

    def resampled(self, n: int) -> "Descriptors":
        """Same curves with n points (re-arc-length-sampled normalized polygons, new kappa)."""
        if n == self.n:
            return self
        pts = resample(self.points, n)
        return Descriptors(self.features, pts, curvature(pts), self.l_max, self.rotation)

    def _spectra(self):
        """rfft of x, y, kappa (3, B, n//2+1) and the squared norms (2, B); cached."""
        if "spec" not in self._cache:
            sig = np.stack([self.points[..., 0], self.points[..., 1], self.kappa])
            self._cache["spec"] = np.fft.rfft(sig, axis=-1)
            self._cache["norm2"] = np.stack([(self.points**2).sum((1, 2)), (self.kappa**2).sum(1)])
        return self._cache["spec"], self._cache["norm2"]

    def _fast(self):
        """float32 (3n, B) stack [x; y; kappa] for the circulant-GEMM query path; cached."""
        if "fast" not in self._cache:
            m = np.concatenate([self.points[..., 0], self.points[..., 1], self.kappa], axis=1)
            self._cache["fast"] = np.ascontiguousarray(m.T, dtype=np.float32)
            self._spectra()
        return self._cache["fast"]


def describe(curves, anchors=None, n: int = N_SAMPLES) -> Descriptors:
    """Descriptors of one (m, 2|3) or many (B, m, 2|3) curves; anchors (2|3,) or (B, 2|3).

    Curves with different vertex counts: describe them in groups and ``Descriptors.concat``.
    """
    norm = normalize(curves, anchors, n)
    return Descriptors(_features_from(norm), norm.points, curvature(norm.points),
                       norm.l_max, norm.rotation)


def _common(a: Descriptors, b: Descriptors) -> tuple[Descriptors, Descriptors]:
    """Upsample the coarser side so both have the same number of points (paper Sec. 5.1)."""
    if a.n < b.n:
        a = a.resampled(b.n)
    elif b.n < a.n:
        b = b.resampled(a.n)
    return a, b


def indicators(a: Descriptors, b: Descriptors) -> tuple[np.ndarray, np.ndarray]:
    """Squared pairwise indicators d_pos^2 and d_angle^2 (paper Eq. 5, 6), exact float64.

    a, b : Descriptors of equal length B or one of length 1 (broadcast). Returns two (B,)
    arrays: d_pos^2 = 1/n min_l sum_k |a_k - b_(k+l)|^2 (normalized units squared) and
    d_angle^2 = min_l sum_k (kappa_a,k - kappa_b,(k+l))^2, all offsets l at once through
    FFT cross-correlation.
    """
    a, b = _common(a, b)
    n = a.n
    sa, na = a._spectra()
    sb, nb = b._spectra()
    prod = np.conj(sa) * sb  # (3, B, n//2+1)
    corr = np.fft.irfft(np.stack([prod[0] + prod[1], prod[2]]), n, axis=-1)  # (2, B, n)
    best = corr.max(axis=-1)
    d2 = np.maximum(na + nb - 2.0 * best, 0.0)
    return d2[0] / n, d2[1]


def squared_differences(a: Descriptors, b: Descriptors) -> np.ndarray:
    """The 8 squared entries of the difference vector per pair: (f_a - f_b)^2, d_pos^2, d_angle^2.

    a, b : Descriptors, equal length B or one of length 1. Returns (B, 8); the metric's
    squared distance is ``squared_differences(a, b) @ A``.
    """
    dp, da = indicators(a, b)
    return np.column_stack([(a.features - b.features) ** 2, dp, da])


def _weights(A) -> np.ndarray:
    """Diagonal metric weights (8,) from an array or anything with ``.weights``."""
    w = np.asarray(getattr(A, "weights", A), dtype=float).reshape(-1)
    if w.shape != (8,) or (w < 0).any() or not np.isfinite(w).all():
        raise ValueError(f"metric weights must be 8 finite values >= 0, got {w}")
    return w


def distances(query: Descriptors, db: Descriptors, A, exact: bool = False) -> np.ndarray:
    """Metric distance from ONE query curve to every stored curve, (B,) normalized units.

    query : Descriptors of length 1; db : Descriptors of length B; A : (8,) weights or a
    Metric. ``exact=False`` (default) evaluates the offset search as one float32 GEMM of the
    stored [x; y; kappa] stack with the query's circulant matrices (error in d^2 below a
    rigorous bound, typically ~1e-5); ``exact=True`` uses the float64 FFT path of
    :func:`indicators`. For the best few or those within a radius prefer :func:`nearest`
    and :func:`within`: exact and several times faster.
    """
    w = _weights(A)
    if len(query) != 1:
        raise ValueError(f"query must hold one curve, got {len(query)}")
    query, db = _common(query, db)
    if exact:
        d2 = squared_differences(query, db) @ w
        return np.sqrt(d2)
    return np.sqrt(_fast_sq(query, db, w)[0])


def _fast_sq(query: Descriptors, db: Descriptors, w: np.ndarray, idx=None):
    """Squared distances by float32 circulant GEMM to db (or db[idx]), with an error bound.

    Returns (d2 (B,), bound (B,)): |d2 - exact d2| <= bound. A float32 dot product of
    length L errs by at most (L + 2) u |x| |y| (u = 2^-24, any summation order, inputs
    rounded), which bounds each offset's correlation and hence the max over offsets.
    """
    n = db.n
    full = idx is None or ("fast" in db._cache and len(idx) > len(db) // 3)  # a gather ~ a GEMM pass
    if full:
        mat, norm2 = db._fast(), db._spectra()[1]  # (3n, B) float32, (2, B)
    elif "fast" in db._cache:
        mat, norm2 = db._cache["fast"][:, idx], db._cache["norm2"][:, idx]
    else:  # from the rows only (a memory-mapped atlas with no float32 matrix)
        sub = db[np.asarray(idx)]
        mat, norm2 = sub._fast(), sub._cache["norm2"]
    circ = (np.arange(n)[None, :] - np.arange(n)[:, None]) % n  # [l, m] -> m - l
    q, qk = query.points[0], query.kappa[0]
    qpos = np.concatenate([q[circ, 0], q[circ, 1]], axis=1).astype(np.float32)  # (n, 2n)
    best_pos = (qpos @ mat[: 2 * n]).max(axis=0)  # max over offsets l
    best_k = (qk[circ].astype(np.float32) @ mat[2 * n :]).max(axis=0)
    qn_pos, qn_k = (q**2).sum(), (qk**2).sum()
    dpos2 = np.maximum(qn_pos + norm2[0] - 2.0 * best_pos, 0.0) / n
    dang2 = np.maximum(qn_k + norm2[1] - 2.0 * best_k, 0.0)
    feats = db.features if full else db.features[idx]
    df = feats - query.features[0]
    d2 = (df * df) @ w[:6] + w[6] * dpos2 + w[7] * dang2
    u = 2.0**-24
    bound = 2.0 * u * (w[6] * 2 * (2 * n + 2) * np.sqrt(qn_pos * norm2[0]) / n
                       + w[7] * 2 * (n + 2) * np.sqrt(qn_k * norm2[1])) + 1e-12 * (1 + d2)
    if full and idx is not None:
        d2, bound = d2[idx], bound[idx]
    return d2, bound


def _rows(db: Descriptors, idx) -> tuple[np.ndarray, np.ndarray]:
    """Spectra (3, m, n//2+1) and squared norms (2, m) of db[idx]: gathered from db's cached
    spectra, or computed from the m rows only (a memory-mapped atlas is touched there only)."""
    if "spec" in db._cache:
        return db._cache["spec"][:, idx], db._cache["norm2"][:, idx]
    sub = db[np.asarray(idx)]
    return sub._spectra()


def _exact_sq(query: Descriptors, db: Descriptors, w: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Exact squared distances (float64 FFT) from the query to db[idx] (m,), over every offset."""
    n = db.n
    sq, nq = query._spectra()
    sb, nb = _rows(db, idx)
    prod = np.conj(sq) * sb
    corr = np.fft.irfft(np.stack([prod[0] + prod[1], prod[2]]), n, axis=-1)
    d2 = np.maximum(nq + nb - 2.0 * corr.max(axis=-1), 0.0)
    df = db.features[idx] - query.features[0]
    return (df * df) @ w[:6] + w[6] * d2[0] / n + w[7] * d2[1]


def lower_bounds(query: Descriptors, db: Descriptors, A) -> np.ndarray:
    """A cheap lower bound (B,) on the squared distance to every stored curve, O(B) work.

    Features enter exactly; for the indicators, sum_k |q_k - c_(k+l)|^2 >= (|q| - |c|)^2 for
    every offset l (triangle inequality), likewise for the curvatures.
    """
    w = _weights(A)
    query, db = _common(query, db)
    _, nq = query._spectra()
    _, nb = db._spectra()
    gap = (np.sqrt(nb) - np.sqrt(nq)) ** 2  # (2, B)
    df = db.features - query.features[0]
    return (df * df) @ w[:6] + w[6] * gap[0] / db.n + w[7] * gap[1]


def nearest(query: Descriptors, db: Descriptors, A, k: int = 5, candidates: int = 256):
    """The k stored curves closest to the query, exactly: (indices (k,), distances (k,)), best first.

    The ``candidates`` curves with the smallest :func:`lower_bounds` are evaluated exactly
    (float64 FFT), then every curve whose bound still beats the k-th distance found; if
    that is many, they are first sifted by the float32 path with its rigorous error bound.
    Every curve left out provably cannot enter the top k.
    """
    w = _weights(A)
    query, db = _common(query, db)
    k = min(int(k), len(db))
    lb = lower_bounds(query, db, w)
    m = min(len(db), max(k, int(candidates)))
    first = np.argpartition(lb, m - 1)[:m] if m < len(db) else np.arange(len(db))
    d2 = _exact_sq(query, db, w, first)
    kth = np.partition(d2, k - 1)[k - 1]
    rest = np.setdiff1d(np.flatnonzero(lb <= kth), first, assume_unique=True)
    if len(rest) > _EXACT_BUDGET:  # loose bound: sift with the float32 path and its error bound
        f2, err = _fast_sq(query, db, w, rest)
        kth = min(kth, np.partition(np.concatenate([d2, f2 + err]), k - 1)[k - 1])
        rest = rest[f2 - err <= kth]
    idx, d2 = np.concatenate([first, rest]), np.concatenate([d2, _exact_sq(query, db, w, rest)])
    order = np.lexsort((idx, d2))[:k]  # ties broken by index: deterministic
    return idx[order], np.sqrt(d2[order])


def within(query: Descriptors, db: Descriptors, A, radius: float):
    """Stored curves closer than radius to the query, exactly: (indices, distances), nearest first.

    For Poisson-disk rejection (Sec. 4.1): only curves whose :func:`lower_bounds` is below
    radius^2 (and, if many, whose bounded float32 distance is) are evaluated exactly.
    """
    w = _weights(A)
    query, db = _common(query, db)
    cand = np.flatnonzero(lower_bounds(query, db, w) < radius**2)
    if len(cand) > _EXACT_BUDGET:
        f2, err = _fast_sq(query, db, w, cand)
        cand = cand[f2 - err < radius**2]
    d = np.sqrt(_exact_sq(query, db, w, cand))
    hit = d < radius
    order = np.argsort(d[hit], kind="stable")
    return cand[hit][order], d[hit][order]


def distance(curve_a, curve_b, A, anchor_a=None, anchor_b=None, n: int = N_SAMPLES) -> float:
    """Metric distance between two curves given as points (convenience, exact path)."""
    da, db = describe(curve_a, anchor_a, n), describe(curve_b, anchor_b, n)
    return float(np.sqrt(squared_differences(da, db) @ _weights(A))[0])
