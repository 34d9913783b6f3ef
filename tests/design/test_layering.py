"""Layering (Sec. 6.2): SAT/MaxSAT against brute force, collision sets against an independent
convex-polygon test at three times as many phases, layer placement in closed form."""

import itertools

import numpy as np
import pytest

pytest.importorskip("pysat")
pytest.importorskip("shapely")

from mechhw.design import layering as L  # noqa: E402
from mechhw.design import outlines as O  # noqa: E402
from mechhw.design import solver  # noqa: E402
from mechhw.errors import LayeringInfeasible  # noqa: E402
from mechhw.files import load_assembly  # noqa: E402


# ----- brute force ------------------------------------------------------------------------------
def brute(inst: L.Instance):
    """(count, least pin length) over every assignment, or None if none is valid with n layers."""
    n = inst.n
    t = inst.triples()
    for m in range(1, n + 1):
        A = np.array(list(itertools.product(range(m), repeat=n)), int)  # (m^n, n)
        ok = np.ones(len(A), bool)
        for a, b in inst.collide:
            ok &= A[:, a] != A[:, b]
        for a, b, c in t:
            lo, hi = np.minimum(A[:, a], A[:, b]), np.maximum(A[:, a], A[:, b])
            ok &= (A[:, c] < lo) | (A[:, c] > hi)
        if ok.any():
            cost = np.abs(A[ok][:, inst.pin_a] - A[ok][:, inst.pin_b]).sum(1) if len(inst.pin_a) else np.zeros(ok.sum())
            return m, int(cost.min())
    return None


def random_instance(rng, n):
    names = [f"p{i}" for i in range(n)]
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    col = [pairs[k] for k in np.flatnonzero(rng.random(len(pairs)) < rng.uniform(0.1, 0.6))]
    pins = []
    for _ in range(rng.integers(0, n + 2)):
        a, b = rng.choice(n, 2, replace=False)
        others = [c for c in range(n) if c not in (a, b)]
        cr = [c for c in others if rng.random() < 0.4]
        pins.append((names[a], names[b], [names[c] for c in cr]))
    return L.Instance.from_names(names, [(names[a], names[b]) for a, b in col], pins)


@pytest.mark.parametrize("method", ["rc2", "lsu"])
def test_sat_matches_brute_force(method):
    rng = np.random.default_rng(7)
    infeasible = 0
    for trial in range(60):
        inst = random_instance(rng, int(rng.integers(2, 7)))
        truth = brute(inst)
        if truth is None:
            infeasible += 1
            with pytest.raises(LayeringInfeasible):
                L.solve(inst, method=method)
            continue
        r = L.solve(inst, method=method)
        assert (r.count, r.pin_length) == truth, f"trial {trial}"
        assert r.optimal
        assert L.check(inst, r.layers) == []
        assert set(r.layers.tolist()) == set(range(r.count))
        assert r.lower_bound <= r.count
    assert 0 < infeasible < 60  # both outcomes exercised


def test_encoding_accepts_exactly_the_valid_assignments():
    # every assignment of small random instances, with the distances set exactly: the hard
    # clauses (order, parity and all) hold iff the brute-force constraint check passes, and
    # the true distance literals count the pin length
    from pysat.solvers import Solver

    rng = np.random.default_rng(11)
    for _ in range(12):
        inst = random_instance(rng, int(rng.integers(2, 5)))
        for m in (1, 2, 3):
            enc = L.Encoding(inst, m)
            with Solver(name="glucose4", bootstrap_with=enc.hard()) as s:
                for A in itertools.product(range(m), repeat=inst.n):
                    A = np.array(A, int)
                    lits = [int(v) if A[i] >= k else -int(v) for i in range(inst.n) for k, v in
                            zip(range(1, m), enc.x[i, 1:m])]
                    d = np.abs(A[inst.pin_a] - A[inst.pin_b]) if len(inst.pin_a) else np.zeros(0, int)
                    lits += [int(v) if d[q] >= j + 1 else -int(v) for q in range(len(d)) for j, v in enumerate(enc.e[q])]
                    valid = not L.check(inst, A)
                    assert s.solve(assumptions=lits) == valid, (A.tolist(), m)
                    if valid:
                        assert (np.asarray(s.get_model())[enc.e.ravel() - 1] > 0).sum() == L.pin_length(inst, A)


def test_odd_cycle_of_pins_costs_one_more_than_its_length():
    # a 5-cycle, each pin joining colliding neighbours: 3 layers (odd cycle), and the lengths
    # round a cycle sum to an even number >= 5, so the optimum is 6 (0,1,0,1,2 reaches it)
    names = [f"r{i}" for i in range(5)]
    ring = [(names[i], names[(i + 1) % 5]) for i in range(5)]
    r = L.solve(L.Instance.from_names(names, ring, [(a, b, []) for a, b in ring]))
    assert (r.count, r.pin_length, r.optimal) == (3, 6, True)


