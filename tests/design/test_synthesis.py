"""Continuous optimization (paper Sec. 4.2): Eq. 2, its IFT gradient (Eq. 3), placement, fits.

Independent truths: central differences of the objective through full re-solves, curves
traced by known mechanisms (re-synthesis must find them again), the placed assembly
simulated by the solver.
"""


import numpy as np
import pytest

from mechhw.files import database as FD
from mechhw.design import mechanisms as M
from mechhw.design import fit as F
from mechhw.design import placement as P
from mechhw.design import synthesis as S
from mechhw.design.model import euler_matrix
from mechhw.design.solver import simulate

from .linkages import fourbar

FB = M.get("fourbar")
P_TRUE = FB.params(crank=14, coupler=40, rocker=35, ground=45, ground_angle=0.3, u=20, v=18)


def _rot2(a):
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def build3d(p):
    """A four-bar whose plane is tilted by (gamma, beta) = p[6:8]: a non-planar assembly."""
    return P.place_assembly(fourbar(*p[:6]), P.Similarity(1.0, euler_matrix(p[6], p[7], 0.0), np.zeros(3)))


@pytest.mark.parametrize("name", ["fourbar", "geared_fivebar_r-2", "geared_slider_r1"])
def test_ift_gradient_matches_finite_differences_of_the_objective(name):
    mt = M.get(name)
    p = mt.sample(np.random.default_rng(4), 1)[0]
    ph = np.arange(16) / 16 + 0.01
    target = mt.trace(p * 1.03, ph)[:, :2] + 0.5  # somewhere near, not at the optimum
    sim = P.Similarity(1.2, _rot2(0.3), np.array([3.0, -2.0]))
    F, g = S.objective(mt.build_fn, p, target, ph, similarity=sim)
    h = 1e-5 * np.maximum(1.0, np.abs(p))
    fd = np.array([(S.objective(mt.build_fn, p + h[k] * e, target, ph, similarity=sim)[0]
                    - S.objective(mt.build_fn, p - h[k] * e, target, ph, similarity=sim)[0]) / (2 * h[k])
                   for k, e in enumerate(np.eye(len(p)))])
    assert F > 0 and np.abs(fd).max() > 1e-3
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())


@pytest.mark.parametrize("extra", ["phases", "shift"])
def test_full_gradient_with_placement_and_phases(extra):
    """dF/d(placement) and dF/d(phases) (marker velocity by the IFT) against differences."""
    build = FB.build_fn
    m = 12
    target = FB.trace(P_TRUE, np.arange(m) / m)[:, :2] * 1.1 + 3.0
    prob = S._Problem(build, target, "P", True, None, FB.nparams, P.Similarity.identity(2), 1e-6, extra)
    prob.c0, prob.c1 = np.array([5.0, 20.0]), target.mean(0)
    e = np.arange(m) / m + 0.02 if extra == "phases" else [0.03]
    theta = np.concatenate([P_TRUE, [0.1, 0.2, 1.0, -1.0], e])
    base = np.arange(m) / m
    F, g = prob.value_and_grad(theta, base)
    fd = np.empty_like(theta)
    for k in range(len(theta)):
        h = 1e-6 * max(1.0, abs(theta[k]))
        tp, tm = theta.copy(), theta.copy()
        tp[k] += h
        tm[k] -= h
        fd[k] = (prob.value_and_grad(tp, base)[0] - prob.value_and_grad(tm, base)[0]) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=2e-4, atol=1e-6 * np.abs(fd).max())


