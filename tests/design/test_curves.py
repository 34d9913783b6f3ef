"""Curve features, pairwise indicators, distances and alignment against closed forms."""

import numpy as np
import pytest
from scipy.optimize import fsolve

from mechhw.design import curves as cv
from mechhw.design import placement as PL


def rot(phi):
    return np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])


def equilateral(n=64, seed=0):
    """An asymmetric closed polygon with all n edges of equal length (resampling = identity)."""
    k = np.arange(n)
    base = 2 * np.pi * k / n + 0.5 * np.sin(4 * np.pi * k / n) + 0.3 * np.cos(6 * np.pi * k / n + seed)

    def closure(c):
        th = base + c[0] * np.cos(2 * np.pi * k / n) + c[1] * np.sin(2 * np.pi * k / n)
        return [np.cos(th).sum(), np.sin(th).sum()]

    c = fsolve(closure, [0.0, 0.0], xtol=1e-12)
    th = base + c[0] * np.cos(2 * np.pi * k / n) + c[1] * np.sin(2 * np.pi * k / n)
    pts = np.cumsum(np.column_stack([np.cos(th), np.sin(th)]), axis=0)
    assert np.abs(pts[-1]).max() < 1e-9  # closed
    return np.roll(pts, 1, axis=0)  # start at the origin


def polygon_circle(r, n, start=0.0):
    t = start + 2 * np.pi * np.arange(n) / n
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


# ----- resampling ---------------------------------------------------------------------------
def test_resample_square_hits_corners_and_midpoints():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], float)
    out = cv.resample(sq, 8)
    expect = [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [1, 2], [0, 2], [0, 1]]
    np.testing.assert_allclose(out, expect, atol=1e-12)


def test_resample_discards_timing_and_batches():
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    uneven = t + 0.4 * np.sin(t)  # same ellipse, different velocity profile
    a = np.column_stack([3 * np.cos(t), np.sin(t)])
    b = np.column_stack([3 * np.cos(uneven), np.sin(uneven)])
    ra, rb = cv.resample(np.stack([a, b]), 50)
    seg = np.linalg.norm(np.diff(np.vstack([ra, ra[:1]]), axis=0), axis=1)
    assert seg.std() / seg.mean() < 0.05  # constant strides (chords of equal arcs)
    np.testing.assert_allclose(ra, rb, atol=2e-3)
    np.testing.assert_allclose(cv.resample(a, 50), ra)


def test_zero_length_curve_raises():
    with pytest.raises(cv.DegenerateCurve):
        cv.resample(np.ones((10, 2)))
    with pytest.raises(cv.DegenerateCurve) as e:
        cv.describe(np.stack([polygon_circle(1, 20), np.zeros((20, 2))]))
    assert e.value.indices == [1]


# ----- features against closed forms --------------------------------------------------------
def test_circle_features_closed_form():
    n, r = 64, 3.0
    f = cv.features(polygon_circle(r, n), anchors=[10.0, 0.0], n=n)
    assert f[0] == pytest.approx(n * np.sin(np.pi / n), abs=1e-12)  # perimeter / (2 r)
    assert f[1] == pytest.approx(0.5 * n * np.sin(2 * np.pi / n) / 4, abs=1e-12)  # area / (2r)^2
    assert f[2] == pytest.approx(1.0, abs=1e-12)
    assert f[3] == pytest.approx(10.0 / (2 * r), abs=1e-12)
    assert f[4] == pytest.approx(0.0, abs=1e-9)
    assert f[5] == 0
    dense = cv.features(polygon_circle(r, 4000), anchors=[10.0, 0.0])
    assert dense[0] == pytest.approx(np.pi, rel=2e-3)  # 2 pi r / l_max, l_max = 2 r
    assert dense[1] == pytest.approx(np.pi / 4, rel=2e-3)


def test_ellipse_area_and_ellipticity():
    a, b = 4.0, 1.5
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    f = cv.features(np.column_stack([a * np.cos(t), b * np.sin(t)]), n=256)
    assert f[2] == pytest.approx(b / a, rel=1e-6)
    assert f[1] == pytest.approx(np.pi * a * b / (2 * a) ** 2, rel=1e-3)  # CCW: positive
    cw = cv.features(np.column_stack([a * np.cos(-t), b * np.sin(-t)]), n=256)
    assert cw[1] == pytest.approx(-f[1])
    assert f[3] == pytest.approx(0.0, abs=1e-9)  # anchor at the centre


