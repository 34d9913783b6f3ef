"""`mechhw calib`, `bench --cal`, `drive --cal`: bad input is one line naming file and field, exit 2,
nothing written."""

from pathlib import Path

import pytest

from mechhw.cli import main
from mechhw.files.calibration import Calibration, load_calibration, write_calibration

ROOT = Path(__file__).resolve().parents[1]
DEVICE = ROOT / "configs" / "devices" / "sim-xm430.toml"
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"


def _cal(path, **kw):
    base = dict(zero_offset_deg=1.0, direction=1, ratio=1.0, backlash_deg=0.1, torque_constant_Nm_per_A=1.7,
                coulomb_friction_Nm=0.05, viscous_friction_Nm_s=0.005, device_model="XM430-W350",
                firmware_version="46", device_id="dynamixel:1", date="2026-12-16T00:00:00+00:00")
    base.update(kw)
    write_calibration(path, Calibration(**base))
    return path


def test_cal_file_round_trip(tmp_path):
    p = _cal(tmp_path / "CAL.toml", backlash_deg=0.25)
    c = load_calibration(p)
    assert c.backlash_deg == 0.25 and c.direction == 1 and c.device_id == "dynamixel:1"


@pytest.mark.parametrize("cmd", ["bench", "drive"])
def test_calibration_of_another_device_is_refused(tmp_path, capsys, cmd):
    cal = _cal(tmp_path / "CAL.toml", device_id="dynamixel:7")
    out = tmp_path / "out"
    args = ([cmd, str(CRANK), "--device", str(DEVICE), "--cal", str(cal)]
            + (["--out", str(out), "--rpm", "10"] if cmd == "bench" else ["--log", str(out / "run.csv")]))
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "CAL.toml" in err[0] and "device_id" in err[0] and "dynamixel:7" in err[0]
    assert not out.exists()


def test_bad_cal_field_named(tmp_path, capsys):
    p = _cal(tmp_path / "CAL.toml")
    p.write_text(p.read_text().replace("direction = 1", "direction = 3"))
    assert main(["bench", str(CRANK), "--device", str(DEVICE), "--cal", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "direction" in err and "CAL.toml" in err and not (tmp_path / "o").exists()


def test_calib_needs_a_design_for_a_servo(tmp_path, capsys):
    out = tmp_path / "CAL.toml"
    assert main(["calib", str(DEVICE), "--out", str(out)]) == 2
    assert "--design" in capsys.readouterr().err and not out.exists()


def test_bad_sim_table_named(tmp_path, capsys):
    dev = tmp_path / "dev.toml"
    dev.write_text(DEVICE.read_text() + "\n[sim]\nbacklash_deg = -1.0\n")
    out = tmp_path / "CAL.toml"
    assert main(["calib", str(dev), "--design", str(CRANK), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "sim.backlash_deg" in err and str(dev) in err and not out.exists()
