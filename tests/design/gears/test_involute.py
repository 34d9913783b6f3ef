"""Involute spur gears against closed form: base radius, involute flank, pitch thickness, centre
distance, contact ratio; outlines closed and simple; a pair in mesh never overlaps."""

import math
from fractions import Fraction

import numpy as np
import pytest
import shapely

from mechhw.design.gears import involute as inv
from mechhw.errors import GearError

A20 = math.radians(20)


def polar(xy):
    return np.hypot(xy[:, 0], xy[:, 1]), np.arctan2(xy[:, 1], xy[:, 0])


def circle_crossings(xy, radius):
    """Angles (rad) where the closed polygon crosses the circle |p| = radius (exact per edge)."""
    p0, p1 = xy, np.roll(xy, -1, axis=0)
    d = p1 - p0
    a = (d * d).sum(1)
    b = 2 * (p0 * d).sum(1)
    c = (p0 * p0).sum(1) - radius ** 2
    disc = b * b - 4 * a * c
    out = []
    for sgn in (-1, 1):
        t = (-b + sgn * np.sqrt(np.maximum(disc, 0))) / (2 * a)
        ok = (disc >= 0) & (t >= -1e-9) & (t <= 1 + 1e-9)
        q = p0[ok] + t[ok, None] * d[ok]
        out.append(np.arctan2(q[:, 1], q[:, 0]))
    a = np.sort(np.mod(np.concatenate(out), 2 * np.pi))
    return a[np.concatenate([[True], np.diff(a) > 1e-9])]  # a vertex on the circle ends two edges


def test_involute_function_published_values():
    # inv(20 deg) = 0.014904, inv(25 deg) = 0.029975 (standard involute-function tables)
    assert float(inv.involute(math.radians(20))) == pytest.approx(0.0149044, abs=1e-7)
    assert float(inv.involute(math.radians(25))) == pytest.approx(0.0299753, abs=1e-7)


@pytest.mark.parametrize("m,z,x,b", [(2.0, 20, 0.0, 0.0), (1.5, 31, 0.0, 0.15), (1.0, 12, 5 / 17, 0.1),
                                     (2.5, 9, 8 / 17, 0.2), (1.25, 60, -0.3, 0.15)])
def test_pitch_thickness_and_flank_are_the_closed_form(m, z, x, b):
    g = inv.SpurGear(m, z, shift=x, backlash=b)
    r, rb = m * z / 2, m * z * math.cos(A20) / 2
    assert g.pitch_radius == pytest.approx(r) and g.base_radius == pytest.approx(rb, rel=1e-14)
    xy = g.outline()
    # thickness on the pitch circle, measured on the polygon: crossings pair up as tooth flanks
    ang = circle_crossings(xy, r)
    phase = 0.0  # tooth 0 is centred on angle 0: rotate so a space straddles the seam of arctan2
    ang = np.sort(np.mod(ang + math.pi / z, 2 * math.pi))
    ang = ang[np.concatenate([[True], np.diff(ang) > 1e-9])]
    assert len(ang) == 2 * z
    widths = (ang[1::2] - ang[0::2]) * r
    s = m * (math.pi / 2 + 2 * x * math.tan(A20)) - b
    np.testing.assert_allclose(widths, s, atol=1e-9)
    # every outline point between the form circle and the tip lies on the involute of the base circle
    R, th = polar(xy)
    k = np.rint((th - phase) / (2 * math.pi / z))
    psi = np.abs(th - phase - k * 2 * math.pi / z)
    flank = (R > g.form_radius() + 1e-6) & (R < g.tip_radius - 1e-6)
    alpha_r = np.arccos(rb / R[flank])
    expect = s / (2 * r) + (math.tan(A20) - A20) - (np.tan(alpha_r) - alpha_r)
    assert flank.sum() > 10 * z
    np.testing.assert_allclose(psi[flank], expect, atol=1e-12)
    # bounded by root and tip circles, closed and simple
    assert R.min() == pytest.approx(r - m * (1.25 - x), abs=1e-9)
    assert R.max() == pytest.approx(r + m * (1 + x), abs=1e-9)
    poly = shapely.Polygon(xy)
    assert poly.is_valid and poly.exterior.is_simple


