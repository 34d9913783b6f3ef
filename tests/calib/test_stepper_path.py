"""The stepper path under simavr: `mechhw sim stepper --tcp`, index calibration, and the bench's
fastest reliable speed where the load passes the pull-out torque (missed steps, seen at the index)."""

import subprocess
import sys
from pathlib import Path

import pytest

from mechhw.drivers.sim.stepper_sim import toolchain_missing

pytestmark = pytest.mark.skipif(toolchain_missing() is not None, reason=f"simavr: {toolchain_missing()}")

ROOT = Path(__file__).resolve().parents[2]
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"
STEPPER = ROOT / "configs" / "devices" / "sim-stepper.toml"


def _weak_stepper(path: Path, pull_out: float) -> Path:
    path.write_text(f"""format = 1
name = "sim-stepper-weak"
kind = "stepper"
port = "sim"
baud = 250000
max_rpm = 120.0
max_accel = 4.0
telemetry_hz = 50.0
[options]
index = true
watchdog_ms = 1500
stall_torque_Nm = {pull_out}
no_load_rpm = 600.0
[sim]
pull_out_torque_Nm = {pull_out}
""")
    return path


def test_sim_stepper_serves_on_a_pty_and_tcp():
    from mechhw.calib.stepper import _at_index
    from mechhw.files.device import config_from_dict
    from mechhw.jobs.drive import open_device

    p = subprocess.Popen([sys.executable, "-c", "import sys; from mechhw.cli import main; sys.exit(main())",
                          "sim", "stepper", "--tcp", "0"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        first, second = p.stdout.readline(), p.stdout.readline()
        assert first.startswith("port: /dev/pts/") and second.startswith("tcp: socket://127.0.0.1:")
        cfg = config_from_dict({"format": 1, "name": "tcp-stepper", "kind": "stepper", "baud": 250000,
                                "port": second.split(":", 1)[1].strip(), "max_rpm": 60.0, "max_accel": 4.0,
                                "telemetry_hz": 50.0, "options": {"index": True, "watchdog_ms": 1500}})
        with open_device(cfg) as d:
            d.enable()
            d.home()
            d.move_to(1.0, 0.5)
            assert _at_index(d) and abs(d.telemetry().phase - 1.0) < 1e-9
    finally:
        p.terminate()
        p.wait(10)


def test_stepper_calibration_homes_on_the_index(tmp_path):
    from mechhw.files.calibration import load_calibration
    from mechhw.jobs.calib import calibrate

    calibrate(STEPPER, out=tmp_path / "CAL.toml")
    cal = load_calibration(tmp_path / "CAL.toml")
    assert cal.device_id == "stepper:sim-stepper" and cal.device_model == "mechhw-stepper"
    assert cal.direction == 1 and cal.ratio == 1.0 and cal.torque_constant_Nm_per_A == 0.0


def test_fastest_reliable_speed_is_below_the_pull_out_crossing(tmp_path):
    from mechhw.jobs.bench import bench, fastest_reliable

    # weighted crank: peak load m g r = 0.4905 N m; pull-out 0.6 (1 - rpm / 600) falls below it
    # above 600 (1 - 0.4905 / 0.6) = 109.5 rpm
    speeds = bench(CRANK, _weak_stepper(tmp_path / "weak.toml", 0.6), rpms=(60, 100, 120), cycles=1,
                   out=tmp_path / "out")
    assert [s.figures["index_ok"] for s in speeds] == [True, True, False]
    assert fastest_reliable(speeds) == 100
    assert "fastest reliable speed 100 rpm" in (tmp_path / "out" / "report.md").read_text()
