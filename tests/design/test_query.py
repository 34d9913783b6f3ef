"""The exact query at scale: best-first k-d tree search, batched alignment, database.query.

Truth: the exact distance to every stored curve (``curves.distances(exact=True)``, ties broken
by index) and similarities built by hand.
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mechhw.design import atlas as A
from mechhw.design import curves as cv
from mechhw.design import database as D
from mechhw.design.placement import Similarity, align, align_batch
from mechhw.files.database import load_database, shipped_path


@pytest.fixture(scope="module")
def shipped():
    return load_database(shipped_path())


def _brute(q, d, w, k):
    full = cv.distances(q, d, w, exact=True)
    top = np.lexsort((np.arange(len(full)), full))[:k]
    return top, full[top]


def _targets(db, count, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        c = db.curves[rng.integers(len(db))]
        out.append(c[::2] * rng.uniform(0.5, 2.0) + rng.normal(0, 0.3, (48, 2)))
    return out


@pytest.mark.parametrize("k,candidates", [(1, (32,)), (5, (32, 256)), (5, (1, 2, 4)), (20, (8,)), (5, ())])
def test_best_first_tree_search_equals_the_full_scan(shipped, k, candidates):
    """Top k through the tree, from as few as k first candidates (many rounds, then the ball
    query; or the ball query alone), against the exact distance to every curve; same indices
    in the same order, same distances."""
    d, w = shipped.shape, shipped.weights
    tree = cKDTree(A.bound_coords(d, w), balanced_tree=False, compact_nodes=False)
    for x in _targets(shipped, 12, seed=k + len(candidates)):
        q = cv.describe(x, x.mean(0))
        idx, dist = A.nearest(q, d, w, k=k, index=tree, candidates=candidates)
        top, dtop = _brute(q, d, w, k)
        np.testing.assert_array_equal(idx, top)
        np.testing.assert_allclose(dist, dtop, rtol=1e-12, atol=1e-15)


def test_float32_sift_and_exact_ties_keep_the_full_scan_result(shipped, monkeypatch):
    """With the exact budget at 4 curves every round goes through the float32 sift; with every
    curve stored twice, ties at equal distance are broken by index as in the full scan."""
    monkeypatch.setattr(cv, "_EXACT_BUDGET", 4)
    half = shipped.shape[np.arange(0, len(shipped), 2)]
    d = cv.Descriptors.concat([half, half])  # curve j and j + len(half) are identical
    w = shipped.weights
    tree = cKDTree(A.bound_coords(d, w))
    for x in _targets(shipped, 8, seed=3):
        q = cv.describe(x, x.mean(0))
        idx, dist = A.nearest(q, d, w, k=6, index=tree, candidates=(2, 4))
        top, dtop = _brute(q, d, w, 6)
        np.testing.assert_array_equal(idx, top)
        np.testing.assert_allclose(dist, dtop, rtol=1e-12, atol=1e-15)
        assert np.all(idx[1::2] - idx[::2] == len(half))  # each tie: the lower index first


def test_query_on_memory_maps_reads_rows_only(shipped, tmp_path):
    """Descriptors as read-only memory maps (no spectra cached for the atlas): same result, and
    the atlas gets no derived caches (its spectra would be 1.6 KiB a curve)."""
    for key, a in shipped.shape.to_arrays().items():
        np.save(tmp_path / f"{key}.npy", a)
    d = cv.Descriptors(*(np.load(tmp_path / f"{k}.npy", mmap_mode="r")
                         for k in ("features", "points", "kappa", "l_max", "rotation")))
    w = shipped.weights
    tree = cKDTree(A.bound_coords(d, w))
    for x in _targets(shipped, 4, seed=5):
        q = cv.describe(x, x.mean(0))
        idx, dist = A.nearest(q, d, w, k=5, index=tree)
        top, _ = _brute(q, shipped.shape, w, 5)
        np.testing.assert_array_equal(idx, top)
    assert d._cache == {}


def test_align_batch_recovers_a_known_similarity_and_offset():
    """Targets built as scale R roll(source, o) + t from an equilateral polygon (which arc-length
    resampling leaves as it is): the scale, rotation, translation and offset come back, rms 0."""
    n = 48
    k = np.arange(n)
    theta = 2 * np.pi * k / n + 0.5 * np.sin(4 * np.pi * k / n + 0.3)  # period n/2: the polygon closes
    src = np.cumsum(np.c_[np.cos(theta), np.sin(theta)], axis=0)
    sims = [Similarity.planar(1.7, 0.4, [3.0, -2.0]), Similarity.planar(0.3, -2.9, [0.5, 9.0])]
    offsets = [0, 7]
    for sim, o in zip(sims, offsets):
        tgt = sim.apply(np.roll(src, -o, axis=0))
        got = align_batch(np.stack([src, src[::-1][::-1]]), tgt)
        for al in got:
            assert al.rms < 1e-9
            assert al.similarity.scale == pytest.approx(sim.scale, rel=1e-12)
            # the polygon is centrally symmetric: (o, angle) or (o + n/2, angle + pi)
            np.testing.assert_allclose(al.similarity.apply(np.roll(src, -al.offset, axis=0)), tgt, atol=1e-9)
            np.testing.assert_allclose(al.aligned, al.similarity.apply(src), atol=1e-12)


def test_align_batch_equals_align_curve_by_curve(shipped):
    x = _targets(shipped, 1, seed=9)[0]
    src = shipped.curves[[3, 400, 2100, 3999]]
    for one, many in zip([align(s, x) for s in src], align_batch(src, x)):
        assert one.offset == many.offset
        assert many.rms == pytest.approx(one.rms, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(many.similarity.R, one.similarity.R, atol=1e-12)
        np.testing.assert_allclose(many.aligned, one.aligned, atol=1e-9)


def test_database_query_through_the_tree_equals_the_full_scan_of_both_directions(shipped, monkeypatch):
    """database.query with the k-d tree forced (INDEX_MIN 0): its k matches are the k smallest exact
    distances over both traversals of the target (distinct curves), each aligned as ``align`` does."""
    monkeypatch.setattr(A, "INDEX_MIN", 0)
    w = shipped.weights
    for x in _targets(shipped, 3, seed=11):
        got = D.query(shipped, x, k=5)
        best = {}
        for rev, xt in ((False, x), (True, x[::-1])):
            full = cv.distances(cv.describe(xt, xt.mean(0), n=shipped.shape.n), shipped.shape, w, exact=True)
            for i in np.argsort(full)[:5]:
                best[int(i)] = min(best.get(int(i), (np.inf, rev)), (float(full[i]), rev))
        want = sorted((d, i) for i, (d, _) in best.items())[:5]
        assert [m.index for m in got] == [i for _, i in want]
        np.testing.assert_allclose([m.distance for m in got], [d for d, _ in want], rtol=1e-12)
        for m in got:
            ref = align(shipped.curves[m.index], x[::-1] if m.reversed else x)
            assert m.rms == pytest.approx(ref.rms, rel=1e-12, abs=1e-12)


def test_float32_from_the_rows_only_stays_within_its_error_bound(shipped):
    """``curves._fast_sq`` on a subset of an atlas with no cached matrix (the memory-mapped case):
    |float32 d^2 - exact d^2| <= its proved bound for every curve, and no atlas-wide cache is made."""
    d = shipped.shape[np.arange(len(shipped))]  # a fresh Descriptors: no caches
    w = shipped.weights
    idx = np.random.default_rng(2).choice(len(d), 300, replace=False)
    for x in _targets(shipped, 3, seed=13):
        q = cv.describe(x, x.mean(0))
        f2, err = cv._fast_sq(q, d, w, idx)
        exact = cv.squared_differences(q, d[idx]) @ w
        assert np.all(np.abs(f2 - exact) <= err)
        assert np.all(err < 1e-3 * (1 + exact))  # and the bound is not vacuous
    assert d._cache == {}
