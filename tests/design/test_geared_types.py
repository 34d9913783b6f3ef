"""Real gears in every geared mechanism type (mechhw.design.gears.geared_types).

Checked on the simulated assemblies: every meshing pair sits at m (z1 + z2) / 2 and turns at
-z1 / z2 (phases solved by the solver, differenced over the cycle); the idler of a positive
ratio touches both pitch circles; gears that do not mesh keep their tip circles apart; the
traced curve is the type's closed form, so the real gears change nothing kinematically.
"""

import math

import numpy as np
import pytest

from mechhw.design import mechanisms as mech
from mechhw.design.gears.geared_types import CLEARANCE, real_gears, snap_cost, snap_distance
from mechhw.design.placement import Similarity
from mechhw.design.solver import simulate

TYPES = [n for n in mech.TYPES if mech.TYPES[n].gear_ratio is not None]


def test_all_eight_geared_types_are_covered():
    assert sorted(mech.get(n).gear_ratio for n in TYPES) == [-2, -2, -1, -1, 1, 1, 2, 2]


@pytest.mark.parametrize("name", TYPES)
def test_meshes_distance_speed_idler_and_overlap(name):
    mt = mech.get(name)
    g = real_gears(name, mt.default)
    m = g.module
    traj = simulate(g.assembly, steps=72)
    comps = {c.name: c for c in g.assembly.components}
    for a, b in g.meshes:
        (ca, za), (cb, zb) = g.gears[a], g.gears[b]
        pa, pb = comps[a].position[:2], comps[b].position[:2]
        assert np.allclose(pa, ca) and np.allclose(pb, cb)
        assert math.hypot(*(pa - pb)) == pytest.approx(m * (za + zb) / 2, abs=1e-9)
        al_a, al_b = traj.state(a)[:, 5], traj.state(b)[:, 5]
        rate = np.diff(al_b) / np.diff(al_a)
        assert np.allclose(rate, -za / zb, atol=1e-9)
        # the pitch radius point the file keeps is m z / 2
        assert np.linalg.norm(comps[a].points["pitch"]) == pytest.approx(m * za / 2)
    # gear 2 turns at the type's ratio whatever carries it
    r = np.diff(traj.state("gear2")[:, 5]) / np.diff(traj.state("gear1")[:, 5])
    assert np.allclose(r, mt.gear_ratio, atol=1e-9)
    names = list(g.gears)
    meshing = {frozenset(p) for p in g.meshes}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if frozenset((a, b)) in meshing:
                continue
            (ca, za), (cb, zb) = g.gears[a], g.gears[b]
            tips = m * (za + zb) / 2 + 2 * m
            assert math.hypot(*(ca - cb)) >= tips + CLEARANCE - 1e-9
    if mt.gear_ratio > 0:
        assert "idler" in g.gears and len(g.meshes) == 2
    # the real gears leave the motion as the closed form says
    assert np.allclose(traj.marker("P"), mt.trace(mt.default, traj.phases), atol=1e-6)


def test_snap_distance_is_a_meshing_distance():
    d, z1, z2 = snap_distance(-2.0, 40.0, 1.5)
    assert (z1, z2) == (2 * z2, z2) and d == pytest.approx(1.5 * (z1 + z2) / 2)
    assert abs(d - 40.0) <= 1.5 * 3 / 2 / 2 + 1e-12  # within half a step of m k (p + q) / 2


def test_snap_cost_is_reported_and_reoptimizing_does_not_lose():
    name = "geared_fivebar_r-1"
    mt = mech.get(name)
    p = mt.params(distance=40.7)  # 1.5 mm teeth need a multiple of 1.5: 40.5 mm (27 + 27 teeth)
    sim = Similarity.planar(1.0, 0.0, np.zeros(2))
    target = mt.trace(p, np.arange(60) / 60)[:, :2]
    c = snap_cost(name, p, sim, target, module=1.5, maxiter=40)
    assert c.params[0] == pytest.approx(40.5) and c.teeth == (27, 27)
    assert c.rms[0] < 1e-6  # the target is this mechanism's own curve
    assert c.rms[1] > 1e-3  # snapping the distance moved the curve
    assert c.rms[2] <= c.rms[1]  # re-optimizing with the teeth fixed never loses
    g = real_gears(name, c.params, 1.5)
    assert g.module == pytest.approx(1.5) and g.gears["gear1"][1] == 27
