"""`mechhw calib` on the simulated XM430 turning the MuJoCo world, with known [sim] imperfections.

Driver and simulated servo run on one ``VirtualClock``: the calibration's runs take simulated
time only, so the recovered figures are the same on an idle and on a loaded machine.
"""

from pathlib import Path

import pytest

pytest.importorskip("dynamixel_sdk")
pytest.importorskip("mujoco")

from mechhw.drivers.base import VirtualClock  # noqa: E402
from mechhw.files.calibration import load_calibration  # noqa: E402
from mechhw.files.toml import read_toml  # noqa: E402
from mechhw.jobs.calib import calibrate  # noqa: E402
from tests.calib.sim_devices import device_file  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"

TRUTH = {"zero_offset_deg": 7.5, "backlash_deg": 1.0, "torque_constant_Nm_per_A": 1.55,
         "coulomb_friction_Nm": 0.08, "viscous_friction_Nm_s": 0.02}


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    d = tmp_path_factory.mktemp("calib")
    dev = device_file(d / "dev.toml", TRUTH)
    cal = calibrate(dev, CRANK, d / "CAL.toml", clock=VirtualClock())
    return d, dev, cal


def test_calibration_recovers_the_imperfections(calibrated):
    _, _, cal = calibrated
    assert abs(cal.zero_offset_deg - TRUTH["zero_offset_deg"]) < 1.0
    assert abs(cal.backlash_deg - TRUTH["backlash_deg"]) < 0.2
    assert abs(cal.torque_constant_Nm_per_A / TRUTH["torque_constant_Nm_per_A"] - 1) < 0.05
    assert abs(cal.coulomb_friction_Nm / TRUTH["coulomb_friction_Nm"] - 1) < 0.10
    assert abs(cal.viscous_friction_Nm_s / TRUTH["viscous_friction_Nm_s"] - 1) < 0.10
    assert cal.direction == 1 and abs(cal.ratio - 1.0) < 0.005


def test_cal_file_has_the_keys_and_identity(calibrated):
    d, _, cal = calibrated
    data = read_toml(d / "CAL.toml")
    for k in ("zero_offset_deg", "direction", "ratio", "backlash_deg", "torque_constant_Nm_per_A",
              "coulomb_friction_Nm", "viscous_friction_Nm_s", "date", "device_model", "firmware_version", "device_id"):
        assert k in data, k
    assert data["device_model"] == "XM430-W350" and data["device_id"] == "dynamixel:1"
    assert data["firmware_version"] == "46"  # the simulated servo's Firmware Version item
    assert load_calibration(d / "CAL.toml").torque_constant_Nm_per_A == cal.torque_constant_Nm_per_A