def test_place_assembly_moves_the_marker_by_the_similarity():
    mt = M.get("geared_fivebar_r-2")
    asm = mt.build(mt.default)
    ph = np.arange(36) / 36
    x = simulate(asm, ph + 0.1).marker("P")
    sim = P.Similarity(1.7, _rot2(0.7), np.array([30.0, -12.0]))
    placed = simulate(P.place_assembly(asm, sim, phase_shift=0.1), ph).marker("P")
    np.testing.assert_allclose(placed[:, :2], sim.apply(x), atol=1e-9)
    np.testing.assert_allclose(placed[:, 2], 0.0, atol=1e-12)

    # a 3-D rotation (the planar mechanism leaves the xy plane): linkages and geared types
    for name in ("fourbar", "crank_slider", "geared_fivebar_r-2", "geared_slider_r1"):
        asm = M.get(name).build(M.get(name).default)
        R = euler_matrix(0.4, -0.9, 0.3)
        sim3 = P.Similarity(0.5, R, np.array([1.0, 2.0, 3.0]))
        placed3 = simulate(P.place_assembly(asm, sim3), ph).marker("P")
        np.testing.assert_allclose(placed3, sim3.apply(simulate(asm, ph).marker("P")), atol=1e-6)


def test_tilted_gear_turns_about_its_own_axis():
    from mechhw.design.assembly import Assembly, Component, Driver, Fixed, Marker, PointRef

    R = euler_matrix(0.4, 0.0, 0.0)
    asm = Assembly("g", [Component("g1", points={"B": [10, 0, 0]}, euler=[0.4, 0, 0])],
                   [Fixed("g1", free_phase=True), Driver("g1", 1.0, 0.0)], [Marker("P", PointRef("g1", "B"))])
    ph = np.arange(8) / 8
    th = 2 * np.pi * ph
    want = np.column_stack([10 * np.cos(th), 10 * np.sin(th), 0 * th]) @ R.T
    np.testing.assert_allclose(simulate(asm, ph).marker("P"), want, atol=1e-6)


def test_arc_correspondence_recovers_the_phases():
    dense = FB.trace(P_TRUE, np.arange(720) / 720)[:, :2]
    true = np.mod(np.linspace(0, 1, 15, endpoint=False) + 0.37, 1.0)
    target = FB.trace(P_TRUE, true)[:, :2]
    # arc-length correspondence is exact only for uniform speed: the pairing error stays small
    ph = F.arc_correspondence(dense, target)
    assert np.abs(F.interp_closed(dense, ph) - target).max() < 0.25 * np.ptp(target, axis=0).max()
    # the closest-point correspondence of points on the curve is exact
    np.testing.assert_allclose(F.interp_closed(dense, F.closest_correspondence(dense, target)), target, atol=1e-3)
    assert F.best_shift(dense, target, true - 0.2) == pytest.approx(0.2, abs=2e-3)


@pytest.mark.parametrize("method", ["lbfgsb", "trf"])
@pytest.mark.parametrize("timing", [False, True])
def test_resynthesize_a_known_fourbar(timing, method):
    """18 points traced by a known four-bar, start 5-10 % off: max error <= 0.5 % of the span."""
    target = FB.trace(P_TRUE, np.arange(18) / 18)[:, :2]
    p0 = P_TRUE * np.array([1.1, 0.93, 1.05, 0.95, 1.0, 0.9, 1.1])
    p0[4] += 0.1
    build, feasible, lo, hi = S.type_problem("fourbar")
    r = S.optimize(build, p0, lo, hi, target, timing=timing, feasible=feasible, maxiter=80, outer=2, method=method)
    span = np.ptp(target, axis=0).max()
    assert r.max_error0 > 0.05 * span  # the start is visibly off
    assert r.max_error <= 0.005 * span, (r.max_error, span)
    assert r.F < 1e-3 * r.F0
    if timing:  # with timing the phases of the target points are reproduced too
        np.testing.assert_allclose(r.points, target, atol=0.005 * span)


def test_optimization_improves_the_database_seed():
    db = FD.load_database(FD.shipped_path())
    mt = M.get("geared_fivebar_r-1")
    p = mt.sample(np.random.default_rng(11), 1)[0]
    target = mt.trace(p, np.arange(30) / 30)[:, :2] * 1.4 + np.array([20.0, 5.0])
    res = S.synthesize(target, db, k=2, time_limit=3.0)
    best = res.best
    assert best.result is not None
    assert best.result.F < best.result.F0  # strictly better than the seed
    assert best.rms < best.seed_rms
    # the placed assembly traces the optimized curve
    asm = res.assembly(0)
    x = simulate(asm, np.arange(720) / 720).marker("P")[:, :2]
    np.testing.assert_allclose(F.curve_distance(target, x), F.curve_distance(target, best.result.curve), atol=1e-6)


