"""`mechhw synthesize` and `mechhw db build`: inputs (CSV, SVG), outputs, bad input (exit 2)."""

import json

import numpy as np
import pytest

from mechhw.cli import main
from mechhw.files import database as FD
from mechhw.design import mechanisms as M
from mechhw.files import target as targets
from mechhw.design.synthesis import curve_distance
from mechhw.design.solver import simulate
from mechhw.files import load_assembly


@pytest.fixture(autouse=True)
def no_user_cache(tmp_path, monkeypatch):
    """Use the shipped database, never a user's ~/.cache one."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def _curve():
    """A curve a geared five-bar traces (so a good fit exists), in mm, 20 points."""
    mt = M.get("geared_fivebar_r-1")
    return mt.trace(mt.default, np.arange(20) / 20)[:, :2] * 1.3 + np.array([50.0, 10.0])


def _csv(path, pts, header="x,y", phases=None):
    rows = [header] + [",".join(f"{v:.6f}" for v in (p if phases is None else (*p, t)))
                       for p, t in zip(pts, phases if phases is not None else [None] * len(pts))]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_csv_input_writes_a_runnable_assembly(tmp_path, capsys):
    pts = _curve()
    f = _csv(tmp_path / "c.csv", pts)
    out = tmp_path / "out"
    assert main(["synthesize", str(f), "--top", "2", "--time-limit", "3", "--out", str(out)]) == 0
    assert "best:" in capsys.readouterr().out
    info = json.loads((out / "result.json").read_text())
    assert info["best"]["type"] in M.DATABASE_TYPES
    assert len(info["alternatives"]) == 2
    assert info["timings_s"]["query"] > 0 and info["timings_s"]["optimization"] > 0
    assert (out / "match.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the assembly file traces the curve: its first marker, simulated from the file
    tr = simulate(load_assembly(out / "assembly.toml"), np.arange(720) / 720)
    d = curve_distance(pts, tr.markers[:, 0, :2])
    assert np.sqrt((d**2).mean()) == pytest.approx(info["best"]["rms_mm"], rel=1e-3, abs=1e-4)
    span = np.ptp(pts, axis=0).max()
    assert info["best"]["max_mm"] < 0.05 * span  # a 3 s budget on the small shipped database
    assert info["best"]["rms_mm"] <= info["best"]["seed_rms_mm"]
    # printable by default: without --gearbox the database candidates are those whose placed
    # extent fits a square of 4 spans; the optimized mechanism's bounding box is reported
    assert info["gearbox_mm"]["default"] is True
    assert info["gearbox_mm"]["size"] == pytest.approx([4 * span, 4 * span], abs=1e-5)
    box = info["mechanism_bbox_mm"]
    lo, hi = np.array(box["min"]), np.array(box["max"])
    assert np.all(tr.markers[:, 0, :2] >= lo - 1e-3) and np.all(tr.markers[:, 0, :2] <= hi + 1e-3)


def test_csv_with_phase_column_is_timed(tmp_path):
    pts = _curve()
    f = _csv(tmp_path / "c.csv", pts, "x,y,phase", np.arange(20) / 20)
    out = tmp_path / "out"
    assert main(["synthesize", str(f), "--top", "1", "--time-limit", "2", "--out", str(out)]) == 0
    info = json.loads((out / "result.json").read_text())
    assert info["target"]["timing"] is True and "phase_shift_rev" in info["best"]


def test_svg_input(tmp_path):
    # a closed path with every supported command, absolute and relative
    d = ("M 10 10 L 40 10 h 10 q 10 0 10 10 V 30 c 0 10 -10 10 -20 10 H 20 "
         "Q 10 40 10 30 l 0 -10 C 10 15 10 12 10 10 Z")
    svg = (f'<svg xmlns="http://www.w3.org/2000/svg" width="100" height="100">'
           f'<path d="{d}" fill="none"/><path d="M 0 0 L 1 1"/></svg>')
    f = tmp_path / "c.svg"
    f.write_text(svg)
    raw = targets.parse_svg_path(d)
    # independent truth: the corners and Bézier end points of the path
    for corner in ([10, 10], [40, 10], [50, 10], [60, 20], [60, 30], [40, 40], [20, 40], [10, 30], [10, 20]):
        assert np.min(np.linalg.norm(raw - corner, axis=1)) < 1e-9
    # the quadratic q 10 0 10 10 from (50, 10): midpoint at t = 1/2 is (57.5, 12.5)
    assert np.min(np.linalg.norm(raw - [57.5, 12.5], axis=1)) < 1e-9
    t = targets.load_target(f)
    assert len(t.points) == targets.SVG_POINTS and t.points[:, 1].max() <= -10 + 1e-9  # y flipped
    out = tmp_path / "out"
    assert main(["synthesize", str(f), "--top", "1", "--time-limit", "2", "--out", str(out)]) == 0
    assert (out / "assembly.toml").exists()
    # the file holds two paths: the result says which one was taken
    assert json.loads((out / "result.json").read_text())["target"]["path"] == "<path>, the first of 2 shapes (2 paths)"


BAD = {
    "few.csv": ("x,y\n0,0\n1,0\n1,1\n0,1\n0.5,2\n", "at least 6 points"),
    "nan.csv": ("x,y\n0,0\n1,0\n1,nan\n0,1\n0.5,2\n3,3\n", "finite"),
    "point.csv": ("x,y\n" + "2,3\n" * 8, "zero length and zero area"),
    "cols.csv": ("a,b\n" + "1,2\n" * 8, "missing column"),
    "text.csv": ("x,y\n" + "1,2\n" * 6 + "one,2\n", "expected a number"),
    "empty.svg": ("<svg xmlns='http://www.w3.org/2000/svg'></svg>", "no <path"),
    "broken.svg": ("<svg><path d='M 0 0 L", "not valid SVG"),
    "junk.svg": ("<svg><path d='M 0 0 L 5 5 X 3 Z'/></svg>", "unexpected characters"),
    "dot.svg": ("<svg><path d='M 3 3 L 3 3 L 3 3 Z'/></svg>", "zero length"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, name):
    text, msg = BAD[name]
    f = tmp_path / name
    f.write_text(text)
    out = tmp_path / "out"
    assert main(["synthesize", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and msg in err and name in err
    assert not out.exists()


def test_unreadable_files_exit_2(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["synthesize", str(tmp_path / "missing.csv"), "--out", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["synthesize", str(tmp_path), "--out", str(out)]) == 2  # a directory
    (tmp_path / "bin.csv").write_bytes(b"\xff\xfe\x00bad")
    assert main(["synthesize", str(tmp_path / "bin.csv"), "--out", str(out)]) == 2
    assert not out.exists()


def test_bad_options_exit_2(tmp_path, capsys):
    f = _csv(tmp_path / "c.csv", _curve())
    out = tmp_path / "out"
    for extra in (["--gearbox", "10"], ["--gearbox", "0,5"], ["--types", "nope"], ["--top", "0"]):
        assert main(["synthesize", str(f), "--out", str(out)] + extra) == 2
    assert not out.exists()


def test_db_build_command(tmp_path, capsys):
    out = tmp_path / "db.npz"
    assert main(["db", "build", "--types", "geared_slider_r2", "--max-per-type", "40", "--workers", "1",
                 "--out", str(out)]) == 0
    assert "wrote 40 curves" in capsys.readouterr().out
    db = FD.load_database(out)
    assert db.types == ("geared_slider_r2",) and len(db) == 40
    assert main(["db", "build", "--types", "nope", "--out", str(out)]) == 2
