"""The simulated stepper turns the MuJoCo world: our firmware under simavr, its pin-level
step count driving a hybrid-stepper torque on the crank joint of the design's MuJoCo model.

Truth is the closed form of the weighted crank (1 kg at r = 50 mm, gravity -y): holding it at
crank angle th takes m g r cos(th). A stepper of holding torque T lags its command by the
electrical angle asin(load / T) / p (p = 50 pole pairs: 4 full steps per electrical period),
and past T the rotor slips whole electrical periods: steps are missed.

A non-circular timing pair (tests/fab/data/timing_pair.toml) must turn its output gear by the
profile's closed form, f(u) through the file's samples, as the Python ``World`` does; and the
designed froggy (``mechhw design``) is turned by a motor sized from its predicted peak torque
without a missed step, and by one weaker than that peak with steps missed.
"""

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mechhw.calib.stepper import _at_index
from mechhw.drivers.base import DeviceConfig
from mechhw.drivers.sim.stepper_sim import StepperMotor, StepperSim
from mechhw.drivers.stepper import StepperDriver
from mechhw.errors import DeviceError
from mechhw.jobs.drive import move_profile
from mechhw.jobs.sim import stepper_crank
from tests.fakes.load import load_factor
from tests.fakes.stepper_fixtures import require_toolchain

ROOT = Path(__file__).resolve().parents[2]
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"
MGR = 1.0 * 9.81 * 0.050  # N m, the weighted crank's peak load
U = 200 * 16  # microsteps per motor (= crank) revolution
P = 50  # pole pairs of a 200-step hybrid stepper
START = 0.25  # crank rev where the harness places the crank (the rotor is aligned there)
DAMPING = StepperMotor(1.0).damping_Nms  # rotor viscous friction, N m s/rad (the always-on part)


def config(pull_out: float, start: float = START) -> DeviceConfig:
    opts = {"steps_per_rev": 200, "microsteps": 16, "index": True, "watchdog_ms": int(1500 * load_factor()),
            "no_load_rpm": 600.0, "sim_crank_start": start}
    return DeviceConfig(name="sim-stepper", kind="stepper", port="sim", baud=250000, ratio=1.0, direction=1,
                        zero_offset=0.0, max_rpm=120.0, max_accel=4.0, telemetry_hz=50.0, options=opts,
                        sim={"pull_out_torque_Nm": pull_out})


def turn(pull_out: float, distance: float, rps: float, design=CRANK, start: float = START):
    """Enable, then one move of ``distance`` crank rev at ``rps`` from ``start``; the harness's
    stats (dicts) at every telemetry sample, the final stats and whether the host sees the index."""
    require_toolchain()
    with stepper_crank(design, start) as crank:
        drv = StepperDriver(config(pull_out, start), move_profile=move_profile, plant=crank)
    try:
        drv.enable()
        t, x = move_profile(distance, rps, 4.0)
        rows = []
        drv.run_schedule(type("S", (), {"time_s": t, "phase": x})(), on_sample=lambda _t, _tel: rows.append(
            drv.sim.stats()))
        return rows, drv.sim.stats(), _at_index(drv)
    finally:
        drv.close()


