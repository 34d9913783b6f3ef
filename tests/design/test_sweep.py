"""World points and outlines over a cycle (``sweep``): against scipy's rotations and hulls and
the four-bar's closed form."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from mechhw.design import sweep
from mechhw.design.solver import simulate

from .linkages import fourbar, fourbar_closed_form


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_world_points_match_scipy_rotations(seed):
    rng = np.random.default_rng(seed)
    B, T, N, K = 2, 3, 4, 5
    S = np.concatenate([rng.uniform(-50, 50, (B, T, N, 3)), rng.uniform(-4, 4, (B, T, N, 3))], -1)
    comp = rng.integers(0, N, K)
    local = rng.uniform(-30, 30, (B, K, 3))
    got = sweep.world_points(S, comp, local)
    R = Rotation.from_euler("XYZ", S[..., comp, 3:].reshape(-1, 3)).as_matrix().reshape(B, T, K, 3, 3)
    want = S[..., comp, :3] + np.einsum("btkij,bkj->btki", R, local)
    np.testing.assert_allclose(got, want, atol=1e-10)
    # the planar shortcut is exact when there is no tilt
    S[..., 3:5] = 0.0
    np.testing.assert_allclose(sweep.world_points(S, comp, local, planar=True), sweep.world_points(S, comp, local),
                               atol=1e-10)


def test_fourbar_sweep_follows_the_closed_form():
    asm = fourbar(12, 35, 30, 40, 10, 15)
    t = np.arange(72) / 72
    tr = simulate(asm, phases=t)
    sw = sweep.sweep(tr)
    names = tr.model.point_names
    B = sw.points[:, names.index("crank.B")]
    np.testing.assert_allclose(B[:, 0] + 1j * B[:, 1], 12 * np.exp(2j * np.pi * t), atol=1e-9)
    want, _ = fourbar_closed_form(12, 35, 30, 40, 10, 15, 1.0, 2 * np.pi * t)
    np.testing.assert_allclose(sw.points[:, names.index("coupler.P"), :2], want, atol=1e-7)
    np.testing.assert_allclose(sw.component("coupler")[:, :, :2].shape[1], 3)
    np.testing.assert_allclose(sweep.marker_points(tr.model, tr.states[None])[0], tr.markers, atol=1e-12)
    box = sw.extent()
    xy = np.concatenate([B[:, :2], want, sw.points[:, names.index("coupler.C"), :2]])
    assert np.all(box[:2] <= xy.min(0) + 1e-9) and np.all(box[2:] >= xy.max(0) - 1e-9)


def test_outlines_are_carried_rigidly():
    tr = simulate(fourbar(12, 35, 30, 40, 10, 15), phases=np.arange(24) / 24)
    sw = sweep.sweep(tr)
    ol = sw.outline("coupler")  # (T, 3, 2): the triangle B, C, P
    assert ol.shape == (24, 3, 2)

    def signed_area(p):
        x, y = p[..., 0], p[..., 1]
        return 0.5 * (x * np.roll(y, -1, -1) - np.roll(x, -1, -1) * y).sum(-1)

    area = signed_area(ol)
    assert np.all(area > 0)  # counter-clockwise at every phase
    np.testing.assert_allclose(area, area[0], rtol=1e-12)
    corners = sw.component("coupler")[..., :2]
    for k in range(24):  # the outline's vertices are the component's points at that phase
        d = np.linalg.norm(ol[k][:, None] - corners[k][None], axis=-1)
        assert d.min(1).max() < 1e-9


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(3, 25))
def test_outline_is_the_convex_hull(seed, n):
    pts = np.random.default_rng(seed).uniform(-10, 10, (n, 3))
    got = sweep.outline_local(pts)
    hull = ConvexHull(pts[:, :2])
    assert len(got) == len(hull.vertices)
    np.testing.assert_allclose(sorted(map(tuple, got)), sorted(map(tuple, pts[hull.vertices, :2])))
    x, y = got[:, 0], got[:, 1]
    assert 0.5 * (x * np.roll(y, -1) - np.roll(x, -1) * y).sum() == pytest.approx(hull.volume, rel=1e-12)


def test_degenerate_outlines():
    assert sweep.outline_local(np.zeros((0, 3))).shape == (0, 2)
    np.testing.assert_array_equal(sweep.outline_local(np.array([[1.0, 2, 0]])), [[1.0, 2]])
    seg = sweep.outline_local(np.array([[0.0, 0, 0], [1, 1, 0], [2, 2, 0]]))
    np.testing.assert_array_equal(seg, [[0.0, 0], [2, 2]])