def test_3d_target_with_tilt_parameters_converges():
    p_true = np.array([12.0, 35.0, 30.0, 40.0, 10.0, 15.0, 0.5, -0.3])
    ph = np.arange(24) / 24
    target = F.trace(build3d, p_true, phases=ph)
    assert np.ptp(target, axis=0).min() > 10  # a genuinely 3-D curve
    p0 = p_true + np.array([1.0, -2, 2, -2, 2, -2, 0.15, 0.1])
    lo = np.array([5, 20, 20, 25, -30, -30, -np.pi, -np.pi / 2])
    hi = np.array([20, 50, 45, 60, 30, 30, np.pi, np.pi / 2])
    r = S.optimize(build3d, p0, lo, hi, target, timing=True, phases=ph, transform=False, maxiter=60, outer=2)
    span = np.ptp(target, axis=0).max()
    assert r.rms0 > 0.05 * span
    assert r.max_error < 1e-3 * span
    np.testing.assert_allclose(r.params, p_true, atol=1e-2)
    assert r.evaluations < 100  # solves, not seconds: the machine's load does not enter (54 today)


@pytest.mark.parametrize("name", ["geared_fivebar_r-1", "geared_slider_r2", "jansen"])
def test_type_sensitivities_match_resolves_of_built_assemblies(name):
    """The fast path (parameter matrix + closed-form plan + IFT) against central differences of
    full re-solves of ``build(p)`` assemblies (Newton and plan through the Assembly path), and
    the marker velocity against differences in phase of the closed-form trace."""
    from mechhw.design import types as ty
    from mechhw.design.sensitivity import finite_difference_markers, type_sensitivities

    mt = M.get(name)
    p = mt.default if name == "jansen" else mt.sample(np.random.default_rng(5), 1)[0]
    ph = np.arange(24) / 24 + 0.013
    s = type_sensitivities(ty.builtin(name), p, ph, velocity=True)
    np.testing.assert_allclose(s.markers[:, 0], mt.trace(p, ph), atol=1e-9)
    fd = finite_difference_markers(mt.build_fn, p, ph, rel_step=1e-5)
    scale = np.abs(fd).max()
    assert scale > 0.1
    np.testing.assert_allclose(s.dmarkers_dp, fd, atol=2e-6 * scale)
    h = 1e-6
    v = (mt.trace(p, ph + h) - mt.trace(p, ph - h)) / (2 * h)
    np.testing.assert_allclose(s.dmarkers_dt[:, 0], v, atol=1e-5 * np.abs(v).max())


def test_fast_path_and_assembly_path_give_the_same_objective_and_gradient():
    mt = M.get("geared_fivebar_r2")
    p = mt.sample(np.random.default_rng(8), 1)[0]
    target = mt.trace(p * 1.02, np.arange(20) / 20)[:, :2] + 1.0
    prob = S._Problem(mt.build_fn, target, "P", False, None, mt.nparams, P.Similarity.identity(2), 1e-6, "phases")
    theta = np.concatenate([p, np.arange(20) / 20 + 0.01])
    r0, J0 = prob.residuals(theta)
    prob.param_type = S.param_type(mt.name)
    r1, J1 = prob.residuals(theta)
    np.testing.assert_allclose(r1, r0, atol=1e-9)
    np.testing.assert_allclose(J1, J0, atol=1e-5 * np.abs(J0).max())


def test_single_thread_blas_restores_the_thread_counts():
    setters = F._openblas_setters()
    before = [get() for _, get in setters]
    with F.single_thread_blas():
        assert all(get() == 1 for _, get in setters)
    assert [get() for _, get in setters] == before
