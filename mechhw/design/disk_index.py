"""The stored curves of a Poisson-disk exploration, indexed for its rejection test (Sec. 4.1).

``database.explore`` asks, for every batch of probes, which probes lie closer than ``radius``
(metric units) to a stored curve. A linear test (``database.close_pairs``) costs one lower
bound per (probe, stored curve) pair, so it grows with the atlas. Here the stored curves are
kept in two parts:

* a k-d tree (``scipy.spatial.cKDTree``) over ``atlas.bound_coords`` of the older ones: the
  squared Euclidean distance of these coordinates is a lower bound of the squared metric
  distance, so a ball query at the radius (widened by 1e-9 relative for rounding) returns
  every stored curve that can be within it, and usually few others;
* a linear buffer of the newest ``buffer`` curves, tested by ``database.close_pairs``; when
  it is full the tree is rebuilt over every stored curve and the buffer is emptied.

The pairs the tree returns are decided as ``close_pairs`` decides them, with the same
operations in the same order (its feature lower bound first, then the exact
offset-minimized indicators), so the accepted set is the one of the linear test.
"""

from __future__ import annotations

import numpy as np

from mechhw.design import curves as cv

__all__ = ["BUFFER", "DiskIndex", "close_gathered"]

BUFFER = 1024  # newest stored curves tested linearly before they go into the tree
_FIELDS = ("features", "points", "kappa", "l_max", "rotation")
_WIDEN = (1 + 1e-9, 1e-10)  # ball radius^2 = r^2 * WIDEN[0] + WIDEN[1]: rounding of the tree's sums
_PAIR_CHUNK = 20000  # pairs per exact indicator evaluation (memory bound)


def close_gathered(a: cv.Descriptors, b: cv.Descriptors, i: np.ndarray, j: np.ndarray, weights,
                   radius: float) -> np.ndarray:
    """(m,) bool: metric distance < radius for the pairs (a[i], b[j]), decided as
    ``database.close_pairs`` decides them (same bound, same exact indicators, same rounding).

    i, j (m,) int indices into a and b. The FFT spectra of a and b (``Descriptors._spectra``,
    computed row by row) are computed once per side, or taken from their cache, and gathered
    per pair: only the inverse transforms are per pair.
    """
    w = np.asarray(getattr(weights, "weights", weights), float)
    r2 = float(radius) ** 2
    F, lb = _pair_bounds(a, b, i, j, w)
    out = lb < r2
    if w[6] or w[7]:
        s_idx = np.flatnonzero(out)
        out[s_idx] = _exact_close(a, b, i[s_idx], j[s_idx], F[s_idx], w, r2)
    return out


def _pair_bounds(a: cv.Descriptors, b: cv.Descriptors, i: np.ndarray, j: np.ndarray, w: np.ndarray):
    """(F, lb) per pair (a[i], b[j]): the weighted feature part of d^2 and ``close_pairs``'s
    lower bound of d^2 (F plus the gaps of the signal norms)."""
    fa, fb = a.features[i], b.features[j]
    F = np.zeros(len(i))
    for m in range(6):
        if w[m]:
            F += w[m] * (fa[:, m] - fb[:, m]) ** 2
    na, nb = a._spectra()[1], b._spectra()[1]
    pa, ka = np.sqrt(na[0, i]), np.sqrt(na[1, i])  # database._norms of the rows
    pb, kb = np.sqrt(nb[0, j]), np.sqrt(nb[1, j])
    return F, F + w[6] * (pa - pb) ** 2 / a.n + w[7] * (ka - kb) ** 2


