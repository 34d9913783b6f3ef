"""The compiled closed-form plan (mechhw.design.plan), against closed forms."""

from __future__ import annotations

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