def test_cyclic_crossing_is_infeasible():
    inst = L.Instance.from_names(["a", "b", "c"], [], [("a", "b", ["c"]), ("b", "c", ["a"]), ("a", "c", ["b"])])
    assert brute(inst) is None
    with pytest.raises(LayeringInfeasible):
        L.solve(inst)


def test_max_clique_against_subsets():
    rng = np.random.default_rng(3)
    for _ in range(30):
        n = int(rng.integers(1, 10))
        pairs = [(a, b) for a in range(n) for b in range(a + 1, n) if rng.random() < 0.5]
        E = np.array(pairs, int).reshape(-1, 2)
        adj = np.zeros((n, n), bool)
        adj[E[:, 0], E[:, 1]] = adj[E[:, 1], E[:, 0]] = True
        best = max(len(s) for k in range(1, n + 1) for s in itertools.combinations(range(n), k)
                   if all(adj[a, b] for a, b in itertools.combinations(s, 2)))
        c = L.max_clique(n, E)
        assert len(c) == best
        assert all(adj[a, b] for a, b in itertools.combinations(c, 2))


def test_planted_instance_needs_its_clique_and_keeps_pins_short():
    # 40 parts in 8 planted layers, a clique of 8, every pin between adjacent planted layers:
    # the count is the clique (8) and each pin joins colliding parts, so the optimum is one per pin.
    rng = np.random.default_rng(0)
    n, m = 40, 8
    lay = np.concatenate([np.arange(m), rng.integers(0, m, n - m)])
    col = {(i, j) for i in range(m) for j in range(i + 1, m)}
    pins = []
    while len(pins) < 30:
        a, b = rng.choice(n, 2, replace=False)
        if abs(lay[a] - lay[b]) != 1:
            continue
        lo, hi = sorted((lay[a], lay[b]))
        cr = [c for c in np.flatnonzero((lay < lo) | (lay > hi)) if rng.random() < 0.1]
        pins.append((a, b, cr))
        col.add((min(a, b), max(a, b)))
    names = [f"c{i}" for i in range(n)]
    inst = L.Instance.from_names(names, [(names[a], names[b]) for a, b in col],
                                 [(names[a], names[b], [names[c] for c in cr]) for a, b, cr in pins])
    r = L.solve(inst)
    assert (r.count, r.pin_length, r.optimal) == (m, len(pins), True)
    assert L.check(inst, r.layers) == []
    # iterated SAT on a tiny conflict budget: a valid assignment, never below the optimum,
    # and "optimal" only when it reached it
    for budget in (1, 10, None):
        q = L.solve(inst, method="lsu", budget=budget)
        assert q.count == m and L.check(inst, q.layers) == []
        assert q.pin_length >= len(pins) and L.pin_length(inst, q.layers) == q.pin_length
        assert not q.optimal or q.pin_length == len(pins)
    assert q.optimal and q.pin_length == len(pins)  # no budget: proven


def test_layer_z_closed_form():
    z, tl = L.layer_z(np.array([0, 1, 1, 2]), np.array([2.0, 3.0, 5.0, 1.0]), gap=0.5)
    np.testing.assert_allclose(tl, [2.0, 5.0, 1.0])
    np.testing.assert_allclose(z, [1.0, 2.5 + 2.5, 2.5 + 2.5, 8.0 + 0.5])


# ----- collision sets against an independent convex test -----------------------------------------
def _world(states, comp, local):
    """World xy (T, k, 2) of local points (k, 2) on component ``comp`` of planar states (T, N, 6)."""
    s = states[:, comp]
    c, si = np.cos(s[:, 5])[:, None], np.sin(s[:, 5])[:, None]
    return np.stack([s[:, 0, None] + c * local[:, 0] - si * local[:, 1],
                     s[:, 1, None] + si * local[:, 0] + c * local[:, 1]], -1)


def _seg_dist(p, a, b):
    """Distance from points p (..., 2) to segment a-b (..., 2)."""
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-300), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _inside(p, poly):
    """Points p (T, 2) inside the convex CCW polygons poly (T, h, 2)."""
    e = np.roll(poly, -1, 1) - poly
    r = p[:, None] - poly
    return np.all(e[..., 0] * r[..., 1] - e[..., 1] * r[..., 0] >= 0, 1)


def _poly_dist(P, Q):
    """Distance (T,) between convex CCW polygons P (T, h, 2) and Q (T, g, 2); 0 when they overlap."""
    a, b = P, np.roll(P, -1, 1)
    c, d = Q, np.roll(Q, -1, 1)
    d1 = _seg_dist(Q[:, None, :, :], a[:, :, None], b[:, :, None]).min((1, 2))
    d2 = _seg_dist(P[:, None, :, :], c[:, :, None], d[:, :, None]).min((1, 2))
    dist = np.minimum(d1, d2)
    overlap = _inside(Q[:, 0], P) | _inside(P[:, 0], Q)
    # edges crossing: separating-axis test over both polygons' edge normals
    sep = np.zeros(len(P), bool)
    for poly in (P, Q):
        e = np.roll(poly, -1, 1) - poly
        nrm = np.stack([e[..., 1], -e[..., 0]], -1)  # (T, h, 2)
        pp = np.einsum("thk,tvk->thv", nrm, P)
        qq = np.einsum("thk,tvk->thv", nrm, Q)
        sep |= np.any((pp.max(2) < qq.min(2)) | (qq.max(2) < pp.min(2)), 1)
    return np.where(overlap | ~sep, 0.0, dist)


