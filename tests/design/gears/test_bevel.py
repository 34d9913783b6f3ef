"""Bevel pairs against closed form: cone angles, cone distance, touching pitch circles, rolling."""

import math

import numpy as np
import pytest

from mechhw.design.gears.bevel import BevelPair
from mechhw.errors import GearError


def test_right_angle_pair_closed_form():
    p = BevelPair.from_axes([0, 0, 30], [0, 0, 1], [40, 0, 0], [1, 0, 0], 20, 40, 1.5)
    d1, d2 = p.cone_angles
    assert math.tan(d1) == pytest.approx(20 / 40) and d1 + d2 == pytest.approx(math.pi / 2)
    assert p.cone_distance == pytest.approx(1.5 / 2 * math.hypot(20, 40))
    np.testing.assert_allclose(p.apex, 0, atol=1e-12)
    zv = p.virtual_teeth()
    assert zv[0] == pytest.approx(20 / math.cos(d1)) and zv[1] == pytest.approx(40 / math.cos(d2))
    assert p.back_cone_gear(0).teeth == round(zv[0])
    assert p.ratio == -0.5


@pytest.mark.parametrize("shaft_deg,z1,z2", [(90, 20, 40), (60, 17, 30), (120, 25, 18)])
def test_pitch_circles_touch_and_roll(shaft_deg, z1, z2):
    s = math.radians(shaft_deg)
    u1, u2 = np.array([0, 0, 1.0]), np.array([math.sin(s), 0, math.cos(s)])
    p = BevelPair.from_axes(10 * u1 + [5, 5, 5], u1, 50 * u2 + [5, 5, 5], u2, z1, z2, 2.0)
    assert p.shaft_angle == pytest.approx(s)
    r1, r2 = 2.0 * z1 / 2, 2.0 * z2 / 2
    c1, c2 = p.pitch_circle_centres()
    P = p.apex + p.cone_distance * p.contact_generator()  # the common point of the pitch circles
    for c, u, r in ((c1, u1, r1), (c2, u2, r2)):
        assert np.linalg.norm(P - c) == pytest.approx(r, rel=1e-12)
        assert (P - c) @ u == pytest.approx(0, abs=1e-9)
    # rolling without slip: both gears move the contact point at the same velocity
    w1 = 1.0
    w2 = p.ratio * w1
    v1 = np.cross(w1 * u1, P - p.apex)
    v2 = np.cross(w2 * u2, P - p.apex)
    np.testing.assert_allclose(v1, v2, atol=1e-9)


def test_bad_axes_and_face_width():
    with pytest.raises(GearError, match="do not intersect"):
        BevelPair.from_axes([0, 0, 0], [0, 0, 1], [40, 5, 0], [1, 0, 0], 20, 20, 1.5)
    with pytest.raises(GearError, match="parallel"):
        BevelPair.from_axes([0, 0, 0], [0, 0, 1], [40, 0, 0], [0, 0, 1], 20, 20, 1.5)
    with pytest.raises(GearError, match="R/3"):
        BevelPair.from_axes([0, 0, 10], [0, 0, 1], [10, 0, 0], [1, 0, 0], 20, 20, 1.5, face_width=20)
