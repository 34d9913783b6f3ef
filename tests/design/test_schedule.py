"""Crank schedules: constant, timing profile, torque-limited; the 1-DOF dynamics they use."""

import numpy as np
import pytest

from mechhw.design import mechanisms
from mechhw.design import schedule as sc
from mechhw.design.dynamics import driver_torque, generalized
from mechhw.design.solver import simulate
from mechhw.design.gears.noncircular import PhaseProfile


@pytest.fixture(scope="module")
def jansen():
    t = mechanisms.get("jansen")
    return simulate(t.build(t.default), steps=360)


def test_generalized_dynamics_reproduce_constant_speed_torque(jansen):
    M, dM, G = generalized(jansen)
    w = 2 * np.pi * 40 / 60
    np.testing.assert_allclose(0.5 * dM * w * w + G, driver_torque(jansen, 40), atol=1e-12)
    # M' is the derivative of M along the cycle (central differences on a fine cycle)
    t = mechanisms.get("jansen")
    fine = simulate(t.build(t.default), steps=2880)
    Mf, dMf, _ = generalized(fine)
    np.testing.assert_allclose(np.gradient(Mf, 2 * np.pi / 2880)[3:-3], dMf[3:-3], atol=1e-3 * np.abs(dMf).max())


def test_constant_schedule_ramps_cruises_and_lands():
    s = sc.constant(30, cycles=2.5, accel_rps2=1.5, dt=0.001)
    assert s.phase[0] == 0 and abs(s.phase[-1] - 2.5) < 1e-12
    assert abs(s.velocity_rps.max() - 0.5) < 1e-3 and abs(s.velocity_rps[0]) < 2e-3 and abs(s.velocity_rps[-1]) < 2e-3
    acc = np.gradient(s.velocity_rps, s.time_s)
    assert np.abs(acc[2:-2]).max() <= 1.5 * 1.01
    # trapezoid duration: cruise distance / v + two ramps of v / a
    assert abs(s.duration - ((2.5 - 0.5**2 / 1.5) / 0.5 + 2 * 0.5 / 1.5)) < 2e-3


def test_short_move_is_a_triangle():
    s = sc.constant(600, cycles=0.2, accel_rps2=2.0, dt=0.001)
    assert abs(s.phase[-1] - 0.2) < 1e-12 and s.velocity_rps.max() < 10
    assert abs(s.duration - 2 * np.sqrt(0.2 / 2.0)) < 2e-3


def test_timing_schedule_plays_the_profile():
    f = PhaseProfile([0.25, 0.5, 0.75], [0.12, 0.5, 0.88])
    base = sc.constant(20, cycles=2, accel_rps2=2.0, dt=0.002)
    s = sc.timing(f, 20, cycles=2, accel_rps2=2.0, dt=0.002)
    np.testing.assert_allclose(s.phase, f(base.phase), atol=1e-12)
    assert abs(s.phase[-1] - 2.0) < 1e-12
    # the crank is slow where f' < 1 and fast where f' > 1 at cruise
    cruise = (base.velocity_rps > 0.999 * base.velocity_rps.max())
    ratio = s.velocity_rps[cruise] / base.velocity_rps[cruise]
    np.testing.assert_allclose(ratio, f.derivative(base.phase[cruise]), atol=0.02)


def test_torque_limited_respects_the_motor_and_beats_constant_speed(jansen):
    lim = sc.MotorLimits(stall_torque_Nm=0.02, no_load_rps=3.0)
    margin = 0.8
    s = sc.torque_limited(jansen, lim, cycles=3, margin=margin, dt=0.002)
    assert s.phase[0] == 0 and abs(s.phase[-1] - 3) < 1e-9
    excess = np.abs(s.torque_Nm) - margin * lim.torque_at(s.velocity_rps)
    assert excess.max() <= 0.1 * margin * lim.stall_torque_Nm  # discretisation of the bang-bang profile
    # the fastest constant-rpm trapezoid (same accel as the torque-limited start) that stays inside
    best = None
    for rpm in np.arange(10, 180, 5):
        c = sc.constant(rpm, cycles=3, accel_rps2=2.0, dt=0.002, traj=jansen)
        if np.all(np.abs(c.torque_Nm) <= margin * lim.torque_at(c.velocity_rps)):
            best = c
    assert best is not None and s.duration < best.duration


def test_too_weak_a_motor_is_refused(jansen):
    G = generalized(jansen)[2]
    with pytest.raises(sc.MotorTooWeak, match="cannot turn the crank past phase"):
        sc.torque_limited(jansen, sc.MotorLimits(0.5 * np.abs(G).max(), 2.0), margin=1.0)


def test_profile_is_smooth_across_the_seam_and_periodic():
    f = PhaseProfile([0.2, 0.45, 0.7, 0.9], [0.1, 0.4, 0.8, 0.93])
    np.testing.assert_allclose(f([0.0, 1.0, 2.0]), [0.0, 1.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(f.derivative(np.array([0.0])), f.derivative(np.array([1.0 - 1e-12])), rtol=1e-6)
    np.testing.assert_allclose(f.derivative(np.array([0.0]), 2), f.derivative(np.array([1.0 - 1e-12]), 2), rtol=1e-5)
    np.testing.assert_allclose(f([0.2, 0.45, 0.7, 0.9]), [0.1, 0.4, 0.8, 0.93], atol=1e-12)
    u = np.linspace(0, 3, 50)
    np.testing.assert_allclose(f.inverse(f(u)), u, atol=1e-12)
    r1, r2 = f.pitch_radii(30.0, u)
    np.testing.assert_allclose(r1 + r2, 30.0)
    np.testing.assert_allclose(r1 / r2, f.derivative(u))


def test_profile_that_turns_back_is_refused():
    with pytest.raises(ValueError, match="must increase"):
        PhaseProfile([0.3, 0.35], [0.5, 0.2])


def test_profile_drives_a_phase_connection():
    """A Phase connection with the profile makes the follower's phase f(input phase)."""
    from mechhw.design.assembly import Assembly, Component, Driver, Fixed, Marker, Phase, PointRef

    f = PhaseProfile([0.25, 0.5, 0.75], [0.15, 0.5, 0.85])
    asm = Assembly("pair", [Component("g1", {"O": [0, 0, 0]}), Component("g2", {"O": [0, 0, 0], "P": [10, 0, 0]}, position=[30, 0, 0])],
                   [Fixed("g1", free_phase=True), Fixed("g2", free_phase=True), Driver("g1"),
                    Phase("g2", "g1", profile=f.radians)], [Marker("P", PointRef("g2", "P"))])
    tr = simulate(asm, steps=100)
    np.testing.assert_allclose(tr.state("g2")[:, 5], 2 * np.pi * f(tr.phases), atol=1e-9)
