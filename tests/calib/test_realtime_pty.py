"""The bench job on the wall clock, against `mechhw sim dxl` on a pty in its own process: the
real dynamixel-sdk, the byte-accurate simulator and real time, as a user runs them.

The other bench and calibration tests run driver and servo in simulated time
(``VirtualClock``); this one keeps the default wall-clock path tested. The reply timeout's
margin scales with the machine's load (``load_factor``); what is asserted is exact: sample
counts across the returned figures and the written files, and a cruise that covers the turn
asked for.
"""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")
pytest.importorskip("mujoco")

from mechhw.files.device import config_from_dict  # noqa: E402
from mechhw.jobs.bench import bench  # noqa: E402
from tests.fakes.dxl_process import DxlSimProcess  # noqa: E402
from tests.fakes.load import load_factor  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"


@pytest.fixture(scope="module")
def pty_servo():
    """`mechhw sim dxl --load CRANK`: an XM430 turning the weighted crank's MuJoCo world."""
    srv = DxlSimProcess("--load", str(CRANK))
    yield srv
    assert srv.close() == 0, srv.stderr


def _device(port: str):
    # the server is another process on a shared machine: its replies come later when the
    # host is busy, so the margin (3 ms idle, as for hardware) scales with the load
    return config_from_dict({"format": 1, "name": "pty-xm430", "kind": "dynamixel", "port": port,
                             "baud": 1_000_000, "max_rpm": 40.0, "max_accel": 2.0, "telemetry_hz": 100.0,
                             "options": {"id": 1, "usb_latency_ms": 0.0, "retries": 5,
                                         "timeout_margin_ms": 3.0 * load_factor()}}, "pty-xm430.toml")


def test_bench_on_the_wall_clock_over_a_pty(pty_servo, tmp_path):
    (s,) = bench(CRANK, _device(pty_servo.port), rpms=(30,), cycles=1, out=tmp_path)
    f = s.figures
    assert s.error is None and "stopped" not in f
    with open(tmp_path / "bench.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == f["samples"] == len(s.time_s)
    assert sum(int(r["cruise"]) for r in rows) == f["cruise_samples"]
    assert json.loads((tmp_path / "summary.json").read_text())["speeds"][0]["samples"] == f["samples"]
    assert np.all(np.diff(s.time_s) > 0)
    # the cruise covers the whole turn asked for, whatever ticks a busy host skipped
    assert np.ptp(s.phase[s.cruise]) >= 1.0 - 2.0 / 72
    assert np.isfinite(s.torque_meas).all() and np.isfinite(s.current_A).all()
    # the torque figures are computed (their values are checked in simulated time, test_bench:
    # on the wall clock a busy host delays the velocity commands and the servo's response
    # includes that, so a bound on them here would test the host, not the code)
    assert {"correlation", "rms_Nm", "bindings", "margin_fraction"} <= set(f)

