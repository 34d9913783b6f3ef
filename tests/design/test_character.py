"""The character model and `mechhw design` of every bundled character.

Truth used: closed-form polygon mass properties, forward kinematics of a dyad posed by two
known rotations, the involute mesh distance m (z1 + z2) / 2 and ratio -z1/z2 checked on the
gear phases simulated from design.toml, tip-circle clearances, and the marker's simulated path
against the target written in the character file.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mechhw.design.assembly import Pin, PointRef
from mechhw.design.character import (
    Actuation,
    Character,
    Part,
    chains,
    default_gearbox,
    dyad_ik,
    snap_options,
)
from mechhw.errors import InputError

from tests.bundled import BUNDLED, CHARACTERS, ROOT
from tests.bundled import designed as designed_once


# ----- model -----------------------------------------------------------------------------------------
def test_rectangle_mass_properties():
    w, h, t = 30.0, 10.0, 4.0
    o = np.array([[0, 0], [w, 0], [w, h], [0, h]], float) + [5.0, -2.0]
    mass, com, izz = Part("p", o, {}, thickness=t).mass_properties()
    rho = 1.24e-6
    assert mass == pytest.approx(rho * w * h * t, rel=1e-12)
    assert com == pytest.approx([5 + w / 2, -2 + h / 2], abs=1e-12)
    assert izz == pytest.approx(mass * (w * w + h * h) / 12, rel=1e-12)
    # clockwise outline and a given mass
    m2, c2, i2 = Part("p", o[::-1], {}, thickness=t, mass=0.5).mass_properties()
    assert (m2, *c2) == pytest.approx((0.5, 5 + w / 2, -2 + h / 2))
    assert i2 == pytest.approx(0.5 * (w * w + h * h) / 12, rel=1e-12)


def _rot(v, a):
    c, s = math.cos(a), math.sin(a)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def test_dyad_ik_inverts_forward_kinematics():
    H, K0 = np.array([0.0, 0.0]), np.array([10.0, -50.0])
    X0, Q0 = np.array([40.0, -95.0]), np.array([25.0, -90.0])  # a bent knee (about 45 deg)
    rng = np.random.default_rng(1)
    a = rng.uniform(-0.4, 0.4, 50)  # thigh and shin rotations (rad) near the drawn pose,
    b = rng.uniform(-0.3, 0.3, 50)  # the knee staying bent the same way (the drawn branch)
    X, Q = [], []
    for ai, bi in zip(a, b):
        K = H + _rot(K0 - H, ai)
        X.append(K + _rot(X0 - K0, ai + bi))
        Q.append(K + _rot(Q0 - K0, ai + bi))
    got = dyad_ik(H, K0, X0, Q0, np.array(X))
    assert np.abs(got - np.array(Q)).max() < 1e-9


def test_dyad_ik_names_an_unreachable_point():
    with pytest.raises(InputError) as e:
        dyad_ik([0, 0], [0, -50], [0, -100], [0, -100], [[0, -90], [0, -130], [0, -95]], what="man.toml: foot")
    assert "point 2" in str(e.value) and "reach" in str(e.value)


def test_default_gearbox_is_documented_size_below_the_curve():
    th = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    c = np.stack([10 + 20 * np.cos(th), -50 + 5 * np.sin(th)], 1)
    box = default_gearbox(c)
    span = np.ptp(c[:, 0])
    assert box.size == pytest.approx([3 * span, 2 * span])
    assert box.hi[1] == pytest.approx(c[:, 1].min() - 0.25 * span)
    assert box.center[0] == pytest.approx(10.0, abs=1e-9)


@pytest.mark.parametrize("ratio", [-2.0, -1.0, -0.5])
def test_snap_direct_pairs_mesh_exactly(ratio):
    for (z1, z2), d in snap_options(ratio, 61.3, 0.0, 1.5):
        assert z1 / z2 == pytest.approx(abs(ratio))
        assert d == pytest.approx(1.5 * (z1 + z2) / 2, abs=1e-12)
        assert min(z1, z2) >= 17


@pytest.mark.parametrize("ratio", [1.0, 2.0])
def test_snap_idler_touches_both_pitch_circles(ratio):
    from mechhw.design.gears.involute import idler_position

    m, dist = 1.5, 90.0
    for (z1, z2, z3), d in snap_options(ratio, dist, 24.0, m):
        assert d == dist and z1 / z2 == pytest.approx(ratio)
        r1, r2, r3 = (m * z / 2 for z in (z1, z2, z3))
        c3 = idler_position((0, 0), r1, (dist, 0), r2, r3)
        assert np.hypot(*c3) == pytest.approx(r1 + r3, abs=1e-9)
        assert np.hypot(*(c3 - [dist, 0])) == pytest.approx(r2 + r3, abs=1e-9)
        assert dist >= r1 + r2 + 2 * m  # the outer gears' tips clear each other


def _leg_character(**changes):
    sq = np.array([[-5, -5], [5, -5], [5, 5], [-5, 5]], float)
    parts = [Part("body", sq, {"hip": np.array([0.0, 0.0])}),
             Part("thigh", sq, {"hip": np.array([0.0, 0.0]), "knee": np.array([10.0, -50.0])}),
             Part("shin", sq, {"knee": np.array([10.0, -50.0]), "ankle": np.array([0.0, -100.0]),
                               "toe": np.array([12.0, -105.0])})]
    pins = [Pin(PointRef("body", "hip"), PointRef("thigh", "hip")), Pin(PointRef("thigh", "knee"), PointRef("shin", "knee"))]
    act = Actuation("foot", PointRef("shin", "toe"), PointRef("shin", "ankle"), np.zeros((8, 2)))
    kw = dict(name="leg", parts=parts, pins=pins, body="body", actuations=[act], input=np.zeros(2), source="leg.toml")
    kw.update(changes)
    return Character(**kw)


def test_chains_find_the_dyad():
    (c,) = chains(_leg_character())
    assert (c.a, c.b, c.body_point, c.a_pins, c.b_pin) == ("thigh", "shin", "hip", ("hip", "knee"), "knee")
    assert c.H.tolist() == [0, 0] and c.K.tolist() == [10, -50]


@pytest.mark.parametrize("change, field, word", [
    ("unknown_part", "actuations[0].point", "shinx"),
    ("unknown_point", "actuations[0].attach", "heel"),
    ("one_dof", "actuations[0].attach", "1 degree of freedom"),
    ("free_part", "parts", "tail"),
    ("pin_apart", "pins[1]", "same point"),
])
def test_chains_name_what_is_wrong(change, field, word):
    ch = _leg_character()
    act = ch.actuations[0]
    if change == "unknown_part":
        act.marker = PointRef("shinx", "toe")
    elif change == "unknown_point":
        act.attach = PointRef("shin", "heel")
    elif change == "one_dof":
        ch.pins = [Pin(PointRef("body", "hip"), PointRef("shin", "knee"))]
        ch.parts[0].points["hip"] = np.array([10.0, -50.0])
        ch.parts = [ch.parts[0], ch.parts[2]]
    elif change == "free_part":
        ch.parts.append(Part("tail", ch.parts[0].outline, {}))
    elif change == "pin_apart":
        ch.part("shin").points["knee"] = np.array([11.0, -50.0])
    with pytest.raises(InputError) as e:
        chains(ch)
    assert e.value.field == field and word in str(e.value) and e.value.file == "leg.toml"


# ----- bundled characters, designed end to end ------------------------------------------------------------
@pytest.fixture(scope="module", params=BUNDLED)
def designed(request, tmp_path_factory):
    return request.param, designed_once(request.param, tmp_path_factory)[1]


def _load(out):
    from mechhw.design.solver import simulate
    from mechhw.files.assembly import load_assembly

    asm = load_assembly(out / "design.toml")
    info = json.loads((out / "design.json").read_text())
    return asm, info, simulate(asm, steps=360)


def test_one_driver_and_a_full_cycle(designed):
    name, out = designed
    asm, info, tr = _load(out)
    assert len(asm.drivers()) == 1 and asm.drivers()[0].component == "input"
    assert np.isfinite(tr.states).all() and tr.states.shape[0] == 360
    # the input turned one full revolution; so did every driving gear (gear 1 at +1 or through its timing pair)
    k = tr.model.comp_names.index("input")
    assert tr.states[-1, k, 5] - tr.states[0, k, 5] == pytest.approx(2 * np.pi * 359 / 360, abs=1e-9)
    for c in info["curves"]:
        a = tr.model.comp_names.index(f"{c['name']}_gear1")
        turned = tr.states[-1, a, 5] - tr.states[0, a, 5]
        assert 0.5 * 2 * np.pi < turned < 1.2 * 2 * np.pi
    s = info["statistics"]
    assert s["driving_mechanisms"] == len(info["curves"]) and s["components"] == len(asm.components)
    assert s["connections"] == len(asm.all_connections()) and s["drivers"] == 1
    for f in ("design.png", "cycle.gif"):
        assert (out / f).stat().st_size > 1000
    assert (out / "cycle.gif").read_bytes()[:6] == b"GIF89a"


def _gear_table(asm, info):
    radius = {}
    for g in info["gears"]:
        c = asm.component(g["name"])
        assert np.allclose(c.position, g["center"], atol=1e-9)  # one name, one gear in both files
        radius[g["name"]] = float(np.linalg.norm(c.points["pitch"] - c.points["O"]))
    return {g["name"]: g for g in info["gears"]}, radius


def test_meshing_pairs_sit_at_their_distance_and_turn_at_their_ratio(designed):
    _, out = designed
    asm, info, tr = _load(out)
    gears, radius = _gear_table(asm, info)
    names = tr.model.comp_names
    alpha = tr.states[:, :, 5]
    pairs = {tuple(sorted((a, b))) for a, g in gears.items() for b in g["meshes_with"]}
    checked = 0
    for a, b in pairs:
        ga, gb = gears[a], gears[b]
        if ga.get("noncircular") or gb.get("noncircular"):
            continue
        za, zb, m = ga["teeth"], gb["teeth"], ga["module"]
        assert gb["module"] == m
        assert radius[a] == pytest.approx(m * za / 2, abs=1e-9) and radius[b] == pytest.approx(m * zb / 2, abs=1e-9)
        assert ga["center"][2] == gb["center"][2]
        d = math.dist(ga["center"][:2], gb["center"][:2])
        assert d == pytest.approx(m * (za + zb) / 2, abs=1e-6), (a, b)
        da = alpha[:, names.index(a)] - alpha[0, names.index(a)]
        db = alpha[:, names.index(b)] - alpha[0, names.index(b)]
        assert np.abs(db - (-za / zb) * da).max() < 1e-9, (a, b)
        checked += 1
    assert checked >= 3 * len(info["curves"])


def test_no_two_gears_of_one_layer_overlap(designed):
    _, out = designed
    asm, info, _ = _load(out)
    gears, radius = _gear_table(asm, info)
    names = list(gears)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            ga, gb = gears[a], gears[b]
            if ga["center"][2] != gb["center"][2]:
                continue
            d = math.dist(ga["center"][:2], gb["center"][:2])
            ra = ga["radius"] if ga.get("noncircular") else radius[a]
            rb = gb["radius"] if gb.get("noncircular") else radius[b]
            if b in ga["meshes_with"]:
                if not ga.get("noncircular"):
                    assert d == pytest.approx(ra + rb, abs=1e-6)
                continue
            tips = ra + rb + ga["module"] + gb["module"]
            assert d >= tips, f"{a} and {b} overlap: {d:.2f} mm < {tips:.2f} mm"


def test_markers_trace_their_targets(designed):
    from mechhw.files.character import load_character

    name, out = designed
    asm, info, tr = _load(out)
    ch = load_character(CHARACTERS / f"{name}.toml")
    for j, act in enumerate(ch.actuations):
        path = tr.marker(act.name)[:, :2]
        span = float(np.max(np.ptp(act.curve, axis=0)))
        # distance to the nearest of 360 path samples: an upper bound of the distance to the path
        d = np.sqrt(((act.curve[:, None] - path[None]) ** 2).sum(-1)).min(1)
        assert np.sqrt((d ** 2).mean()) < 0.06 * span, act.name
        assert d.max() < 0.15 * span, act.name
        if act.timed:  # the timing pair puts the marker on each target point at its phase
            from mechhw.design.solver import simulate

            t = np.mod(act.phases, 1.0)
            o = np.argsort(t)
            x = simulate(asm, t[o]).marker(act.name)[:, :2]
            e = np.sqrt(((x - act.curve[o]) ** 2).sum(1))
            assert np.sqrt((e ** 2).mean()) < 0.08 * span, act.name
    if name == "ema_walk":
        assert sum(g.get("noncircular", False) for g in info["gears"]) >= 2
        assert len(info["curves"]) >= 5
    if name == "pushing_man":
        assert len(info["curves"]) == 3


def test_mesh_part_gives_its_outline_and_thickness(tmp_path):
    import trimesh

    from mechhw.files.character import load_character

    text = (ROOT / "tests" / "test_cli_design.py").read_text()
    leg = text.split('LEG = """', 1)[1].split('"""', 1)[0]
    trimesh.creation.box(extents=(20.0, 12.0, 6.0)).apply_translation((0.0, 4.0, 3.0)).export(tmp_path / "body.stl")
    leg = leg.replace('outline = [[-18, -6], [18, -6], [18, 14], [-18, 14]]', 'mesh = "body.stl"', 1)
    (tmp_path / "leg.toml").write_text(leg)
    ch = load_character(tmp_path / "leg.toml")
    body = ch.part("body")
    assert body.thickness == pytest.approx(6.0)
    lo, hi = body.outline.min(0), body.outline.max(0)
    assert lo == pytest.approx([-10, -2]) and hi == pytest.approx([10, 10])
    mass, com, _ = body.mass_properties()
    assert mass == pytest.approx(1.24e-6 * 20 * 12 * 6) and com == pytest.approx([0, 4])


# ----- printable crank pins --------------------------------------------------------------------------------
def test_min_crank_radius_keeps_pin_head_and_shaft_head_apart():
    """Under a gear, the crank pin's head (pin radius + clearance + head margin) and the shaft's
    head (shaft radius + clearance + head margin) lie side by side: at the bound their discs are
    exactly the in-layer clearance apart (shapely), and the pin's hole keeps min_wall from the bore."""
    shapely = pytest.importorskip("shapely")
    from mechhw.design.printable import min_crank_radius
    from mechhw.design.printing import PrintProfile

    for prof in (PrintProfile(), PrintProfile(pin_diameter=4.0, shaft_diameter=6.0, head_margin=2.0)):
        r = min_crank_radius(prof)
        pin_head = prof.pin_diameter / 2 + prof.pin_clearance + prof.head_margin
        shaft_head = prof.shaft_diameter / 2 + prof.shaft_clearance + prof.head_margin
        gap = shapely.Point(r, 0).buffer(pin_head, quad_segs=256).distance(shapely.Point(0, 0).buffer(shaft_head, quad_segs=256))
        assert gap == pytest.approx(max(0.5, 2 * prof.pin_clearance), abs=1e-3)
        wall = r - (prof.pin_diameter / 2 + prof.pin_clearance) - (prof.shaft_diameter / 2 + prof.shaft_clearance)
        assert wall >= prof.min_wall
    assert min_crank_radius(PrintProfile()) == pytest.approx(2.9 + 3.4 + 0.5)


