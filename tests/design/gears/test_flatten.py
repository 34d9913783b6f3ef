"""The torque-flattening pair (mechhw.design.gears.flatten) against closed forms.

The load is the weighted crank written down by hand: a 1 kg point at r = 50 mm on a crank,
M = m r^2, M' = 0, G(q) = m g r cos q. At constant speed the motor peak is m g r. Any pair
turns the crank through one cycle per motor turn, so int |tau_m| du = int |tau_load| ds: the
peak can never fall below (2 / pi) m g r when the inertia is negligible (low speed).
"""

import math

import numpy as np
import pytest

from mechhw.design.gears import flatten as fl
from mechhw.design.gears.noncircular import NoncircularPair
from mechhw.errors import ProfileError

MASS, R, GRAV = 1.0, 0.05, 9.81


def weighted_crank(T=360):
    s = np.arange(T) / T
    return fl.crank_load(s, np.full(T, MASS * R * R), np.zeros(T), MASS * GRAV * R * np.cos(2 * np.pi * s))


def test_constant_speed_torque_is_the_closed_form():
    load = weighted_crank()
    s = np.linspace(0, 1, 97)
    tau = load.motor_torque(s, np.ones_like(s), np.zeros_like(s), 0.5)
    assert np.allclose(tau, MASS * GRAV * R * np.cos(2 * np.pi * s), atol=1e-7)


def test_motor_torque_of_a_known_motion():
    # F(u) = u + b sin(2 pi u) / (2 pi): q = 2 pi F, q' = 2 pi F' nu, q'' = 2 pi F'' nu^2;
    # tau_m = F' (m r^2 q'' + m g r cos q) by hand
    load, nu, b = weighted_crank(720), 1.5, 0.3
    u = np.linspace(0, 1, 41)
    F = u + b * np.sin(2 * np.pi * u) / (2 * np.pi)
    d1 = 1 + b * np.cos(2 * np.pi * u)
    d2 = -2 * np.pi * b * np.sin(2 * np.pi * u)
    want = d1 * (MASS * R * R * 2 * np.pi * d2 * nu ** 2 + MASS * GRAV * R * np.cos(2 * np.pi * F))
    assert np.allclose(load.motor_torque(F, d1, d2, nu), want, atol=2e-6)


def test_torque_partials_match_differences():
    load = weighted_crank()
    rng = np.random.default_rng(1)
    s, d1, d2 = rng.uniform(0, 1, 50), rng.uniform(0.5, 2, 50), rng.uniform(-3, 3, 50)
    _, p = load.motor_torque(s, d1, d2, 1.0, grad=True)
    h = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        fd = (load.motor_torque(s + e[0], d1 + e[1], d2 + e[2], 1.0)
              - load.motor_torque(s - e[0], d1 - e[1], d2 - e[2], 1.0)) / (2 * h)
        assert np.allclose(fd, p[:, k], atol=1e-7)


def test_curvature_agrees_with_the_pitch_curves():
    basis = fl.SplineBasis(12, np.linspace(0.01, 0.99, 77))
    y = 0.01 * np.sin(np.arange(1, 12) * 1.3)
    _, d1, d2, d3 = basis.jet(y)
    pair = NoncircularPair(basis.profile(y), 40.0)
    for gear, (D, S) in zip((1, 2), fl.curvature_terms(40.0, d1, d2, d3)):
        assert np.allclose(S.v ** 1.5 / D.v, pair.curvature_radius(gear, basis.u), rtol=1e-9)


def test_spline_basis_is_the_profile_the_file_gets():
    basis = fl.SplineBasis(10, np.linspace(0, 1, 51))
    y = 0.02 * np.cos(np.arange(1, 10))
    F, d1, d2, _ = basis.jet(y)
    prof = basis.profile(y)
    assert np.allclose(F, prof(basis.u), atol=1e-12)
    assert np.allclose(d1, prof.derivative(basis.u), atol=1e-10)
    assert np.allclose(d2, prof.derivative(basis.u, 2), atol=1e-8)


def test_flattened_peak_between_the_bound_and_constant_speed():
    load = weighted_crank()
    res = fl.flatten(load, 0.05, 48.0, 1.5, knots=16)  # 3 rpm: inertia negligible
    mgr = MASS * GRAV * R
    assert res.peak_before == pytest.approx(mgr, rel=1e-3)
    assert res.peak_after < 0.8 * mgr
    assert res.peak_after >= 2 / math.pi * mgr * (1 - 1e-3)
    # the same average speed: one crank cycle per motor turn, and a pair that prints
    assert res.profile(1.0) == pytest.approx(1.0, abs=1e-12) and res.profile(0.0) == pytest.approx(0.0, abs=1e-12)
    pair = NoncircularPair(res.profile, 48.0)
    pair.fit_teeth(module=1.5)  # raises ProfileError if any rule of the pair is broken


def test_a_distance_too_small_is_refused_by_name():
    with pytest.raises(ProfileError) as e:
        fl.printable_limits(12.0, 1.5)
    assert e.value.constraint == "distance"


def test_plate_mass_properties_of_a_disc_and_a_rectangle():
    th = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    disc = np.stack([3 + 10 * np.cos(th), -2 + 10 * np.sin(th)], -1)
    m, c, j = fl.pair_mass_properties(disc, 2.0, 1e-6)
    area = math.pi * 100
    assert m == pytest.approx(2e-6 * area, rel=1e-5)
    assert np.allclose(c, [3, -2], atol=1e-9)
    assert j == pytest.approx(0.5 * m * 100, rel=1e-5)
    rect = np.array([[0, 0], [4, 0], [4, 2], [0, 2]], float)[::-1]  # clockwise on purpose
    m, c, j = fl.pair_mass_properties(rect, 1.0, 1.0)
    assert (m, *c) == pytest.approx((8.0, 2.0, 1.0))
    assert j == pytest.approx(8.0 * (16 + 4) / 12)
