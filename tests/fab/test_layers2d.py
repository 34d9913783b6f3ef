"""Laser-cut layers: SVG and DXF read back with their layer names, closed outlines and areas."""

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import ezdxf
import numpy as np
import pytest

from mechhw.design.printing import PrintProfile
from mechhw.design.solver import simulate
from mechhw.fab import solids
from mechhw.fab.export import write_fabrication
from mechhw.fab.parts import WallSpec, build_parts
from mechhw.files.assembly import load_assembly

ROOT = Path(__file__).resolve().parents[2]
PROFILE = PrintProfile()
LAYERS = {"ground": 0, "crank": 1, "coupler": 2, "rocker": 3}


def ngon_area(r, n):
    return 0.5 * n * r * r * math.sin(2 * math.pi / n)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    asm = load_assembly(ROOT / "mechhw" / "examples" / "fourbar.toml")
    tr = simulate(asm, steps=72)
    wall = WallSpec("back", np.array([[-20, -20], [60, -20], [60, 50], [-20, 50]], float), z=-8.0, thickness=4.0,
                    bearings=np.array([[0.0, 0.0], [40.0, 0.0]]))
    parts = build_parts(asm, LAYERS, PROFILE, walls=[wall])
    out = tmp_path_factory.mktemp("layers")
    write_fabrication(parts, tr, out, steps=72)
    return asm, parts, out


def ground_area():
    """Closed form of the ground link's outline: a 40 mm stadium (tessellated) minus two pin holes."""
    R, r = PROFILE.link_radius, PROFILE.pin_hole_radius
    n, m = solids.segments(R, PROFILE), solids.segments(r, PROFILE)
    return ngon_area(R, n) + 2 * R * 40 - 2 * ngon_area(r / math.cos(math.pi / m), m)


def signed_area(p):
    x, y = p[:, 0], p[:, 1]
    return 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_svg_has_one_group_per_layer_with_closed_outlines(written):
    _, parts, out = written
    root = ET.parse(out / "layers.svg").getroot()
    ns = {"s": "http://www.w3.org/2000/svg"}
    assert root.get("width").endswith("mm")
    groups = root.findall("s:g", ns)
    assert [g.get("id") for g in groups] == ["layer_0", "layer_1", "layer_2", "layer_3", "wall_back"]
    contours = {g.get("id"): [(pg.get("data-part"), np.array([[float(v) for v in xy.split(",")]
                                                               for xy in pg.get("points").split()]))
                              for pg in g.findall("s:polygon", ns)] for g in groups}
    # each link: its outer contour and one hole per pin point; the wall: two bearings
    assert [len(contours[f"layer_{k}"]) for k in range(4)] == [3, 3, 3, 3]
    assert len(contours["wall_back"]) == 3
    # y is flipped in SVG, so outer contours turn clockwise there; |outer| - |holes| is the area
    a = sorted((abs(signed_area(p)) for _, p in contours["layer_0"]), reverse=True)
    assert a[0] - a[1] - a[2] == pytest.approx(ground_area(), rel=1e-4)
    n_b = solids.segments(PROFILE.bearing_radius, PROFILE)
    bearing = ngon_area(PROFILE.bearing_radius / math.cos(math.pi / n_b), n_b)
    a = sorted((abs(signed_area(p)) for _, p in contours["wall_back"]), reverse=True)
    assert a[0] - a[1] - a[2] == pytest.approx(80 * 70 - 2 * bearing, rel=1e-4)
    # sheets side by side: no two layers' outlines overlap in x
    spans = [(min(p[:, 0].min() for _, p in c), max(p[:, 0].max() for _, p in c)) for c in contours.values()]
    assert all(spans[i][1] < spans[i + 1][0] for i in range(len(spans) - 1))


def test_dxf_reads_back_with_layers_units_and_closed_lwpolylines(written):
    _, parts, out = written
    doc = ezdxf.readfile(out / "layers.dxf")
    assert doc.dxfversion == "AC1024"  # R2010
    assert doc.units == ezdxf.units.MM
    names = {layer.dxf.name for layer in doc.layers}
    assert {"layer_0", "layer_1", "layer_2", "layer_3", "wall_back"} <= names
    msp = doc.modelspace()
    assert len(msp.query("LINE CIRCLE ARC POLYLINE")) == 0
    plines = list(msp.query("LWPOLYLINE"))
    assert len(plines) == 4 * 3 + 3 and all(pl.closed for pl in plines)
    ground = [np.array([(x, y) for x, y, *_ in pl.get_points()]) for pl in plines if pl.dxf.layer == "layer_0"]
    a = sorted((abs(signed_area(p)) for p in ground), reverse=True)
    assert a[0] - a[1] - a[2] == pytest.approx(ground_area(), rel=1e-4)


def test_wall_bearings_hold_the_ground_shafts_positions(written):
    """The wall is a fixed part; its bearing holes sit on the world xy given (the ground pins' axes)."""
    _, parts, out = written
    w = parts.part("wall:back")
    holes = [p for p in solids.section_polygons(w.section) if solids.polygon_area(p) < 0]
    centres = sorted(tuple(np.round(h.mean(axis=0) + w.local[:2, 3], 6)) for h in holes)
    assert centres == [(0.0, 0.0), (40.0, 0.0)]
