"""Solver against closed-form kinematics; diagnosis of bad assemblies; branch safety."""

import numpy as np
import pytest

from mechhw.design.assembly import Component, Fixed, Marker, Phase, Pin, PointOnLine, PointRef
from mechhw.design.model import compile_assembly, compile_batch, euler_matrix
from mechhw.design.solver import simulate, simulate_batch, solve
from mechhw.errors import LockUp, OverConstrained, UnderConstrained

from .linkages import fourbar, fourbar_closed_form

T = 360
PH = np.arange(T) / T
GEOM = dict(a=12.0, b=35.0, c=30.0, d=40.0, u=10.0, v=15.0)


def closed(sign=1.0, crank_angle=0.0, offset_deg=0.0, phases=PH, **g):
    geo = {**GEOM, **g}
    th = crank_angle + np.deg2rad(offset_deg) + 2 * np.pi * phases
    P, h2 = fourbar_closed_form(geo["a"], geo["b"], geo["c"], geo["d"], geo["u"], geo["v"], sign, th)
    return P, h2


@pytest.mark.parametrize("closed_form", [True, False], ids=["plan", "newton"])
@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["elbow-up", "elbow-down"])
def test_fourbar_every_phase_on_the_drawn_branch(closed_form, sign):
    asm = fourbar(sign=sign, **GEOM)
    res = solve(compile_assembly(asm), PH, closed_form=closed_form)
    assert res.ok[0], res.errors
    want, _ = closed(sign)
    np.testing.assert_allclose(res.markers[0, :, 0, :2], want, atol=1e-8)
    assert np.all(res.markers[0, :, 0, 2] == 0)


def test_driver_offset_reached_from_the_drawn_pose_by_continuation():
    # drawn with the crank at 30 deg, phase 0 at a further +200 deg: same branch throughout
    asm = fourbar(sign=-1.0, crank_angle=np.deg2rad(30), offset_deg=200, **GEOM)
    for cf in (True, False):
        res = solve(compile_assembly(asm), PH, closed_form=cf)
        want, _ = closed(-1.0, np.deg2rad(30), 200)
        np.testing.assert_allclose(res.markers[0, :, 0, :2], want, atol=1e-8)


def test_cycle_closes():
    tr = simulate(fourbar(**GEOM), phases=[0.0, 1.0, 2.0])
    np.testing.assert_allclose(tr.markers[0], tr.markers[1], atol=1e-9)
    np.testing.assert_allclose(tr.markers[0], tr.markers[2], atol=1e-9)
    # the crank's phase is continuous (unwrapped): one full turn per revolution
    np.testing.assert_allclose(np.diff(tr.state("crank")[:, 5]), 2 * np.pi, atol=1e-9)


def test_newton_never_jumps_branch_near_a_dead_point():
    # nearly change-point: b + c barely exceeds the largest |BD| = a + d, so at phase 0.5
    # the coupler and rocker are almost collinear and the two branches almost meet
    g = dict(a=12.0, b=26.05, c=26.0, d=40.0, u=5.0, v=3.0)
    asm = fourbar(sign=1.0, **g)
    res = solve(compile_assembly(asm), PH, closed_form=False)
    want, h2 = closed(1.0, **g)
    assert h2.min() > 0 and h2.min() < 0.1 * h2.max()
    assert res.ok[0]
    np.testing.assert_allclose(res.markers[0, :, 0, :2], want, atol=1e-6)


@pytest.mark.parametrize("closed_form", [True, False], ids=["plan", "newton"])
def test_lockup_reports_the_phase(closed_form):
    # rocker too short: the linkage cannot follow the crank past a closed-form phase
    g = dict(a=20.0, b=30.0, c=15.0, d=40.0, u=5.0, v=5.0)
    asm = fourbar(sign=1.0, **g)
    _, h2 = closed(1.0, **g)
    first_bad = PH[np.argmax(h2 < 0)]
    assert h2[0] > 0 and (h2 < 0).any()
    with pytest.raises(LockUp) as e:
        solve(compile_assembly(asm), PH, closed_form=closed_form).member(0)
    assert abs(e.value.phase - first_bad) <= 1.0 / T + 1e-12
    assert "lock-up at phase" in str(e.value)