def test_a_slowly_driven_crank_follows_with_the_lag_its_load_predicts():
    T0, rps = 1.0, 0.2
    # from phase 0.25 over the top and round to just past the index (its window is [0, 0.005) rev)
    rows, last, at_index = turn(T0, 0.7525, rps)
    assert last["world"] and last["position"] == round(0.7525 * U)  # the pins moved exactly as commanded
    assert all(r["slip_periods"] == 0 for r in rows) and last["slip_periods"] == 0  # no step missed
    assert last["first_slip_rev"] is None  # the rotor never left its electrical well (seen every tick)
    assert at_index and last["index_active"]  # and the index, read from the MuJoCo crank, agrees
    # the world runs in simulated AVR time at >= 1 kHz, one tick behind it at most
    assert all(r["world_dt_s"] <= 1e-3 and abs(r["world_time_s"] - r["sim_s"]) <= 1.0001 * r["world_dt_s"]
               for r in rows)
    cruise = [r for r in rows if abs(r["crank_speed_rps"] - rps) < 0.02 * rps]
    assert len(cruise) > 50  # of ~190 samples (50 Hz over 3.8 s)
    th = 2 * math.pi * np.array([r["crank_rev"] for r in cruise])
    cmd = START + np.array([r["position"] for r in cruise]) / U
    lag_us = (cmd - np.array([r["crank_rev"] for r in cruise])) * U  # microsteps the crank is behind
    w = 2 * math.pi * rps
    T = T0 * (1 - rps * 60 / 600)
    predicted = np.arcsin((MGR * np.cos(th) + DAMPING * w) / T) / P * U / (2 * math.pi)
    # the lag swings from +5.3 (lifting at phase 0) to -5.3 microsteps (braking at phase 0.5)
    assert predicted.max() > 4.5 and predicted.min() < -4.5
    err = lag_us - predicted
    # within 1.5 microsteps: the command's own resolution, plus the ringing that the step
    # staircase excites in the crank on the motor's spring (~20 Hz, lightly damped; 0.4
    # microsteps rms); on average within 0.3
    assert np.max(np.abs(err)) < 1.5, np.max(np.abs(err))
    assert abs(np.mean(err)) < 0.3


def test_past_the_holding_torque_steps_are_missed_where_the_load_exceeds_it_and_the_index_shows_it():
    T0, rps = 0.4, 0.2  # less than m g r: it cannot hold the crank horizontal
    rows, last, at_index = turn(T0, 0.7525, rps)
    assert last["position"] == round(0.7525 * U)  # every step was given at the pins ...
    assert last["slip_periods"] != 0 and not at_index and not last["index_active"]  # ... and some were lost
    # the harness notes (every world tick) where the rotor first passed half an electrical period
    # behind or ahead: where the load m g r |cos th| has grown past the holding torque
    T = T0 * (1 - rps * 60 / 600)
    first = last["first_slip_rev"]
    assert first is not None and START < first < START + 0.7525
    assert MGR * abs(math.cos(2 * math.pi * first)) > T, first
    assert MGR * abs(math.cos(2 * math.pi * START)) < T  # it started held


def test_a_world_without_its_motor_torque_is_refused():
    require_toolchain()
    with pytest.raises(DeviceError, match="pull-out"):
        with stepper_crank(CRANK) as crank:
            StepperSim(crank=crank, motor=StepperMotor(0.0))


# ----- a non-circular gear pair ---------------------------------------------------------------
TIMING = ROOT / "tests" / "fab" / "data" / "timing_pair.toml"
USTEP = 2 * math.pi / U  # rad per microstep of the crank (ratio 1)


def predicted_torque(design, phase_rev, rps: float) -> np.ndarray:
    """mechhw's required crank torque (N m) at constant ``rps`` at crank phases (n,) rev."""
    from mechhw.design.schedule import Dynamics1D
    from mechhw.design.solver import simulate
    from mechhw.files.assembly import load_assembly

    dyn = Dynamics1D(simulate(load_assembly(design), steps=360))
    ph = np.asarray(phase_rev, float)
    return dyn.torque(ph, np.full(ph.shape, rps), np.zeros(ph.shape))


def lag_bound_rad(peak_Nm: float, T: float, rps: float) -> float:
    """The crank's largest lag behind the command while cruising (rad): the electrical lag of
    the peak load plus the rotor's friction, asin((tau + B w) / T) / p, plus 1.5 microsteps
    (the command's resolution and the ringing the step staircase excites, as above)."""
    return math.asin((peak_Nm + DAMPING * 2 * math.pi * rps) / T) / P + 1.5 * USTEP


