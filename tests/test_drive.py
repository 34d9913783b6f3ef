"""`mechhw drive` end to end on the simulated XM430: tracking, torque against prediction."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")

from mechhw.design.dynamics import driver_torque  # noqa: E402
from mechhw.design.solver import cycle_phases, simulate  # noqa: E402
from mechhw.drivers.base import VirtualClock  # noqa: E402
from mechhw.files.assembly import load_assembly  # noqa: E402
from mechhw.files.device import load_device_config  # noqa: E402
from mechhw.design.schedule import Dynamics1D  # noqa: E402
from mechhw.jobs.drive import drive  # noqa: E402
from mechhw.render.drive import run_plot  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEVICE = ROOT / "configs" / "devices" / "sim-xm430.toml"
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"


def test_weighted_crank_torque_matches_the_simulation(tmp_path):
    """A 1 kg weight at 50 mm on the crank: the servo's measured torque follows the
    simulation's m g r cos(theta) (+ the drive's friction as an offset). Driver and servo run
    in simulated time (one VirtualClock): the result does not depend on the host's load."""
    res = drive(CRANK, DEVICE, rpm=20, cycles=2, log=tmp_path / "run.csv", clock=VirtualClock())
    cruise = (res.time_s > 0.5) & (res.time_s < res.time_s[-1] - 0.5)
    # independent truth for the prediction: m g r cos(2 pi phase) at constant speed
    np.testing.assert_allclose(res.torque_pred[cruise], 1.0 * 9.81 * 0.05 * np.cos(2 * np.pi * res.phase_meas[cruise]),
                               atol=0.02)
    A = np.vstack([res.torque_pred[cruise], np.ones(cruise.sum())]).T
    (gain, offset), *_ = np.linalg.lstsq(A, res.torque_meas[cruise], rcond=None)
    assert 0.85 < gain < 1.15 and 0.0 <= offset < 0.15
    assert np.corrcoef(res.torque_pred[cruise], res.torque_meas[cruise])[0, 1] > 0.95
    assert np.sqrt(np.mean(res.phase_error_deg[cruise] ** 2)) < 1.0
    rows = list(csv.reader(open(tmp_path / "run.csv")))
    assert rows[0][:5] == ["time_s", "phase_cmd", "phase_meas", "velocity_rps", "torque_Nm"]
    assert len(rows) - 1 == len(res.time_s)
    assert run_plot(res)[:8] == b"\x89PNG\r\n\x1a\n"


def test_torque_limited_schedule_runs_within_the_device_limits(tmp_path):
    cfg = load_device_config(DEVICE)
    res = drive(CRANK, cfg, kind="torque-limited", cycles=1.5, log=tmp_path / "run.csv", clock=VirtualClock())
    assert res.schedule.kind == "torque-limited"
    assert res.schedule.velocity_rps.max() <= cfg.max_rpm / 60 * 1.001
    acc = np.gradient(res.schedule.velocity_rps, res.schedule.time_s)
    assert np.abs(acc[2:-2]).max() <= cfg.max_accel * 1.05
    assert abs(res.phase_meas[-1] - 1.5) < 0.02


def test_cli_drive_and_its_bad_input(tmp_path):
    log, png = tmp_path / "run.csv", tmp_path / "run.png"
    ok = subprocess.run([sys.executable, "-m", "mechhw.cli", "drive", str(CRANK), "--device", str(DEVICE),
                         "--rpm", "20", "--cycles", "0.5", "--log", str(log), "--plot", str(png)],
                        capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert "phase error RMS" in ok.stdout and log.exists() and png.exists()
    bad = subprocess.run([sys.executable, "-m", "mechhw.cli", "drive", str(CRANK), "--device", str(tmp_path / "no.toml")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "no.toml" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    fast = subprocess.run([sys.executable, "-m", "mechhw.cli", "drive", str(CRANK), "--device", str(DEVICE),
                           "--rpm", "400"], capture_output=True, text=True, timeout=60)
    assert fast.returncode == 2 and "max_rpm" in fast.stderr
    timing = subprocess.run([sys.executable, "-m", "mechhw.cli", "drive", str(CRANK), "--device", str(DEVICE),
                             "--schedule", "timing"], capture_output=True, text=True, timeout=60)
    assert timing.returncode == 2 and "--profile" in timing.stderr


def test_too_weak_a_motor_exits_3_before_touching_the_device(tmp_path):
    """The stepper's 0.35 N m pull-out (80 % margin) cannot lift 1 kg at 50 mm (0.49 N m):
    planning refuses with the phase and the torque, no device is opened, no log written."""
    log = tmp_path / "run.csv"
    r = subprocess.run([sys.executable, "-m", "mechhw.cli", "drive", str(CRANK), "--device",
                        str(ROOT / "configs" / "devices" / "sim-stepper.toml"), "--schedule", "torque-limited",
                        "--log", str(log)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 3 and "cannot turn the crank past phase" in r.stderr and "0.49 N m" in r.stderr
    assert not log.exists()


def test_constant_speed_torque_of_the_1dof_model_is_the_power_balance_at_any_speed():
    """The 1-DOF model the schedules and the bench prediction use, G + 1/2 M' w^2 at constant
    speed (Lagrange form), against the driver torque from the power balance
    (``driver_torque``, another computation) at 10, 20 and 35 rpm."""
    traj = simulate(load_assembly(ROOT / "configs" / "examples" / "fourbar.toml"), cycle_phases(90))
    dyn = Dynamics1D(traj)
    u = np.asarray(traj.phases, float)
    for rpm in (10.0, 20.0, 35.0):
        want = driver_torque(traj, rpm)
        w = np.full_like(u, rpm / 60.0)
        got = dyn.torque(u, w, np.zeros_like(u))
        assert np.abs(got - want).max() <= 1e-3 * np.abs(want).max()

def test_phase_averaged_residual_removes_zero_mean_ripple_and_keeps_a_repeating_error():
    from mechhw.design import schedule as sc
    from mechhw.jobs.drive import DriveResult

    n, cycles = 3600, 3
    t = np.linspace(0.0, 6.0, n, endpoint=False)
    phase = cycles * t / t[-1]
    pred = 0.3 * np.cos(2 * np.pi * phase)
    # ripple at 7 1/3 periods per crank turn: in each phase bin the 3 turns see it shifted by
    # a third of its period, and three sines 120 degrees apart sum to exactly zero
    ripple = 0.05 * np.sin(2 * np.pi * (7 + 1 / 3) * phase)
    sched = sc.Schedule("constant", t, phase, np.gradient(phase, t), np.zeros(n))
    res = DriveResult("test", sched, t, phase, phase, np.gradient(phase, t), pred + ripple, pred, None)
    assert res.phase_averaged_residual() < 2e-3
    res_off = DriveResult("test", sched, t, phase, phase, np.gradient(phase, t), pred + ripple + 0.1, pred, None)
    assert abs(res_off.phase_averaged_residual() - 0.1) < 2e-3
