"""`mechhw synthesize` on a timed curve (the untimed mechanism plus a non-circular timing pair) and with --module.

The target is a four-bar's coupler curve whose point j is reached at input phase phi_j = j / m
but at the four-bar's phase h(phi_j), h(phi) = phi + 0.4 sin(2 pi phi) / (2 pi): a known,
strongly non-uniform timing. The written assembly, simulated from the file at phi_j, must put
its marker on target point j as closely as the untimed fit passes the points (Eq. 2 with timing),
where the same linkage without the pair, at its best common phase shift, misses by far more.
"""

import json

import numpy as np
import pytest

from mechhw.cli import main
from mechhw.design import mechanisms as M
from mechhw.design.gears.timing import DRIVER, OUTPUT
from mechhw.design.solver import simulate
from mechhw.files import load_assembly

PHI = np.arange(40) / 40


@pytest.fixture(autouse=True)
def no_user_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def test_timed_curve_gives_linkage_plus_pair(tmp_path):
    mt = M.get("fourbar")
    h = PHI + 0.4 * np.sin(2 * np.pi * PHI) / (2 * np.pi)
    pts = mt.trace(mt.default, h)[:, :2] * 1.5 + np.array([30.0, 5.0])
    f = tmp_path / "timed.csv"
    f.write_text("x,y,phase\n" + "".join(f"{x:.6f},{y:.6f},{t:.6f}\n" for (x, y), t in zip(pts, PHI)))
    out = tmp_path / "out"
    assert main(["synthesize", str(f), "--top", "2", "--time-limit", "4", "--out", str(out)]) == 0
    info = json.loads((out / "result.json").read_text())
    tp = info["timing_pair"]
    asm = load_assembly(out / "assembly.toml")
    names = {c.name for c in asm.components}
    assert {DRIVER, OUTPUT} <= names and asm.drivers()[0].component == DRIVER
    err = np.linalg.norm(simulate(asm, phases=PHI).marker("P")[:, :2] - pts, axis=1)
    span = np.ptp(pts, axis=0).max()
    assert np.sqrt(np.mean(err ** 2)) == pytest.approx(tp["timed_rms_mm"], abs=1e-5)  # the file keeps ~1e-7 mm
    assert np.sqrt(np.mean(err ** 2)) <= 1.05 * info["best"]["rms_mm"] + 1e-3 * span
    assert err.max() < 0.03 * span
    # the linkage alone (the driver back on its crank), at its best start phase, misses the timing
    plain = M.get(info["best"]["type"]).build(np.array(list(info["best"]["parameters"].values())))
    curve = simulate(plain, phases=np.arange(720) / 720).marker("P")[:, :2]
    p = info["best"]["placement"]
    a = np.radians(p["angle_deg"])
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    placed = p["scale"] * curve @ R.T + np.array(p["translation_mm"])
    k = (np.arange(720)[:, None] + np.round(PHI * 720).astype(int)[None]) % 720  # every common shift
    miss = np.linalg.norm(placed[k] - pts[None], axis=2).max(axis=1)
    assert miss.min() > 5 * err.max()


def test_module_snaps_the_gears_and_reports_what_it_cost(tmp_path):
    """--module: the written geared mechanism meshes teeth of that module (distance m (z1 + z2) / 2)
    and result.json's gear_snap reports the curve error before and after, which the file reproduces."""
    from mechhw.design.synthesis import curve_distance

    mt = M.get("geared_fivebar_r-1")
    pts = mt.trace(mt.default, np.arange(20) / 20)[:, :2] * 1.3 + np.array([50.0, 10.0])
    f = tmp_path / "c.csv"
    f.write_text("x,y\n" + "".join(f"{x:.6f},{y:.6f}\n" for x, y in pts))
    out = tmp_path / "out"
    assert main(["synthesize", str(f), "--top", "2", "--time-limit", "3", "--module", "1.5", "--out", str(out)]) == 0
    info = json.loads((out / "result.json").read_text())
    snap = info["gear_snap"]
    assert snap["module_mm"] == 1.5 and snap["rms_mm"]["reoptimized"] <= snap["rms_mm"]["snapped"] + 1e-12
    asm = load_assembly(out / "assembly.toml")
    comps = {c.name: c for c in asm.components}
    z1, z2 = snap["teeth"][:2]
    d = np.linalg.norm(comps["gear1"].position[:2] - comps["gear2"].position[:2])
    if M.get(info["best"]["type"]).gear_ratio < 0:
        assert d == pytest.approx(1.5 * (z1 + z2) / 2, rel=1e-9)
    for name, z in zip(("gear1", "gear2"), (z1, z2)):
        assert np.linalg.norm(comps[name].points["pitch"]) == pytest.approx(1.5 * z / 2, rel=1e-9)
    tr = simulate(asm, np.arange(720) / 720)
    dist = curve_distance(pts, tr.markers[:, 0, :2])
    assert np.sqrt(np.mean(dist ** 2)) == pytest.approx(snap["rms_mm"]["reoptimized"], rel=1e-3, abs=1e-4)
    assert info["best"]["rms_mm"] == pytest.approx(snap["rms_mm"]["reoptimized"])
