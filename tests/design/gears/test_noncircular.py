"""Non-circular pairs (Sec. 4.3) against closed form and geometry: elliptic gears, rolling without
slip, a timed target through a Phase connection, teeth in mesh, named errors."""

import math

import numpy as np
import pytest
import shapely
from scipy.special import ellipe

from mechhw.design.assembly import Assembly, Component, Driver, Fixed, Marker, Phase, PointRef
from mechhw.design.gears.involute import SpurGear
from mechhw.design.gears.noncircular import NoncircularPair, PhaseProfile
from mechhw.design.solver import simulate
from mechhw.errors import ProfileError

TIMING = ([0.25, 0.5, 0.75], [0.15, 0.5, 0.85])


def rot(xy, t):
    c, s = math.cos(t), math.sin(t)
    return xy @ np.array([[c, s], [-s, c]])


def elliptic(a=30.0, e=0.3, n=64):
    """Two equal ellipses turning about their foci, 2a apart: tan(th2/2) = (1-e)/(1+e) tan(th1/2)."""
    k = (1 - e) / (1 + e)
    u = np.arange(1, n) / n
    f = (2 * np.arctan(k * np.tan(np.pi * u)) + 2 * np.pi * np.round(u)) / (2 * np.pi)
    return NoncircularPair(PhaseProfile(u, f), 2 * a)


def test_elliptic_gears_are_ellipses_about_their_foci():
    a, e = 30.0, 0.3
    pair = elliptic(a, e)
    u = np.linspace(0, 1, 1001)
    r1, r2 = pair.radii(u)
    np.testing.assert_allclose(r1, a * (1 - e * e) / (1 + e * np.cos(2 * np.pi * u)), rtol=2e-5)
    np.testing.assert_allclose(r1 + r2, 2 * a, rtol=1e-14)
    perimeter = 4 * a * ellipe(e * e)  # complete elliptic integral of the second kind, m = e^2
    assert pair.arc_length() == pytest.approx(perimeter, rel=1e-5)
    g = pair.geometry()
    b = a * math.sqrt(1 - e * e)
    assert g.min_convex_radius[0] == pytest.approx(b * b / a, rel=0.02)  # at the major-axis vertices
    assert g.concave == ([], [])
    # the transmission angle of a focal ellipse peaks at arcsin(e)
    assert g.pressure_angle[1] - 20 == pytest.approx(math.degrees(math.asin(e)), rel=2e-3)


@pytest.mark.parametrize("samples", [TIMING, ([0.2, 0.45, 0.7, 0.9], [0.1, 0.4, 0.8, 0.93])])
def test_pitch_curves_roll_without_slip(samples):
    A = 60.0
    prof = PhaseProfile(*samples)
    pair = NoncircularPair(prof, A)
    u = np.linspace(0, 1, 20001)
    c1, c2 = pair.pitch_curve(1, u), pair.pitch_curve(2, u)
    # polyline arc lengths of the two sampled curves, measured independently of the code's table
    s1 = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(c1, axis=0).T))])
    s2 = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(c2, axis=0).T))])
    assert abs(s1[-1] - s2[-1]) < 1e-3 * s1[-1]
    assert np.abs(s1 - s2).max() < 1e-3 * s1[-1]
    # turned as the pair turns (gear 1 by 2 pi u, gear 2 by -2 pi f(u) about (A, 0)), the contact
    # points of both curves are the same world point on the line of centres, tangents parallel
    k = np.arange(500, len(u) - 1, 500)
    th1, th2 = 2 * np.pi * u[k], -2 * np.pi * prof(u[k])
    w1 = np.stack([np.cos(th1) * c1[k, 0] - np.sin(th1) * c1[k, 1], np.sin(th1) * c1[k, 0] + np.cos(th1) * c1[k, 1]], -1)
    w2 = np.stack([np.cos(th2) * c2[k, 0] - np.sin(th2) * c2[k, 1] + A, np.sin(th2) * c2[k, 0] + np.cos(th2) * c2[k, 1]], -1)
    np.testing.assert_allclose(w1, w2, atol=1e-9)
    np.testing.assert_allclose(w1[:, 1], 0, atol=1e-9)
    t1 = c1[k + 1] - c1[k - 1]
    t2 = c2[k + 1] - c2[k - 1]
    t1 = np.stack([np.cos(th1) * t1[:, 0] - np.sin(th1) * t1[:, 1], np.sin(th1) * t1[:, 0] + np.cos(th1) * t1[:, 1]], -1)
    t2 = np.stack([np.cos(th2) * t2[:, 0] - np.sin(th2) * t2[:, 1], np.sin(th2) * t2[:, 0] + np.cos(th2) * t2[:, 1]], -1)
    cross = (t1[:, 0] * t2[:, 1] - t1[:, 1] * t2[:, 0]) / (np.hypot(*t1.T) * np.hypot(*t2.T))
    assert np.abs(cross).max() < 1e-3
    # f' = r1 / r2 (finite differences of f, not the spline's derivative)
    r1, r2 = pair.radii(u[k])
    h = 1e-6
    np.testing.assert_allclose((prof(u[k] + h) - prof(u[k] - h)) / (2 * h), r1 / r2, rtol=1e-6)


