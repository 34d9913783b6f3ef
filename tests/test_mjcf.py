"""MJCF export: MuJoCo's dynamics of the exported design against mechhw's and closed forms."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from mechhw.cli import main  # noqa: E402
from mechhw.design.assembly import Phase  # noqa: E402
from mechhw.drivers.sim.world import World  # noqa: E402
from mechhw.errors import AssemblyError  # noqa: E402
from mechhw.files.assembly import load_assembly  # noqa: E402
from mechhw.files.mjcf import assembly_to_mjcf  # noqa: E402
from mechhw.jobs.export import torque_check  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ["configs/examples/fourbar.toml", "configs/examples/jansen.toml", "configs/examples/geared_fivebar.toml",
           "tests/data/weighted_crank.toml"]


@pytest.mark.parametrize("design", DESIGNS)
def test_masses_and_centres_of_mass_in_si(design):
    raw = tomllib.loads((ROOT / design).read_text())
    ex = assembly_to_mjcf(load_assembly(ROOT / design))
    m = mujoco.MjModel.from_xml_string(ex.xml)
    np.testing.assert_allclose(m.opt.gravity, raw["gravity"]["vector"])
    for c in raw["components"]:
        if c.get("fixed"):
            continue
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, c["name"])
        assert m.body_mass[b] == pytest.approx(c["mass"], rel=1e-12)
        np.testing.assert_allclose(m.body_ipos[b], np.array(c["com"]) * 1e-3, atol=1e-15)
        if "inertia" in c and c["inertia"][2] > 0:
            assert m.body_inertia[b][2] == pytest.approx(c["inertia"][2] * 1e-6, rel=1e-9)


@pytest.mark.parametrize("design", DESIGNS)
@pytest.mark.parametrize("rpm", [10.0, 60.0])
def test_mujoco_and_virtual_work_torque_agree(design, rpm):
    asm = load_assembly(ROOT / design)
    chk = torque_check(asm, assembly_to_mjcf(asm), rpm, steps=120)
    assert chk.ok(rel=0.02, abs_Nm=1e-4), chk.summary()
    assert chk.max_dev_Nm <= 1e-5 * chk.peak_Nm  # measured ~1e-8 of peak: a real error shows at once
    assert chk.loop_error_m < 1e-6


@pytest.mark.parametrize("design", DESIGNS + ["configs/examples/crank_slider.toml"])
def test_marker_paths_match_the_solver(design):
    """MuJoCo's kinematics (its own loop closure) puts each marker where mechhw's solver does."""
    from mechhw.design.solver import simulate

    asm = load_assembly(ROOT / design)
    ex = assembly_to_mjcf(asm)
    w = World(ex.xml, ex.crank_joint)
    t = np.arange(24) / 24
    tr = simulate(asm, t)
    for k, ph in enumerate(t):
        w.place(2 * np.pi * ph * ex.driver_ratio)
        for j, name in enumerate(tr.model.marker_names):
            site = mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_SITE, f"marker_{name}")
            np.testing.assert_allclose(w.data.site_xpos[site], tr.markers[k, j] * 1e-3, atol=1e-9)


def test_weighted_crank_closed_form():
    """tau = m g r cos(theta) + I alpha, m = 1 kg, r = 50 mm, I = m r^2 about the pin."""
    m_, g, r = 1.0, 9.81, 0.05
    ex = assembly_to_mjcf(load_assembly(ROOT / "tests/data/weighted_crank.toml"))
    w = World(ex.xml, ex.crank_joint)
    ph, tau = w.required_torque(30.0, steps=36)
    np.testing.assert_allclose(tau, m_ * g * r * np.cos(2 * np.pi * ph), atol=1e-9)
    # forward: under a motor torque the crank accelerates at (tau - m g r cos theta) / I
    w.place(0.3, 0.0)
    w.data.ctrl[w.drive_id] = 0.2
    mujoco.mj_forward(w.model, w.data)
    alpha = (0.2 - m_ * g * r * math.cos(0.3)) / (m_ * r * r)
    assert w.data.qacc[w.crank_dof] == pytest.approx(alpha, rel=1e-6)


def test_geared_fivebar_coupling_and_loop_hold_over_a_turn():
    ex = assembly_to_mjcf(load_assembly(ROOT / "configs/examples/geared_fivebar.toml"))
    w = World(ex.xml, ex.crank_joint)
    w.track(30.0, 2.0)
    m = w.model
    q = {j: w.data.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]]
         for j in ("gear1_hinge", "gear2_hinge")}
    assert q["gear1_hinge"] == pytest.approx(2 * np.pi, abs=0.05)  # one turn in 2 s
    assert q["gear2_hinge"] == pytest.approx(-q["gear1_hinge"], abs=1e-6)  # ratio -1
    assert w.loop_error() < 1e-6


def test_crank_slider_exports_with_a_slide_joint():
    ex = assembly_to_mjcf(load_assembly(ROOT / "configs/examples/crank_slider.toml"))
    m = mujoco.MjModel.from_xml_string(ex.xml)
    assert mujoco.mjtJoint.mjJNT_SLIDE in set(m.jnt_type)
    asm = load_assembly(ROOT / "configs/examples/crank_slider.toml")
    assert torque_check(asm, ex, 30.0, steps=60).ok()


def test_a_slider_that_closes_the_loop_gets_a_carriage():
    """Pins first: the crank-slider's point_on_line becomes a carriage + connect."""
    from mechhw.design.solver import simulate
    from mechhw.files.mjcf import MjcfOptions

    asm = load_assembly(ROOT / "configs/examples/crank_slider.toml")
    ex = assembly_to_mjcf(asm, MjcfOptions(sliders_first=False))
    assert ex.joints["rod"] == ["rod_hinge"] and ex.floored_mass == ["slider0"]
    chk = torque_check(asm, ex, 30.0, steps=60)
    assert chk.max_dev_Nm <= 1e-4 * chk.peak_Nm
    assert chk.loop_error_m < 5e-5  # measured 20 um: a 1 mg carriage makes a softer constraint
    w = World(ex.xml, ex.crank_joint)
    tr = simulate(asm, [0.37])
    w.place(2 * np.pi * 0.37)
    site = mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_SITE, f"marker_{tr.model.marker_names[0]}")
    np.testing.assert_allclose(w.data.site_xpos[site], tr.markers[0, 0] * 1e-3, atol=1e-9)


def test_non_circular_gears_are_refused():
    asm = load_assembly(ROOT / "configs/examples/geared_fivebar.toml")
    for c in asm.connections:
        if isinstance(c, Phase):
            c.profile = lambda a: (-a, -np.ones_like(a))
    with pytest.raises(AssemblyError, match="non-circular"):
        assembly_to_mjcf(asm)


def test_cli_writes_a_model_mujoco_loads(tmp_path, capsys):
    out = tmp_path / "jansen.xml"
    assert main(["export", "mjcf", str(ROOT / "configs/examples/jansen.toml"), "--out", str(out),
                 "--check-rpm", "20"]) == 0
    m = mujoco.MjModel.from_xml_string(out.read_text())
    assert m.nv == 7 and m.neq == 3  # 7 moving parts on hinges; 3 loops closed by connect
    assert "torque check at 20 rpm" in capsys.readouterr().out


def test_cli_bad_design_exit_2_nothing_written(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "tests/data/weighted_crank.toml").read_text().replace('b = "crank.O"', 'b = "crank.Q"'))
    out = tmp_path / "out.xml"
    assert main(["export", "mjcf", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0]
    assert not out.exists()
