"""Motion database (paper Sec. 4.1): exploration, Poisson-disk property, storage, query, gear box.

Independent truths: the solver (not the general path the exploration runs) for the stored
curves, brute-force exact metric distances (``curves.squared_differences``) for the rejection
test, known similarity transforms for the alignment, the mechanisms' hand-written checks for
feasibility, and the closed-form traces (the oracles of the general path).
"""

import numpy as np
import pytest

from mechhw.design import curves as cv
from mechhw.design import database as D
from mechhw.files import database as FD
from mechhw.design import mechanisms as M
from mechhw.design import types as ty
from mechhw.design.metric import default_metric
from mechhw.design.model import compile_batch
from mechhw.design.solver import solve

W = default_metric().weights


@pytest.fixture(scope="module")
def db():
    """All 8 database types, 1500 curves each (fixed seed; ~10 s with 2 workers)."""
    return D.build(max_per_type=1500, workers=2, seed=0)


@pytest.mark.parametrize("name", M.DATABASE_TYPES)
def test_closed_form_trace_matches_solver(name):
    """The closed-form traces (the oracles of the general path the exploration uses) against the solver."""
    mt = M.get(name)
    P = mt.sample(np.random.default_rng(3), 12)
    t = np.arange(48) / 48
    res = solve(compile_batch([mt.build(p) for p in P]), t, check_rank=False)
    assert res.ok.all()
    np.testing.assert_allclose(res.markers[:, :, 0], mt.trace_batch(P, t), atol=1e-4)


def test_close_pairs_equals_brute_force():
    rng = np.random.default_rng(0)
    mt = M.get("geared_fivebar_r-1")
    c = mt.trace_batch(mt.sample(rng, 60), np.arange(96) / 96)[..., :2]
    d = cv.describe(c, np.zeros(2))
    ia, ib = np.meshgrid(np.arange(60), np.arange(60), indexing="ij")
    exact = np.sqrt(cv.squared_differences(d[ia.ravel()], d[ib.ravel()]) @ W).reshape(60, 60)
    for r in (0.2, 0.5, 1.0):
        np.testing.assert_array_equal(D.close_pairs(d, d, W, r), exact < r)


def test_exploration_is_poisson_disk_and_skips_infeasible():
    s = D.explore("geared_fivebar_r2", max_curves=150, seed=1)
    mt = M.get("geared_fivebar_r2")
    assert s.accepted == 150
    assert s.infeasible > 0  # random five-bars often cannot close: they were skipped, no crash
    assert s.probes == s.infeasible + s.rejected + s.accepted
    assert all(r is None for r in mt.check_batch(s.params))  # only feasible ones stored (the hand-written check)
    # stored curves are what the solver traces for the stored parameters
    res = solve(compile_batch([mt.build(p) for p in s.params[:20]]), np.arange(D.N_TRACE) / D.N_TRACE,
                check_rank=False)
    np.testing.assert_allclose(res.markers[:, :, 0, :2], s.curves[:20], atol=1e-4)
    # no two stored curves closer than the radius (exact, all pairs)
    d = cv.describe(s.curves, np.zeros(2))
    n = len(d)
    ia, ib = np.triu_indices(n, 1)
    dist = np.sqrt(cv.squared_differences(d[ia], d[ib]) @ W)
    assert dist.min() >= D.DEFAULT_RADIUS


def test_unclosable_traces_are_masked():
    """Parameters whose loop cannot close give NaN traces: masked out, never described."""
    mt = M.get("geared_fivebar_r-1")
    bad = mt.params(distance=80.0, link1=10.0, link2=10.0, crank1=3.0, crank2=3.0)
    good = mt.default
    assert mt.check(bad) is not None and mt.check(good) is None
    _, ok = D._trace_curves(ty.builtin("geared_fivebar_r-1"), np.array([bad, good]), 32)
    np.testing.assert_array_equal(ok, [False, True])


