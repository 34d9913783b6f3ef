"""The public API of ``mechhw`` (docs/api.md): every exported name, against independent truth."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mechhw
from tests.design.test_closed_form import fourbar_cf

ROOT = Path(__file__).resolve().parents[1]
FOURBAR = ROOT / "mechhw" / "examples" / "fourbar.toml"
TESTED = {"load_assembly", "save_assembly", "compile_assembly", "simulate", "solve", "mechanisms",
          "simulate_type", "synthesize", "open_driver"}


def test_every_exported_name_has_a_test_here():
    assert set(mechhw.__all__) == TESTED
    for name in mechhw.__all__:
        assert getattr(mechhw, name) is not None


def test_import_mechhw_is_light():
    code = "import sys, mechhw; print(sorted(m for m in ('numpy', 'scipy', 'matplotlib', 'mechhw.design') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr


def closed_form_P(steps):
    """The example four-bar's coupler point P (T, 2) mm by circle intersection (tests/design)."""
    z = fourbar_cf(mechhw.mechanisms.get("fourbar").default, np.arange(steps) / steps)
    return np.column_stack([z.real, z.imag])


def test_load_simulate_marker_and_state_match_the_closed_form():
    asm = mechhw.load_assembly(FOURBAR)
    tr = mechhw.simulate(asm, steps=72)
    P = tr.marker("P")
    assert P.shape == (72, 3)
    np.testing.assert_allclose(P[:, :2], closed_form_P(72), atol=1e-8)
    np.testing.assert_allclose(P[:, 2], 0.0, atol=1e-12)
    crank = tr.state("crank")
    assert crank.shape == (72, 6)
    # the driven crank turns one revolution per cycle: its angle is 2 pi t (+ its drawn angle 0)
    turn = np.angle(np.exp(1j * (crank[:, 5] - 2 * np.pi * tr.phases)))
    np.testing.assert_allclose(turn, 0.0, atol=1e-9)
    np.testing.assert_allclose(crank[:, :3], 0.0, atol=1e-9)  # pinned to the ground at A = origin


def test_save_then_load_traces_the_same_curve(tmp_path):
    out = tmp_path / "sub" / "leg.toml"
    mechhw.save_assembly(mechhw.load_assembly(FOURBAR), out)
    tr = mechhw.simulate(mechhw.load_assembly(out), steps=36)
    np.testing.assert_allclose(tr.marker("P")[:, :2], closed_form_P(36), atol=1e-8)
    assert [p.name for p in tmp_path.rglob("*")] == ["sub", "leg.toml"]  # nothing else left behind


def test_compile_once_and_solve_phases():
    model = mechhw.compile_assembly(mechhw.load_assembly(FOURBAR))
    assert list(model.comp_names) == ["ground", "crank", "coupler", "rocker"]
    t = np.array([0.0, 0.125, 0.5, 0.9])
    res = mechhw.solve(model, t)
    assert res.ok.tolist() == [True] and res.markers.shape == (1, 4, 1, 3)
    want = fourbar_cf(mechhw.mechanisms.get("fourbar").default, t)
    np.testing.assert_allclose(res.markers[0, :, 0, 0] + 1j * res.markers[0, :, 0, 1], want, atol=1e-8)
    # a Model is accepted by simulate too (compiled once, solved again)
    np.testing.assert_allclose(mechhw.simulate(model, steps=8).marker("P")[:, :2], closed_form_P(8), atol=1e-8)


def test_mechanism_registry_and_simulate_type():
    reg = mechhw.mechanisms
    assert {"fourbar", "crank_slider", "jansen"} <= set(reg.TYPES)
    assert reg.get("fourbar").name == "fourbar"
    tr = mechhw.simulate_type("fourbar", steps=24)  # the default: one member
    assert tr.ok.tolist() == [True]
    np.testing.assert_allclose(tr.marker(reg.get("fourbar").marker)[0, :, :2], closed_form_P(24), atol=1e-8)


def _dist_to_polyline(pts, curve):
    """Distance (m,) from points (m, 2) to the closed polyline curve (n, 2), brute force."""
    a, b = curve, np.roll(curve, -1, axis=0)
    ab = b - a
    u = np.clip(np.einsum("mnk,nk->mn", pts[:, None] - a[None], ab) / np.einsum("nk,nk->n", ab, ab), 0, 1)
    return np.linalg.norm(pts[:, None] - (a[None] + u[..., None] * ab[None]), axis=2).min(axis=1)


@pytest.fixture
def no_user_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def test_synthesize_points_and_file(tmp_path, no_user_cache):
    mt = mechhw.mechanisms.get("geared_fivebar_r-1")
    target = mt.trace(mt.default, np.arange(20) / 20)[:, :2] * 1.3 + [50.0, 10.0]
    res = mechhw.synthesize(target, k=1, time_limit=2.0)
    tr = mechhw.simulate(res.assembly(0), steps=720)
    d = _dist_to_polyline(target, tr.marker(mechhw.mechanisms.get(res.best.type).marker)[:, :2])
    assert d.max() < 0.05 * np.ptp(target, axis=0).max()
    csv = tmp_path / "c.csv"
    csv.write_text("x,y\n" + "".join(f"{x:.6f},{y:.6f}\n" for x, y in target))
    res2 = mechhw.synthesize(csv, k=1, time_limit=1.0)
    assert res2.candidates and np.allclose(res2.target, target, atol=1e-6)


def test_open_driver_on_the_simulated_servo():
    with mechhw.open_driver(ROOT / "configs" / "devices" / "sim-xm430.toml") as d:
        d.enable()
        d.move_to(0.25)
        s = d.telemetry()
        assert s.errors == () and s.phase == pytest.approx(0.25, abs=0.01)  # 0.088 deg ticks, settle band
        d.close()
    d.close()  # closing twice is safe


def _doc_examples():
    text = (ROOT / "docs" / "api.md").read_text()
    blocks = text.split("```python\n")[1:]
    return [b.split("```", 1)[0] for b in blocks]


@pytest.mark.parametrize("k", range(len(_doc_examples())))
def test_docs_api_examples_run(k, monkeypatch, tmp_path, capsys):
    """Every example of docs/api.md runs as written, from the checkout's root."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.chdir(ROOT)
    exec(compile(_doc_examples()[k], f"docs/api.md example {k + 1}", "exec"), {"__name__": "__doc_example__"})