def test_crank_problem_names_the_crank_on_either_side_of_its_bounds():
    from mechhw.design import mechanisms as mech
    from mechhw.design.printable import crank_problem

    mt = mech.get("geared_fivebar_r-1")
    p = mt.params(distance=40.0, crank1=10.0, crank2=10.0)
    assert crank_problem(mt.name, p, 1.0, 1.5) is None
    assert "crank1" in crank_problem(mt.name, mt.params(distance=40.0, crank1=6.79), 1.0, 1.5)
    assert crank_problem(mt.name, mt.params(distance=40.0, crank1=6.81), 1.0, 1.5) is None
    # ratio -1 at 40 mm: pitch radii 20 mm; the mate's tip circle leaves 20 - 1.5; the head 2.9 + 0.5
    assert crank_problem(mt.name, mt.params(distance=40.0, crank2=15.09), 1.0, 1.5) is None
    assert "crank2" in crank_problem(mt.name, mt.params(distance=40.0, crank2=15.11), 1.0, 1.5)
    # a placement scale multiplies every length: 3.5 mm in the mechanism frame is 7 mm in the world
    assert crank_problem(mt.name, mt.params(distance=40.0, crank1=3.5, crank2=3.5), 2.0, 1.5) is None


def test_designed_cranks_are_printable(designed):
    """Every bundled design's crank pins (design.json parameters x placement scale) keep the
    bounds derived from the default print profile, after the fit, the re-fit and the snap."""
    from mechhw.files.character import load_character

    name, out = designed
    module = load_character(CHARACTERS / f"{name}.toml").module
    info = json.loads((out / "design.json").read_text())
    for c in info["curves"]:
        s, p = c["placement"]["scale"], c["parameters"]
        ratio = float(c["type"].rsplit("_r", 1)[1])
        span = s * p["distance"] * (1.0 if ratio < 0 else 2.0 / 3.0)  # a positive ratio leaves room for an idler
        r1 = span * abs(ratio) / (1 + abs(ratio))  # r1 + r2 = span, r1 / r2 = |ratio|
        for k, r in (("crank1", r1), ("crank2", span - r1)):
            w = s * p[k]
            assert w >= 6.8 * 0.9999, (c["name"], k, w)
            assert w <= r - module - 2.9 - 0.5 + 1e-6, (c["name"], k, w)