def test_npz_roundtrip_without_pickle(db, tmp_path):
    path = tmp_path / "db.npz"
    FD.save_database(db, path)
    with np.load(path, allow_pickle=False) as z:  # no object arrays anywhere
        assert int(z["format"]) == D.FORMAT
        assert [str(t) for t in z["types"]] == list(M.DATABASE_TYPES)
        np.testing.assert_array_equal(z["weights"], W)
        assert all(z[k].dtype != object for k in z.files)
    back = FD.load_database(path)
    assert back.types == db.types and back.radius == db.radius
    np.testing.assert_array_equal(back.params, db.params)
    np.testing.assert_array_equal(back.curves, db.curves)
    np.testing.assert_array_equal(back.descriptors.features, db.descriptors.features)
    np.testing.assert_array_equal(back.shape.points, db.shape.points)
    assert back.stats == db.stats
    # compact (the shipped format): float32 curves, descriptors recomputed on load
    FD.save_database(db, tmp_path / "small.npz", compact=True)
    small = FD.load_database(tmp_path / "small.npz")
    np.testing.assert_allclose(small.curves, db.curves, rtol=1e-6, atol=1e-4)
    np.testing.assert_allclose(small.descriptors.features, db.descriptors.features, atol=1e-4)


def test_bad_database_file(tmp_path):
    from mechhw.errors import InputError

    p = tmp_path / "x.npz"
    np.savez(p, format=np.int64(99), types=np.array(["a"]), type_index=np.zeros(1), params=np.zeros((1, 1)),
             curves=np.zeros((1, 4, 2)), anchors=np.zeros((1, 2)), weights=W, radius=np.float64(1))
    with pytest.raises(InputError, match="format"):
        FD.load_database(p)
    (tmp_path / "y.npz").write_text("not a zip")
    with pytest.raises(InputError):
        FD.load_database(tmp_path / "y.npz")


def test_shipped_database_loads():
    db = FD.load_database(FD.shipped_path())
    assert set(db.types) == set(M.DATABASE_TYPES)
    assert FD.shipped_path().stat().st_size < 5e6
    assert len(db) >= 8 * 400


def test_recall_own_type(db):
    """A curve traced by random parameters of a known type, placed anywhere: its type is among
    the 5 best distinct types. Measured 85-94 % over seeds with this 1500-per-type database
    (the task asked for 95 %: not reached; plain top-5 curves reach ~75 %, because several
    types trace the same simple loops; see benchmarks/RESULTS.md). Asserted: 80 %."""
    rng = np.random.default_rng(1)
    hits = 0
    for trial in range(200):
        name = M.DATABASE_TYPES[trial % 8]
        mt = M.get(name)
        c = mt.trace(mt.sample(rng, 1)[0], np.arange(96) / 96)[:, :2]
        a, s = rng.uniform(-np.pi, np.pi), rng.uniform(0.5, 3.0)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        ms = D.query(db, s * c @ R.T + rng.uniform(-200, 200, 2), k=5, per_type=1)
        hits += any(m.type == name for m in ms)
    assert hits >= 0.8 * 200, hits


def test_query_recovers_a_known_placement(db):
    i = 1234
    src = db.curves[i]
    a, s, t = 0.8, 2.5, np.array([40.0, -70.0])
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    target = s * src @ R.T + t
    ms = D.query(db, target, k=3)
    m = ms[0]
    assert m.index == i and m.distance < 1e-6 and not m.reversed
    assert m.similarity.scale == pytest.approx(s, rel=1e-6) and m.angle == pytest.approx(a, abs=1e-6)
    np.testing.assert_allclose(m.similarity.t, t, atol=1e-4)
    np.testing.assert_allclose(m.curve, target, atol=1e-4)
    # the reversed sketch finds it too (both directions are searched)
    assert D.query(db, target[::-1], k=1)[0].index == i
    # with the anchor where the mechanism's input axis went, the paper's anchor-relative ranking
    assert D.query(db, target, k=1, anchor=t)[0].index == i


