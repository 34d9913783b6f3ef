"""Mechanism builders and the solver against independent closed-form kinematics.

The closed forms here are written with complex numbers and the law of cosines, apart from
``mechanisms.py`` (which uses vector circle intersection); branches are chosen by plain
geometric words at the drawn pose (higher / lower / further left) and then kept.
"""

from __future__ import annotations

import csv
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

from mechhw.design import mechanisms as M

REPO = pathlib.Path(__file__).resolve().parents[2]
CONTRACT = REPO.parent / "shared" / "contract"  # the shared contract beside the checkout
N = 72
T = np.arange(N + 1) / N  # includes t = 1 for cycle closure
TOL = 1e-6  # mm


def solver():
    from mechhw.design import solver as S  # a broken import must fail, never skip

    return S


# ----- independent closed forms (complex plane) --------------------------------------------
def apex(p1, r1, p2, r2, side):
    """Point at r1 from p1 and r2 from p2; side +1 turns counter-clockwise from p1->p2."""
    d = p2 - p1
    D = np.abs(d)
    cos_g = (r1**2 + D**2 - r2**2) / (2 * r1 * D)
    assert np.all(np.abs(cos_g) <= 1), "loop does not close"
    return p1 + r1 * np.exp(1j * (np.angle(d) + side * np.arccos(cos_g)))


def pick(p1, r1, p2, r2, prefer):
    """The side (+1/-1) whose drawn-pose (index 0) apex ``prefer`` chooses."""
    cand = {s: apex(p1[:1], r1, p2[:1], r2, s)[0] for s in (+1, -1)}
    return prefer(cand)


def higher(c):
    return max(c, key=lambda s: c[s].imag)


def lower(c):
    return min(c, key=lambda s: c[s].imag)


def lefter(c):
    return min(c, key=lambda s: c[s].real)


def frame_point(base, toward, u, v):
    return base + (u + 1j * v) * np.exp(1j * np.angle(toward - base))


def fourbar_cf(p, t):
    a, b, c, d, phi, u, v = p
    B = a * np.exp(2j * np.pi * t)
    D = d * np.exp(1j * phi) * np.ones_like(B)
    # drawn-pose branch of the library: C left of B->D, i.e. the "elbow up" for D on +x
    C = apex(B, b, D, c, +1)
    return frame_point(B, C, u, v)


def slider_cf(p, t):
    r, l, e, psi, u, v = p
    th = 2 * np.pi * t - psi  # crank angle measured from the slider line
    x = r * np.cos(th) + np.sqrt(l**2 - (e - r * np.sin(th)) ** 2)  # slider formula
    rot = np.exp(1j * psi)
    B = r * np.exp(2j * np.pi * t)
    S = (x + 1j * e) * rot
    return frame_point(B, S, u, v)


def fivebar_cf(p, t, ratio):
    d, phi, r1, r2, th2, L1, L2, u, v = p
    B1 = r1 * np.exp(2j * np.pi * t)
    B2 = d * np.exp(1j * phi) + r2 * np.exp(1j * (th2 + ratio * 2 * np.pi * t))
    J = apex(B1, L1, B2, L2, +1)
    return frame_point(B1, J, u, v)


def gslider_cf(p, t, ratio):
    d, phi, r1, r2, th2, L, u, v = p
    B = r1 * np.exp(2j * np.pi * t)
    Q = d * np.exp(1j * phi) + r2 * np.exp(1j * (th2 + ratio * 2 * np.pi * t))
    return frame_point(B, Q, u, v)


def jansen_cf(p, t):
    a, b, c, d, e, f, g, h, i, j, k, l, m = p
    Mp = m * np.exp(2j * np.pi * t)
    Z = complex(-a, -l) * np.ones_like(Mp)
    J1 = apex(Mp, j, Z, b, pick(Mp, j, Z, b, higher))
    J2 = apex(Mp, k, Z, c, pick(Mp, k, Z, c, lower))
    J3 = apex(Z, d, J1, e, pick(Z, d, J1, e, lefter))
    J4 = apex(J3, f, J2, g, pick(J3, f, J2, g, lower))
    return apex(J2, i, J4, h, pick(J2, i, J4, h, lower))


