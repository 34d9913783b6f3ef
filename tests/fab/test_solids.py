"""Solids against closed forms: link volume, pin-in-hole clearance, gears, thin-wall warnings."""

import math

import numpy as np
import pytest

from mechhw.design.assembly import Assembly, Component, Driver, Pin, PointRef
from mechhw.design.printing import PrintProfile
from mechhw.errors import FabricationError
from mechhw.fab import solids
from mechhw.fab.export import to_trimesh
from mechhw.fab.parts import build_parts

PROFILE = PrintProfile()


def ngon_area(r, n):
    """Area of a regular n-gon with circumradius r."""
    return 0.5 * n * r * r * math.sin(2 * math.pi / n)


def watertight(solid):
    mesh = to_trimesh(solid)
    return mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0


@pytest.mark.parametrize("L, t", [(40.0, 3.0), (12.0, 2.0), (7.3, 5.0)])
def test_link_volume_is_the_stadium_minus_its_holes(L, t):
    p = PROFILE
    R, r = p.link_radius, p.pin_hole_radius
    link = solids.link([[0, 0], [L, 0]], [[0, 0], [L, 0]], t, p)
    exact = (math.pi * R * R + 2 * R * L - 2 * math.pi * r * r) * t  # true circles
    # tessellation: every boundary is within arc_tolerance of its circle, so the area
    # differs by at most tolerance x perimeter
    bound = p.arc_tolerance * (2 * math.pi * R + 2 * L + 2 * 2 * math.pi * r * 1.01) * t
    assert abs(link.volume() - exact) <= bound
    assert bound < 0.01 * exact  # the bound is tight enough to mean something
    # the polygons themselves, in closed form: inscribed outer n-gon halves + rectangle,
    # circumscribed holes (circumradius r / cos(pi/m))
    n, m = solids.segments(R, p), solids.segments(r, p)
    poly = ngon_area(R, n) + 2 * R * L - 2 * ngon_area(r / math.cos(math.pi / m), m)
    assert link.volume() == pytest.approx(poly * t, rel=1e-9)
    assert watertight(link) and link.genus() == 2


def test_three_point_link_is_the_hull_of_its_discs():
    p = PROFILE
    pts = np.array([[0, 0], [30, 0], [0, 20]], float)
    link = solids.link(pts, pts, 3.0, p)
    R, r = p.link_radius, p.pin_hole_radius
    # hull of discs of radius R around a triangle: triangle + perimeter x R + pi R^2
    tri = 0.5 * 30 * 20
    per = 30 + 20 + math.hypot(30, 20)
    exact = (tri + per * R + math.pi * R * R - 3 * math.pi * r * r) * 3.0
    assert link.volume() == pytest.approx(exact, abs=p.arc_tolerance * (per + 2 * math.pi * (R + 3 * r)) * 3.0)
    assert link.genus() == 3


def test_pin_keeps_the_radial_clearance_to_its_hole():
    """Two links pinned together: the gap between pin and link is exactly the radial clearance."""
    p = PrintProfile(pin_clearance=0.2, axial_clearance=0.35, layer_gap=1.6)
    asm = Assembly("pair", [Component("a", {"P": [0, 0, 0], "Q": [20, 0, 0]}, fixed=True),
                            Component("b", {"P": [0, 0, 0], "R": [0, 25, 0]})],
                   [Pin(PointRef("a", "P"), PointRef("b", "P")), Driver("b")])
    ps = build_parts(asm, {"a": 0, "b": 1}, p)
    placed = {q.name: q.solid.transform(q.local[:3, :]) for q in ps.parts}
    pin, cap = placed["pin:a.P-b.P"], placed["cap:a.P-b.P"]
    for link in ("a", "b"):
        assert (pin ^ placed[link]).volume() == 0.0
        # the pin's shaft (inscribed polygon, radius d/2) in a circumscribed hole (apothem
        # d/2 + clearance): never closer than the clearance, and no looser than the tolerance
        gap = pin.min_gap(placed[link], 1.0)
        assert p.pin_clearance - 1e-9 <= gap <= p.pin_clearance + p.arc_tolerance
    # head and cap keep the axial clearance to the links they hold
    assert cap.min_gap(placed["b"], 1.0) == pytest.approx(p.axial_clearance, abs=1e-6)
    assert (cap ^ pin).volume() == pytest.approx(0.0, abs=1e-9)  # the cap sits on the shaft (friction fit)
    # the pin reaches from under a to over b: head under a, shaft through the cap
    zlo_a, zhi_b = ps.layer_bottom[0], ps.layer_bottom[1] + ps.layer_thickness[1]
    bb = np.asarray(pin.bounding_box())
    assert bb[2] == pytest.approx(zlo_a - p.axial_clearance - p.head_height, abs=1e-9)
    assert bb[5] == pytest.approx(zhi_b + p.axial_clearance + p.head_height, abs=1e-9)
    assert bb[3] - bb[0] > 2 * p.pin_hole_radius  # the head is wider than the hole it holds
    assert ps.layer_bottom[1] - (ps.layer_bottom[0] + ps.layer_thickness[0]) == pytest.approx(p.layer_gap)


def star(n, r1, r2):
    a = np.pi * np.arange(2 * n) / n
    rr = np.where(np.arange(2 * n) % 2 == 0, r1, r2)
    return np.stack([rr * np.cos(a), rr * np.sin(a)], 1)


