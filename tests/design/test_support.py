"""Support structure (Sec. 6.3): zone grids of a layer stack, wall slots, shaft reach against
constructed cases, a zone-by-zone walk and a flood fill, the smallest cover against brute force."""

import numpy as np
import pytest

shapely = pytest.importorskip("shapely")

from mechhw.design import support as S  # noqa: E402


def disc(x, y, r):
    return shapely.Point(x, y).buffer(r, quad_segs=16)


def test_shaft_blocked_between_its_parts_is_unsupported_and_another_is_held():
    # A (layers 0 and 2) turns on the shaft at the origin; B (layer 1) sweeps across it between them
    parts = [disc(0, 0, 5), disc(0, 0, 5), shapely.box(-10, -2, 10, 2)]
    grid = S.stack_grid(parts, [0, 2, 1], m=3, h=1.0, extra_xy=np.array([[30.0, 0.0]]))
    shaft = S.Shaft("ground.O-A.O", np.array([0.0, 0.0]), [0, 1], radius=1.0)
    assert S.reachable(grid, shaft).tolist() == [] and S.slot_reach(grid, shaft).tolist() == []
    # a second shaft off to the side (x = 30, nothing over it) is held by the same plan
    far = S.Shaft("ground.Q-A.Q", np.array([30.0, 0.0]), [0], radius=1.0)
    p = S.plan_slots(grid, [shaft, far])
    assert p.unsupported == ["ground.O-A.O"] and p.supported == {"ground.Q-A.Q": [0]} and p.walls == [0]
    assert p.reach == {"ground.O-A.O": [], "ground.Q-A.Q": [0, 1, 2, 3]}


def test_shaft_reaches_the_free_side_only():
    # A (layer 1) turns on the shaft; B (layer 0) sweeps over it under A; C (layer 2) is away
    parts = [disc(0, 0, 5), shapely.box(-10, -2, 10, 2), shapely.box(20, -2, 24, 2)]
    grid = S.stack_grid(parts, [1, 0, 2], m=3, h=1.0)
    assert grid.shape[2] == 13 and grid.zr.tolist() == [[6, 7], [2, 3], [10, 11]]
    shaft = S.Shaft("s", np.array([0.0, 0.0]), [0], radius=1.0)
    # every zone over A; under it, down to B's zone (B's caps, slot 1, A's heads)
    np.testing.assert_array_equal(S.reachable(grid, shaft), [3, 4, 5, 7, 8, 9, 10, 11, 12])
    np.testing.assert_array_equal(S.slot_reach(grid, shaft), [1, 2, 3])  # not slot 0, under B
    p = S.plan_slots(grid, [shaft])
    assert p.walls == [1] and p.supported == {"s": [1]}  # ties: the lowest slot
    assert S.plan_slots(grid, [shaft], cost=np.array([0, 1000, 1000, 0])).walls == [3]
    # a wall chosen by the user below the stack does not hold it
    q = S.plan_slots(grid, [shaft], walls=[0])
    assert q.unsupported == ["s"]


def test_reach_matches_a_zone_walk():
    """Random boxes on random layers: the zones a shaft reaches against a zone-by-zone walk with
    closed-form box distances."""
    rng = np.random.default_rng(5)
    seen = [0, 0]
    for _ in range(30):
        m, n = int(rng.integers(2, 5)), 5
        boxes = [tuple(np.r_[xy, xy + rng.uniform(2, 8, 2)]) for xy in rng.uniform(-8, 4, (n, 2))]
        L = rng.integers(0, m, n)
        grid = S.stack_grid([shapely.box(*b) for b in boxes], L, m=m, h=1.0,
                            extra_xy=np.array([[-9.0, -9.0], [9.0, 9.0]]))
        carried = [int(rng.integers(n))]
        shaft = S.Shaft("s", rng.uniform(-5, 5, 2), carried, radius=0.7)
        got = S.reachable(grid, shaft).tolist()
        blocked = np.zeros(4 * m + 1, bool)
        for i in range(n):
            if i not in carried and _box_distance(boxes[i], shaft.xy) < shaft.radius:
                blocked[4 * L[i] + 2] = True
        k = 4 * L[carried[0]] + 2
        want = []
        if not blocked[k]:
            z = k - 1
            while z >= 0 and not blocked[z]:
                want.append(z)
                z -= 1
            z = k + 1
            while z <= 4 * m and not blocked[z]:
                want.append(z)
                z += 1
        assert got == sorted(want)
        seen[len(want) < 4 * m] += 1  # the shaft reached every zone / was stopped somewhere
    assert min(seen) >= 5, seen