def _exact_close(a: cv.Descriptors, b: cv.Descriptors, i: np.ndarray, j: np.ndarray, F: np.ndarray,
                 w: np.ndarray, r2: float) -> np.ndarray:
    """(m,) bool: exact d^2 < r2 for the pairs (a[i], b[j]), F their feature part
    (``curves.indicators`` on the gathered spectra, in chunks)."""
    sa, na = a._spectra()
    sb, nb = b._spectra()
    n = a.n
    out = np.zeros(len(i), bool)
    for s in range(0, len(i), _PAIR_CHUNK):
        iq, jq = i[s:s + _PAIR_CHUNK], j[s:s + _PAIR_CHUNK]
        prod = np.conj(sa[:, iq]) * sb[:, jq]
        corr = np.fft.irfft(np.stack([prod[0] + prod[1], prod[2]]), n, axis=-1)
        d2 = np.maximum(na[:, iq] + nb[:, jq] - 2.0 * corr.max(axis=-1), 0.0)
        out[s:s + _PAIR_CHUNK] = F[s:s + _PAIR_CHUNK] + w[6] * (d2[0] / n) + w[7] * d2[1] < r2
    return out


def _bounded_pairs(a: cv.Descriptors, b: cv.Descriptors, start: int, w: np.ndarray, radius: float):
    """(i, j) of the pairs (a[i], b[j]), j >= start, whose ``database.close_pairs`` lower bound
    is below radius^2 (the others are not close); b carries its spectra cache."""
    fb = b.features[start:]
    F = np.zeros((len(a), len(fb)))
    for m in range(6):
        if w[m]:
            F += w[m] * (a.features[:, m, None] - fb[None, :, m]) ** 2
    na, nb = a._spectra()[1], b._spectra()[1][:, start:]
    pa, ka = np.sqrt(na)
    pb, kb = np.sqrt(nb)
    lb = F + w[6] * (pa[:, None] - pb[None, :]) ** 2 / a.n + w[7] * (ka[:, None] - kb[None, :]) ** 2
    i, j = np.nonzero(lb < float(radius) ** 2)
    return i, j + start


