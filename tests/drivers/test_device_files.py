"""Bad device files through the CLI: exit 2, one line naming the file and the field, nothing written."""

import subprocess
import sys
from pathlib import Path

import pytest

from mechhw.drivers.dynamixel import TORQUE_CONSTANT_NM_PER_A, DynamixelOptions
from mechhw.drivers.stepper import StepperOptions
from mechhw.errors import InputError
from mechhw.files.device import config_from_dict, options_for

ROOT = Path(__file__).resolve().parents[2]
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"

SERVO = """format = 1
name = "s"
kind = "dynamixel"
port = "sim"
baud = 1000000
"""
STEPPER = """format = 1
name = "st"
kind = "stepper"
port = "sim"
baud = 250000
"""

BAD = [
    ("unknown-field", SERVO + "colour = \"red\"\n", "colour"),
    ("bad-type", SERVO.replace("baud = 1000000", "baud = \"fast\""), "baud"),
    ("missing", SERVO.replace('port = "sim"\n', ""), "port"),
    ("bad-ratio", SERVO + "ratio = 0\n", "ratio"),
    ("dxl-unknown-option", SERVO + "[options]\nspeed = 3\n", "options.speed"),
    ("dxl-bad-option", SERVO + "[options]\ntorque_constant = \"1.8\"\n", "options.torque_constant"),
    ("dxl-bad-id", SERVO + "[options]\nid = 300\n", "options.id"),
    ("stepper-unknown-option", STEPPER + "[options]\nmicrostep = 16\n", "options.microstep"),
    ("stepper-bad-option", STEPPER + "[options]\nindex = 1\n", "options.index"),
    ("stepper-bad-steps", STEPPER + "[options]\nsteps_per_rev = 0\n", "options.steps_per_rev"),
    ("syntax", SERVO + "max_rpm = \n", ""),
]


@pytest.mark.parametrize("name,text,field", BAD, ids=[b[0] for b in BAD])
def test_bad_device_file_is_exit_2_naming_file_and_field_with_nothing_written(tmp_path, name, text, field):
    dev = tmp_path / f"{name}.toml"
    dev.write_text(text)
    log, plot, out = tmp_path / "run.csv", tmp_path / "run.png", tmp_path / "bench"
    cmds = [["drive", str(CRANK), "--device", str(dev), "--log", str(log), "--plot", str(plot)]]
    if name in ("unknown-field", "dxl-unknown-option", "stepper-bad-option"):  # bench reads the file the same way
        cmds.append(["bench", str(CRANK), "--device", str(dev), "--out", str(out)])
    for cmd in cmds:
        r = subprocess.run([sys.executable, "-m", "mechhw.cli", *cmd], capture_output=True, text=True, timeout=120,
                           cwd=tmp_path)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and f"{dev}: {field}" in lines[0], lines
        if not field:
            assert "not valid TOML" in lines[0]
        assert r.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == [dev.name]  # nothing written


def test_options_are_typed_once_with_their_defaults():
    cfg = config_from_dict({"format": 1, "name": "x", "kind": "dynamixel", "port": "sim", "baud": 1_000_000,
                            "options": {"id": 3, "torque_offset": 1}}, "x.toml")
    o = options_for(cfg)
    assert isinstance(o, DynamixelOptions) and o.id == 3 and o.model == "XM430-W350"
    assert o.torque_constant == TORQUE_CONSTANT_NM_PER_A == 1.8
    assert o.torque_offset == 1.0 and isinstance(o.torque_offset, float)
    assert o.lead_s(100.0) == pytest.approx(0.015) and o.margin_s(sim=True) == 0.020 and o.margin_s(sim=False) == 0.003
    with pytest.raises(AttributeError):
        o.id = 4  # frozen
    s = options_for(config_from_dict({"format": 1, "name": "y", "kind": "stepper", "port": "sim", "baud": 250000},
                                     "y.toml"))
    assert isinstance(s, StepperOptions) and s.steps_per_motor_rev == 3200 and s.index is False
    with pytest.raises(InputError) as e:
        config_from_dict({"format": 1, "name": "y", "kind": "stepper", "port": "sim", "baud": 250000,
                          "options": {"retries": 2.5}}, "y.toml")
    assert str(e.value) == "y.toml: options.retries: must be int, got 2.5"