def test_small_gears_get_the_shift_that_avoids_undercut():
    assert inv.min_teeth_without_undercut(A20) == 17
    assert inv.undercut_shift(17) == 0 and inv.undercut_shift(40) == 0
    assert inv.undercut_shift(10) == pytest.approx(7 / 17)
    assert inv.SpurGear(2.0, 10).undercut and not inv.SpurGear(2.0, 10, shift=7 / 17).undercut
    # the unshifted 10-tooth gear is undercut: just above the base circle its flank lies inside
    # the involute (the rack's tip has cut it away); the shifted one keeps the involute there
    m, z = 2.0, 10
    r, rb = m * z / 2, m * z * math.cos(A20) / 2
    for x, cut in ((0.0, True), (7 / 17, False)):
        R, psi = inv.SpurGear(m, z, shift=x, backlash=0.0).tooth(n_flank=96)
        near = (R > rb) & (R < rb + 0.05) & (psi < 0)
        a_r = np.arccos(rb / R[near])
        involute_half = (m * (math.pi / 2 + 2 * x * math.tan(A20))) / (2 * r) + math.tan(A20) - A20 - (np.tan(a_r) - a_r)
        gap = involute_half - np.abs(psi[near])
        assert near.any() and ((gap.min() > 5e-4) if cut else (np.abs(gap).max() < 1e-9))
    x1, x2 = inv.pair_shifts(10, 40)
    assert x1 == pytest.approx(7 / 17) and x1 + x2 == 0
    with pytest.raises(GearError, match="undercut"):
        inv.pair_shifts(10, 20)
    with pytest.raises(GearError, match="pointed"):
        inv.SpurGear(2.0, 8, shift=0.9)


def test_contact_ratio_of_a_standard_pair():
    # 20/20 teeth, 20 deg, standard addendum: eps = (2 sqrt(11^2 - (10 cos a)^2) - 20 sin a) / (pi cos a)
    eps = (2 * math.sqrt(11 ** 2 - (10 * math.cos(A20)) ** 2) - 20 * math.sin(A20)) / (math.pi * math.cos(A20))
    g = inv.SpurGear(1.0, 20)
    assert inv.contact_ratio(g, g) == pytest.approx(eps, rel=1e-12)
    assert eps == pytest.approx(1.557, abs=1e-3)
    assert inv.center_distance(1.5, 20, 30) == 37.5


@pytest.mark.parametrize("z1,z2", [(17, 34), (12, 40), (25, 25)])
def test_a_pair_at_the_centre_distance_turns_without_overlap_and_touches(z1, z2):
    m = 2.0
    x1, x2 = inv.pair_shifts(z1, z2)
    g1 = inv.SpurGear(m, z1, shift=x1, backlash=0.1)
    g2 = inv.SpurGear(m, z2, shift=x2, backlash=0.1)
    a = m * (z1 + z2) / 2
    tight1, tight2 = inv.SpurGear(m, z1, shift=x1, backlash=0.0), inv.SpurGear(m, z2, shift=x2, backlash=0.0)
    for th in np.linspace(0, 2 * math.pi / z1, 7):
        # gear 2's space faces gear 1's tooth on the line of centres at th = 0; it turns at -z1/z2
        th2 = math.pi + math.pi / z2 - th * z1 / z2
        p1 = shapely.Polygon(g1.outline(phase=th))
        p2 = shapely.Polygon(g2.outline(phase=th2, center=(a, 0)))
        assert p1.intersection(p2).area < 1e-6
        q1 = shapely.Polygon(tight1.outline(phase=th))
        q2 = shapely.Polygon(tight2.outline(phase=th2, center=(a, 0)))
        assert q1.distance(q2) < 0.02 and q1.intersection(q2).area < 1e-3  # zero backlash: in contact


def test_teeth_for_a_ratio_and_an_idler():
    z1, z2, m = inv.teeth_for_ratio(Fraction(3, 2), 75.0, module=1.5)
    assert Fraction(z2, z1) == Fraction(3, 2) and m * (z1 + z2) / 2 == 75.0 and min(z1, z2) >= 17
    z1, z2, m = inv.teeth_for_ratio(2, 60.0)
    assert z2 == 2 * z1 and m * (z1 + z2) / 2 == pytest.approx(60.0) and m >= inv.MIN_MODULE
    with pytest.raises(GearError, match="nearest is"):
        inv.teeth_for_ratio(Fraction(3, 2), 76.0, module=1.5)
    # an idler between two gears: every pitch circle tangent, the outer gears' tips clear
    c1, c2, m = np.array([0.0, 0.0]), np.array([70.0, 10.0]), 1.5
    z3 = inv.idler_teeth(c1, 20, c2, 30, m)
    r1, r2, r3 = m * 10, m * 15, m * z3 / 2
    for side in (1, -1):
        c3 = inv.idler_position(c1, r1, c2, r2, r3, side)
        assert np.hypot(*(c3 - c1)) == pytest.approx(r1 + r3, abs=1e-9)
        assert np.hypot(*(c3 - c2)) == pytest.approx(r2 + r3, abs=1e-9)
        u, v = c2 - c1, c3 - c1
        assert np.sign(u[0] * v[1] - u[1] * v[0]) == side
    # brute force: one tooth fewer cannot reach both (or is under the minimum)
    d = np.hypot(*(c2 - c1))
    assert z3 == 17 or r1 + r2 + m * (z3 - 1) <= d
    with pytest.raises(GearError, match="overlap"):
        inv.idler_teeth(c1, 20, np.array([40.0, 0.0]), 30, m)