class DiskIndex:
    """Stored descriptors (growing), a k-d tree over the lower-bound coordinates of the first
    ``n_tree`` of them and a linear buffer of the rest.

    weights (8,) metric; radius in metric units; ``buffer``: curves kept in the linear part
    before the tree is rebuilt (``None``: no tree, every probe against every stored curve by
    ``database.close_pairs``, the test before this index).
    """

    def __init__(self, weights, radius: float, buffer: int | None = BUFFER):
        self.w = np.asarray(getattr(weights, "weights", weights), float)
        self.radius = float(radius)
        self.buffer = np.inf if buffer is None else int(buffer)
        self.n = self.n_tree = 0
        self.tree = None
        self._arrays: dict[str, np.ndarray] = {}
        # growing arrays, one row a curve: the descriptors' fields, spec (cap, 3, n//2+1) the rfft
        # of x, y, kappa, norm2 (cap, 2) their squared norms, coords (cap, c) for the tree
        self.rebuilds = 0
        self.peak_bytes = 0  # largest array of one test: buffer pairs or gathered tree pairs, float64

    def __len__(self) -> int:
        return self.n

    @property
    def stored(self) -> cv.Descriptors:
        """The stored descriptors (views of the growing arrays, with their spectra), in insertion order."""
        out = cv.Descriptors(*(self._arrays[k][: self.n] for k in _FIELDS))
        out._cache["spec"] = np.moveaxis(self._arrays["spec"][: self.n], 0, 1)
        out._cache["norm2"] = self._arrays["norm2"][: self.n].T
        return out

    def coords(self, d: cv.Descriptors) -> np.ndarray | None:
        """(B, c) lower-bound coordinates of d (``atlas.bound_coords``), or None while no tree is used."""
        if self.buffer == np.inf:
            return None
        from mechhw.design.atlas import bound_coords

        return bound_coords(d, self.w)

    def close_any(self, d: cv.Descriptors, phi: np.ndarray | None = None) -> np.ndarray:
        """(B,) bool: is each curve of d closer than the radius to a stored curve?

        phi (B, c): ``coords(d)`` when already computed.
        """
        out = np.zeros(len(d), bool)
        if not self.n or not len(d):
            return out
        stored = self.stored
        if self.buffer == np.inf:  # no index: the plain linear test against every stored curve
            from mechhw.design.database import close_pairs

            self.peak_bytes = max(self.peak_bytes, 8 * len(d) * self.n)
            return close_pairs(d, stored, self.w, self.radius).any(axis=1)
        i, j = np.zeros(0, np.intp), np.zeros(0, np.intp)
        if self.n > self.n_tree:  # the buffer: every pair bounded, as in database.close_pairs
            i, j = _bounded_pairs(d, stored, self.n_tree, self.w, self.radius)
            self.peak_bytes = max(self.peak_bytes, 8 * len(d) * (self.n - self.n_tree))
        if self.tree is not None:
            phi = self.coords(d) if phi is None else phi
            rb = np.sqrt(self.radius**2 * _WIDEN[0] + _WIDEN[1])
            hits = self.tree.query_ball_point(phi, rb, return_sorted=False)
            counts = np.fromiter((len(h) for h in hits), np.intp, len(hits))
            if counts.sum():
                i = np.concatenate([i, np.repeat(np.arange(len(d)), counts)])
                j = np.concatenate([j, np.concatenate([np.asarray(h, np.intp) for h in hits if len(h)])])
        self.peak_bytes = max(self.peak_bytes, 8 * len(i))
        if not len(i):
            return out
        r2 = self.radius**2
        F, lb = _pair_bounds(d, stored, i, j, self.w)
        live = np.flatnonzero(lb < r2)
        if not (self.w[6] or self.w[7]):
            out[i[live]] = True
            return out
        # a probe is close once one pair is: its candidates in order of their bound, in rounds
        # of ranks [0, 1), [1, 2), [2, 4), ...; a probe found close drops out of later rounds
        live = live[np.lexsort((lb[live], i[live]))]
        first = np.flatnonzero(np.r_[True, i[live][1:] != i[live][:-1]])
        rank = np.arange(len(live)) - np.repeat(first, np.diff(np.r_[first, len(live)]))
        lo = 0
        while lo <= rank.max(initial=-1):
            hi = max(1, 2 * lo)
            q = live[(rank >= lo) & (rank < hi)]
            q = q[~out[i[q]]]
            if len(q):
                out[i[q[_exact_close(d, stored, i[q], j[q], F[q], self.w, r2)]]] = True
            lo = hi
        return out

    def add(self, d: cv.Descriptors, phi: np.ndarray | None = None) -> None:
        """Store the curves d (phi (B, c): their ``coords``); rebuild the tree when the buffer is full."""
        m = len(d)
        if not m:
            return
        spec, norm2 = d._spectra()
        rows = {k: getattr(d, k) for k in _FIELDS}
        rows["spec"], rows["norm2"] = np.moveaxis(spec, 1, 0), norm2.T  # row-major: one row a curve
        if self.buffer != np.inf:
            rows["coords"] = self.coords(d) if phi is None else phi
        cap = len(self._arrays["features"]) if self._arrays else 0
        if self.n + m > cap:  # grow by doubling: O(1) amortized copying per stored curve
            cap = max(2 * cap, self.n + m, 64)
            for k, v in rows.items():
                grown = np.empty((cap,) + v.shape[1:], v.dtype)
                if self.n:
                    grown[: self.n] = self._arrays[k][: self.n]
                self._arrays[k] = grown
        for k, v in rows.items():
            self._arrays[k][self.n:self.n + m] = v
        self.n += m
        if self.n - self.n_tree >= self.buffer:
            from scipy.spatial import cKDTree

            self.tree = cKDTree(self._arrays["coords"][: self.n], balanced_tree=False, compact_nodes=False)
            self.n_tree = self.n
            self.rebuilds += 1

    @property
    def nbytes(self) -> int:
        """Bytes held (capacity, up to twice what is used): the stored descriptors, their spectra,
        the coordinates (which the tree references, not copies) and the tree's index array."""
        tree = 0 if self.tree is None else self.tree.indices.nbytes
        return sum(a.nbytes for a in self._arrays.values()) + tree
