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
    asm = load_assembly(ROOT / design)
    _markers_where_the_solver_puts_them(asm, assembly_to_mjcf(asm), 24)


def _markers_where_the_solver_puts_them(asm, ex, steps: int) -> None:
    """MuJoCo placed at ``steps`` crank phases (its own loop closure): every marker site where
    mechhw's solver puts the marker, to 1e-9 m."""
    from mechhw.design.solver import simulate

    w = World(ex.xml, ex.crank_joint)
    t = np.arange(steps) / steps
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


def _wobbly(name: str, amp: float):
    """Library type ``name`` whose last gear pair is non-circular: ``alpha_a = offset + ratio alpha_b
    + amp sin(alpha_b - alpha_b0)`` (rad; the same pose at phase 0, then up to ``amp`` off)."""
    from mechhw.design.solver import simulate

    t = mechhw_type(name)
    asm = t.build(t.default)
    c = [c for c in asm.connections if isinstance(c, Phase)][-1]
    tr = simulate(asm, [0.0])
    b0 = float(tr.state(c.b)[0, 5])
    r = c.ratio
    c.profile = lambda a: (r * a + amp * np.sin(a - b0), r + amp * np.cos(a - b0))
    return asm


def test_a_profile_that_is_not_a_gear_pair_is_refused():
    asm = load_assembly(ROOT / "configs/examples/geared_fivebar.toml")
    for c in asm.connections:
        if isinstance(c, Phase):
            c.profile = lambda a: (-a - 0.01 * a * a, -1 - 0.02 * a)  # turns more on every turn
    with pytest.raises(AssemblyError, match="whole number of turns"):
        assembly_to_mjcf(asm)


@pytest.mark.parametrize("name", ["geared_fivebar_r-1", "geared_fivebar_r1"])
def test_non_circular_pair_agrees_with_virtual_work(name):
    """The profile rides in <custom>; World re-linearizes the coupling at every pose. Against
    mechhw's own kinematics of the profile (design.kinds.gear_phase) and virtual work."""
    asm = _wobbly(name, 0.15)
    ex = assembly_to_mjcf(asm)
    m = mujoco.MjModel.from_xml_string(ex.xml)
    assert m.nnumeric == 2 and len(ex.noncircular) == 1  # the driver ratio and one profile
    chk = torque_check(asm, ex, 30.0, steps=72)
    plain = torque_check(_wobbly(name, 0.0), assembly_to_mjcf(_wobbly(name, 0.0)), 30.0, steps=72)
    assert np.max(np.abs(chk.mechhw_Nm - plain.mechhw_Nm)) > 0.05 * chk.peak_Nm  # the profile matters
    assert chk.max_dev_Nm <= 1e-5 * chk.peak_Nm, chk.summary()
    assert chk.coupling_error_rad < 1e-5 and chk.loop_error_m < 1e-6, chk.summary()
    # kinematics: every marker where mechhw's solver puts it, on the non-circular phase
    _markers_where_the_solver_puts_them(asm, ex, 12)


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


# ----- every library type, and designed characters (gear trains to one input) -------------------------
@pytest.mark.parametrize("name", ["crank_slider", "geared_slider_r-1", "geared_slider_r1", "geared_slider_r2"])
def test_a_sliding_tree_joint_keeps_the_point_on_its_line(name):
    """Geometry only: for any slide and hinge values of a point_on_line joint in MuJoCo's tree,
    the sliding point stays on its line (the geared slider's line is on the child body, the
    crank-slider's on the parent: MuJoCo composes a body's joints in order, so the order
    decides whether the pivot stays on the point)."""
    from mechhw.design.assembly import PointOnLine
    from mechhw.files.mjcf import MM

    t = mechhw_type(name)
    asm = t.build(t.default)
    ex = assembly_to_mjcf(asm)
    m = mujoco.MjModel.from_xml_string(ex.xml)
    d = mujoco.MjData(m)
    pol = next(c for c in asm.all_connections() if isinstance(c, PointOnLine))
    child = next(c for c in (pol.a.component, pol.b.component) if any("slide" in j for j in ex.joints.get(c, [])))
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ex.joints[child]]
    assert sorted(int(m.jnt_type[i]) for i in ids) == sorted([int(mujoco.mjtJoint.mjJNT_SLIDE),
                                                               int(mujoco.mjtJoint.mjJNT_HINGE)])
    rng = np.random.default_rng(3)
    for _ in range(20):
        d.qpos[:] = 0.0
        for i in ids:
            d.qpos[m.jnt_qposadr[i]] = rng.uniform(-0.02, 0.02) if m.jnt_type[i] == mujoco.mjtJoint.mjJNT_SLIDE \
                else rng.uniform(-np.pi, np.pi)
        mujoco.mj_kinematics(m, d)

        def world(ref):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, ref.component)
            return d.xpos[b] + d.xmat[b].reshape(3, 3) @ (asm.component(ref.component).points[ref.point] * MM), b

        p, _ = world(pol.a)
        q, bl = world(pol.b)
        u = d.xmat[bl].reshape(3, 3) @ (pol.direction / np.linalg.norm(pol.direction))
        off = (p - q) - np.dot(p - q, u) * u
        assert np.linalg.norm(off) < 1e-12


