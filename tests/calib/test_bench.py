"""Bench tests and torque calibration on the simulated XM430 against the simulation."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")

from mechhw.calib.bench import calibrated_torque_options, cruise, fit_torque  # noqa: E402
from mechhw.files.device import load_device_config  # noqa: E402
from mechhw.jobs.bench import bench  # noqa: E402
from mechhw.jobs.drive import drive  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DEVICE = ROOT / "configs" / "devices" / "sim-xm430.toml"
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"


def test_fit_recovers_gain_and_offset():
    rng = np.random.default_rng(0)
    pred = 0.5 * np.sin(np.linspace(0, 12, 400))
    meas = 0.8 * pred + 0.07 + rng.normal(0, 0.003, pred.shape)
    f = fit_torque(pred, meas)
    assert abs(f.gain - 0.8) < 0.01 and abs(f.offset_Nm - 0.07) < 0.002 and f.r > 0.99
    with pytest.raises(ValueError, match="varying"):
        fit_torque(np.zeros(50), np.ones(50))


def test_calibration_makes_the_device_read_the_load():
    """Fit on one run, write the calibrated options, run again: the reading is the load."""
    cfg = load_device_config(DEVICE)
    first = drive(CRANK, cfg, rpm=20, cycles=1.5)
    m = cruise(first)
    f1 = fit_torque(first.torque_pred[m], first.torque_meas[m])
    assert f1.offset_Nm > 0.02  # the simulated gearbox has friction: uncalibrated it shows
    calibrated = dataclasses.replace(cfg, options={**cfg.options, **calibrated_torque_options(cfg, f1)})
    second = drive(CRANK, calibrated, rpm=20, cycles=1.5)
    m = cruise(second)
    f2 = fit_torque(second.torque_pred[m], second.torque_meas[m])
    assert abs(f2.gain - 1.0) < 0.05 and abs(f2.offset_Nm) < 0.02, f2


def test_bench_speeds_and_report(tmp_path):
    rows = bench(CRANK, DEVICE, rpms=(10, 25), cycles=1.5, out=tmp_path)
    for r in rows:
        assert abs(r.speed_meas_rps - r.speed_cmd_rps) < 0.01 * r.speed_cmd_rps
        assert r.phase_rms_deg < 1.0
        assert r.torque is not None and r.torque.r > 0.95
    data = json.loads((tmp_path / "bench.json").read_text())
    assert [r["rpm"] for r in data["runs"]] == [10, 25]
    assert (tmp_path / "bench.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "run_10rpm.csv").exists()


def test_cli_bench_bad_speed_list(tmp_path):
    r = subprocess.run([sys.executable, "-m", "mechhw.cli", "bench", str(CRANK), "--device", str(DEVICE),
                        "--rpm", "ten", "--out", str(tmp_path / "b")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--rpm" in r.stderr and not (tmp_path / "b").exists()
