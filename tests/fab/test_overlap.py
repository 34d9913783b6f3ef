"""The broad phase of the exact check never drops a pair that shares volume: against brute force
(every pair at every phase intersected with manifold3d), on random solids and on a real build."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mechhw.jobs.build import intersections

m3 = pytest.importorskip("manifold3d")
pytest.importorskip("shapely")
from mechhw.fab.overlap import candidates, slabs  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _brute(solids, place, tol):
    """{(t, i, j): volume} of every pair meeting by more than ``tol`` mm^3, no broad phase at all."""
    T, P = place.shape[:2]
    out = {}
    for t in range(T):
        placed = [s.transform(place[t, i, :3, :]) for i, s in enumerate(solids)]
        for i in range(P):
            for j in range(i + 1, P):
                v = (placed[i] ^ placed[j]).volume()
                if v > tol:
                    out[(t, i, j)] = v
    return out


def _random_solids(rng, n):
    """Pins with heads (three slabs), plates with holes, stacked discs, cubes: (n,) Manifolds."""
    out = []
    for k in range(n):
        kind = k % 4
        if kind == 0:
            r = rng.uniform(1, 2)
            out.append(m3.Manifold.cylinder(6.0, r, r, 24) + m3.Manifold.cylinder(1.0, 2 * r, 2 * r, 24)
                       + m3.Manifold.cylinder(1.0, 2 * r, 2 * r, 24).translate((0, 0, 5.0)))
        elif kind == 1:
            plate = m3.Manifold.cube((12.0, 5.0, 2.0)).translate((-1.0, -2.5, 0.0))
            out.append(plate - m3.Manifold.cylinder(4.0, 1.6, 1.6, 24).translate((0, 0, -1)))
        elif kind == 2:
            out.append(m3.Manifold.cylinder(1.5, 4.0, 4.0, 32) + m3.Manifold.cylinder(3.0, 2.0, 2.0, 32))
        else:
            out.append(m3.Manifold.cube((3.0, 3.0, 3.0)))
    return out


def _placements(rng, T, P, tilt=()):
    """(T, P, 4, 4): turns about z, some parts flipped upside down, ``tilt`` parts tilted about x."""
    place = np.tile(np.eye(4), (T, P, 1, 1))
    a = rng.uniform(0, 2 * np.pi, (T, P))
    c, s = np.cos(a), np.sin(a)
    place[..., 0, 0], place[..., 0, 1], place[..., 1, 0], place[..., 1, 1] = c, -s, s, c
    flip = rng.random(P) < 0.3
    place[:, flip, :3, 1:3] *= -1  # rotation by pi about x: y and z turn over
    for p in tilt:
        b = rng.uniform(0.2, 1.0, T)
        Rx = np.zeros((T, 3, 3))
        Rx[:, 0, 0] = 1
        Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = np.cos(b), -np.sin(b), np.sin(b), np.cos(b)
        place[:, p, :3, :3] = Rx @ place[:, p, :3, :3]
    place[..., :2, 3] = rng.uniform(0, 14, (T, P, 2))
    place[..., 2, 3] = rng.uniform(-4, 4, (T, P))
    return place


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_broad_phase_keeps_every_pair_that_shares_volume(seed):
    rng = np.random.default_rng(seed)
    P, T = 12, 4
    sol = _random_solids(rng, P)
    place = _placements(rng, T, P, tilt=(5,))
    truth = _brute(sol, place, 0.0)
    iu = np.argwhere(np.triu(np.ones((P, P), bool), 1))
    every = np.array([(t, i, j) for t in range(T) for i, j in iu])
    kept = {tuple(r) for r in candidates([slabs(s) for s in sol], place, every)}
    assert set(truth) <= kept
    assert len(truth) > 10  # the random scenes do collide
    assert len(kept) < len(every)  # and the broad phase does prune


def test_slabs_of_a_pin_with_heads_are_its_three_discs():
    pin = m3.Manifold.cylinder(6.0, 1.0, 1.0, 32) + m3.Manifold.cylinder(1.0, 2.0, 2.0, 32) \
        + m3.Manifold.cylinder(1.0, 2.0, 2.0, 32).translate((0, 0, 5.0))
    s = slabs(pin)
    assert [(round(a, 5), round(b, 5)) for a, b, _ in s] == [(0, 1), (1, 5), (5, 6)]
    # areas of the inscribed 32-gons of radius 2, 1, 2: (n/2) r^2 sin(2 pi / n), grown by 1e-6 mm
    area = [16 * r * r * np.sin(2 * np.pi / 32) for r in (2, 1, 2)]
    assert np.allclose([g.area for _, _, g in s], area, atol=1e-4)


def test_exact_check_of_a_real_build_equals_brute_force(tmp_path):
    """geared_fivebar's parts at 4 phases, moved so that many pairs collide: ``intersections``
    (broad phase + booleans) reports exactly the pairs and first phases that brute force does."""
    from mechhw.fab.motion import placements
    from mechhw.jobs.build import build_file

    res = build_file(ROOT / "configs" / "examples" / "geared_fivebar.toml", tmp_path / "out", check_steps=4,
                     progress=None)
    from mechhw.design import solver

    tr = solver.simulate(res.assembly, steps=4)
    names = res.parts.names()
    sol = [p.solid for p in res.parts.parts]
    place = placements(res.parts, list(tr.model.comp_names), tr.states)
    rng = np.random.default_rng(7)
    place[..., :3, 3] += rng.normal(0, 1.5, place.shape[:2] + (3,))  # parts pushed into each other
    truth = _brute(sol, place, 1e-3)
    assert len(truth) > 5
    first = {}
    for (t, i, j), v in sorted(truth.items()):
        first.setdefault((names[i], names[j]), (float(t) / 4, v))
    hits = intersections(sol, names, place, np.arange(4) / 4)
    assert {(a, b): ph for a, b, ph, _ in hits} == {k: ph for k, (ph, _) in first.items()}
    assert np.allclose([v for *_, v in hits], [first[(a, b)][1] for a, b, *_ in hits])
