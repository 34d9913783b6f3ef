"""`mechhw gears flatten` end to end on the weighted crank (tests/data/weighted_crank.toml).

The written design.toml is simulated again through mechhw's solver and dynamics at the motor's
constant speed: its driver torque is the motor torque, and it must be what the optimiser claimed.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from mechhw.cli import main
from mechhw.design.dynamics import driver_torque
from mechhw.design.gears.flatten import CRANK_GEAR, MOTOR_GEAR, physical_outlines
from mechhw.design.solver import simulate
from mechhw.files.assembly import load_assembly

ROOT = Path(__file__).resolve().parents[1]
CRANK = ROOT / "tests" / "data" / "weighted_crank.toml"
XM430 = ROOT / "configs" / "devices" / "sim-xm430.toml"
STEPPER = ROOT / "configs" / "devices" / "sim-stepper.toml"
MGR = 1.0 * 9.81 * 0.05  # the weighted crank's peak torque at constant speed: m g r


@pytest.fixture(scope="module")
def flattened(tmp_path_factory):
    from mechhw.jobs.gears import flatten

    out = tmp_path_factory.mktemp("flat")
    return flatten(CRANK, XM430, rpm=30, knots=16, out=out), out


def test_cli_writes_the_pair_and_the_design(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["gears", "flatten", str(CRANK), "--device", str(XM430), "--knots", "12", "--out", str(out)]) == 0
    assert "peak motor torque" in capsys.readouterr().out
    names = sorted(p.name for p in out.iterdir())
    assert names == ["design.toml", "flatten.json", "gears.json", "gears.svg", "pitch.csv"]
    info = json.loads((out / "flatten.json").read_text())
    assert info["torque_after_Nm"]["peak"] < info["torque_before_Nm"]["peak"]
    assert info["torque_before_Nm"]["peak"] == pytest.approx(MGR, rel=1e-4)


def test_peak_is_lower_and_the_resimulated_design_agrees(flattened):
    res, out = flattened
    r = res.result
    assert r.peak_before == pytest.approx(MGR, rel=1e-4)
    assert r.peak_after < 0.8 * MGR
    asm = load_assembly(out / "design.toml")
    (drv,) = asm.drivers()
    assert drv.component == MOTOR_GEAR
    traj = simulate(asm, steps=360)
    tau = driver_torque(traj, 30.0)  # the motor turns at constant speed
    claim = res.claimed_torque(traj.phases)
    assert np.abs(tau - claim).max() < 1e-3 * MGR
    assert np.abs(tau).max() < 0.8 * MGR
    # the same average speed: the crank makes exactly one turn per motor turn
    ends = simulate(asm, phases=np.linspace(0.0, 1.0, 9)).state("crank")[:, 5]
    assert ends[-1] - ends[0] == pytest.approx(2 * np.pi, abs=1e-9)
    crank = traj.state("crank")[:, 5]
    # and follows F: the crank's phase is 2 pi F(u) at every motor phase u
    assert np.allclose(crank - crank[0], 2 * np.pi * res.result.profile(traj.phases), atol=1e-8)


def test_the_pitch_curves_touch_on_the_line_of_centres(flattened):
    """In the simulated motion the crank gear's pitch curve (turned by its simulated angle) and the
    motor gear's (turned the printed way, clockwise) meet on the line of centres at every phase."""
    res, out = flattened
    asm = load_assembly(out / "design.toml")
    traj = simulate(asm, steps=90)
    A = res.pair.distance
    c_m, c_c = asm.component(MOTOR_GEAR).position, asm.component(CRANK_GEAR).position
    assert np.allclose(c_c[:2] - c_m[:2], [A, 0.0])
    u = np.linspace(0, 1, 4001)[:-1]
    curves = [res.pair.pitch_curve(k, u) * np.array([1.0, -1.0]) for k in (1, 2)]  # the printed (mirrored) pair

    def radius_towards(curve, turn, angle):
        ang = np.arctan2(curve[:, 1], curve[:, 0]) + turn
        rad = np.hypot(curve[:, 0], curve[:, 1])
        k = np.argsort((ang - angle + np.pi) % (2 * np.pi))
        return np.interp(np.pi, ((ang - angle + np.pi) % (2 * np.pi))[k], rad[k])

    alpha_c = traj.state(CRANK_GEAR)[:, 5]
    for t, ac in zip(traj.phases, alpha_c):
        r1 = radius_towards(curves[0], -2 * np.pi * t, 0.0)  # motor gear: clockwise, towards the crank
        r2 = radius_towards(curves[1], ac, np.pi)  # crank gear: towards the motor
        assert r1 + r2 == pytest.approx(A, abs=2e-3)


def test_the_outlines_are_the_written_svg(flattened):
    res, out = flattened
    o1, o2 = physical_outlines(res.pair, res.teeth, res.module)
    svg = (out / "gears.svg").read_text()
    assert f"{o1[0, 0]:.4f},{o1[0, 1]:.4f}" in svg and f"{o2[0, 0] + res.pair.distance:.4f},{o2[0, 1]:.4f}" in svg


def test_a_distance_that_cannot_print_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["gears", "flatten", str(CRANK), "--device", str(XM430), "--distance", "12", "--out", str(out)])
    assert rc == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "--distance" in err and len(err.strip().splitlines()) == 1


def test_a_motor_too_weak_even_after_flattening_exits_3(tmp_path, capsys):
    # the stepper gives 0.35 (1 - 30/600) = 0.3325 N m at 30 rpm; the weighted crank needs more
    out = tmp_path / "o"
    rc = main(["gears", "flatten", str(CRANK), "--device", str(STEPPER), "--knots", "12", "--out", str(out)])
    assert rc == 3 and not out.exists()
    assert "0.332" in capsys.readouterr().err
