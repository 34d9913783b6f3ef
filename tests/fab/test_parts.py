"""A simulated four-bar, a gear pair and a crank-slider made into parts: watertight, placed
by motion.csv, pairwise disjoint at every phase; 3MF and STL read back."""

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from mechhw.design.printing import PrintProfile
from mechhw.design.solver import simulate
from mechhw.errors import FabricationError
from mechhw.fab.export import load_3mf, write_fabrication
from mechhw.fab.gears import spur_shape
from mechhw.fab.motion import placements, read_motion_csv
from mechhw.fab.parts import MeshShape, WallSpec, build_parts
from mechhw.files.assembly import load_assembly

ROOT = Path(__file__).resolve().parents[2]
FOURBAR = ROOT / "mechhw" / "examples" / "fourbar.toml"
PROFILE = PrintProfile()
# by hand: every pair of links that overlaps is on different layers, and no link passes
# over a pin that crosses its layer (pin D crosses crank and coupler, which never reach D)
GOOD = {"ground": 0, "crank": 1, "coupler": 2, "rocker": 3}
# the coupler sweeps over the ground-crank pin A, which here crosses the coupler's layer
BAD = {"ground": 0, "rocker": 1, "coupler": 2, "crank": 3}


def overlaps(parts, place):
    """Largest intersection volume (mm^3) of any two parts, and that pair, for placements (P, 4, 4)."""
    solids = [p.solid.transform(M[:3, :]) for p, M in zip(parts.parts, place)]
    boxes = np.array([s.bounding_box() for s in solids])
    worst, pair = 0.0, None
    for i, j in itertools.combinations(range(len(solids)), 2):
        if np.any(boxes[i, 3:] < boxes[j, :3]) or np.any(boxes[j, 3:] < boxes[i, :3]):
            continue  # boxes apart: disjoint
        v = (solids[i] ^ solids[j]).volume()
        if v > worst:
            worst, pair = v, (parts.parts[i].name, parts.parts[j].name)
    return worst, pair


@pytest.fixture(scope="module")
def fourbar(tmp_path_factory):
    asm = load_assembly(FOURBAR)
    tr = simulate(asm, steps=360)
    parts = build_parts(asm, GOOD, PROFILE)
    out = tmp_path_factory.mktemp("fab")
    written = write_fabrication(parts, tr, out, steps=72)
    return asm, tr, parts, out, written


def test_every_part_is_a_watertight_stl_named_by_component(fourbar):
    asm, _, parts, out, _ = fourbar
    stls = sorted(p.stem for p in (out / "parts").glob("*.stl"))
    assert {c.name for c in asm.components} <= set(stls)
    assert len(stls) == len(parts.parts) == 4 + 2 * 4  # 4 links, a pin and a cap per pin joint
    for p in parts.parts:
        mesh = trimesh.load(out / "parts" / f"{p.name.replace(':', '_')}.stl")
        assert mesh.is_watertight and mesh.volume > 0
        assert mesh.volume == pytest.approx(p.solid.volume(), rel=1e-6)


def test_motion_csv_places_the_parts_disjoint_at_all_72_phases(fourbar):
    _, _, parts, out, _ = fourbar
    phases, names, place = read_motion_csv((out / "motion.csv").read_text())
    assert len(phases) == 72 and np.allclose(phases, np.arange(72) / 72)
    assert names == parts.names()
    worst = max(overlaps(parts, place[k])[0] for k in range(72))
    assert worst < 1e-6


def test_a_layering_that_lets_the_coupler_cross_a_pin_is_caught():
    """The same check on a wrong layer assignment finds the collision (the check can fail)."""
    asm = load_assembly(FOURBAR)
    tr = simulate(asm, steps=72)
    parts = build_parts(asm, BAD, PROFILE)
    place = placements(parts, list(tr.model.comp_names), tr.states)
    vols = [overlaps(parts, place[k]) for k in range(0, 72, 4)]
    worst, pair = max(vols, key=lambda v: v[0])
    assert worst > 1.0 and set(pair) == {"coupler", "pin:ground.A-crank.A"}


def test_placement_carries_each_point_where_the_solver_puts_it(fourbar):
    """The coupler part's placement maps its local point P onto the simulated marker P."""
    asm, tr, parts, out, _ = fourbar
    phases, names, place = read_motion_csv((out / "motion.csv").read_text())
    k = names.index("coupler")
    part = parts.part("coupler")
    P_local = np.append(asm.component("coupler").points["P"][:2], [0.0, 1.0])
    P_print = np.linalg.inv(part.local) @ P_local  # the same point in the STL's frame
    world = np.einsum("tij,j->ti", place[:, k], P_print)[:, :3]
    marker = tr.marker("P")[::5]
    assert np.allclose(world[:, :2], marker[:, :2], atol=1e-5)  # csv rounds to 1e-6 mm
    bottom = P_print.copy()
    bottom[2] = 0.0  # the STL's bottom face sits at the bottom of the layer, centred in it
    zc = parts.layer_bottom[2] + parts.layer_thickness[2] / 2
    assert np.allclose(np.einsum("tij,j->ti", place[:, k], bottom)[:, 2], zc - part.thickness / 2, atol=1e-6)