def test_a_timed_target_through_the_pair_is_met():
    """Gear 2, driven through a Phase connection with the pair's profile, carries a marker; at each
    user sample alpha1_i the marker is where output phase alpha2_i puts it (gear 2 turns backwards)."""
    A, rm = 60.0, 10.0
    pair = NoncircularPair(PhaseProfile(*TIMING), A)
    asm = Assembly("pair", [Component("g1", {"O": [0, 0, 0]}),
                            Component("g2", {"O": [0, 0, 0], "P": [rm, 0, 0]}, position=[A, 0, 0])],
                   [Fixed("g1", free_phase=True), Fixed("g2", free_phase=True), Driver("g1"),
                    Phase("g2", "g1", profile=pair.phase_connection)], [Marker("P", PointRef("g2", "P"))])
    tr = simulate(asm, np.array([0.0, *TIMING[0]]))
    want = 2 * np.pi * np.array([0.0, *TIMING[1]])
    target = np.stack([A + rm * np.cos(-want), rm * np.sin(-want)], -1)
    np.testing.assert_allclose(tr.marker("P")[:, :2], target, atol=1e-8)


def test_circular_profile_gives_the_spur_gear():
    pair = NoncircularPair(PhaseProfile(*([[0.25, 0.5, 0.75]] * 2)), 60.0)
    n, m = pair.fit_teeth(teeth=40)
    assert m == pytest.approx(1.5, rel=1e-12)
    o1, o2 = pair.outlines(n, m, n_flank=24)
    spur = SpurGear(1.5, 40).outline(n_flank=24)
    assert shapely.Polygon(o1).hausdorff_distance(shapely.Polygon(spur)) < 1e-6
    # gear 2 has a space where gear 1 has a tooth: half a tooth turned, and seen from the other side
    assert shapely.Polygon(o2).hausdorff_distance(shapely.Polygon(rot(spur, math.pi + math.pi / 40))) < 1e-6


def test_teeth_of_a_timing_pair_mesh_through_the_cycle():
    prof = PhaseProfile(*TIMING)
    pair = NoncircularPair(prof, 60.0)
    n, m = pair.fit_teeth(module=1.5)
    assert abs(pair.arc_length() / n - math.pi * m) < 1e-9 and abs(m - 1.5) < 1.5 / (2 * n)
    o1, o2 = pair.outlines(n, m)
    p1, p2 = shapely.Polygon(o1), shapely.Polygon(o2)
    assert p1.is_valid and p2.is_valid
    for u in np.linspace(0, 1, 61):
        q1 = shapely.Polygon(rot(o1, 2 * np.pi * u))
        q2 = shapely.Polygon(rot(o2, -2 * np.pi * float(prof(u))) + [60.0, 0.0])
        assert q1.intersection(q2).area < 1e-6
        assert q1.distance(q2) < 0.2  # and in contact, up to backlash: the teeth engage


def test_seam_is_smooth_for_the_radii():
    pair = NoncircularPair(PhaseProfile(*TIMING), 50.0)
    h = 1e-7
    r_lo, r_hi = pair.radii(np.array([h, 1 - h]))
    np.testing.assert_allclose(r_lo[0], r_lo[1], atol=1e-5)
    d0 = (pair.radii(np.array([2 * h]))[0] - pair.radii(np.array([0.0]))[0]) / (2 * h)
    d1 = (pair.radii(np.array([1 - 1e-12]))[0] - pair.radii(np.array([1 - 2 * h]))[0]) / (2 * h)
    np.testing.assert_allclose(d0, d1, rtol=1e-3, atol=1e-3)


def test_named_errors():
    with pytest.raises(ProfileError, match="must increase") as e:
        PhaseProfile([0.3, 0.35], [0.5, 0.2])
    assert e.value.exit_code == 2 and e.value.constraint == "alpha2"
    with pytest.raises(ProfileError, match="outside"):
        PhaseProfile([1.5], [0.5])
    pair = NoncircularPair(PhaseProfile(*TIMING), 60.0)
    with pytest.raises(ProfileError, match="not --module"):
        pair.fit_teeth(teeth=30, module=1.5)
    with pytest.raises(ProfileError, match="under the printable"):
        pair.fit_teeth(teeth=100)
    # a strongly varying profile: gear 1 curves too tightly for 12 big teeth, gear 2 for 30 smaller
    sharp = NoncircularPair(PhaseProfile([0.2, 0.5, 0.8], [0.1, 0.5, 0.9]), 40.0)
    with pytest.raises(ProfileError, match="radius of curvature") as e:
        sharp.fit_teeth(teeth=12)
    assert e.value.where == "gear 1"
    with pytest.raises(ProfileError, match="radius of curvature") as e:
        sharp.fit_teeth(teeth=30)
    assert e.value.where == "gear 2"
    assert sharp.geometry().concave[0]  # gear 1 is concave around phase 0