def test_over_constrained_names_the_contradiction():
    asm = fourbar(**GEOM)
    asm.components[0].points["E"] = np.array([5.0, 5.0, 0.0])
    asm.components[3].points["E"] = np.array([20.0, 20.0, 0.0])  # far from ground.E
    asm.connections.append(Pin(PointRef("ground", "E"), PointRef("rocker", "E")))
    for cf in (True, False):
        with pytest.raises(OverConstrained) as e:
            solve(compile_assembly(asm), PH[:10], closed_form=cf).member(0)
        assert "ground.E-rocker.E" in str(e.value)


def test_redundant_consistent_constraints_are_fine():
    asm = fourbar(**GEOM)
    # a second, consistent pin between rocker and ground at the same place
    asm.connections.append(Pin(PointRef("rocker", "D"), PointRef("ground", "D")))
    tr = simulate(asm, PH)
    np.testing.assert_allclose(tr.marker("P")[:, :2], closed()[0], atol=1e-8)


def test_under_constrained_says_which_component_is_free():
    asm = fourbar(**GEOM)
    del asm.connections[3]  # rocker no longer pinned to the ground
    with pytest.raises(UnderConstrained) as e:
        simulate(asm, PH[:4])
    assert "rocker" in str(e.value) or "coupler" in str(e.value)
    asm = fourbar(**GEOM)
    asm.components.append(Component("loose", {"Q": [1.0, 2.0, 0.0]}))
    with pytest.raises(UnderConstrained) as e:
        simulate(asm, PH[:4])
    assert str(e.value).count("loose") == 6 and "6 degree(s)" in str(e.value)


def test_out_of_plane_freedom_is_found():
    # a slider held only by a point-on-line can spin about the line: free in 3-D although the
    # planar rows would not see it
    asm = fourbar(**GEOM)
    asm.components.append(Component("block", {"S": [50.0, 0.0, 0.0], "T": [60.0, 0.0, 0.0]}))
    asm.components[0].points["L"] = np.array([50.0, 0.0, 0.0])
    asm.connections.append(PointOnLine(PointRef("block", "S"), PointRef("ground", "L"), [1, 0, 0]))
    asm.connections.append(PointOnLine(PointRef("block", "T"), PointRef("ground", "L"), [1, 0, 0]))
    with pytest.raises(UnderConstrained) as e:
        simulate(asm, PH[:4])
    assert "block" in str(e.value)


@pytest.mark.parametrize("eul", [(np.pi / 2, 0.3, 0.0), (0.0, np.pi / 2, 0.0), (0.2, -np.pi / 2, 0.0)],
                         ids=["tilted", "gimbal+90", "gimbal-90"])
def test_spatial_solver_on_a_tilted_linkage(eul):
    """The same four-bar in a tilted plane goes through the full 3-D path, gimbal lock included."""
    asm = fourbar(**GEOM)
    for c in asm.components:
        c.euler = np.array(eul)
    model = compile_assembly(asm)
    assert not model.planar
    tr = simulate(model, PH[::4])
    R = euler_matrix(*eul)
    want = np.c_[closed(phases=PH[::4])[0], np.zeros(len(PH[::4]))] @ R.T
    np.testing.assert_allclose(tr.marker("P"), want, atol=1e-8)


def test_shaft_and_gears():
    """A fixed state with free phase is a shaft; a phase connection turns the crank at -2x."""
    asm = fourbar(**GEOM)
    # replace the crank's ground pin by a shaft; add a driving gear meshing at ratio -1/2
    del asm.connections[0]
    asm.connections.append(Fixed("crank", free_phase=True))
    asm.components.append(Component("gear", {"O": [0.0, -30.0, 0.0]}))
    asm.connections.append(Fixed("gear", free_phase=True))
    drv = asm.connections[3]
    drv.component = "gear"
    asm.connections.append(Phase("crank", "gear", ratio=-2.0))
    tr = simulate(asm, PH)
    th = -2 * 2 * np.pi * PH
    want, _ = fourbar_closed_form(12, 35, 30, 40, 10, 15, 1.0, th)
    np.testing.assert_allclose(tr.marker("P")[:, :2], want, atol=1e-8)
    np.testing.assert_allclose(tr.state("gear")[:, 5], 2 * np.pi * PH, atol=1e-12)