def test_gear_from_any_polygon_has_its_area_minus_the_bore():
    p = PROFILE
    n, r1, r2, t, bore = 15, 20.0, 17.0, 4.0, 2.2
    g = solids.gear(star(n, r1, r2), t, p, bore_radius=bore)
    star_area = n * r1 * r2 * math.sin(math.pi / n)  # 2n triangles of sides r1, r2, angle pi/n
    m = solids.segments(bore, p)
    assert g.volume() == pytest.approx((star_area - ngon_area(bore / math.cos(math.pi / m), m)) * t, rel=1e-9)
    assert watertight(g) and g.genus() == 1


def test_pin_cap_wall_are_watertight_with_their_volume():
    p = PROFILE
    pin = solids.pin(10.0, p)
    n_h, n_s = solids.segments(p.head_radius, p), solids.segments(p.pin_diameter / 2, p)
    head, shaft = ngon_area(p.head_radius, n_h), ngon_area(p.pin_diameter / 2, n_s)
    assert pin.volume() == pytest.approx(head * p.head_height + shaft * 10.0, rel=1e-9)
    cap = solids.cap(p)
    assert cap.volume() == pytest.approx((head - shaft) * p.head_height, rel=1e-9)
    w = solids.wall([[0, 0], [60, 0], [60, 40], [0, 40]], 5.0, [[10, 10], [40, 20]], p)
    n_b = solids.segments(p.bearing_radius, p)
    assert w.volume() == pytest.approx((2400 - 2 * ngon_area(p.bearing_radius / math.cos(math.pi / n_b), n_b)) * 5,
                                       rel=1e-9)
    for s in (pin, cap, w):
        assert watertight(s)
    assert (pin.genus(), cap.genus(), w.genus()) == (0, 1, 2)


def test_wall_thinner_than_min_wall_is_listed_by_name():
    thin = PrintProfile(link_margin=0.5, min_wall=0.8)
    asm = Assembly("pair", [Component("base", {"P": [0, 0, 0], "Q": [30, 0, 0]}, fixed=True),
                            Component("arm", {"P": [0, 0, 0], "R": [0, 25, 0]})],
                   [Pin(PointRef("base", "P"), PointRef("arm", "P")), Driver("arm")])
    ps = build_parts(asm, {"base": 0, "arm": 1}, thin)
    assert sorted(w.split(":")[0] for w in ps.warnings) == ["arm", "base"]
    # the wall is outer apothem-free radius minus the hole's circumradius, ~0.5 mm
    R, r = thin.link_radius, thin.pin_hole_radius
    wall = solids.min_wall(ps.part("arm").section)
    assert R - r - 2 * thin.arc_tolerance <= wall <= R - r
    assert build_parts(asm, {"base": 0, "arm": 1}, PROFILE).warnings == []
    thin_plate = build_parts(asm, {"base": 0, "arm": 1}, PROFILE, thickness={"arm": 0.6})
    assert [w.split(":")[0] for w in thin_plate.warnings] == ["arm"]


def test_mesh_part_is_drilled_for_its_pins():
    import trimesh

    box = trimesh.creation.box((40, 20, 6))
    box.apply_translation((10, 0, 0))
    from mechhw.fab.parts import MeshShape

    asm = Assembly("body", [Component("torso", {"P": [0, 0, 0], "H": [20, 5, 0]}, fixed=True),
                            Component("arm", {"P": [0, 0, 0], "R": [0, 25, 0]})],
                   [Pin(PointRef("torso", "P"), PointRef("arm", "P")), Driver("arm")])
    ps = build_parts(asm, {"torso": 0, "arm": 1}, PROFILE,
                     shapes={"torso": MeshShape(np.asarray(box.vertices), np.asarray(box.faces))})
    torso = ps.part("torso")
    m = solids.segments(PROFILE.pin_hole_radius, PROFILE)
    hole = ngon_area(PROFILE.pin_hole_radius / math.cos(math.pi / m), m)
    assert torso.solid.volume() == pytest.approx((800 - hole) * 6, rel=1e-9)
    assert ps.layer_thickness[0] == pytest.approx(6.0) and torso.solid.genus() == 1
    open_box = MeshShape(np.asarray(box.vertices), np.asarray(box.faces)[:-2])  # two triangles missing
    with pytest.raises(FabricationError, match="body part 'torso'"):
        build_parts(asm, {"torso": 0, "arm": 1}, PROFILE, shapes={"torso": open_box})


from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=12, deadline=None)
@given(d=st.floats(1.5, 8.0), clearance=st.floats(0.05, 0.5), tol_frac=st.floats(0.02, 0.25),
       angle=st.floats(0, 2 * math.pi))
def test_any_profile_keeps_the_pin_gap_between_clearance_and_clearance_plus_tolerance(d, clearance, tol_frac, angle):
    # axial clearance wider than any radial gap here, so the nearest surfaces are radial
    p = PrintProfile(pin_diameter=d, pin_clearance=clearance, arc_tolerance=clearance * tol_frac,
                     axial_clearance=0.7, layer_gap=2.2)
    q = [30 * math.cos(angle), 30 * math.sin(angle), 0]
    asm = Assembly("pair", [Component("a", {"P": [0, 0, 0], "Q": q}, fixed=True),
                            Component("b", {"P": [0, 0, 0], "R": [q[1], -q[0], 0]})],
                   [Pin(PointRef("a", "P"), PointRef("b", "P")), Driver("b")])
    ps = build_parts(asm, {"a": 0, "b": 1}, p)
    placed = {q.name: q.solid.transform(q.local[:3, :]) for q in ps.parts}
    for link in ("a", "b"):
        gap = placed["pin:a.P-b.P"].min_gap(placed[link], 2.0)
        assert p.pin_clearance - 1e-9 <= gap <= p.pin_clearance + p.arc_tolerance