def xy(z):
    return np.stack([z.real, z.imag], axis=-1)


CASES = [("fourbar", fourbar_cf), ("crank_slider", slider_cf), ("jansen", jansen_cf)]
CASES += [(f"geared_fivebar_r{int(r)}", lambda p, t, r=r: fivebar_cf(p, t, r)) for r in M.GEAR_RATIOS]
CASES += [(f"geared_slider_r{int(r)}", lambda p, t, r=r: gslider_cf(p, t, r)) for r in M.GEAR_RATIOS]
IDS = [c[0] for c in CASES]


# ----- library closed form and drawn pose vs the independent truth (no solver needed) -------
@pytest.mark.parametrize("name,cf", CASES, ids=IDS)
def test_trace_matches_independent_closed_form(name, cf):
    mt = M.get(name)
    rng = np.random.default_rng(7)
    for p in [mt.default, *mt.sample(rng, 5)]:
        got = mt.trace(p, T)
        np.testing.assert_allclose(got[:, :2], xy(cf(p, T)), atol=TOL, rtol=0)
        assert np.all(got[:, 2] == 0)


@pytest.mark.parametrize("name,cf", CASES, ids=IDS)
def test_drawn_pose_marker_is_closed_form_at_phase_zero(name, cf):
    mt = M.get(name)
    asm = mt.build(mt.default)
    (mk,) = [m for m in asm.markers if m.name == mt.marker]
    comp = asm.component(mk.point.component)
    P = comp.position + comp.points[mk.point.point]
    np.testing.assert_allclose(P[:2], xy(cf(mt.default, np.zeros(1)))[0], atol=TOL)


def test_jansen_holy_numbers_reproduce_published_pose():
    """Jansen's leg with the crank pointing up, relative to the crank axis (holy numbers)."""
    foot = jansen_cf(M.JANSEN_HOLY, np.array([0.25]))[0]
    # published drawing: axle (38, 7.8), foot (30.3109, -82.5894) with the fixed pivot at 0
    assert abs(foot - complex(30.3109 - 38, -82.5894 - 7.8)) < 1e-3
    path = jansen_cf(M.JANSEN_HOLY, T)
    # the long, flat stride: over a third of the cycle within 0.5 mm of the lowest point
    assert np.ptp(path.real) > 60 and np.mean(path.imag < path.imag.min() + 0.5) > 1 / 3


def test_fourbar_default_is_the_contract_example():
    """The default four-bar is the contract's crank-rocker (same coupler point)."""
    want = read_csv(CONTRACT / "fourbar.expected.csv", "P")
    t = np.arange(len(want)) / len(want)
    np.testing.assert_allclose(fourbar_cf(M.get("fourbar").default, t), want[:, 1] + 1j * want[:, 2], atol=2e-8)


# ----- solver at every phase vs the independent closed form -------------------------------
@pytest.mark.parametrize("name,cf", CASES, ids=IDS)
def test_solver_matches_closed_form_every_phase(name, cf):
    S = solver()
    mt = M.get(name)
    traj = S.simulate(mt.build(mt.default), phases=T)
    got = traj.marker(mt.marker)
    np.testing.assert_allclose(got[:, :2], xy(cf(mt.default, T)), atol=TOL, rtol=0)
    np.testing.assert_allclose(got[:, 2], 0, atol=TOL)
    # cycle closure: phase 0 and phase 1 are the same configuration
    np.testing.assert_allclose(got[0], got[-1], atol=TOL)
    np.testing.assert_allclose(traj.states[0], traj.states[-1] - _phase_wrap(traj.states), atol=1e-6)


def _phase_wrap(states):
    """Phases may have gone round whole turns between t = 0 and t = 1: remove them."""
    d = states[-1] - states[0]
    w = np.zeros_like(d)
    w[..., 3:] = np.round(d[..., 3:] / (2 * np.pi)) * 2 * np.pi
    return w


