"""The stepper path under simavr: `mechhw sim stepper --tcp` (and `--load`, its MuJoCo crank),
index calibration, and the bench's fastest reliable speed on the MuJoCo world, where the load
passes the motor's torque-speed line (missed steps, seen at the index)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mechhw.drivers.sim.stepper_sim import toolchain_missing

pytestmark = pytest.mark.skipif(toolchain_missing() is not None, reason=f"simavr: {toolchain_missing()}")

ROOT = Path(__file__).resolve().parents[2]
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"
STEPPER = ROOT / "configs" / "devices" / "sim-stepper.toml"


def _short_crank(path: Path, mass: float = 10.0) -> Path:
    """The weighted crank with ``mass`` kg at r = 5 mm (10 kg: the same peak load m g r, a tenth
    of the inertia)."""
    text = CRANK.read_text().replace("W = [50, 0, 0]", "W = [5, 0, 0]").replace("com = [50, 0, 0]", "com = [5, 0, 0]")
    path.write_text(text.replace("mass = 1.0", f"mass = {mass}"))
    return path


def _stepper(path: Path, pull_out: float, max_rpm: float, max_accel: float) -> Path:
    """configs/devices/sim-stepper.toml with another motor and limits."""
    text = STEPPER.read_text()
    for old, new in (("max_rpm = 120.0", f"max_rpm = {max_rpm}"), ("max_accel = 4.0", f"max_accel = {max_accel}"),
                     ("pull_out_torque_Nm = 0.35", f"pull_out_torque_Nm = {pull_out}"),
                     ("stall_torque_Nm = 0.35", f"stall_torque_Nm = {pull_out}")):
        assert old in text
        text = text.replace(old, new)
    path.write_text(text)
    return path


def _serve_and_turn(*args: str):
    """Start `mechhw sim stepper ARGS --tcp 0`, check it prints its pty and then its TCP URL, and
    turn one revolution through the TCP port; returns the driver's telemetry phase at the end
    and whether it ends on the index."""
    from mechhw.calib.stepper import _at_index
    from mechhw.files.device import config_from_dict
    from mechhw.jobs.drive import open_device

    p = subprocess.Popen([sys.executable, "-c", "import sys; from mechhw.cli import main; sys.exit(main())",
                          "sim", "stepper", *args, "--tcp", "0"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                         text=True)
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
            return d.telemetry().phase, _at_index(d)
    finally:
        p.terminate()
        p.wait(10)


def test_sim_stepper_serves_on_a_pty_and_tcp():
    phase, at_index = _serve_and_turn()
    assert at_index and abs(phase - 1.0) < 1e-9


def test_sim_stepper_turns_the_mujoco_model_of_its_load(tmp_path):
    """`mechhw sim stepper --load DESIGN --pull-out T`: the port line first, then a crank that
    follows (index after a whole turn) when T holds the load; without T the command refuses."""
    design = _short_crank(tmp_path / "short_crank.toml")
    r = subprocess.run([sys.executable, "-m", "mechhw.cli", "sim", "stepper", "--load", str(design)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--pull-out" in r.stderr and not r.stdout
    _, at_index = _serve_and_turn("--load", str(design), "--pull-out", "0.8")
    assert at_index


def test_stepper_calibration_homes_on_the_index(tmp_path):
    from mechhw.files.calibration import load_calibration
    from mechhw.jobs.calib import calibrate

    calibrate(STEPPER, out=tmp_path / "CAL.toml")
    cal = load_calibration(tmp_path / "CAL.toml")
    assert cal.device_id == "stepper:sim-stepper" and cal.device_model == "mechhw-stepper"
    assert cal.direction == 1 and cal.ratio == 1.0 and cal.torque_constant_Nm_per_A == 0.0


def test_stepper_calibration_on_the_mujoco_crank_needs_a_motor_that_lifts_it(tmp_path):
    """sim-stepper.toml's motor holds 0.35 (1 - 30 / 600) = 0.3325 N m at the 30 rpm of homing:
    it lifts 5 kg at 5 mm (m g r = 0.245 N m) to the index, not 10 kg (0.49 N m): the index is
    never reached and calibration fails as a device error (exit 4), writing nothing."""
    from mechhw.cli import main
    from mechhw.files.calibration import load_calibration

    assert 5 * 9.81 * 0.005 < 0.35 * (1 - 30 / 600) < 10 * 9.81 * 0.005
    out = tmp_path / "CAL.toml"
    assert main(["calib", str(STEPPER), "--design", str(_short_crank(tmp_path / "light.toml", 5.0)),
                 "--out", str(out)]) == 0
    assert load_calibration(out).device_id == "stepper:sim-stepper"
    out.unlink()
    assert main(["calib", str(STEPPER), "--design", str(_short_crank(tmp_path / "heavy.toml", 10.0)),
                 "--out", str(out)]) == 4
    assert not out.exists()


def test_bench_finds_the_fastest_reliable_speed_on_the_mujoco_crank(tmp_path, capsys):
    """`mechhw bench` on the simulated stepper turning the short weighted crank's MuJoCo model.

    Closed form: the crank needs m g r cos(th) plus J alpha on the ramps; the motor gives
    T(w) = 0.8 (1 - rpm / 600). Below the crossing T(w) = m g r + J alpha every step is
    followed; far above it (T(560 rpm) is a ninth of m g r) steps are missed, seen at the index.
    """
    from mechhw.cli import main

    m, r, accel = 10.0, 0.005, 60.0  # kg, m, crank rev/s^2
    load = m * 9.81 * r + m * r * r * 2 * np.pi * accel  # N m: m g r + J alpha (J = m r^2)
    crossing = 600 * (1 - load / 0.8)
    assert 120 < crossing < 560 and 0.8 * (1 - 560 / 600) < m * 9.81 * r / 9
    dev = _stepper(tmp_path / "stepper.toml", 0.8, 600.0, accel)
    rc = main(["bench", str(_short_crank(tmp_path / "short_crank.toml")), "--device", str(dev), "--rpm",
               "60,120,560", "--cycles", "1", "--out", str(tmp_path / "out")])
    assert rc == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [s["index_ok"] for s in summary["speeds"]] == [True, True, False]
    assert summary["fastest_reliable_rpm"] == 120
    assert "fastest reliable speed 120 rpm" in (tmp_path / "out" / "report.md").read_text()
    assert "fastest reliable speed: 120" in capsys.readouterr().out