def test_3mf_loads_back_with_every_part_placed_at_phase_0(fourbar):
    _, tr, parts, out, _ = fourbar
    scene = load_3mf((out / "assembly.3mf").read_bytes())
    place0 = placements(parts, list(tr.model.comp_names), tr.states[:1])[0]
    nodes = {n: scene.graph.get(n) for n in scene.graph.nodes_geometry}
    assert len(nodes) == len(parts.parts)
    by_geom = {}
    for n, (M, g) in nodes.items():
        by_geom[g] = M
    for p, M in zip(parts.parts, place0):
        geom = scene.geometry[p.name]
        assert geom.is_watertight
        assert geom.volume == pytest.approx(p.solid.volume(), rel=1e-6)
        assert np.allclose(by_geom[p.name], M, atol=1e-9)


def test_nothing_is_written_when_a_part_cannot_be_made(tmp_path):
    asm = load_assembly(FOURBAR)
    with pytest.raises(FabricationError, match="crank.B-coupler.B.*layer 1"):
        build_parts(asm, {"ground": 0, "crank": 1, "coupler": 1, "rocker": 2}, PROFILE)
    with pytest.raises(FabricationError, match="rocker"):
        build_parts(asm, {"ground": 0, "crank": 1, "coupler": 2}, PROFILE)
    tr = simulate(asm, steps=72)
    parts = build_parts(asm, GOOD, PROFILE)
    with pytest.raises(FabricationError, match="multiple of 7"):
        write_fabrication(parts, tr, tmp_path / "out", steps=7 * 11)
    assert not (tmp_path / "out").exists()


def test_involute_gears_mesh_with_backlash_and_never_touch():
    """40:20 teeth at m = 1 on shafts 30 mm apart, turning at -2: disjoint at 72 phases; the
    same pair turned half a tooth (tooth on tooth) collides."""
    asm = load_assembly(ROOT / "configs" / "examples" / "gears.toml")
    tr = simulate(asm, steps=72)
    layers = {"ground": 0, "gear1": 1, "gear2": 1, "crank": 2}

    # a support wall under the ground plate, holding both shafts in bearings
    wall = WallSpec("base", np.array([[-30, -30], [50, -30], [50, 30], [-30, 30]], float), z=-5.0, thickness=3.0,
                    bearings=np.array([[0.0, 0.0], [30.0, 0.0]]))

    def build(phase2):
        sh = {"gear1": spur_shape(1.0, 40, "O", PROFILE), "gear2": spur_shape(1.0, 20, "O", PROFILE, phase=phase2)}
        return build_parts(asm, layers, PROFILE, shapes=sh, walls=[wall])

    meshing = build(math.pi + math.pi / 20)  # a space of gear2 faces gear1's tooth on the line of centres
    place = placements(meshing, list(tr.model.comp_names), tr.states)
    assert max(overlaps(meshing, place[k])[0] for k in range(72)) < 1e-6
    assert {p.name for p in meshing.parts} >= {"shaft:gear1+ground", "shaft:gear2+crank+ground", "wall:base"}
    # each shaft reaches from under the wall to over its highest part, through the bearings
    for name, top in (("shaft:gear1+ground", "gear1"), ("shaft:gear2+crank+ground", "crank")):
        i = meshing.names().index(name)
        bb = np.asarray(meshing.parts[i].solid.transform(place[0, i, :3, :]).bounding_box())
        zb = meshing.layer_bottom[meshing.layers[top]] + meshing.layer_thickness[meshing.layers[top]]
        assert bb[2] == pytest.approx(-5.0 - PROFILE.axial_clearance - PROFILE.head_height)
        assert bb[5] == pytest.approx(zb + PROFILE.axial_clearance + PROFILE.head_height)
    clash = build(math.pi)
    place = placements(clash, list(tr.model.comp_names), tr.states[:1])
    worst, pair = overlaps(clash, place[0])
    assert worst > 0.1 and set(pair) == {"gear1", "gear2"}


def test_slider_rides_in_a_slot_as_long_as_its_stroke():
    """Offset crank-slider (crank 15, rod 50, offset 5): the slot spans the stroke
    sqrt((l+r)^2 - e^2) - sqrt((l-r)^2 - e^2) plus the hole's width, and nothing collides."""
    asm = load_assembly(ROOT / "configs" / "examples" / "crank_slider.toml")
    tr = simulate(asm, steps=72)
    layers = {"ground": 0, "crank": 1, "rod": 2}
    with pytest.raises(FabricationError, match="trajectory"):
        build_parts(asm, layers, PROFILE)
    parts = build_parts(asm, layers, PROFILE, trajectory=tr)
    r, l, e = 15.0, 50.0, 5.0
    stroke = math.sqrt((l + r) ** 2 - e * e) - math.sqrt((l - r) ** 2 - e * e)
    from mechhw.fab.solids import section_polygons, polygon_area

    holes = [p for p in section_polygons(parts.part("ground").section) if polygon_area(p) < 0]
    slot = max(holes, key=lambda p: np.ptp(p[:, 0]))
    width = 2 * PROFILE.pin_hole_radius
    assert np.ptp(slot[:, 0]) == pytest.approx(stroke + width, abs=2 * PROFILE.arc_tolerance + 1e-3)
    assert np.ptp(slot[:, 1]) == pytest.approx(width, abs=2 * PROFILE.arc_tolerance)
    place = placements(parts, list(tr.model.comp_names), tr.states)
    assert max(overlaps(parts, place[k])[0] for k in range(72)) < 1e-6