def test_a_noncircular_pair_turns_its_output_by_the_profile_as_the_python_world_does():
    from mechhw.design.gears.noncircular import PhaseProfile
    from mechhw.drivers.sim.world import World
    from mechhw.files.assembly import load_assembly
    from mechhw.files.mjcf import assembly_to_mjcf

    # the closed form: alpha_out = 2 pi f(alpha_in / 2 pi), f the periodic spline through the file's samples
    prof = next(c["profile"] for c in tomllib.loads(TIMING.read_text())["connections"] if "profile" in c)
    f = PhaseProfile(prof["input"], prof["output"])
    T0, rps, start, dist = 0.35, 0.2, 0.25, 0.5  # the sim-stepper.toml motor; input phase 0.25 -> 0.75
    rows, last, _ = turn(T0, dist, rps, TIMING, start)
    assert last["position"] == round(dist * U) and last["first_slip_rev"] is None
    assert all(r["slip_periods"] == 0 for r in rows)
    (eq,) = last["noncircular"]  # the harness read the one profile of the export
    qa, qb, res = (np.array([r["noncircular"][eq][i] for r in rows]) for i in range(3))
    crank = 2 * math.pi * np.array([r["crank_rev"] for r in rows])
    assert np.max(np.abs(qb - crank)) < 1e-8  # the pair's input is the crank
    # 1. at the MuJoCo crank angle the output is on the profile but for the coupling's own
    # softness, which the harness reports (its spline through the export's 720 samples is the
    # profile: the file's knots are among the samples, so it reproduces f to rounding)
    on_profile = qa - 2 * math.pi * f(qb / (2 * math.pi))
    assert np.max(np.abs(on_profile - res)) < 1e-8, np.max(np.abs(on_profile - res))
    cruise = np.abs(np.array([r["crank_speed_rps"] for r in rows]) - rps) < 0.05 * rps
    assert cruise.sum() > 50
    # MuJoCo's soft coupling: the light input (~9e-6 kg m^2 with the rotor) jerked by every
    # microstep against the heavy output gear leaks (1 - 0.9999) of the unconstrained
    # acceleration; measured <= 3e-5 rad cruising, 3.3e-4 on the first step from rest
    assert np.max(np.abs(res[cruise])) < 1e-4 and np.max(np.abs(res)) < 1e-3
    # the coupling as linear (the phase-0 slope the export writes for viewers) would put the
    # output radians away (measured 3.5 rad at the end of the move)
    slope0 = float(f.derivative(0.0))
    assert np.max(np.abs(qa - slope0 * qb)) > 0.5
    # 2. against the commanded crank angle: the motor's electrical lag times the profile's
    # largest slope, plus the coupling's softness
    cmd = 2 * math.pi * (start + np.array([r["position"] for r in rows]) / U)
    peak = float(np.max(np.abs(predicted_torque(TIMING, np.linspace(start, start + dist, 100), rps))))
    T = T0 * (1 - rps * 60 / 600)
    fmax = float(np.max(f.derivative(np.linspace(0, 1, 2001))))
    tol = fmax * lag_bound_rad(peak, T, rps) + 1e-4
    err = (qa - 2 * math.pi * f(cmd / (2 * math.pi)))[cruise]
    assert np.max(np.abs(err)) < tol, (np.max(np.abs(err)), tol)  # measured 1.8e-3 against 4.8e-3 rad
    # 3. the Python World (scipy's spline, its own projection onto the couplings) puts the
    # output at the same angle for the same crank angle: the two differ by the harness's
    # soft residual only
    ex = assembly_to_mjcf(load_assembly(TIMING))
    world = World(ex.xml, ex.crank_joint)
    import mujoco

    out_q = world.model.jnt_qposadr[mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_JOINT, ex.joints["out"][0])]
    for k in range(0, len(rows), 6):
        world.place(qb[k])
        assert abs(qa[k] - world.data.qpos[out_q] - res[k]) < 1e-8, k


# ----- the designed froggy --------------------------------------------------------------------
FROGGY_RPS = 0.1  # 6 rpm