def test_orientation_feature_is_angle_between_axis_and_anchor_line():
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    ell = np.column_stack([2 * np.cos(t), 0.5 * np.sin(t)])
    for ang in (0.0, 0.3, -0.9, 1.4):
        anchor = -5.0 * np.array([np.cos(ang), np.sin(ang)])  # centroid seen from the anchor at ang
        f = cv.features(ell, anchor)
        assert f[4] == pytest.approx(ang, abs=1e-6)
        assert f[3] == pytest.approx(5.0 / 4.0, rel=1e-6)


@pytest.mark.parametrize("start", [0.0, np.pi / 2, 0.37])
@pytest.mark.parametrize("n", [32, 63, 64, 200])
def test_figure_eight_has_one_crossing(start, n):
    t = start + np.linspace(0, 2 * np.pi, 1000, endpoint=False)
    eight = np.column_stack([np.cos(t), 0.6 * np.sin(t) * np.cos(t)])  # double point hit for start=pi/2
    assert cv.features(eight, n=n)[5] == 1


def test_crossing_counts():
    t = np.linspace(0, 2 * np.pi, 800, endpoint=False)
    r = 0.5 + np.cos(t)  # limacon with an inner loop: one double point
    limacon = np.column_stack([r * np.cos(t), r * np.sin(t)])
    convex = np.column_stack([np.cos(t), 0.3 * np.sin(t)])
    trefoil = np.column_stack([np.cos(t) + 1.5 * np.cos(2 * t), np.sin(t) - 1.5 * np.sin(2 * t)])
    counts = cv.self_intersections(cv.resample(np.stack([limacon, convex, trefoil]), 96))
    assert counts.tolist() == [1, 0, 3]
    segment = np.column_stack([np.cos(t), np.zeros_like(t)])  # slider: back and forth on a line
    assert cv.self_intersections(cv.resample(segment, 64)) == 0


def test_three_d_curve_matches_its_planar_self():
    t = np.linspace(0, 2 * np.pi, 500, endpoint=False)
    flat = np.column_stack([2 * np.cos(t) + 0.3 * np.cos(2 * t), np.sin(t)])
    anchor = np.array([3.0, 1.0])
    f2 = cv.features(flat, anchor)
    R3 = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    R3 = R3 * np.sign(np.linalg.det(R3))
    if (R3 @ [0, 0, 1])[2] < 0:  # keep the normal on the +z side so handedness is defined
        R3 = R3 @ np.diag([1.0, -1.0, -1.0])
    lift = lambda p: np.column_stack([p, np.zeros(len(p))]) @ R3.T + [1.0, -2.0, 5.0]
    f3 = cv.features(lift(flat), lift(anchor[None])[0])
    np.testing.assert_allclose(f3, f2, atol=1e-9)


# ----- invariance -----------------------------------------------------------------------------
def test_metric_invariant_to_similarity_and_start_exactly():
    poly = equilateral(64)
    anchor = np.array([4.0, -3.0])
    base = cv.describe(poly, anchor)
    rng = np.random.default_rng(1)
    for _ in range(5):
        s, phi, t, k = rng.uniform(0.1, 10), rng.uniform(0, 2 * np.pi), rng.normal(0, 50, 2), rng.integers(64)
        moved = np.roll(s * poly @ rot(phi).T + t, -k, axis=0)
        d = cv.describe(moved, s * rot(phi) @ anchor + t)
        np.testing.assert_allclose(d.features, base.features, atol=1e-9)
        dp, da = cv.indicators(base, d)
        assert dp[0] < 1e-14 and da[0] < 1e-12  # rounding of the FFT expansion
        assert cv.distances(base, d, np.ones(8))[0] < 2e-3  # float32 fast path
        assert cv.distances(base, d, np.ones(8), exact=True)[0] < 1e-6  # sqrt of rounding


def test_metric_nearly_invariant_for_generic_sampling():
    t = np.linspace(0, 2 * np.pi, 3000, endpoint=False)
    curve = np.column_stack([np.cos(t) + 0.25 * np.cos(2 * t), 0.7 * np.sin(t) + 0.1 * np.sin(3 * t)])
    anchor = np.array([0.5, 2.0])
    moved = np.roll(7.0 * curve @ rot(2.0).T + [3, 4], 1234, axis=0)
    a, b = cv.describe(curve, anchor), cv.describe(moved, 7.0 * rot(2.0) @ anchor + [3, 4])
    np.testing.assert_allclose(a.features, b.features, atol=2e-3)
    dp, da = cv.indicators(a, b)
    assert dp[0] < 1e-3
    # d_angle sees where the 64 samples fall on the two sharp bends (docs/metric.md)
    assert da[0] < 0.2


