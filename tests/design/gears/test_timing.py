"""Timing by a non-circular pair (mechhw.design.gears.timing) on a four-bar with a known timing.

The target is the default four-bar's own coupler curve, point j reached at input phase
phi_j but at mechanism phase h(phi_j), h(phi) = phi + 0.4 sin(2 pi phi) / (2 pi): the linkage
alone cannot meet it; the linkage fitted untimed plus the pair through (phi_j, h(phi_j)) meets it.
"""

import numpy as np
import pytest

from mechhw.design import mechanisms as mech
from mechhw.design.gears import timing as tm
from mechhw.design.solver import simulate
from mechhw.design.synthesis import optimize
from mechhw.errors import ProfileError

M = 30
PHI = np.arange(M) / M


def h(phi):
    return phi + 0.4 * np.sin(2 * np.pi * phi) / (2 * np.pi)


@pytest.fixture(scope="module")
def fitted():
    mt = mech.get("fourbar")
    target = mt.trace(mt.default, h(PHI))[:, :2]
    p0 = mt.default * np.array([1.03, 0.98, 1.02, 1.0, 1.0, 1.05, 0.95])
    r = optimize(mt.build_fn, p0, mt.lower, mt.upper, target, feasible=mt.check, transform=False,
                 maxiter=40, method="trf")
    return mt, target, r


def test_the_profile_sends_each_timestamp_to_its_correspondence(fitted):
    _, _, r = fitted
    tp = tm.timing_profile(r.phases, PHI)
    assert tp.direction == 1
    t = tp.mechanism_phase(PHI)
    assert np.allclose((t - r.phases + 0.5) % 1.0 - 0.5, 0.0, atol=1e-12)
    # the correspondences are h(phi) up to the fit: the timing the target was made with
    assert np.allclose((r.phases - h(PHI) + 0.5) % 1.0 - 0.5, 0.0, atol=1e-4)


def test_the_timed_assembly_meets_the_timed_target(fitted):
    mt, target, r = fitted
    tp = tm.fit_pair(tm.timing_profile(r.phases, PHI))
    asm = mt.build(r.params)
    timed = tm.timed_assembly(asm, simulate(asm, steps=36), tp)
    (drv,) = timed.drivers()
    assert drv.component == tm.DRIVER
    err = np.linalg.norm(simulate(timed, phases=PHI).marker("P")[:, :2] - target, axis=1)
    assert err.max() < 1e-3  # mm: the untimed fit's residual
    plain = np.linalg.norm(simulate(asm, phases=PHI).marker("P")[:, :2] - target, axis=1)
    assert plain.max() > 1.0  # without the pair the timing is off by millimetres
    # the pair is printable and rolls: r1 + r2 = A, equal arc lengths
    geo = tp.pair.geometry()
    assert abs(geo.arc_length[0] - geo.arc_length[1]) <= 1e-3 * geo.arc_length[0]


def test_a_mechanism_running_against_the_timing_turns_its_crank_backwards(fitted):
    mt, target, r = fitted
    rev = (-PHI) % 1.0  # the same points reached in the opposite order
    tp = tm.fit_pair(tm.timing_profile(r.phases, rev))
    assert tp.direction == -1
    asm = mt.build(r.params)
    timed = tm.timed_assembly(asm, simulate(asm, steps=36), tp)
    err = np.linalg.norm(simulate(timed, phases=rev).marker("P")[:, :2] - target, axis=1)
    assert err.max() < 1e-3


def test_points_out_of_order_are_refused_by_name():
    corr = np.array([0.0, 0.3, 0.1, 0.6])
    with pytest.raises(ProfileError) as e:
        tm.timing_profile(corr, np.array([0.0, 0.25, 0.5, 0.75]))
    assert e.value.constraint == "phase"


def test_monotone_assignment_is_the_brute_force_optimum():
    import itertools

    rng = np.random.default_rng(3)
    N, m = 11, 4
    D = rng.uniform(0, 1, (m, N))
    best = min(sum(D[j, (k0 + s[j]) % N] for j in range(m))
               for k0 in range(N) for s in itertools.combinations(range(1, N), m - 1)
               for s in [(0,) + s])
    cost, k0, s = tm._dp_offsets(D)
    assert cost == pytest.approx(best, abs=1e-12)
    assert s[0] == 0 and np.all(np.diff(s) > 0) and s[-1] < N
    assert sum(D[j, (k0 + s[j]) % N] for j in range(m)) == pytest.approx(cost, abs=1e-12)


def test_monotone_correspondence_recovers_a_reversed_timing():
    t = np.arange(720) / 720
    curve = np.stack([np.cos(2 * np.pi * t), np.sin(4 * np.pi * t) / 2], -1)  # a figure eight: it crosses itself
    phases = np.arange(12) / 12
    truth = (0.3 - h(phases)) % 1.0  # passed backwards, non-uniformly
    pts = np.stack([np.cos(2 * np.pi * truth), np.sin(4 * np.pi * truth) / 2], -1)
    corr = tm.monotone_correspondence(curve, pts, phases)
    assert np.allclose((corr - truth + 0.5) % 1.0 - 0.5, 0.0, atol=2e-4)
    assert tm.is_monotone(corr, phases)