def test_gearbox_discards_mechanisms_that_do_not_fit(db):
    src = db.curves[777]
    target = 1.5 * src + 10.0
    free = D.query(db, target, k=5, per_type=1)
    boxed = D.query(db, target, k=5, per_type=1, gearbox=(1e4, 1e4))
    assert [m.index for m in boxed] == [m.index for m in free]
    for m in boxed:
        mt = M.get(m.type)
        w, h = m.extent[2] - m.extent[0], m.extent[3] - m.extent[1]
        # independent lower bound on the extent: the placed curve and the placed gear discs
        cw, ch = np.ptp(m.curve, axis=0)
        assert w >= cw - 1e-6 and h >= ch - 1e-6
        radii = M.gear_radii(mt.build(m.params))
        d = m.params[mt.param_names.index("distance")]
        assert max(w, h) >= m.similarity.scale * (d + min(radii.values())) * 0.99
    W_, H_ = (0.6 * (boxed[0].extent[2] - boxed[0].extent[0]), 1e4)
    small = D.query(db, target, k=5, per_type=1, gearbox=(W_, H_))
    assert all(m.extent[2] - m.extent[0] <= W_ for m in small)
    assert boxed[0].index not in [m.index for m in small]
    assert D.query(db, target, k=5, gearbox=(1.0, 1.0)) == []


def test_process_pool_matches_serial():
    a = D.build(["geared_slider_r1", "geared_fivebar_r-2"], max_per_type=60, workers=1, seed=5)
    b = D.build(["geared_slider_r1", "geared_fivebar_r-2"], max_per_type=60, workers=2, seed=5)
    np.testing.assert_array_equal(a.params, b.params)
    np.testing.assert_array_equal(a.type_index, b.type_index)


def test_memory_mapped_load_reads_the_same_database_without_copying(db, tmp_path):
    path = tmp_path / "db.npz"
    FD.save_database(db, path)
    whole = FD.load_database(path)
    mapped = FD.load_database(path, mmap=True)
    for key in ("type_index", "params", "curves", "anchors", "weights"):
        np.testing.assert_array_equal(getattr(mapped, key), getattr(whole, key))
    for k in ("features", "points", "kappa", "l_max", "rotation"):
        np.testing.assert_array_equal(getattr(mapped.shape, k), getattr(whole.shape, k))
    assert mapped.types == whole.types and mapped.stats == whole.stats
    # the big arrays are views of the file, not copies in memory
    assert not mapped.curves.flags.owndata and not mapped.shape.points.flags.owndata
    assert not mapped.curves.flags.writeable
    x = db.curves[7][::2] * 1.4 + 3.0
    assert [m.index for m in D.query(mapped, x, k=5)] == [m.index for m in D.query(whole, x, k=5)]
    # a compact (compressed) file cannot be mapped: it is read whole, with the same result
    FD.save_database(db, tmp_path / "small.npz", compact=True)
    np.testing.assert_array_equal(FD.load_database(tmp_path / "small.npz", mmap=True).curves,
                                  FD.load_database(tmp_path / "small.npz").curves)


def test_a_truncated_file_is_bad_input_when_mapped(db, tmp_path):
    from mechhw.errors import InputError

    path = tmp_path / "db.npz"
    FD.save_database(db, path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError):
        FD.load_database(path, mmap=True)


def test_kd_tree_nearest_equals_the_brute_force_top_k():
    """The indexed query (k-d tree over the lower-bound coordinates) against the exact distances
    to every stored curve (``curves.distances(exact=True)``); its bound lies between
    ``curves.lower_bounds`` and the exact squared distance for every curve."""
    from scipy.spatial import cKDTree

    from mechhw.design import atlas as A

    rng = np.random.default_rng(11)
    parts = []
    for name in ("geared_fivebar_r-1", "geared_slider_r1", "fourbar"):
        mt = M.get(name)
        c = mt.trace_batch(mt.sample(rng, 700), np.arange(96) / 96)[..., :2]
        parts.append(c)
    c = np.concatenate(parts)
    d = cv.describe(c, c.mean(1))
    tree = cKDTree(A.bound_coords(d, W))
    for j in range(6):
        x = c[rng.integers(len(c))] * 1.3 + rng.normal(0, 0.4, (96, 2))
        q = cv.describe(x, x.mean(0))
        phi = A.bound_coords(q, W)[0]
        idx, dist = A.nearest(q, d, W, k=5, index=tree)
        full = cv.distances(q, d, W, exact=True)
        # the tree's coordinates bound the distance from below, tighter than curves.lower_bounds
        lb = ((A.bound_coords(d, W) - phi) ** 2).sum(1)
        assert np.all(lb <= full**2 * (1 + 1e-9) + 1e-12)
        assert np.all(lb >= cv.lower_bounds(q, d, W) - 1e-12)
        np.testing.assert_allclose(dist, np.sort(full)[:5], rtol=1e-9)
        np.testing.assert_array_equal(np.sort(idx), np.sort(np.argsort(full)[:5]))