def mechhw_type(name):
    from mechhw.design import mechanisms

    return mechanisms.get(name)


def _library_types():
    from mechhw.design import mechanisms

    return sorted(mechanisms.TYPES)


@pytest.mark.parametrize("name", _library_types())
def test_every_library_type_agrees_with_virtual_work(name):
    """Each type at its default parameters. Before, MuJoCo refused the geared types' gear discs
    (principal moments exactly [I/2, I/2, I]: A + B >= C failed on the 12-digit text) and the
    geared sliders locked (their slide ran before their hinge)."""
    t = mechhw_type(name)
    asm = t.build(t.default)
    chk = torque_check(asm, assembly_to_mjcf(asm), 30.0, steps=60)
    assert chk.max_dev_Nm <= 1e-5 * chk.peak_Nm, chk.summary()  # measured <= 1.4e-6 of peak
    assert chk.loop_error_m < 1e-6 and chk.coupling_error_rad < 1e-5  # measured <= 0.2 um, 2.4 urad


def designed_assembly(name: str, tmp_path_factory):
    """A bundled character designed (mechanisms attached, gear train to one input): its Assembly."""
    from tests.bundled import designed

    _, out = designed(name, tmp_path_factory)
    return load_assembly(out / "design.toml")


@pytest.fixture(scope="module", params=["froggy", "pushing_man", "ema_walk"])
def character(request, tmp_path_factory):
    return request.param, designed_assembly(request.param, tmp_path_factory)


def test_designed_character_agrees_with_virtual_work(character):
    """froggy (a geared slider, two geared five-bars, 16 gear couplings), pushing_man and ema_walk
    (43 couplings, 4 of them non-circular timing pairs)."""
    name, asm = character
    ex = assembly_to_mjcf(asm)
    assert len(ex.couplings) >= 15 and len(ex.loops) >= 6
    # froggy as the demo drives it; the others at 30 rpm on fewer phases (ema_walk's virtual-work
    # torque costs ~0.3 s per phase: one QR of its 400-column Jacobian each)
    rpm, steps = (10.0, 72) if name == "froggy" else (30.0, 24)
    chk = torque_check(asm, ex, rpm, steps=steps)
    assert chk.ok(rel=0.02, abs_Nm=1e-4), chk.summary()
    assert chk.max_dev_Nm <= 1e-5 * chk.peak_Nm, chk.summary()  # measured 1.6e-7 to 2.7e-7 of peak
    # soft constraints after one turn held at speed: loops to 0.05 um; the couplings of gears of
    # ~1e-7 kg m^2 leak (1 - impedance) of their unconstrained acceleration: up to 21 urad (0.0012 deg)
    assert chk.loop_error_m < 1e-6 and chk.coupling_error_rad < 1e-4, chk.summary()


def test_simulated_servo_turns_froggy_and_feels_the_predicted_load(tmp_path_factory):
    """Forward dynamics in MuJoCo under the XM430's torque (velocity mode, 10 rpm, no gearbox
    friction): a whole turn, no jam, and the servo's torque is mechhw's M(q) a + M'(q) w^2 / 2
    + G(q) + J_motor a along the measured motion."""
    from mechhw.design.schedule import Dynamics1D
    from mechhw.design.solver import simulate
    from mechhw.drivers.sim.motor import Friction
    from mechhw.drivers.sim.servo import ServoParams, ServoSim

    asm = designed_assembly("froggy", tmp_path_factory)
    ex = assembly_to_mjcf(asm)
    world = World(ex.xml, ex.crank_joint)
    s = ServoSim("XM430-W350", plant=world, params=ServoParams(friction=Friction(0.0, 0.0)))
    for reg, v in (("Operating Mode", 1), ("Torque Enable", 1), ("Goal Velocity", 44)):  # 10.08 rpm
        it = s.model.item(reg)
        assert s.write(it.addr, it.encode(v), s.t) == 0
    s.advance(1.0)
    rows = []
    for k in range(1, 1201):  # 6 s: one turn, sampled every 5 ms
        s.advance(1.0 + 5e-3 * k)
        rows.append((world.crank_q, world.crank_w, world.data.qacc[world.crank_dof], s.tau))
    q, w, a, tau = (np.array(c) / (2 * np.pi) for c in zip(*rows))
    tau = tau * 2 * np.pi
    assert np.ptp(q) > 1.0  # a whole turn
    dyn = Dynamics1D(simulate(asm, steps=360))
    expect = dyn.torque(q, w, a) + s.motor.J * a * 2 * np.pi
    peak = np.max(np.abs(dyn.torque(np.arange(360) / 360, np.full(360, 1 / 6), np.zeros(360))))
    assert np.max(np.abs(tau - expect)) < 0.01 * peak  # measured 0.07 %