@pytest.mark.parametrize("closed_form", [True, False], ids=["plan", "newton"])
def test_batch_matches_brute_force_feasibility(closed_form):
    rng = np.random.default_rng(7)
    n = 120 if closed_form else 24
    geo = np.column_stack([rng.uniform(8, 20, n), rng.uniform(20, 45, n), rng.uniform(15, 40, n),
                           np.full(n, 40.0), rng.uniform(-10, 10, n), rng.uniform(-10, 10, n)])
    phases = np.arange(60) / 60
    asms, want, feasible = [], [], []
    for g in geo:
        try:
            asms.append(fourbar(*g))
        except ValueError:
            continue
        P, h2 = fourbar_closed_form(*g, 1.0, 2 * np.pi * phases)
        want.append(P)
        feasible.append(bool(np.all(h2 > 0)))
    res = solve(compile_batch(asms), phases, check_rank=False, closed_form=closed_form)
    feasible = np.array(feasible)
    assert 0 < feasible.sum() < len(feasible)
    # a sample that only just fails between grid phases may still be flagged: compare exactly
    np.testing.assert_array_equal(res.ok, feasible)
    for b in np.flatnonzero(feasible):
        np.testing.assert_allclose(res.markers[b, :, 0, :2], want[b], atol=1e-7)
    for b in np.flatnonzero(~feasible):
        assert isinstance(res.failures[b], LockUp)
    # failed members carry NaN, never numbers that look like a pose
    assert np.isnan(res.states[~feasible]).all() and np.isnan(res.markers[~feasible]).all()
    assert np.isfinite(res.states[feasible]).all()
    if res.form_states is not None:
        assert np.isnan(res.form_states[~feasible]).all()


def test_simulate_batch_accepts_assemblies():
    res = simulate_batch([fourbar(**GEOM), fourbar(**{**GEOM, "u": 3.0})], PH[:8])
    assert res.markers.shape == (2, 8, 1, 3) and res.ok.all()
    assert not np.allclose(res.markers[0], res.markers[1])


def test_topologies_must_match_to_batch():
    other = fourbar(**GEOM)
    other.markers.append(Marker("Q", PointRef("rocker", "C")))
    with pytest.raises(Exception, match="different topology"):
        compile_batch([fourbar(**GEOM), other])


def test_prismatic_pair_from_two_locked_point_on_lines():
    """A block held by two point-on-lines with lock_rotation is a prismatic joint: driven by a
    crank and rod it slides like the offset crank-slider (closed form), with both solvers."""
    from mechhw.design.assembly import Assembly, Driver

    r, L, e = 15.0, 50.0, 5.0
    S0 = np.array([r + np.sqrt(L**2 - e**2), e, 0.0])
    asm = Assembly("slider", [
        Component("ground", {"O": [0, 0, 0], "L": [0, e, 0]}, fixed=True),
        Component("crank", {"O": [0, 0, 0], "B": [r, 0, 0]}),
        Component("rod", {"B": [r, 0, 0], "S": S0}),
        Component("block", {"S": S0, "T": S0 + [10, 0, 0]}),
    ], [
        Pin(PointRef("ground", "O"), PointRef("crank", "O")),
        Pin(PointRef("crank", "B"), PointRef("rod", "B")),
        Pin(PointRef("rod", "S"), PointRef("block", "S")),
        PointOnLine(PointRef("block", "S"), PointRef("ground", "L"), [1, 0, 0], lock_rotation=True),
        PointOnLine(PointRef("block", "T"), PointRef("ground", "L"), [1, 0, 0], lock_rotation=True),
        Driver("crank"),
    ], [Marker("S", PointRef("block", "S"))])
    th = 2 * np.pi * PH
    want_x = r * np.cos(th) + np.sqrt(L**2 - (e - r * np.sin(th)) ** 2)
    for cf in (True, False):
        res = solve(compile_assembly(asm), PH, closed_form=cf)
        assert res.ok[0], res.errors
        np.testing.assert_allclose(res.markers[0, :, 0, 0], want_x, atol=1e-8)
        np.testing.assert_allclose(res.markers[0, :, 0, 1], e, atol=1e-9)
        np.testing.assert_allclose(res.states[0, :, 3, 5], 0.0, atol=1e-9)  # the block never turns


def test_solving_leaves_the_model_a_plain_value():
    """Nothing is cached on a Model: the solver's derived data live in ``prepare``."""
    import dataclasses

    from mechhw.design.model import Model
    from mechhw.design.solver import prepare

    m = compile_assembly(fourbar(**GEOM))
    fields = {f.name for f in dataclasses.fields(Model)}
    solve(m, PH[:8])
    assert set(vars(m)) == fields
    prep = prepare(m)
    assert prep is prepare(m) and prep.rank_checked
    other = m.with_params(m.params.take([0]))
    assert prepare(other) is not prep and not prepare(other).rank_checked
