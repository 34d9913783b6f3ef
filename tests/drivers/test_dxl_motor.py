"""Servo physics against closed form, stepping simulated time (no sleeping, no I/O)."""

import math


import pytest

from mechhw.drivers.dynamixel import protocol as P
from mechhw.drivers.sim.motor import TWO_PI, DCMotor, Friction, Profile, Thermal, constant_load, load_from_table
from mechhw.drivers.dynamixel.table import XL430_W250, XM430_W350
from mechhw.drivers.sim.servo import HW_OVERHEAT, HW_OVERLOAD, ServoParams, ServoSim

VEL_UNIT_RPS = 0.229 / 60.0


def make(model="XM430-W350", load=None, ratio=1.0, friction=(0.0, 0.0), **params):
    p = ServoParams(friction=Friction(*friction), **params)
    return ServoSim(model, plant=load, ratio=ratio, params=p)


def put(s: ServoSim, name: str, value: int) -> None:
    it = s.model.item(name)
    assert s.write(it.addr, it.encode(value), s.t) == 0, name


def run(s: ServoSim, seconds: float) -> None:
    s.advance(s.t + seconds)


def rpm(s: ServoSim) -> float:
    return s.w * 60.0 / TWO_PI


def test_motor_constants_reproduce_the_datasheet():
    m = DCMotor.from_spec(XM430_W350.spec)
    assert m.stall_torque(12.0) == pytest.approx(4.1)
    assert m.no_load_speed(12.0) * 60 / TWO_PI == pytest.approx(46.0)
    assert m.Kt == pytest.approx(4.1 / 2.3)  # ≈ 1.78 N m/A, HARDWARE.md's ≈ 1.8


@pytest.mark.parametrize("pwm,volts", [(885, 12.0), (442, 12.0 * 442 / 885)])
def test_no_load_speed_at_voltage(pwm, volts):
    s = make()
    put(s, "Operating Mode", 16)
    put(s, "Torque Enable", 1)
    put(s, "Goal PWM", pwm)
    run(s, 0.5)  # mechanical time constant J R / (Kt Ke) ≈ 15 ms
    expected_rpm = volts / s.motor.Ke * 60 / TWO_PI  # = 46 rpm x V / 12 V
    assert rpm(s) == pytest.approx(expected_rpm, rel=1e-3)
    assert s.get("Present Velocity") * 0.229 == pytest.approx(expected_rpm, abs=0.229)
    assert abs(s.I) < 1e-3  # no load, no friction: no current


def test_stall_torque_and_current():
    # a stiff spring at the crank holds the shaft near zero: all of V drives current
    spring = lambda phase, speed: 1000.0 * phase  # N m per rev
    s = make(load=spring, overload_time_s=100.0)
    put(s, "Operating Mode", 16)
    put(s, "Torque Enable", 1)
    put(s, "Goal PWM", 885)
    run(s, 1.0)
    assert abs(s.w) < 1e-3
    assert s.tau == pytest.approx(4.1, rel=1e-3)
    assert s.I == pytest.approx(2.3, rel=1e-3)
    assert s.get("Present Current") * 0.00269 == pytest.approx(2.3, abs=0.003)


def test_constant_load_torque_and_energy_balance():
    tau_crank = 2.0  # N m at the crank, through a 2:1 reduction -> 1 N m at the servo
    s = make(load=constant_load(tau_crank), ratio=2.0, overload_time_s=100.0)
    put(s, "Operating Mode", 16)
    put(s, "Torque Enable", 1)
    put(s, "Goal PWM", 664)
    run(s, 1.0)
    m, V = s.motor, 12.0 * 664 / 885
    tau_shaft = tau_crank / 2.0
    assert s.w == pytest.approx((V - m.R * tau_shaft / m.Kt) / m.Ke, rel=1e-4)
    assert s.tau == pytest.approx(tau_shaft, rel=1e-4)  # torque balance at steady speed
    p_in = s.V * s.I
    # copper loss + mechanical output + gearbox loss (Kt < Ke: efficiency 4.1/2.3 / (12/46 rpm) ≈ 0.72)
    assert m.gear_efficiency == pytest.approx((4.1 / 2.3) / (12.0 / (46.0 * TWO_PI / 60.0)))
    assert p_in == pytest.approx(s.I**2 * m.R + s.tau * s.w / m.gear_efficiency, rel=1e-6)
    assert s.tau * s.w == pytest.approx(tau_crank * s.w / 2.0, rel=1e-4)  # = power into the crank