@pytest.mark.parametrize("example", ["fourbar", "jansen"])
def test_collision_sets_against_brute_force(example):
    asm = load_assembly(f"configs/examples/{example}.toml")
    coarse = solver.simulate(asm, steps=360)
    fine = solver.simulate(asm, steps=1080)
    outl = O.component_outlines(coarse.model, width=4.0, segments=8)
    r_pin = 1.5
    col = L.collision_sets(coarse, outl, clearance=0.0, pin_radius=r_pin)
    pairs = {tuple(p) for p in col.pairs().tolist()}
    n = len(col.names)
    W = [_world(fine.states, ci, outl[ci]) for ci in col.comp]
    Wc = [_world(coarse.states, ci, outl[ci]) for ci in col.comp]
    for i in range(n):
        for j in range(i + 1, n):
            d_fine = _poly_dist(W[i], W[j])
            if (d_fine <= 0).any():  # overlaps somewhere in the cycle: must be found
                assert (i, j) in pairs, (col.names[i], col.names[j])
            if (i, j) in pairs:  # found: really within the pads at its reported phases
                t = col.hits[(col.hits[:, 1] == i) & (col.hits[:, 2] == j), 0]
                d = _poly_dist(Wc[i][t], Wc[j][t])
                assert d.max() <= 0.5 * (col.pad[i] + col.pad[j]) + 1e-6
    assert len(pairs) >= n - 1  # a connected linkage: pinned neighbours overlap
    # pins: a component is crossed when the pin's disc meets it at some fine phase
    local = {nm: coarse.model.params.points[0, k, :2] for k, nm in enumerate(coarse.model.point_names)}
    cidx = {nm: k for k, nm in enumerate(coarse.model.comp_names)}
    layered = [(a, b) for a, b, _ in col.pins]
    for k, (a, b, cr) in enumerate(col.pins):
        ca = col.names[a]
        pt = next(p for p in local if p.startswith(ca + ".") and any(
            f"{col.names[b]}." in q and np.allclose(local[p], local[q]) for q in local))
        P = _world(fine.states, cidx[ca], local[pt][None])[:, 0]
        for c in range(n):
            if c in (a, b):
                continue
            poly = W[c]
            d = np.minimum(_seg_dist(P[:, None], poly, np.roll(poly, -1, 1)).min(1), np.where(_inside(P, poly), 0, np.inf))
            if (d < r_pin - 1e-6).any():
                assert c in cr.tolist(), (col.names[a], col.names[b], col.names[c])
    assert len(layered) == sum(1 for c in asm.connections if type(c).__name__ == "Pin") - len(col.shafts)


def test_layered_jansen_has_no_clash_and_a_z_jump_is_reported():
    asm = load_assembly("configs/examples/jansen.toml")
    traj = solver.simulate(asm, steps=360)
    outl = O.component_outlines(traj.model, width=4.0)
    col = L.collision_sets(traj, outl)
    r = L.solve(col.instance())
    th = np.full(len(col.names), 3.0)
    z, _ = L.layer_z(r.layers, th)
    assert L.planar_collisions(col, traj, outl, z, th) == []
    # everything in one plane: every colliding pair clashes, at its first overlapping phase
    flat = L.planar_collisions(col, traj, outl, np.zeros(len(z)), th)
    got = {(c.a, c.b): c.phase for c in flat if c.what == "parts"}
    for i, j in col.pairs():
        first = col.hits[(col.hits[:, 1] == i) & (col.hits[:, 2] == j), 0].min()
        assert got[(col.names[i], col.names[j])] == pytest.approx(traj.phases[first])
    # a non-planar motion: one part rises by a layer from phase 0.5 on
    k = int(np.argmin(r.layers))
    ci = col.comp[k]
    moved = solver.Trajectory(traj.model, traj.phases, traj.states.copy(), traj.markers)
    moved.states[traj.phases >= 0.5, ci, 2] += 3.0
    clashes = L.planar_collisions(col, moved, outl, z, th)
    above = [j for j in range(len(col.names)) if r.layers[j] == r.layers[k] + 1]
    expect = []
    for j in above:
        a, b = sorted((k, j))
        t = col.hits[(col.hits[:, 1] == a) & (col.hits[:, 2] == b), 0]
        t = t[traj.phases[t] >= 0.5]
        if len(t):
            expect.append((col.names[a], col.names[b], traj.phases[t.min()]))
    parts = [(c.a, c.b, c.phase) for c in clashes if c.what == "parts"]
    assert expect and sorted(parts) == sorted(expect)
