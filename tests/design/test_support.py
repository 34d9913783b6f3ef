"""Support structure (Sec. 6.3): voxels, walls, shaft reach against constructed cases and a
voxel-by-voxel walk."""

import numpy as np
import pytest

shapely = pytest.importorskip("shapely")

from mechhw.design import support as S  # noqa: E402


def disc(x, y, r):
    return shapely.Point(x, y).buffer(r, quad_segs=16)


def test_shaft_blocked_by_moving_parts_on_both_sides_is_unsupported():
    # A turns on the shaft at the origin (z 3..6); B (z 0..3) and C (z 6..9) sweep over it.
    swept = [disc(0, 0, 5), shapely.box(-10, -2, 10, 2), shapely.box(-2, -10, 2, 10)]
    zlo, zhi = np.array([3.0, 0.0, 6.0]), np.array([6.0, 3.0, 9.0])
    grid = S.voxelize(swept, zlo, zhi, h=1.0)
    shaft = S.Shaft("ground.O-A.O", np.array([0.0, 0.0]), [0], radius=1.0)
    p = S.plan(grid, [shaft])
    assert p.unsupported == ["ground.O-A.O"] and p.supported == {}
    assert p.reach["ground.O-A.O"] == []
    # a second shaft off to the side (x = 30, nothing over it) is supported by the same grid
    far = S.Shaft("ground.Q-A.Q", np.array([30.0, 0.0]), [0], radius=1.0)
    grid2 = S.voxelize(swept, zlo, zhi, h=1.0, extra_xy=np.array([[30.0, 0.0]]))
    p2 = S.plan(grid2, [shaft, far])
    assert p2.unsupported == ["ground.O-A.O"] and list(p2.supported) == ["ground.Q-A.Q"]


def test_shaft_reaches_the_free_side_only():
    # C moved away from the shaft: the shaft reaches every slice from A's top (z = 6) up,
    # and nothing below (B covers z 0..3 right under A).
    swept = [disc(0, 0, 5), shapely.box(-10, -2, 10, 2), shapely.box(20, -2, 24, 2)]
    zlo, zhi = np.array([3.0, 0.0, 6.0]), np.array([6.0, 3.0, 9.0])
    grid = S.voxelize(swept, zlo, zhi, h=1.0, margin=1)
    assert grid.origin[2] == -1.0 and grid.shape[2] == 11  # z -1 .. 10
    shaft = S.Shaft("s", np.array([0.0, 0.0]), [0], radius=1.0)
    reach = S.reachable(grid, shaft)
    np.testing.assert_array_equal(reach, np.arange(7, 11))  # slices above z = 6
    p = S.plan(grid, [shaft])
    assert p.walls == [7] and p.wall_z == [6.5] and p.supported == {"s": [7]}
    # a wall chosen by the user below the mechanism does not support it
    q = S.plan(grid, [shaft], walls=[0])
    assert q.unsupported == ["s"]


def test_reach_matches_a_voxel_walk():
    rng = np.random.default_rng(5)
    for _ in range(20):
        n = 5
        swept = [shapely.box(*(lambda x, y: (x, y, x + rng.uniform(2, 8), y + rng.uniform(2, 8)))(
            rng.uniform(-8, 4), rng.uniform(-8, 4))) for _ in range(n)]
        zlo = rng.integers(0, 8, n).astype(float)
        zhi = zlo + rng.integers(1, 3, n)
        grid = S.voxelize(swept, zlo, zhi, h=1.0, extra_xy=np.array([[-9.0, -9.0], [9.0, 9.0]]))
        carried = [int(rng.integers(n))]
        shaft = S.Shaft("s", rng.uniform(-5, 5, 2), carried, radius=0.7)
        got = set(S.reachable(grid, shaft).tolist())
        # walk voxel by voxel through the occupancy of every other component
        others = np.ones(n, bool)
        others[carried] = False
        sub = S.Grid(grid.origin, grid.h, grid.shape, grid.footprint[others], grid.zr[others])
        occ = sub.occupied()
        cols = S.shaft_columns(grid, shaft)
        col_occ = occ[cols].any(0)  # (nz,)
        k0, k1 = grid.zr[carried[0]]
        want = set()
        if not col_occ[k0:k1].any():
            for k in range(k1, grid.shape[2]):
                if col_occ[k]:
                    break
                want.add(k)
            for k in range(k0 - 1, -1, -1):
                if col_occ[k]:
                    break
                want.add(k)
        assert got == want


def test_footprint_covers_every_touched_voxel_and_little_more():
    box = (-3.3, -1.7, 4.1, 2.9)
    grid = S.voxelize([shapely.box(*box)], np.array([0.0]), np.array([2.0]), h=1.0)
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
    np.testing.assert_array_equal(grid.zr[0], [1, 3])  # z 0..2 with one margin slice below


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
    th = np.full(len(col.names), 3.0)
    z, _ = L.layer_z(r.layers, th)
    grid, plan = S.design_supports(col, traj, outl, z, th)
    assert sorted(list(plan.supported) + plan.unsupported) == ["shaft gear1", "shaft gear2"]
    for name, walls in plan.supported.items():
        assert set(walls) <= set(plan.walls) and set(walls) <= set(plan.reach[name])