@pytest.fixture(scope="module")
def froggy(tmp_path_factory):
    """froggy through ``mechhw design`` (once per module): its design TOML, a start phase where
    it rests without the motor (its static torque crosses zero rising: a minimum of its potential),
    the distance from there to just past its peak load, and that peak (N m, mechhw's prediction)."""
    from tests.bundled import designed

    _, out = designed("froggy", tmp_path_factory)
    design = out / "design.toml"
    u = np.arange(720) / 720
    static = predicted_torque(design, u, 0.0)
    rising = np.flatnonzero((static < 0) & (np.roll(static, -1) >= 0))
    assert len(rising)
    k = rising[0]
    start = float(u[k] - static[k] / (static[(k + 1) % 720] - static[k]) / 720)  # the zero, interpolated
    tq = predicted_torque(design, u, FROGGY_RPS)
    peak_u = float(u[np.argmax(np.abs(tq))])
    dist = (peak_u - start) % 1.0 + 0.03
    sweep = predicted_torque(design, start + np.linspace(0, dist, 400), FROGGY_RPS)
    return design, start, dist, float(np.max(np.abs(sweep)))


def test_froggy_on_a_motor_sized_from_its_predicted_peak_loses_no_step(froggy):
    design, start, dist, peak = froggy
    rps = FROGGY_RPS
    w = 2 * math.pi * rps
    T0 = 2 * (peak + DAMPING * w) / (1 - rps * 60 / 600)  # twice the load at speed
    rows, last, _ = turn(T0, dist, rps, design, start)
    assert last["position"] == round(dist * U)
    assert all(r["slip_periods"] == 0 for r in rows) and last["first_slip_rev"] is None
    # and MuJoCo's froggy loads the motor as mechhw predicts: the lag is asin((tau + B w) / T) / p.
    # That is the quasi-static lag: the crank rings on the motor's spring for ~0.1 s after each
    # 25 ms ramp (speed 13 % off 40 ms in, 1 % at 0.1 s), and a telemetry sample that meets the
    # speed test mid-ring is off by ~2 microsteps (seen on a loaded host, where samples fall
    # elsewhere). So the cruise starts 0.1 s of steps after the first and ends as far before the last.
    settle = round(0.1 * rps * U)
    cruise = [r for r in rows if abs(r["crank_speed_rps"] - rps) < 0.05 * rps
              and settle <= r["position"] <= round(dist * U) - settle]
    assert len(cruise) > 50
    crank = np.array([r["crank_rev"] for r in cruise])
    lag_us = (start + np.array([r["position"] for r in cruise]) / U - crank) * U
    T = T0 * (1 - rps * 60 / 600)
    predicted = np.arcsin((predicted_torque(design, crank, rps) + DAMPING * w) / T) / P / USTEP
    assert predicted.max() > 4.0  # asin(1/2) / p: 5.3 microsteps at the peak
    err = lag_us - predicted
    assert np.max(np.abs(err)) < 1.5, np.max(np.abs(err))  # measured 0.7 and 1.3 (rms 0.43)
    assert abs(np.mean(err)) < 0.3


def test_froggy_on_a_motor_weaker_than_its_predicted_peak_misses_steps(froggy):
    design, start, dist, peak = froggy
    rps = FROGGY_RPS
    T0 = 0.5 * peak
    T = T0 * (1 - rps * 60 / 600)
    rows, last, _ = turn(T0, dist, rps, design, start)
    assert last["position"] == round(dist * U)  # every step given at the pins ...
    assert last["slip_periods"] != 0  # ... and whole electrical periods lost
    first = last["first_slip_rev"]
    assert first is not None and start < first < start + dist
    # the rotor first left its well after the predicted load (with the rotor's friction) passed T
    load = predicted_torque(design, [start, first], rps) + DAMPING * 2 * math.pi * rps
    assert abs(load[0]) < T < abs(load[1]), (load, T)