def test_metric_sees_anchor_placement_and_shape():
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    ell = np.column_stack([2 * np.cos(t), np.sin(t)])
    w = np.ones(8)
    near = cv.distance(ell, ell, w, [5.0, 0.0], [5.1, 0.0])
    far = cv.distance(ell, ell, w, [5.0, 0.0], [0.0, 5.0])
    round_ = cv.distance(ell, np.column_stack([2 * np.cos(t), 2 * np.sin(t)]), w, [5, 0], [5, 0])
    assert near < 0.1 < far and near < round_


# ----- pairwise indicators: FFT against brute force ------------------------------------------
def random_db(B=30, n=64, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, 97, endpoint=False)
    k = rng.uniform(0.2, 0.6, (B, 4, 1))
    c = np.stack([np.cos(t) + k[:, 0] * np.cos(2 * t + k[:, 1] * 9),
                  k[:, 2] * 2 * np.sin(t) + k[:, 3] * np.sin(3 * t)], axis=-1)
    return cv.describe(c, rng.normal(0, 1.5, (B, 2)), n)


def brute_indicators(q, db):
    n = db.n
    dp = np.array([min(((q.points[0] - np.roll(p, -l, axis=0)) ** 2).sum() for l in range(n)) / n
                   for p in db.points])
    da = np.array([min(((q.kappa[0] - np.roll(k, -l)) ** 2).sum() for l in range(n)) for k in db.kappa])
    return dp, da


def test_indicators_equal_brute_force_minimum_over_offsets():
    db = random_db()
    q = db[3]
    dp, da = cv.indicators(q, db)
    bp, ba = brute_indicators(q, db)
    np.testing.assert_allclose(dp, bp, atol=1e-12)
    np.testing.assert_allclose(da, ba, atol=1e-10)
    w = np.array([1.0, 2.0, 0.5, 1.0, 0.3, 0.2, 4.0, 0.7])
    brute = np.sqrt(((db.features - q.features) ** 2) @ w[:6] + w[6] * bp + w[7] * ba)
    np.testing.assert_allclose(cv.distances(q, db, w, exact=True), brute, rtol=1e-10, atol=1e-6)
    np.testing.assert_allclose(cv.distances(q, db, w), brute, atol=2e-3)


def test_coarser_curve_is_upsampled():
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    c = np.column_stack([np.cos(t) + 0.3 * np.cos(2 * t), np.sin(t)])
    a32, b64 = cv.describe(c, [2, 0], 32), cv.describe(np.roll(c, 17, 0), [2, 0], 64)
    got = cv.indicators(a32, b64)
    want = cv.indicators(a32.resampled(64), b64)
    np.testing.assert_allclose(got, want)
    assert got[0][0] < 1e-3  # 32-gon chords vs the 64-gon: discretization only


def test_nearest_and_npz_roundtrip(tmp_path):
    db = random_db(200, seed=4)
    idx, d = cv.nearest(db[17], db, np.ones(8), k=3, candidates=20)
    assert idx[0] == 17 and d[0] < 1e-7 and np.all(np.diff(d) >= 0)
    np.savez(tmp_path / "db.npz", **db.to_arrays("c_"))
    back = cv.Descriptors.from_arrays(np.load(tmp_path / "db.npz"), "c_")
    np.testing.assert_array_equal(back.points, db.points)
    np.testing.assert_array_equal(cv.distances(db[5], back, np.ones(8)), cv.distances(db[5], db, np.ones(8)))


# ----- alignment ------------------------------------------------------------------------------
def test_align_recovers_similarity_and_offset_exactly():
    src = equilateral(64, seed=1)
    s, phi, t, k = 2.7, 2.1, np.array([12.0, -4.0]), 23
    tgt = np.roll(s * src @ rot(phi).T + t, -k, axis=0)  # tgt[i] = T(src[i + k])
    al = PL.align(src, tgt)
    assert al.similarity.scale == pytest.approx(s, rel=1e-9)
    np.testing.assert_allclose(al.similarity.R, rot(phi), atol=1e-9)
    np.testing.assert_allclose(al.similarity.t, t, atol=1e-8)
    assert al.offset == k
    assert al.rms < 1e-8
    np.testing.assert_allclose(np.roll(al.aligned, -k, axis=0), tgt, atol=1e-8)


