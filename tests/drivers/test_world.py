"""The MuJoCo crank plant against closed forms, on hand-written MJCF (no design code)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from mechhw.drivers.sim.world import World  # noqa: E402
from mechhw.errors import InputError  # noqa: E402

M, R, G = 0.2, 0.05, 9.81  # kg, m, m/s^2: a point mass on a massless crank arm


def pendulum(gravity: float = G, extra: str = "") -> str:
    """A crank of radius R with mass M at its end, hinged about z; phase 0 along +x."""
    return f"""
<mujoco>
  <option timestep="5e-4" gravity="0 {-gravity} 0" integrator="implicitfast"/>
  <worldbody>
    <body name="crank">
      <joint name="crank" type="hinge" axis="0 0 1"/>
      <inertial pos="{R} 0 0" mass="{M}" diaginertia="1e-12 1e-12 1e-12"/>
    </body>
    {extra}
  </worldbody>
</mujoco>"""


def test_required_torque_is_m_g_r_cos_theta():
    w = World(pendulum(), "crank")
    ph, tau = w.required_torque(30.0, steps=72)
    np.testing.assert_allclose(tau, M * G * R * np.cos(2 * np.pi * ph), atol=1e-9)


def test_constant_torque_spins_up_as_tau_over_I():
    """No gravity: theta = tau t^2 / (2 m r^2), omega = tau t / (m r^2)."""
    w = World(pendulum(gravity=0.0), "crank")
    w.attach(0.0, 0.0, 0.0)
    tau, I = 1e-3, M * R * R + 1e-12  # point mass + its tiny own inertia
    for _ in range(1000):
        w.step(5e-4, tau)
    t = 0.5
    assert w.time == pytest.approx(t)
    assert w.q == pytest.approx(tau * t * t / (2 * I), rel=2e-3)
    assert w.w == pytest.approx(tau * t / I, rel=1e-9)


def test_released_from_horizontal_reaches_sqrt_2g_over_r_at_the_bottom():
    """Energy conservation: m g r = 1/2 m r^2 omega^2 at theta = -90 deg."""
    w = World(pendulum(), "crank", timestep=1e-4)
    w.attach(0.0, 0.0, 0.0)
    speeds = []
    while w.q > -math.pi / 2:
        w.step(1e-4, 0.0)
        speeds.append(w.w)
    assert abs(speeds[-1]) == pytest.approx(math.sqrt(2 * G / R), rel=2e-3)


def test_motor_damping_gives_terminal_speed_drive_over_damping():
    w = World(pendulum(gravity=0.0), "crank")
    w.attach(1e-5, 0.0, 0.0)
    for _ in range(400):
        w.step(5e-3, 2e-3, damping_Nms=1e-3)  # time constant (I + J) / b = 0.51 s; 2 s run
    assert w.w == pytest.approx(2.0, rel=0.03)


@pytest.mark.parametrize("rpm", [20.0, -20.0])
def test_coulomb_friction_adds_c_sign_w(rpm):
    c = 0.01
    plain = World(pendulum(), "crank")
    rough = World(pendulum(), "crank", coulomb_friction_Nm=c)
    _, p0, _, t0 = plain.track(rpm, 1.0)
    _, p1, _, t1 = rough.track(rpm, 1.0)
    np.testing.assert_allclose(p0, p1, atol=1e-6)
    np.testing.assert_allclose((t1 - t0)[100:], c * np.sign(rpm), rtol=1e-3)
    _, req0 = plain.required_torque(rpm, 36)
    _, req1 = rough.required_torque(rpm, 36)
    np.testing.assert_allclose(req1 - req0, c * np.sign(rpm), atol=1e-12)


def test_viscous_friction_adds_b_w():
    b, rpm = 2e-3, 30.0
    plain = World(pendulum(), "crank")
    visc = World(pendulum(), "crank", viscous_friction_Nm_s=b)
    _, _, _, t0 = plain.track(rpm, 1.0)
    _, _, sp, t1 = visc.track(rpm, 1.0)
    np.testing.assert_allclose((t1 - t0)[100:], b * 2 * np.pi * sp[100:], rtol=1e-3)


def test_binding_torque_appears_within_its_phase_window_only():
    bind = {"phase": 0.3, "width": 0.05, "torque_Nm": 0.02}
    plain = World(pendulum(), "crank")
    bound = World(pendulum(), "crank", binding=[bind])
    _, ph, _, t0 = plain.track(30.0, 1.9)  # 0.95 rev from phase 0
    _, _, _, t1 = bound.track(30.0, 1.9)
    extra = t1 - t0
    off = np.abs((ph - 0.3 + 0.5) % 1.0 - 0.5)
    inside, outside = off < 0.025 - 1e-3, off > 0.025 + 1e-3
    assert inside.sum() > 100 and outside.sum() > 1000
    np.testing.assert_allclose(extra[inside], 0.02, rtol=1e-3)
    assert np.max(np.abs(extra[outside])) < 1e-5
    peak = ph[np.argmax(extra)]
    assert abs(peak - 0.3) < 0.025


def test_backlash_is_lost_motion_on_reversal():
    """A free crank with dry friction stays put while the rotor crosses the gap.

    Friction 0.2 N m on I = 5e-4 kg m^2 stops the crank from 10 rpm within
    w^2 I / (2 c) = 1.4e-3 rad (0.08 deg) once the rotor lets go of it.
    """
    b_deg = 2.0
    w = World(pendulum(gravity=0.0), "crank", backlash_deg=b_deg, coulomb_friction_Nm=0.2)
    w.track(10.0, 0.5)
    fwd = w.q - w.crank_q  # rotor ahead by half the gap
    assert math.degrees(fwd) == pytest.approx(b_deg / 2, abs=0.01)
    crank_before, rotor_before = w.crank_q, w.q
    w.track(-10.0, 0.02)  # 1.2 deg back: inside the gap
    assert math.degrees(rotor_before - w.q) == pytest.approx(1.2, abs=0.01)
    assert abs(math.degrees(w.crank_q - crank_before)) < 0.09
    w.track(-10.0, 0.5)
    rev = w.q - w.crank_q
    assert math.degrees(fwd - rev) == pytest.approx(b_deg, abs=0.01)


def test_same_seed_same_run_other_seed_other_run():
    def run(seed):
        w = World(pendulum(), "crank", torque_noise_Nm=1e-3, seed=seed)
        w.attach(0.0, 0.0, 0.0)
        out = []
        for _ in range(200):
            w.step(1e-3, 0.0)
            out.append((w.q, w.w))
        return np.array(out)

    a, b, c = run(1), run(1), run(2)
    assert np.array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1e-6


def test_steps_at_least_1khz():
    w = World(pendulum(), "crank", timestep=5e-3)
    assert w.max_dt <= 1e-3
    w.attach(0.0, 0.0, 0.0)
    w.step(0.01, 0.0)
    assert w.model.opt.timestep <= 1e-3


def test_implements_the_crank_plant_protocol():
    from mechhw.drivers.sim import plant

    assert isinstance(World(pendulum(), "crank"), plant.CrankPlant)


def test_bad_input_names_the_field():
    with pytest.raises(InputError, match="crank_joint"):
        World(pendulum(), "nope")
    with pytest.raises(InputError, match="coulomb_friction_Nm"):
        World(pendulum(), "crank", coulomb_friction_Nm=-1.0)
    with pytest.raises(InputError, match=r"binding\[0\]"):
        World(pendulum(), "crank", binding=[{"phase": 0.1, "width": 0.0, "torque_Nm": 1.0}])
    with pytest.raises(InputError, match=r"binding\[1\]"):
        World(pendulum(), "crank", binding=[{"phase": 0.1, "width": 0.1, "torque_Nm": 1.0}, {"phase": 0.1}])
    with pytest.raises(InputError, match="xml"):
        World("<mujoco", "crank")


def test_simulated_servo_turns_the_world_and_feels_its_load():
    """Velocity mode at 30 rpm on the MuJoCo pendulum: the speed holds and the servo's
    torque follows m g r cos(theta) + (m r^2 + J_motor) alpha (no gearbox friction)."""
    from mechhw.drivers.sim.motor import Friction
    from mechhw.drivers.sim.servo import ServoParams, ServoSim

    world = World(pendulum(), "crank")
    s = ServoSim("XM430-W350", plant=world, params=ServoParams(friction=Friction(0.0, 0.0)))
    for name, v in (("Operating Mode", 1), ("Torque Enable", 1), ("Goal Velocity", 131)):  # 30.0 rpm
        it = s.model.item(name)
        assert s.write(it.addr, it.encode(v), s.t) == 0
    s.advance(1.0)
    th, tau, acc = [], [], []
    for k in range(1, 1001):  # 2 s: one turn at 30 rpm, sampled every 2 ms
        s.advance(1.0 + 2e-3 * k)
        th.append(world.crank_q)
        tau.append(s.tau)
        acc.append(world.data.qacc[world.crank_dof])
    th, tau, acc = map(np.array, (th, tau, acc))
    assert np.ptp(th) == pytest.approx(2 * np.pi, rel=0.01)  # a full turn
    expect = M * G * R * np.cos(th) + (M * R * R + s.motor.J) * acc
    assert np.max(np.abs(tau - expect)) < 0.01 * M * G * R  # measured 0.16 %
    assert np.corrcoef(tau, M * G * R * np.cos(th))[0, 1] > 0.999
