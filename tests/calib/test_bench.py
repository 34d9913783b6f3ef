"""`mechhw bench` on the simulated XM430 turning the MuJoCo world of the design, driver and
servo on one ``VirtualClock`` (simulated time: no waiting, no dependence on the host's load)."""

import csv
import json
from pathlib import Path

import pytest

pytest.importorskip("dynamixel_sdk")
pytest.importorskip("mujoco")

from mechhw.drivers.base import VirtualClock  # noqa: E402
from mechhw.jobs.bench import CSV_COLUMNS, bench  # noqa: E402
from tests.calib.sim_devices import device_file  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DEVICE = ROOT / "configs" / "devices" / "sim-xm430.toml"
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"
FOURBAR = ROOT / "tests" / "calib" / "data" / "heavy_fourbar.toml"


@pytest.mark.parametrize("design", [CRANK, FOURBAR], ids=["weighted-crank", "heavy-coupler-fourbar"])
def test_measured_follows_predicted_at_30rpm(design, tmp_path):
    (s,) = bench(design, DEVICE, rpms=(30,), cycles=2, out=tmp_path, clock=VirtualClock())
    f = s.figures
    assert f["correlation"] >= 0.95, f
    assert f["telemetry_hz"] == pytest.approx(100.0, rel=1e-9)  # in simulated time no tick is ever skipped
    assert f["bindings"] == [], f  # nothing injected, nothing flagged
    assert 0 < f["margin_fraction"] < 1
    with open(tmp_path / "bench.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) == f["samples"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["speeds"][0]["rpm"] == 30
    for png in ("torque_30rpm.png", "torque_speed.png"):
        assert (tmp_path / png).read_bytes()[:4] == b"\x89PNG"
        assert f"]({png})" in (tmp_path / "report.md").read_text()


def test_injected_binding_is_found_at_its_phase(tmp_path):
    dev = device_file(tmp_path / "dev.toml", {"binding": [{"phase": 0.3, "width": 0.05, "torque_Nm": 0.2}]})
    (s,) = bench(CRANK, dev, rpms=(30,), cycles=2, clock=VirtualClock())
    (b,) = s.figures["bindings"]
    assert abs(b["phase_deg"] - 108.0) < 5.0, b
    assert 0.1 < b["excess_Nm"] < 0.3