def test_footprint_covers_every_touched_voxel_and_little_more():
    box = (-3.3, -1.7, 4.1, 2.9)
    grid = S.stack_grid([shapely.box(*box)], [0], m=1, h=1.0, margin=1)
    h = grid.h
    x0 = grid.origin[0] + np.arange(grid.shape[0]) * h
    y0 = grid.origin[1] + np.arange(grid.shape[1]) * h
    touch = ((x0 + h >= box[0]) & (x0 <= box[2]))[:, None] & ((y0 + h >= box[1]) & (y0 <= box[3]))[None, :]
    fp = grid.footprint[0]
    assert np.all(fp[touch])  # conservative: nothing touched is left free
    cx, cy = x0 + h / 2, y0 + h / 2
    dx = np.maximum(np.maximum(box[0] - cx, cx - box[2]), 0)
    dy = np.maximum(np.maximum(box[1] - cy, cy - box[3]), 0)
    assert np.all(np.hypot(dx[:, None], dy[None, :])[fp] <= h / np.sqrt(2) + 1e-9)
    np.testing.assert_array_equal(grid.zr[0], [2, 3])  # layer 0: zone 2 (slot 0, heads 1, caps 3, slot 4)


def test_fixed_shafts_and_ground_pins_become_shafts():
    pytest.importorskip("pysat")
    from mechhw.design import layering as L
    from mechhw.design import outlines as O
    from mechhw.design import solver
    from mechhw.files import load_assembly

    asm = load_assembly("configs/examples/geared_fivebar.toml")
    traj = solver.simulate(asm, steps=72)
    outl = O.component_outlines(traj.model, width=4.0)
    col = L.collision_sets(traj, outl, meshing=[("gear1", "gear2")])
    drawn = {c.name: c.position[:2] for c in asm.components}
    got = {name: xy for name, _, xy in col.shafts}
    assert sorted(got) == ["shaft gear1", "shaft gear2"]  # the file's two free-phase Fixed gears
    for g in ("gear1", "gear2"):
        np.testing.assert_allclose(got[f"shaft {g}"], drawn[g], atol=1e-9)
    r = L.solve(col.instance())
    grid = S.stack_grid(S.swept_areas(col, traj, outl), r.layers, m=r.count, h=1.0,
                        extra_xy=np.array([xy for *_, xy in col.shafts]))
    shafts = [S.Shaft(name, xy, [k]) for name, k, xy in col.shafts]
    plan = S.plan_slots(grid, shafts)
    assert sorted(list(plan.supported) + plan.unsupported) == ["shaft gear1", "shaft gear2"]
    for name, walls in plan.supported.items():
        assert set(walls) <= set(plan.walls) and set(walls) <= set(plan.reach[name])


# ----- walls in a layer stack: zones, slots between layers, the smallest cover -------------------------
def ring(r_in, r_out):
    """The area a pin sweeps around the origin on a circle: an annulus."""
    return shapely.Point(0, 0).buffer(r_out, quad_segs=32).difference(shapely.Point(0, 0).buffer(r_in, quad_segs=32))


def three_layers(pins=(), span=()):
    """A turns on the shaft at the origin (layer 1); B (layer 0) and C (layer 2) sweep across it."""
    parts = [disc(0, 0, 5), shapely.box(-10, -2, 10, 2), shapely.box(-2, -10, 2, 10)]
    return S.stack_grid(parts, [1, 0, 2], list(pins), list(span), m=3, h=1.0)


