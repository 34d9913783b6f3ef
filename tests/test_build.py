"""Pieces of `mechhw build` against independent truth: kinematics kept by the shaft conversion,
gear teeth that mesh with backlash (shapely distances), the exact check on closed-form overlaps;
and every bundled character (designed once per session, ``tests/bundled.py``) built into parts,
checked from the written files alone: watertight STLs, one driver, placed parts pairwise
disjoint (manifold3d boolean volume) at 8 of the 72 phases."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mechhw.design.assembly import Fixed, Pin
from mechhw.design.solver import simulate
from mechhw.files.assembly import load_assembly
from mechhw.fab.gear_plan import find_gears
from mechhw.jobs.build import grounded_to_shafts, intersections

EXAMPLES = Path(__file__).resolve().parents[1] / "configs" / "examples"


def test_ground_pins_become_shafts_with_the_same_motion():
    asm = load_assembly(EXAMPLES / "jansen.toml")
    conv = grounded_to_shafts(asm)
    fixed = {"ground"}
    assert not [c for c in conv.connections if isinstance(c, Pin) and {c.a.component, c.b.component} & fixed]
    shafts = sorted(c.component for c in conv.connections if isinstance(c, Fixed) and c.free_phase)
    assert shafts == ["crank", "link_c", "upper"]
    a, b = simulate(asm, steps=72), simulate(conv, steps=72)
    assert np.allclose(a.markers, b.markers, atol=1e-7)
    assert np.allclose(conv.component("upper").position[:2], [-38.0, -7.8])  # the pivot Z


def test_spur_gears_mesh_with_backlash_over_the_cycle():
    shapely = pytest.importorskip("shapely")
    from mechhw.design.printing import DEFAULT_PROFILE as prof
    from mechhw.fab.gears import spur_outline

    asm = grounded_to_shafts(load_assembly(EXAMPLES / "geared_fivebar.toml"))
    tr = simulate(asm, steps=360)
    gears, mesh, _ = find_gears(asm, tr.model, tr.states[0])
    assert mesh == [("gear2", "gear1")]
    assert {n: (g.teeth, g.module) for n, g in gears.items()} == {"gear1": (20, 2.0), "gear2": (20, 2.0)}
    ci = tr.model.comp_names
    local = {n: spur_outline(g.module, g.teeth, prof, phase=g.phase) for n, g in gears.items()}
    gaps = []
    for k in range(0, 360, 7):
        poly = {}
        for n, v in local.items():
            s = tr.states[k, ci.index(n)]
            c, si = np.cos(s[5]), np.sin(s[5])
            poly[n] = shapely.Polygon(v @ np.array([[c, si], [-si, c]]) + s[:2])
        assert not poly["gear1"].intersects(poly["gear2"]), k
        gaps.append(poly["gear1"].distance(poly["gear2"]))
    # backlash 0.15 mm on the pitch circle is a gap of about 0.15 cos 20 deg along the line of action
    assert max(gaps) < prof.backlash and min(gaps) > 0.25 * prof.backlash


def test_exact_check_finds_closed_form_overlaps():
    m3 = pytest.importorskip("manifold3d")
    cube = m3.Manifold.cube((1.0, 1.0, 1.0))
    I = np.eye(4)
    shift = np.eye(4)
    shift[0, 3] = 0.75
    far = np.eye(4)
    far[0, 3] = 5.0
    place = np.stack([np.stack([I, shift, far]), np.stack([I, far, shift])])  # (2 phases, 3 parts)
    hits = intersections([cube, cube, cube], ["a", "b", "c"], place, np.array([0.0, 0.5]))
    assert [(a, b, ph) for a, b, ph, _ in hits] == [("a", "b", 0.0), ("a", "c", 0.5)]
    assert [round(v, 9) for *_, v in hits] == [0.25, 0.25]
    assert intersections([cube, cube, cube], ["a", "b", "c"], place, np.array([0.0, 0.5]),
                         skip_pairs=[("a", "b"), ("c", "a")]) == []


# ----- every bundled character, designed once per session, built into parts ---------------------------
@pytest.fixture(scope="module", params=("pushing_man", "ema_walk", "froggy"))
def built_character(request, tmp_path_factory):
    from tests.bundled import CHARACTERS, designed

    pytest.importorskip("manifold3d")
    pytest.importorskip("shapely")
    from mechhw.jobs.build import build_file

    des, _ = designed(request.param, tmp_path_factory)
    out = tmp_path_factory.mktemp(f"build_{request.param}") / "out"
    res = build_file(CHARACTERS / f"{request.param}.toml", out, check_steps=8, progress=None, design=des)
    return request.param, out, res, des


def test_bundled_character_builds_watertight_parts_with_one_driver(built_character):
    trimesh = pytest.importorskip("trimesh")
    from tests.test_cli_build import read_motion, stem

    name, out, res, des = built_character
    phases, names, _ = read_motion(out)
    assert len(phases) == 72
    stls = sorted((out / "parts").glob("*.stl"))
    assert sorted(stem(n) + ".stl" for n in names) == [p.name for p in stls]
    for p in stls:
        mesh = trimesh.load(p, force="mesh")
        assert mesh.is_watertight and mesh.volume > 0, p.name
    built = load_assembly(out / "design.toml")
    assert [d.component for d in built.drivers()] == ["input"]
    tr = simulate(built, steps=72)
    assert np.isfinite(tr.states).all()
    # every designed gear is a printed part (toothed or a disc) and every curve's mechanism is in it
    assert {g["name"] for g in des.gears} <= set(names)
    assert res.stats["driving_mechanisms"] == len(des.curves)


def test_bundled_character_parts_disjoint_on_a_subset_of_phases(built_character):
    from tests.test_cli_build import overlaps

    _, out, _, _ = built_character
    assert overlaps(out, every=9) == []


def test_bundled_character_holds_every_shaft_with_walls_between_layers(built_character):
    """No shaft is left unsupported: one that both outer slots are closed to is held by a wall
    between layers. From the files: every held shaft's STL, placed by motion.csv, runs through
    the walls holding it (a wall piece per chosen slot, at the shaft's axis)."""
    from tests.test_cli_build import read_motion, solids

    name, out, res, _ = built_character
    sp, m = res.supports, res.layering.count
    assert sp.unsupported == [], sp.why
    inner = [s for s, r in sp.reach.items() if not set(r) & {0, m}]
    for s in inner:
        assert any(0 < k < m for k in sp.supported[s]), s
    if name == "froggy":
        assert inner  # froggy needs a wall between layers: the old outer-only walls left 3 shafts over
    _, names, M = read_motion(out)
    walls = [n for n in names if n.startswith("wall:")]
    sol = dict(zip(names, solids(out, names)))

    def zspan(n):
        bb = np.asarray(sol[n].bounding_box(), float)
        z = M[0, names.index(n), 2, 3]
        return z + bb[2], z + bb[5], np.asarray(sol[n].transform(M[0, names.index(n), :3, :]).bounding_box())

    slot_name = {0: "bottom", m: "top"}
    for shaft, slots in sp.supported.items():
        comps = {c.removeprefix("shaft ") for c in shaft.split(" + ")}
        part = next(n for n in names if n.startswith("shaft:") and comps <= set(n[6:].split("+")))
        lo, hi, bb = zspan(part)
        xy = (bb[:2] + bb[3:5]) / 2
        for k in slots:
            base = "wall:" + slot_name.get(k, f"between_{k - 1}_{k}")
            pieces = [w for w in walls if w.split(".")[0] == base]
            assert pieces, (shaft, k)
            held = [w for w in pieces if np.all(zspan(w)[2][:2] <= xy) and np.all(xy <= zspan(w)[2][3:5])]
            assert held, (shaft, k)
            wlo, whi, _ = zspan(held[0])
            assert lo < wlo and whi < hi, (shaft, k, lo, hi, wlo, whi)


def test_a_wall_is_its_bearings_hull_minus_where_crossing_pins_move():
    """Two shafts 40 mm apart: the wall is the hull of 64-gons of radius R (bearing + link margin)
    round them, area A64 + 80 R. A pin moving across it in the band 18 <= x <= 22 cuts it in two
    pieces of (A64 + 72 R) / 2 each (less the two square corners the opening by half the min
    wall rounds: under 2 r^2 between them), one bearing each; a pin circling the first shaft
    takes that piece away with what its path encloses."""
    shapely = pytest.importorskip("shapely")
    from mechhw.design.printing import DEFAULT_PROFILE as prof
    from mechhw.jobs.build_supports import _pieces

    R = prof.bearing_radius + prof.link_margin
    a64 = 32 * R ** 2 * np.sin(2 * np.pi / 64)
    held = [np.array([0.0, 0.0]), np.array([40.0, 0.0])]
    band = shapely.box(18, -50, 22, 50)
    pieces = _pieces("w", held, held, [band], 5.0, prof, shapely)
    assert [p.name for p in pieces] == ["w", "w.2"]
    r = prof.min_wall / 2
    for p in pieces:
        area = shapely.Polygon(p.outline).area
        assert (a64 + 72 * R) / 2 - 2 * r ** 2 < area < (a64 + 72 * R) / 2
        assert len(p.bearings) == 1 and p.z == 5.0 and p.thickness == prof.link_thickness
    loop = shapely.Point(0, 0).buffer(3.5).difference(shapely.Point(0, 0).buffer(2.5))
    (right,) = _pieces("w", held, held, [band, loop], 5.0, prof, shapely)
    np.testing.assert_allclose(right.bearings, [[40.0, 0.0]])
    assert (a64 + 72 * R) / 2 - 2 * r ** 2 < shapely.Polygon(right.outline).area < (a64 + 72 * R) / 2