@pytest.mark.parametrize("ratio", M.GEAR_RATIOS)
def test_solver_geared_fivebar_random_parameters(ratio):
    S = solver()
    mt = M.get(f"geared_fivebar_r{int(ratio)}")
    for p in mt.sample(np.random.default_rng(int(ratio) + 10), 3):
        got = S.simulate(mt.build(p), phases=T).marker("P")
        np.testing.assert_allclose(got[:, :2], xy(fivebar_cf(p, T, ratio)), atol=TOL)


def test_solver_fourbar_random_parameters():
    S = solver()
    mt = M.get("fourbar")
    for p in mt.sample(np.random.default_rng(3), 5):
        got = S.simulate(mt.build(p), phases=T).marker("P")
        np.testing.assert_allclose(got[:, :2], xy(fourbar_cf(p, T)), atol=TOL)


# ----- the assembly-file contract through the CLI -----------------------------------------
def read_csv(path, marker) -> np.ndarray:
    rows = list(csv.DictReader(open(path)))
    return np.array([[float(r["phase"]), float(r[f"{marker}_x"]), float(r[f"{marker}_y"])] for r in rows])


def cli_ready():
    import mechhw.jobs.simulate  # noqa: F401  (a broken import must fail, never skip)


def _mechhw_cmd():
    exe = shutil.which("mechhw")
    return [exe] if exe else [sys.executable, "-m", "mechhw.cli"]


@pytest.mark.parametrize("name,marker", [("fourbar", "P"), ("crank_slider", "S")])
def test_contract_examples_via_cli(name, marker, tmp_path):
    if not (CONTRACT / f"{name}.toml").exists():
        pytest.skip("contract examples not present")
    cli_ready()
    run = subprocess.run(_mechhw_cmd() + ["simulate", str(CONTRACT / f"{name}.toml"), "--steps", "36",
                                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    got = read_csv(tmp_path / "markers.csv", marker)
    want = read_csv(CONTRACT / f"{name}.expected.csv", marker)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=TOL, rtol=0)


@pytest.mark.parametrize("example", ["fourbar", "crank_slider", "geared_fivebar", "jansen", "gears"])
def test_example_configs_simulate_via_cli(example, tmp_path):
    cli_ready()
    path = REPO / "configs" / "examples" / f"{example}.toml"
    run = subprocess.run(_mechhw_cmd() + ["simulate", str(path), "--steps", "72", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    rows = list(csv.DictReader(open(tmp_path / "markers.csv")))
    assert len(rows) >= 72


@pytest.mark.parametrize("example,name,cf", [("fourbar", "fourbar", fourbar_cf), ("jansen", "jansen", jansen_cf),
                                             ("crank_slider", "crank_slider", slider_cf),
                                             ("geared_fivebar", "geared_fivebar_r-1",
                                              lambda p, t: fivebar_cf(p, t, -1.0))])
def test_example_configs_are_the_library_defaults(example, name, cf):
    """configs/examples/*.toml hold the library defaults: their drawn marker is the closed form."""
    import tomllib

    doc = tomllib.loads((REPO / "configs" / "examples" / f"{example}.toml").read_text())
    comp, pt = doc["markers"][0]["point"].split(".")
    (c,) = [c for c in doc["components"] if c["name"] == comp]
    np.testing.assert_allclose(c["points"][pt][:2], xy(cf(M.get(name).default, np.zeros(1)))[0], atol=1e-6)


def test_gears_example_crank_turns_at_minus_two(tmp_path):
    """configs/examples/gears.toml: crank tip T = O2 + 15 e^{i (90 deg - 2 * 2 pi t)}."""
    cli_ready()
    run = subprocess.run(_mechhw_cmd() + ["simulate", str(REPO / "configs/examples/gears.toml"), "--steps", "48",
                                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    got = read_csv(tmp_path / "markers.csv", "T")
    want = 30 + 15 * np.exp(1j * (np.pi / 2 - 2 * 2 * np.pi * got[:, 0]))
    np.testing.assert_allclose(got[:, 1] + 1j * got[:, 2], want, atol=TOL)