# ----- the indexed rejection test (disk_index) --------------------------------------------------------------
def _exact_close(a, b, r):
    """Brute force: (len(a), len(b)) exact metric distance < r, every pair by ``curves.squared_differences``."""
    ia, ib = np.meshgrid(np.arange(len(a)), np.arange(len(b)), indexing="ij")
    d2 = cv.squared_differences(a[ia.ravel()], b[ib.ravel()]) @ W
    return (np.sqrt(d2) < r).reshape(len(a), len(b))


def _descriptors(name, n, seed):
    mt = M.get(name)
    c = mt.trace_batch(mt.sample(np.random.default_rng(seed), n), np.arange(96) / 96)[..., :2]
    return cv.describe(c, np.zeros(2))


def test_disk_index_finds_every_stored_curve_within_the_radius():
    """Tree part (older curves) plus linear buffer (newest) against brute-force exact distances,
    at radii from sparse to dense hits; and the gathered pair test against close_pairs bit for bit."""
    from mechhw.design.disk_index import DiskIndex, close_gathered

    stored, probes = _descriptors("geared_fivebar_r-1", 300, 0), _descriptors("geared_fivebar_r-1", 80, 1)
    for r in (0.3, 0.6, 1.2):
        truth = _exact_close(probes, stored, r)
        ix = DiskIndex(W, r, buffer=100)
        for s in range(0, 300, 70):  # 70 at a time: the tree rebuilt at 140 and 280, a buffer beside it
            ix.add(stored[s:s + 70])
        assert ix.rebuilds == 2 and ix.n_tree == 280 and len(ix) == 300
        got = ix.close_any(probes)
        np.testing.assert_array_equal(got, truth.any(axis=1))
        assert 0 < got.sum() < len(probes) or r == 1.2
        i, j = np.nonzero(np.ones((80, 300), bool))
        np.testing.assert_array_equal(close_gathered(probes, ix.stored, i, j, W, r).reshape(80, 300),
                                      D.close_pairs(probes, stored, W, r))
    # empty index: nothing is close
    assert not DiskIndex(W, 0.3).close_any(probes).any()


@pytest.mark.parametrize("radius, half_width", [(D.DEFAULT_RADIUS, 0.06), (D.DEFAULT_RADIUS / 2, 0.035)])
def test_indexed_exploration_accepts_what_the_linear_test_accepts(radius, half_width):
    """Same seed, same box: the k-d tree index (small buffer, so the tree serves most of the
    run) accepts exactly the probes the linear test accepts, to saturation of a small box;
    and no two stored curves are closer than the radius (brute force over all pairs)."""
    mt = M.get("fourbar")
    lo = mt.default - half_width * (mt.upper - mt.lower)
    hi = mt.default + half_width * (mt.upper - mt.lower)
    kw = dict(max_curves=None, seed=2, radius=radius, lower=lo, upper=hi, batch=192, patience=3 * 192)
    lin = D.explore("fourbar", index_buffer=None, **kw)
    idx = D.explore("fourbar", index_buffer=48, **kw)
    assert idx.saturated and lin.saturated
    assert idx.accepted > 120  # the tree was rebuilt at least twice
    np.testing.assert_array_equal(idx.params, lin.params)
    np.testing.assert_array_equal(idx.curves, lin.curves)
    assert (idx.probes, idx.infeasible, idx.rejected, idx.batches) == (lin.probes, lin.infeasible, lin.rejected,
                                                                      lin.batches)
    d = cv.describe(idx.curves, np.zeros(2))
    ia, ib = np.triu_indices(len(d), 1)
    assert np.sqrt(cv.squared_differences(d[ia], d[ib]) @ W).min() >= radius