def test_a_character_part_is_read_from_its_mesh_file(tmp_path):
    """A body part given as an STL file keeps its volume (minus the pin hole) and its height."""
    box = trimesh.creation.box((30, 16, 5))
    path = tmp_path / "torso.stl"
    box.export(path)
    from mechhw.design.assembly import Assembly, Component, Driver, Pin, PointRef
    from mechhw.fab.solids import segments

    asm = Assembly("body", [Component("torso", {"N": [10, 0, 0]}, fixed=True),
                            Component("head", {"N": [10, 0, 0], "T": [10, 20, 0]})],
                   [Pin(PointRef("torso", "N"), PointRef("head", "N")), Driver("head")])
    parts = build_parts(asm, {"torso": 0, "head": 1}, PROFILE, shapes={"torso": MeshShape.load(path)})
    n = segments(PROFILE.pin_hole_radius, PROFILE)
    hole = 0.5 * n * (PROFILE.pin_hole_radius / math.cos(math.pi / n)) ** 2 * math.sin(2 * math.pi / n)
    assert parts.part("torso").solid.volume() == pytest.approx((30 * 16 - hole) * 5, rel=1e-9)
    assert parts.layer_thickness[0] == pytest.approx(5.0)


def test_a_wall_between_layers_moves_the_layers_above_and_lets_the_pins_through():
    """The four-bar with a 3 mm wall between the crank (layer 1) and the coupler (layer 2): the
    layers from 2 up rise by the wall and a gap; pins B (crank-coupler) and D (rocker-ground),
    which cross the wall, are longer by as much; the wall has holes where they pass (B's whole
    circle of radius 12 about A, D's fixed point); placed by the trajectory, no two parts meet
    at 72 phases; without the cut for B the wall hits pin B."""
    from mechhw.fab.parts import layer_stack

    asm = load_assembly(FOURBAR)
    tr = simulate(asm, steps=72)
    gap, t = PROFILE.layer_gap, 3.0
    ins = np.array([0.0, 0.0, t + gap, 0.0])
    thick = {n: PROFILE.link_thickness for n in GOOD}
    b0, _ = layer_stack(GOOD, thick, gap)
    b1, _ = layer_stack(GOOD, thick, gap, ins)
    np.testing.assert_allclose(b1 - b0, [0, 0, t + gap, t + gap])
    with pytest.raises(FabricationError):
        layer_stack(GOOD, thick, gap, np.array([1.0, 0, 0, 0]))

    def circle(c, r, n=128):  # circumscribed: never less room than r
        a = 2 * np.pi * np.arange(n) / n
        return np.asarray(c, float) + r / np.cos(np.pi / n) * np.stack([np.cos(a), np.sin(a)], 1)

    cut_r = PROFILE.pin_hole_radius + 0.25
    square = np.array([[-30, -30], [70, -30], [70, 60], [-30, 60]], float)
    z = b1[2] - gap - t

    def build(cuts):
        wall = WallSpec("between_1_2", square, z=z, thickness=t, bearings=np.zeros((0, 2)), cuts=cuts)
        return build_parts(asm, GOOD, PROFILE, walls=[wall], insert=ins)

    parts = build((circle((0, 0), 12 + cut_r), circle((40, 0), cut_r)))
    plain = build_parts(asm, GOOD, PROFILE)
    for pin in ("pin:crank.B-coupler.B", "pin:rocker.D-ground.D"):
        assert parts.part(pin).thickness - plain.part(pin).thickness == pytest.approx(t + gap)
    for pin in ("pin:ground.A-crank.A", "pin:coupler.C-rocker.C"):
        assert parts.part(pin).thickness == pytest.approx(plain.part(pin).thickness)
    w = parts.part("wall:between_1_2")
    def shoelace(c):
        return abs(np.dot(c[:, 0], np.roll(c[:, 1], -1)) - np.dot(c[:, 1], np.roll(c[:, 0], -1))) / 2

    area = 100 * 90 - shoelace(circle((0, 0), 12 + cut_r)) - shoelace(circle((40, 0), cut_r))
    assert w.solid.volume() == pytest.approx(area * t, rel=1e-9)
    place = placements(parts, list(tr.model.comp_names), tr.states)
    assert np.allclose(place[:, parts.names().index(w.name), 2, 3], z)
    assert max(overlaps(parts, place[k])[0] for k in range(72)) < 1e-6
    uncut = build((circle((40, 0), cut_r),))
    worst, pair = overlaps(uncut, placements(uncut, list(tr.model.comp_names), tr.states[:1])[0])
    assert worst > 1.0 and set(pair) == {"wall:between_1_2", "pin:crank.B-coupler.B"}
