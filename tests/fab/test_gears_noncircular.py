"""Printed non-circular gears against independent truth: the cutter rack's closed form; elliptic
gears (two equal ellipses about their foci, 2a apart) whose rack-cut teeth split the pitch curve
into equal arcs and mesh at dense phases with backlash (shapely, not the code's own check);
and a design with a timing pair built into watertight toothed parts whose placement by the
solver's own phases never overlaps."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from scipy.special import ellipe

from mechhw.design.gears.noncircular import NoncircularPair, PhaseProfile, rack_tooth
from mechhw.design.printing import DEFAULT_PROFILE as PROF
from mechhw.fab.gears import mesh_clearance, noncircular_teeth, rack_cut, trim_by_mate

DATA = Path(__file__).resolve().parent / "data"
NOMINAL = PROF.backlash * math.cos(math.radians(20.0))  # normal gap per flank side, mm


def rot(xy, t):
    """Points (n, 2) turned by t rad about the origin."""
    c, s = math.cos(t), math.sin(t)
    return np.asarray(xy) @ np.array([[c, s], [-s, c]])


def lens(q1, c1, q2, c2):
    """Each placed gear cut to the disc its mate sweeps (axis c, largest radius) grown by 1 mm:
    the cut's own edges stay 1 mm from the mate, so distances under 1 mm are the whole gears'."""
    r1 = shapely.Point(c1).hausdorff_distance(q1) + 1.0
    r2 = shapely.Point(c2).hausdorff_distance(q2) + 1.0
    return q1.intersection(shapely.Point(c2).buffer(r2, 256)), q2.intersection(shapely.Point(c1).buffer(r1, 256))


def elliptic(a=30.0, e=0.3, n=64):
    """Two equal ellipses turning about their foci, 2a apart: tan(th2/2) = (1-e)/(1+e) tan(th1/2)."""
    k = (1 - e) / (1 + e)
    u = np.arange(1, n) / n
    f = (2 * np.arctan(k * np.tan(np.pi * u)) + 2 * np.pi * np.round(u)) / (2 * np.pi)
    return NoncircularPair(PhaseProfile(u, f), 2 * a)


@pytest.fixture(scope="module")
def ellipse_teeth():
    pair = elliptic()
    n, m = pair.fit_teeth(module=1.5)
    return pair, noncircular_teeth(pair, n, m, PROF)


def test_rack_tooth_is_the_basic_rack():
    m, b, c = 1.5, 0.15, 0.25
    t = rack_tooth(m, b, c)
    poly = shapely.Polygon(t)
    assert poly.is_valid and poly.exterior.is_ccw
    assert t[:, 1].min() == pytest.approx(-m * (1 + c), abs=1e-12)  # reaches the root
    # width on the pitch line: pi m / 2 + backlash (the tooth it leaves is thinner by the backlash)
    cut = poly.intersection(shapely.box(-10, -1e-9, 10, 1e-9))
    assert cut.bounds[2] - cut.bounds[0] == pytest.approx(math.pi * m / 2 + b, abs=1e-6)
    # straight flanks at 20 deg: the width grows by 2 tan(20 deg) per mm of height
    w = [poly.intersection(shapely.box(-10, y - 1e-9, 10, y + 1e-9)).bounds for y in (0.2, 1.2)]
    assert (w[1][2] - w[1][0]) - (w[0][2] - w[0][0]) == pytest.approx(2 * math.tan(math.radians(20)), abs=1e-6)


def test_ellipse_pitch_curves_are_the_closed_form(ellipse_teeth):
    pair, _ = ellipse_teeth
    a, e = 30.0, 0.3
    assert pair.arc_length() == pytest.approx(4 * a * ellipe(e * e), rel=1e-5)
    u = np.linspace(0, 1, 997)
    r1, r2 = pair.radii(u)
    np.testing.assert_allclose(r1 + r2, 2 * a, rtol=1e-14)  # the centre distance never changes
    np.testing.assert_allclose(r1, a * (1 - e * e) / (1 + e * np.cos(2 * np.pi * u)), rtol=2e-5)


def test_teeth_split_the_pitch_curve_into_equal_arcs(ellipse_teeth):
    pair, tt = ellipse_teeth
    L, N = pair.arc_length(), tt.teeth
    assert L / N == pytest.approx(math.pi * tt.module, rel=1e-12)
    s = np.linspace(0, L, 8000, endpoint=False)
    for gear, outline, first in ((1, tt.outline1, 0.0), (2, tt.outline2, 0.5)):
        pitch, _, _ = pair.frames(gear, s)
        body = shapely.Polygon(outline)
        assert body.is_valid
        teeth = shapely.get_parts(body.difference(shapely.Polygon(pitch)))
        teeth = [t for t in teeth if t.area > 0.05 * math.pi * tt.module ** 2 / 4]
        assert len(teeth) == N
        # each tooth's centroid, projected on the pitch curve, sits (k + first) pitches along it
        c = np.array([t.centroid.coords[0] for t in teeth])
        at = s[np.argmin(np.hypot(*(c[:, None] - pitch[None]).transpose(2, 0, 1)), axis=1)] / (L / N) - first
        assert np.max(np.abs(at - np.round(at))) < 0.03
        assert sorted(np.round(at).astype(int) % N) == list(range(N))


def test_elliptic_teeth_never_overlap_and_stay_in_contact(ellipse_teeth):
    pair, tt = ellipse_teeth
    A = pair.distance
    gaps = []
    for u in (np.arange(997) + 0.37) / 997:  # phases unrelated to the cutting steps and the check's
        q1 = shapely.Polygon(rot(tt.outline1, 2 * np.pi * u))
        q2 = shapely.Polygon(rot(tt.outline2, -2 * np.pi * float(pair.profile(u))) + [A, 0.0])
        assert not q1.intersects(q2), u
        gaps.append(shapely.distance(*lens(q1, (0.0, 0.0), q2, (A, 0.0))))
    gaps = np.array(gaps)
    assert gaps.min() > 0.4 * NOMINAL  # never closer than a fraction of the backlash gap
    assert gaps.max() < 1.5 * NOMINAL  # and always that close somewhere: teeth in contact up to backlash
    # the code's own fast check agrees with shapely
    fast = mesh_clearance(pair, tt.outline1, tt.outline2, tt.teeth, (np.arange(997) + 0.37) / 997)
    assert np.max(np.abs(fast - gaps)) < 2e-3


def test_gear_two_turns_through_the_backlash_then_touches(ellipse_teeth):
    """Gear 1 held, gear 2 turned either way until it touches: the play along its pitch curve
    is about the backlash on each side (each tooth is thinner by it)."""
    pair, tt = ellipse_teeth
    A = pair.distance
    for u in np.linspace(0, 1, 13)[:-1] + 0.011:
        q1 = shapely.Polygon(rot(tt.outline1, 2 * np.pi * u))
        r2 = float(pair.radii(u)[1])
        b2 = -2 * np.pi * float(pair.profile(u))
        for side in (1, -1):
            lo, hi = 0.0, 3 * PROF.backlash / r2
            for _ in range(16):
                mid = 0.5 * (lo + hi)
                q2 = shapely.Polygon(rot(tt.outline2, b2 + side * mid) + [A, 0.0])
                lo, hi = (lo, mid) if q1.intersects(q2) else (mid, hi)
            assert 0.5 * PROF.backlash < lo * r2 < 1.6 * PROF.backlash, (u, side, lo * r2)


def test_trimming_by_the_mate_keeps_the_gap_where_the_racks_leave_none(ellipse_teeth):
    """Teeth cut with no backlash touch; gear 2 trimmed by gear 1's motion keeps the asked gap
    at the trimmed phases, as shapely measures it."""
    pair, tt = ellipse_teeth
    o1 = rack_cut(pair, 1, tt.teeth, tt.module, 0.0, PROF.tip_clearance)
    o2 = rack_cut(pair, 2, tt.teeth, tt.module, 0.0, PROF.tip_clearance)
    u = (np.arange(120) + 0.5) / 120
    A = pair.distance

    def gaps(b):
        return np.array([shapely.distance(*lens(shapely.Polygon(rot(o1, 2 * np.pi * x)), (0.0, 0.0),
                                                shapely.Polygon(rot(b, -2 * np.pi * float(pair.profile(x))) + [A, 0.0]),
                                                (A, 0.0))) for x in u])

    assert gaps(o2).min() < 0.02  # no backlash: the flanks touch
    trimmed = trim_by_mate(pair, o2, o1, tt.teeth, 0.1, u)
    g = gaps(trimmed)
    assert g.min() > 0.1 - 1e-3 and g.max() < 0.2
    assert shapely.Polygon(trimmed).is_valid


@pytest.fixture(scope="module")
def built_timing_pair(tmp_path_factory):
    from mechhw.jobs.build import build_file

    out = tmp_path_factory.mktemp("timing_pair")
    return build_file(DATA / "timing_pair.toml", out, progress=None), out


def test_a_timing_pair_is_built_with_meshing_teeth(built_timing_pair):
    res, out = built_timing_pair
    assert ("nc_drv", "out") in res.meshing
    assert {res.gears[n].kind for n in ("nc_drv", "out")} == {"noncircular"}
    assert res.parts.layers["nc_drv"] == res.parts.layers["out"]  # meshing: one layer
    assert not [w for w in res.warnings if "disc" in w or "without teeth" in w]


def test_printed_noncircular_gears_are_watertight_solids(built_timing_pair):
    trimesh = pytest.importorskip("trimesh")
    res, out = built_timing_pair
    for n in ("nc_drv", "out"):
        mesh = trimesh.load(out / "parts" / f"{n}.stl", force="mesh")
        assert mesh.is_watertight and mesh.volume > 0
        # volume = the section's area (outline minus its bore, by shapely) times the thickness
        part = res.parts.part(n)
        sec = mesh.section(plane_origin=(0, 0, part.thickness / 2), plane_normal=(0, 0, 1))
        polys = sorted((shapely.Polygon(p[:, :2]) for p in sec.discrete), key=lambda q: q.area)
        outer, bore = polys[-1], polys[:-1]
        assert all(b.within(outer) for b in bore)
        area = outer.area - sum(b.area for b in bore)
        assert mesh.volume == pytest.approx(area * part.thickness, rel=1e-6)
        assert len(bore) == 1 and bore[0].centroid.distance(shapely.Point(0, 0)) < 1e-6  # a bore on the axis


def test_built_pair_placed_by_the_solver_never_overlaps(built_timing_pair):
    """The gears' outlines placed by their components' poses at 1440 phases of a fresh simulation
    of the written design (the phase connection, not the pair model, turns them)."""
    from mechhw.design.solver import simulate
    from mechhw.files.assembly import load_assembly

    res, out = built_timing_pair
    asm = load_assembly(out / "design.toml")
    tr = simulate(asm, steps=1440)
    names = list(tr.model.comp_names)
    shapes = {}
    for n in ("nc_drv", "out"):
        part = res.parts.part(n)
        sec = part.section.to_polygons()
        ring = max(sec, key=lambda p: shapely.Polygon(p).area)
        shapes[n] = np.asarray(ring) + part.local[:2, 3]  # print frame -> component frame
    gaps = []
    for k in range(1440):
        q, c = [], []
        for n in ("nc_drv", "out"):
            s = tr.states[k, names.index(n)]
            q.append(shapely.Polygon(rot(shapes[n], s[5]) + s[:2]))
            c.append(tuple(s[:2] + rot(asm.component(n).points["O"][:2], s[5])))
        assert not q[0].intersects(q[1]), k
        gaps.append(shapely.distance(*lens(q[0], c[0], q[1], c[1])))
    assert min(gaps) > 0.4 * NOMINAL and max(gaps) < 1.5 * NOMINAL