def test_velocity_step_settles_at_goal():
    s = make(friction=(0.02, 0.01), load=constant_load(0.5))
    put(s, "Operating Mode", 1)
    put(s, "Torque Enable", 1)
    put(s, "Goal Velocity", 150)  # 34.35 rpm
    run(s, 0.3)
    assert s.w / TWO_PI == pytest.approx(150 * VEL_UNIT_RPS, rel=2e-3)
    assert abs(s.get("Present Velocity") - 150) <= 1
    assert s.get("Moving") == 1


def test_velocity_profile_ramps_at_profile_acceleration():
    s = make()
    put(s, "Operating Mode", 1)
    put(s, "Profile Acceleration", 10)  # 10 x 214.577 rev/min^2
    put(s, "Torque Enable", 1)
    put(s, "Goal Velocity", 100)
    a = 10 * 214.577 / 3600.0  # rev/s^2
    run(s, 0.25)
    assert s.profile.v / TWO_PI == pytest.approx(a * 0.25, rel=0.01)
    assert s.get("Moving Status") & 0x02  # profile in progress
    run(s, 1.0)
    assert s.get("Present Velocity") == pytest.approx(100, abs=1)
    assert not s.get("Moving Status") & 0x02


def test_position_mode_reaches_goal_and_reports_in_position():
    s = make(friction=(0.01, 0.0))
    put(s, "Operating Mode", 4)  # extended: goal beyond one turn
    put(s, "Profile Velocity", 100)
    put(s, "Profile Acceleration", 20)
    put(s, "Torque Enable", 1)
    put(s, "Goal Position", 6000)  # 1.46 rev at 0.38 rev/s: ≈ 3.9 s
    run(s, 5.0)
    assert abs(s.get("Present Position") - 6000) <= 4
    assert s.get("Moving Status") & 0x01
    assert s.get("Moving") == 0


def test_overload_trips_after_sustained_torque():
    s = make(load=constant_load(5.0), overload_time_s=0.3)  # more than stall torque
    put(s, "Operating Mode", 1)
    put(s, "Torque Enable", 1)
    put(s, "Goal Velocity", 100)
    run(s, 0.25)
    assert s.hw_error == 0 and s.torque_on
    run(s, 0.3)
    assert s.hw_error & HW_OVERLOAD
    assert not s.torque_on
    assert s.error_byte() & P.ERR_ALERT
    put(s, "Torque Enable", 1)  # ignored: only REBOOT re-enables
    assert not s.torque_on
    s.reboot(s.t)
    assert s.hw_error == 0
    put(s, "Torque Enable", 1)
    assert s.torque_on


def test_thermal_model_matches_first_order_solution():
    th = Thermal(ambient_C=25.0, R_th=6.0, C_th=50.0, T=25.0)
    for _ in range(60000):
        th.step(0.001, 10.0)  # 60 s at 10 W
    tau = 6.0 * 50.0
    assert th.T == pytest.approx(25.0 + 10.0 * 6.0 * (1 - math.exp(-60.0 / tau)), rel=1e-3)


def test_overheat_shuts_down():
    s = make(load=lambda ph, sp: 1000.0 * ph, overload_time_s=1e9)
    put(s, "Temperature Limit", 30)  # EEPROM, torque still off
    put(s, "Operating Mode", 16)
    put(s, "Torque Enable", 1)
    put(s, "Goal PWM", 885)
    # at stall: P = I^2 R = 2.3^2 x 5.22 = 27.6 W; reaching +5 K takes ~9.4 s
    run(s, 8.0)
    assert s.torque_on
    run(s, 3.0)
    assert s.hw_error & HW_OVERHEAT and not s.torque_on
    assert s.get("Present Temperature") >= 30