def test_inner_wall_holds_a_shaft_the_outer_walls_cannot():
    grid = three_layers()
    assert grid.shape[2] == 13  # 4 zones a layer + the slot above
    shaft = S.Shaft("s", np.array([0.0, 0.0]), [0], radius=1.0)
    # B under A and C over it close slots 0 and 3; the slots right under and over A are free
    np.testing.assert_array_equal(S.slot_reach(grid, shaft), [1, 2])
    p = S.plan_slots(grid, [shaft])
    assert p.walls == [1] and p.supported == {"s": [1]} and p.unsupported == [] and p.exact
    # a pin far away crossing slot 1 makes slot 1 cost more: the wall goes to slot 2
    far = S.stack_grid([disc(0, 0, 5), shapely.box(-10, -2, 10, 2), shapely.box(-2, -10, 2, 10)], [1, 0, 2],
                       [disc(30, 30, 1)], [(0, 1)], m=3, h=1.0, extra_xy=np.array([[30.0, 30.0]]))
    assert S.plan_slots(far, [shaft], cost=np.array([0, 1001, 1000, 0])).walls == [2]
    # the outer walls alone hold nothing
    q = S.plan_slots(grid, [shaft], walls=[0, 3])
    assert q.unsupported == ["s"] and "it can be held only in slot(s) [1, 2]" in q.why["s"]


def test_a_pin_path_around_the_shaft_closes_that_slot():
    # a pin between A (1) and C (2) circles the shaft at radius 10..12: slot 2 is free at the
    # shaft but enclosed by the pin's path (a wall there would be an island); slot 1 still holds it
    grid = three_layers([ring(10, 12)], [(1, 2)])
    shaft = S.Shaft("s", np.array([0.0, 0.0]), [0], radius=1.0)
    np.testing.assert_array_equal(S.slot_reach(grid, shaft), [1])
    rim = S.rim_free(grid)
    i, j = S._axis_voxel(grid, shaft)
    assert rim[1][i, j] and not rim[2][i, j] and rim[2][0, 0]


def test_shaft_blocked_at_every_slot_is_reported_with_why():
    grid = three_layers([ring(10, 12), ring(8, 9)], [(1, 2), (0, 1)])
    shaft = S.Shaft("s", np.array([0.0, 0.0]), [0], radius=1.0)
    assert S.slot_reach(grid, shaft).tolist() == []
    p = S.plan_slots(grid, [shaft], names=["A", "B", "C", "pin A-C", "pin B-A"])
    assert p.walls == [] and p.unsupported == ["s"]
    assert p.why["s"] == "below, 'B'; above, 'C'; in slot(s) [1, 2] a pin's path encloses it: no slot can hold it"
    # a part sweeping across the shaft between the shaft's own parts: nothing holds it
    g2 = S.stack_grid([disc(0, 0, 5), disc(0, 0, 5), shapely.box(-10, -2, 10, 2)], [0, 2, 1], m=3, h=1.0)
    two = S.Shaft("t", np.array([0.0, 0.0]), [0, 1], radius=1.0)
    p2 = S.plan_slots(g2, [two], names=["A", "A2", "B"])
    assert p2.unsupported == ["t"] and p2.why["t"].startswith("'B' sweep(s) across it between its own parts")


def _box_distance(b, p):
    dx = max(b[0] - p[0], 0.0, p[0] - b[2])
    dy = max(b[1] - p[1], 0.0, p[1] - b[3])
    return float(np.hypot(dx, dy))


