"""The compiled closed-form plan (mechhw.design.plan), against closed forms.

``plan_reference.npz`` (tests/design/data) holds what the solver of commit ec14778 (before
the per-call overhead work of issue 12) computed for the cases of ``_reference_cases``;
it was written by ``python tests/design/test_plan.py --write-reference OUT`` with that
commit's ``mechhw`` first on PYTHONPATH (``git archive ec14778 mechhw | tar -x -C DIR``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from mechhw.design.assembly import Component, Pin, PointRef
from mechhw.design.model import compile_assembly
from mechhw.design.plan import PlanResult, PlanRunner, build_plan
from mechhw.design.solver import simulate, solve
from mechhw.errors import OverConstrained
from tests.design.linkages import circle_intersection, fourbar, fourbar_closed_form


def _run(asm, phases, **kw):
    m = compile_assembly(asm)
    plan = build_plan(m)
    runner = PlanRunner(m, plan)
    th = (2 * np.pi * np.asarray(phases))[None, :, None]
    return m, plan, runner.run(m.params, th, runner.branch_signs(m.params), **kw)


def test_the_plan_returns_its_result_explicitly():
    m, plan, r = _run(fourbar(), np.arange(12) / 12, residual=True, markers=True)
    assert isinstance(r, PlanResult) and plan.complete
    assert r.states.shape == (1, 12, 4, 3) and r.markers.shape == (1, 12, 1, 3) and r.bad.shape == (1, 12)
    assert not r.bad.any() and r.residual.max() < 1e-12
    want, _ = fourbar_closed_form(12.0, 35.0, 30.0, 40.0, 10.0, 15.0, 1.0, 2 * np.pi * np.arange(12) / 12)
    np.testing.assert_allclose(r.markers[0, :, 0, :2], want, atol=1e-12)
    assert not hasattr(PlanRunner(m, plan), "poses") and not hasattr(plan, "describe")


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_both_branches_are_kept_over_the_cycle(sign):
    t = np.arange(90) / 90
    tr = simulate(fourbar(sign=sign), t)
    want, _ = fourbar_closed_form(12.0, 35.0, 30.0, 40.0, 10.0, 15.0, sign, 2 * np.pi * t)
    np.testing.assert_allclose(tr.marker("P")[:, :2], want, atol=1e-9)


def test_a_link_that_turns_fully_has_a_continuous_phase():
    """Drag link (ground the shortest bar): coupler and rocker turn once per cycle; their phase
    is unwrapped along ordered samples and equals the closed-form angle of D->C."""
    a, b, c, d = 30.0, 35.0, 40.0, 12.0
    t = np.arange(180) / 180
    tr = simulate(fourbar(a, b, c, d, 5.0, 5.0), t)
    rocker = tr.state("rocker")[:, 5]
    assert np.abs(np.diff(rocker)).max() < 0.2  # no 2 pi jumps
    assert rocker[-1] - rocker[0] == pytest.approx(2 * np.pi * 179 / 180, abs=0.2)
    th = 2 * np.pi * t
    B = a * np.stack([np.cos(th), np.sin(th)], -1)
    C, _ = circle_intersection(B, b, np.broadcast_to([d, 0.0], B.shape), c, 1.0)
    drawn = np.arctan2(C[0, 1], C[0, 0] - d)
    want = np.unwrap(np.arctan2(C[:, 1], C[:, 0] - d)) - drawn  # rocker drawn with pose 0
    np.testing.assert_allclose(rocker, want, atol=1e-9)
    # unordered phases: each within half a turn of the drawn phase instead
    shuffled = np.random.default_rng(0).permutation(t)
    rs = simulate(fourbar(a, b, c, d, 5.0, 5.0), shuffled).state("rocker")[:, 5]
    assert np.abs(rs).max() <= np.pi + 1e-12
    np.testing.assert_allclose(np.exp(1j * rs), np.exp(1j * np.interp(shuffled, t, want)), atol=1e-9)


def test_a_redundant_pin_the_plan_did_not_use_is_still_checked():
    """A fourth pin from the coupler point to ground holds at the drawn pose only: the plan
    places every body without it, the residual check finds it broken once the crank turns."""
    asm = fourbar()
    P = asm.components[2].points["P"]
    ground = asm.components[0]
    asm.components[0] = Component("ground", {**ground.points, "Q": P.copy()}, fixed=True)
    asm.connections.append(Pin(PointRef("coupler", "P"), PointRef("ground", "Q")))
    res = solve(compile_assembly(asm), np.arange(36) / 36, check_rank=False)
    assert not res.ok[0]
    assert isinstance(res.failures[0], OverConstrained)


def test_lockup_is_flagged_per_member_and_phase():
    """Crank 29, coupler 35, rocker 30, ground 40: the loop breaks where |B - D| > 65."""
    t = np.arange(16) / 16
    _, _, r = _run(fourbar(a=29.0), t)
    th = 2 * np.pi * t
    dist = np.hypot(29.0 * np.cos(th) - 40.0, 29.0 * np.sin(th))
    assert r.bad[0].tolist() == (dist > 35.0 + 30.0).tolist() and r.bad.any()


@pytest.mark.parametrize("ratio", ["r-2", "r-1", "r1", "r2"])
def test_a_link_sliding_through_a_swivel_is_closed_form(ratio):
    """Geared slider: the link pinned on gear 1 slides through a swivel on gear 2. The plan
    places it in closed form (no Newton); its path is the type's closed form, and Newton on
    the same model agrees to its own tolerance."""
    from mechhw.design import mechanisms

    mt = mechanisms.get(f"geared_slider_{ratio}")
    t = np.arange(48) / 48
    for p in mt.sample(np.random.default_rng(5), 4):
        m = compile_assembly(mt.build(p))
        assert build_plan(m).complete
        res = solve(m, t, check_rank=False)
        np.testing.assert_allclose(res.markers[0, :, 0], mt.trace(p, t), atol=1e-9)
        newton = solve(m, t, check_rank=False, closed_form=False)
        np.testing.assert_allclose(newton.states, res.states, atol=1e-5)


# ----- the overhead work of issue 12 changed no number --------------------------------------
REFERENCE = Path(__file__).with_name("data") / "plan_reference.npz"


def _reference_cases():
    """name -> (model, phases): every plan step kind, ordered and unordered phases, a start
    away from the drawn pose (the path to phase 0), a batch, the 90-component walker."""
    from mechhw.design import mechanisms
    from mechhw.design.model import compile_batch
    from mechhw.design.walker import walker

    def typ(name):
        t = mechanisms.get(name)
        return compile_assembly(t.build(t.default))

    jt = mechanisms.get("jansen")
    P = jt.default * (1 + np.random.default_rng(3).uniform(-0.03, 0.03, (12, 13)))
    return {
        "jansen": (typ("jansen"), np.arange(360) / 360),
        "jansen_shuffled": (typ("jansen"), np.random.default_rng(0).permutation(40) / 40),
        "jansen_from_0.37": (typ("jansen"), 0.37 + np.arange(45) / 45),
        "jansen_batch": (compile_batch(jt.build_batch(P[jt.valid_batch(P)][:6])), np.arange(30) / 30),
        "fourbar": (typ("fourbar"), np.arange(90) / 90),
        "geared_fivebar_r2": (typ("geared_fivebar_r2"), np.arange(90) / 90),
        "geared_fivebar_r-1": (typ("geared_fivebar_r-1"), np.arange(90) / 90),
        "geared_slider_r-2": (typ("geared_slider_r-2"), np.arange(90) / 90),
        "walker": (compile_assembly(walker()), np.arange(50) / 50),
    }


def _solved(model, phases):
    """(markers (B, T, M, 3) mm, planar states (B, T, N, 3) mm and rad) of ``solve``."""
    res = solve(model, phases)
    assert res.ok.all(), res.errors
    return res.markers, res.states[..., [0, 1, 5]]


@pytest.mark.parametrize("name", list(_reference_cases()))
def test_numbers_are_those_before_the_overhead_work(name):
    """Markers, positions and (unwrapped) phases to 1e-12 mm and rad of what ec14778 computed."""
    ref = np.load(REFERENCE)
    model, phases = _reference_cases()[name]
    markers, states = _solved(model, phases)
    np.testing.assert_allclose(markers, ref[f"{name}/markers"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(states, ref[f"{name}/states"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("deg", [0.0, 1e-9, 0.3, -1.0, 4.0, -8.0, 8.2, 30.0, -89.0, 95.0, 179.9, -179.9, 180.0])
def test_the_turn_of_a_step_is_atan2(deg):
    """The compiled small-angle turn (no atan2 below 8.1 deg) against numpy's arctan2, for unit
    complex numbers just under and over its switch and far from it."""
    from mechhw.design.plan_program import _turn

    a = np.deg2rad(deg) * (1 + np.linspace(-1e-3, 1e-3, 7))
    w = np.exp(1j * a)
    got = np.array([_turn(x) for x in w])
    np.testing.assert_allclose(got, np.arctan2(w.imag, w.real), rtol=0, atol=4e-16)


def test_cycle_angles_are_the_drawn_pose_the_path_and_the_cycle():
    """Against the formula written out: theta = offset + ratio 2 pi t, the path in equal steps of
    at most 5 deg from the drawn angle, and the order test (increasing, at most 1/8 turn)."""
    from mechhw.design.plan_program import cycle_angles

    off, ratio, drawn = np.array([[0.2, -1.0]]), np.array([[1.0, -2.0]]), np.array([[0.0, 0.5]])
    step = np.deg2rad(5.0)
    t = np.array([0.1, 0.2, 0.3])
    th, npath, ordered = cycle_angles(t, off, ratio, drawn, step)
    start = off[0] + ratio[0] * 2 * np.pi * 0.1
    assert npath == int(np.ceil(np.abs(start - drawn[0]).max() / step)) == 32 and ordered  # 2.757 rad in 5 deg steps
    assert th.shape == (1, 1 + npath + 3, 2)
    np.testing.assert_array_equal(th[0, 0], drawn[0])
    lam = np.arange(1, npath + 1)[:, None] / npath
    np.testing.assert_allclose(th[0, 1:1 + npath], drawn[0] + lam * (start - drawn[0]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(th[0, 1 + npath:], off[0] + ratio[0] * 2 * np.pi * t[:, None], rtol=0, atol=1e-15)
    assert not cycle_angles(np.array([0.0, 0.2]), off, ratio, drawn, step)[2]  # a step over 1/8 turn
    assert not cycle_angles(np.array([0.2, 0.1]), off, ratio, drawn, step)[2]  # backwards
    assert cycle_angles(np.array([0.2]), off, ratio, drawn, step)[2]
    assert cycle_angles(np.array([0.1, np.nan]), off, ratio, drawn, step)[1] == -1


@pytest.mark.parametrize("closed_form", [True, False], ids=["plan", "newton"])
def test_phases_that_are_not_finite_are_refused(closed_form):
    m = compile_assembly(fourbar())
    for bad in ([0.1, np.inf], [np.nan], [], [[0.1]]):
        with pytest.raises(ValueError, match="finite"):
            solve(m, bad, closed_form=closed_form)


def test_each_solve_returns_its_own_arrays():
    """Results are views of fresh arrays: changing one leaves the next solve (and the data the
    solver keeps per model) alone."""
    m = compile_assembly(fourbar())
    t = np.arange(24) / 24
    a = solve(m, t)
    keep = a.markers.copy(), a.states.copy()
    a.markers[:] = 1e9
    a.states[:] = np.nan
    a.ok[:] = False
    b = solve(m, t)
    assert b.ok.all() and b.markers.shape == (1, 24, 1, 3) and b.states.shape == (1, 24, 4, 6)
    np.testing.assert_array_equal(b.markers, keep[0])
    np.testing.assert_array_equal(b.states, keep[1])


def test_the_first_failing_phase_of_every_member():
    """Crank 29 or 32, coupler 35, rocker 30, ground 40: a member locks where |B - D| > 65 first;
    crank 12 never does. The plan reports that phase per member and how many fail."""
    from mechhw.design.model import compile_batch
    from mechhw.design.solver import prepare

    t = np.arange(36) / 36
    cranks = [29.0, 12.0, 32.0]
    m = compile_batch([fourbar(a=a) for a in cranks])
    prep = prepare(m)
    th = (2 * np.pi * t)[None, :, None].repeat(3, 0)
    r = prep.runner.run(m.params, th, prep.signs, residual=True, tol=prep.tol)
    want = []
    for a in cranks:
        far = np.hypot(a * np.cos(2 * np.pi * t) - 40.0, a * np.sin(2 * np.pi * t)) > 65.0
        want.append(int(np.argmax(far)) if far.any() else -1)
    assert r.first.tolist() == want and r.failed == 2
    res = solve(m, t, check_rank=False)
    assert res.ok.tolist() == [False, True, False]
    assert np.isnan(res.markers[[0, 2]]).all() and np.isfinite(res.markers[1]).all()
    assert [f.phase for f in res.failures[::2]] == [t[want[0]], t[want[2]]]


@pytest.mark.parametrize("forward", [True, False], ids=["a-from-b", "b-from-a"])
def test_gear_phases_in_the_compiled_loop(forward):
    """The crank of a four-bar turned through a gear pair written either way round: crank =
    0.6 - 2 gear. The plan takes it from the driven gear in the loop, in closed form."""
    from mechhw.design.assembly import Fixed, Phase

    asm = fourbar()
    del asm.connections[0]  # the crank's ground pin becomes a shaft
    asm.connections.append(Fixed("crank", free_phase=True))
    asm.components.append(Component("gear", {"O": [0.0, -30.0, 0.0]}))
    asm.connections.append(Fixed("gear", free_phase=True))
    asm.connections[3].component = "gear"  # the driver
    asm.connections.append(Phase("crank", "gear", ratio=-2.0, offset=0.6) if forward
                           else Phase("gear", "crank", ratio=-0.5, offset=0.3))
    m = compile_assembly(asm)
    plan = build_plan(m)
    assert plan.complete and plan.drivers_only
    t = np.arange(72) / 72
    res = solve(m, t)
    crank = 0.6 - 2 * (2 * np.pi * t)
    np.testing.assert_allclose(res.states[0, :, 1, 5], crank, rtol=0, atol=1e-12)
    want, _ = fourbar_closed_form(12.0, 35.0, 30.0, 40.0, 10.0, 15.0, 1.0, crank)
    np.testing.assert_allclose(res.markers[0, :, 0, :2], want, rtol=0, atol=1e-9)


def _write_reference(out: str) -> None:
    """Write the reference of ``test_numbers_are_those_before_the_overhead_work`` to ``out``."""
    arrays = {}
    for name, (model, phases) in _reference_cases().items():
        arrays[f"{name}/markers"], arrays[f"{name}/states"] = _solved(model, phases)
    np.savez_compressed(out, **arrays)


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] != "--write-reference":
        sys.exit("usage: python tests/design/test_plan.py --write-reference OUT.npz")
    _write_reference(sys.argv[2])