def test_bus_watchdog_stops_the_motor_when_host_is_silent():
    s = make(friction=(0.01, 0.001))
    put(s, "Operating Mode", 1)
    put(s, "Torque Enable", 1)
    put(s, "Bus Watchdog", 5)  # 100 ms
    put(s, "Goal Velocity", 100)
    for k in range(10):  # host talks every 50 ms for 0.5 s
        s.touch(s.t + 0.05)
    assert s.get("Present Velocity") == pytest.approx(100, abs=1)
    run(s, 0.09)
    assert s.get("Bus Watchdog") == 5
    run(s, 0.3)  # silent for 390 ms
    assert s.get("Bus Watchdog") == 255
    assert abs(s.get("Present Velocity")) <= 1
    it = s.model.item("Goal Velocity")
    assert s.write(it.addr, it.encode(50), s.t) == P.ERR_DATA_RANGE  # goals locked
    put(s, "Bus Watchdog", 0)  # clears the error
    put(s, "Goal Velocity", 50)
    run(s, 0.3)
    assert s.get("Present Velocity") == pytest.approx(50, abs=1)


def test_reboot_restarts_position_within_one_turn():
    s = make()
    put(s, "Operating Mode", 1)
    put(s, "Torque Enable", 1)
    put(s, "Goal Velocity", 150)
    run(s, 4.0)  # ≈ 2.3 turns
    before = s.get("Present Position")
    assert before > 4096 * 2
    put(s, "Torque Enable", 0)
    run(s, 0.5)
    before = s.get("Present Position")
    s.reboot(s.t)
    after = s.get("Present Position")
    assert 0 <= after < 4096
    assert (before - after) % 4096 == 0


def test_xl430_reports_load_in_tenths_of_percent():
    s = make("XL430-W250", load=lambda ph, sp: 1000.0 * ph, overload_time_s=1e9)
    put(s, "Operating Mode", 16)
    put(s, "Torque Enable", 1)
    put(s, "Goal PWM", 442)
    run(s, 1.0)
    assert s.get("Present Load") == pytest.approx(1000 * 442 / 885, abs=2)  # % of stall at V
    assert not XL430_W250.has("Goal Current")


def test_profile_position_is_trapezoidal():
    p = Profile()
    p.reset(0.0)
    vmax, amax, dt = 2.0, 4.0, 0.001
    ts, vs = [], []
    for k in range(3000):
        p.track_position(3.0, vmax, amax, dt)
        ts.append(k * dt)
        vs.append(p.v)
    assert max(vs) == pytest.approx(vmax)
    assert p.p == pytest.approx(3.0) and not p.active
    # total time of a trapezoid: d / v + v / a
    t_end = next(t for t, v in zip(ts[10:], vs[10:]) if v == 0.0)
    assert t_end == pytest.approx(3.0 / vmax + vmax / amax, abs=0.03)  # discrete-time profile


def test_load_table_interpolates_and_wraps():
    f = load_from_table([0.0, 0.25, 0.5, 0.75], [0.0, 1.0, 0.0, -1.0])
    assert f(0.125, 0.0) == pytest.approx(0.5)
    assert f(0.875, 0.0) == pytest.approx(-0.5)  # between 0.75 and 1.0 (= 0.0)
    assert f(2.25, 0.0) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        load_from_table([0.0], [1.0])


def test_current_mode_torque_is_kt_times_goal_current():
    # current control removes back-EMF damping: viscous friction settles the spring (0 at rest)
    s = make(load=lambda ph, sp: 1000.0 * ph, friction=(0.0, 0.5), overload_time_s=1e9)
    put(s, "Operating Mode", 0)
    put(s, "Torque Enable", 1)
    put(s, "Goal Current", 300)  # 300 x 2.69 mA = 0.807 A
    run(s, 1.0)
    i = 300 * 0.00269
    assert s.I == pytest.approx(i, rel=1e-3)
    assert s.tau == pytest.approx(4.1 / 2.3 * i, rel=1e-3)
    assert s.get("Present Current") == pytest.approx(300, abs=1)


def test_current_based_position_limits_torque_to_goal_current():
    s = make(load=lambda ph, sp: 1000.0 * ph, friction=(0.0, 0.5), overload_time_s=1e9)
    put(s, "Operating Mode", 5)
    put(s, "Torque Enable", 1)
    put(s, "Goal Current", 200)
    put(s, "Goal Position", 1024)  # a quarter turn into a stiff spring: cannot get there
    run(s, 1.0)
    assert abs(s.I) == pytest.approx(200 * 0.00269, rel=0.01)
    assert s.get("Present Position") < 100