def test_align_never_reflects_and_handles_unequal_counts():
    t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    src = np.column_stack([np.cos(t) + 0.4 * np.cos(2 * t), np.sin(t)])
    mirrored = src * [1, -1]
    al = PL.align(src, mirrored)
    assert np.linalg.det(al.similarity.R) == pytest.approx(1.0)
    assert al.rms > 0.05
    t2 = np.linspace(0, 2 * np.pi, 140, endpoint=False) + 0.1
    tgt = 3.0 * np.column_stack([np.cos(t2) + 0.4 * np.cos(2 * t2), np.sin(t2)]) @ rot(0.5).T
    al = PL.align(src, tgt)
    assert al.similarity.scale == pytest.approx(3.0, rel=1e-2)
    np.testing.assert_allclose(al.similarity.R, rot(0.5), atol=1e-2)
    assert al.rms < 0.02 and al.aligned.shape == src.shape


@pytest.mark.parametrize("weights", [np.ones(8), np.array([3.0, 60, 0, 0, 0, 0, 10, 0]),
                                     np.array([0.1, 0, 2, 1, 0.5, 0.3, 1, 3])])
def test_nearest_and_within_are_exact(weights):
    db = random_db(600, seed=9)
    q = random_db(1, seed=10)
    full = cv.distances(q, db, weights, exact=True)
    assert (cv.lower_bounds(q, db, weights) <= full**2 + 1e-12).all()
    idx, d = cv.nearest(q, db, weights, k=7, candidates=8)  # few seeds: the second round must fix it
    np.testing.assert_array_equal(idx, np.argsort(full, kind="stable")[:7])
    np.testing.assert_allclose(d, np.sort(full)[:7], rtol=1e-12)
    r = np.sort(full)[20]
    idx, d = cv.within(q, db, weights, r)
    np.testing.assert_array_equal(np.sort(idx), np.flatnonzero(full < r))
    assert np.all(np.diff(d) >= 0)


def test_float32_path_error_bound_and_sifting_stay_exact(monkeypatch):
    db = random_db(800, seed=12)
    q = random_db(1, seed=13)
    w = np.ones(8)
    full = cv.distances(q, db, w, exact=True) ** 2
    f2, bound = cv._fast_sq(q, db, w)
    assert (np.abs(f2 - full) <= bound).all()
    monkeypatch.setattr(cv, "_EXACT_BUDGET", 5)  # force the float32 sifting stage
    idx, d = cv.nearest(q, db, w, k=6, candidates=6)
    np.testing.assert_array_equal(idx, np.argsort(full, kind="stable")[:6])
    r = np.sqrt(np.sort(full)[40])
    got, _ = cv.within(q, db, w, r)
    np.testing.assert_array_equal(np.sort(got), np.flatnonzero(np.sqrt(full) < r))


hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings, strategies as st  # noqa: E402

_POLY = equilateral(48, seed=2)


@settings(max_examples=40, deadline=None)
@given(s=st.floats(0.05, 50), phi=st.floats(-np.pi, np.pi), tx=st.floats(-1e3, 1e3),
       ty=st.floats(-1e3, 1e3), k=st.integers(0, 47), ax=st.floats(-5, 5), ay=st.floats(-5, 5))
def test_property_similarity_invariance_and_alignment(s, phi, tx, ty, k, ax, ay):
    anchor = np.array([ax, ay])
    moved = np.roll(s * _POLY @ rot(phi).T + [tx, ty], -k, axis=0)
    f0 = cv.features(_POLY, anchor, n=48)
    f1 = cv.features(moved, s * rot(phi) @ anchor + [tx, ty], n=48)
    # f5 is an axis angle: equal modulo pi (it may sit on the +-pi/2 seam)
    np.testing.assert_allclose(np.delete(f1, 4), np.delete(f0, 4), atol=1e-6)
    assert abs(np.sin(f1[4] - f0[4])) < 1e-6
    al = PL.align(_POLY, moved)
    assert al.offset == k and al.rms < 1e-6 * max(s, 1)
    assert al.similarity.scale == pytest.approx(s, rel=1e-9)
    np.testing.assert_allclose(al.similarity.R, rot(phi), atol=1e-9)


def test_concat_carries_caches_and_matches_fresh():
    a, b = random_db(50, seed=20), random_db(3, seed=21)
    for d in (a, b):
        d._fast()
    both = cv.Descriptors.concat([a, b])
    assert "fast" in both._cache and "spec" in both._cache
    fresh = cv.Descriptors.from_arrays(both.to_arrays())
    q = b[1]
    np.testing.assert_allclose(cv.distances(q, both, np.ones(8)), cv.distances(q, fresh, np.ones(8)))
    np.testing.assert_allclose(cv.distances(q, both, np.ones(8), exact=True),
                               cv.distances(q, fresh, np.ones(8), exact=True))