def test_slot_reach_matches_a_zone_walk_and_a_flood_fill():
    """Random boxes on random layers and random pins (boxes over a span of layers): the slots of
    every shaft against a zone-by-zone walk with closed-form box distances and a breadth-first
    flood fill of the free voxels from the rim."""
    rng = np.random.default_rng(11)
    counts = [0, 0, 0, 0]
    for _ in range(25):
        m, n, npin = int(rng.integers(2, 5)), 6, 3
        boxes = [tuple(np.r_[xy, xy + rng.uniform(2, 9, 2)]) for xy in rng.uniform(-10, 4, (n + npin, 2))]
        L = rng.integers(0, m, n)
        span = np.sort(rng.integers(0, m, (npin, 2)), 1)
        grid = S.stack_grid([shapely.box(*b) for b in boxes[:n]], L, [shapely.box(*b) for b in boxes[n:]], span, m=m,
                            h=1.0, extra_xy=np.array([[-14.0, -14.0], [16.0, 16.0]]))
        zr = [(4 * k + 2, 4 * k + 3) for k in L] + [(4 * a + 1, 4 * b + 4) for a, b in span]
        nx, ny, nz = grid.shape
        cx = grid.origin[0] + (np.arange(nx) + 0.5)
        cy = grid.origin[1] + (np.arange(ny) + 0.5)
        for _ in range(4):
            carried = sorted(set(rng.integers(0, n, int(rng.integers(1, 3))).tolist()))
            shaft = S.Shaft("s", rng.uniform(-8, 8, 2), carried, radius=float(rng.uniform(0.5, 2.0)))
            over = [i for i in range(n + npin) if i not in carried and _box_distance(boxes[i], shaft.xy) < shaft.radius]
            blocked = np.zeros(nz, bool)
            for i in over:
                blocked[zr[i][0]:zr[i][1]] = True
            bot, top = min(zr[c][0] for c in carried), max(zr[c][1] for c in carried)
            zones = set()
            if not blocked[bot:top].any():
                zones |= set(range(bot, top))
                z = top
                while z < nz and not blocked[z]:
                    zones.add(z)
                    z += 1
                z = bot - 1
                while z >= 0 and not blocked[z]:
                    zones.add(z)
                    z -= 1
            want = []
            for s in sorted(z // 4 for z in zones if z % 4 == 0):
                occ = [i for i in range(n + npin) if zr[i][0] <= 4 * s < zr[i][1]]
                free = np.ones((nx, ny), bool)
                for i in occ:  # a voxel is taken when its square touches the box (centre within h/sqrt2)
                    x0, y0, x1, y1 = boxes[i]
                    dx = np.maximum(np.maximum(x0 - cx, cx - x1), 0)[:, None]
                    dy = np.maximum(np.maximum(y0 - cy, cy - y1), 0)[None, :]
                    free &= np.hypot(dx, dy) > np.sqrt(0.5)
                seen = np.zeros_like(free)
                todo = [(a, b) for a in range(nx) for b in range(ny) if free[a, b] and a in (0, nx - 1) or
                        free[a, b] and b in (0, ny - 1)]
                for a, b in todo:
                    seen[a, b] = True
                while todo:
                    a, b = todo.pop()
                    for da, db in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                        u, v = a + da, b + db
                        if 0 <= u < nx and 0 <= v < ny and free[u, v] and not seen[u, v]:
                            seen[u, v] = True
                            todo.append((u, v))
                i, j = int((shaft.xy[0] - grid.origin[0]) // 1), int((shaft.xy[1] - grid.origin[1]) // 1)
                if seen[i, j]:
                    want.append(s)
            assert S.slot_reach(grid, shaft).tolist() == want
            counts[min(len(want), 1)] += 1
            counts[2] += any(0 < k < m for k in want)
            counts[3] += len(want) and not any(k in (0, m) for k in want)  # held only between layers
    assert min(counts[:3]) >= 5 and counts[3] >= 1, counts  # none, some, some between layers, only between


def test_smallest_cover_matches_brute_force():
    import itertools

    rng = np.random.default_rng(3)
    for _ in range(200):
        S_, K = int(rng.integers(1, 7)), int(rng.integers(1, 7))
        R = rng.random((S_, K)) < 0.35
        cost = rng.integers(0, 4, K).astype(float)
        need = R.any(1)
        best = None
        for k in range(0, K + 1):
            for c in itertools.combinations(range(K), k):
                if need.any() and not R[need][:, list(c)].any(1).all() or not need.any() and k:
                    continue
                key = (k, cost[list(c)].sum(), -R[:, list(c)].sum())
                best = key if best is None or key < best else best
            if best is not None:
                break
        got, exact = S.smallest_cover(R, cost)
        assert exact
        assert R[need][:, got].any(1).all()
        assert (len(got), cost[got].sum(), -R[:, got].sum()) == best
    # past the enumeration limit: the greedy cover, still a cover, marked not exact
    R = np.eye(12, dtype=bool)
    got, exact = S.smallest_cover(R, limit=10)
    assert not exact and got == list(range(12))
