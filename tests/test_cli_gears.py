"""`mechhw gears noncircular`: the file contract (pitch.csv, gears.svg, gears.json) and bad input (exit 2, nothing written)."""

import csv
import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from mechhw.cli import main


def write_profile(path, rows, header="alpha1,alpha2"):
    path.write_text(header + "\n" + "".join(f"{a},{b}\n" for a, b in rows))
    return path


def test_noncircular_writes_the_three_files(tmp_path, capsys):
    prof = write_profile(tmp_path / "p.csv", [(0.25, 0.15), (0.5, 0.5), (0.75, 0.85)])
    out = tmp_path / "out"
    assert main(["gears", "noncircular", str(prof), "--distance", "60", "--module", "1.5", "--out", str(out)]) == 0
    assert "teeth" in capsys.readouterr().out
    rows = list(csv.DictReader(open(out / "pitch.csv")))
    assert list(rows[0]) == ["alpha", "r1", "f", "r2"] and len(rows) == 720
    a, r1, f, r2 = (np.array([float(r[k]) for r in rows]) for k in ("alpha", "r1", "f", "r2"))
    np.testing.assert_allclose(a, np.arange(720) / 720, atol=1e-6)
    np.testing.assert_allclose(r1 + r2, 60.0, atol=2e-6)
    # f' = r1 / r2, by central differences of the written f column (periodic: f(a + 1) = f(a) + 1)
    fp = (np.roll(f, -1) - np.roll(f, 1) + np.r_[0, np.zeros(718), 1] + np.r_[1, np.zeros(719)]) * 360
    np.testing.assert_allclose(fp, r1 / r2, rtol=2e-3)
    for x, y in ((0.25, 0.15), (0.5, 0.5), (0.75, 0.85)):  # the user's samples are met
        assert f[round(x * 720)] == pytest.approx(y, abs=1e-9)
    info = json.loads((out / "gears.json").read_text())
    n, m = info["teeth"], info["module_mm"]
    L = info["arc_length_mm"]
    assert abs(L[0] - L[1]) <= 1e-3 * L[0] and L[0] / n == pytest.approx(math.pi * m, rel=1e-7)
    assert abs(m - 1.5) <= 1.5 / (2 * n)
    lo, hi = info["pressure_angle_deg"]
    assert lo < 20 < hi
    assert info["min_radius_of_curvature_mm"]["gear1"]["convex"] > 0 and info["concave"] == {"gear1": [], "gear2": []}
    # the polygon arc length of pitch.csv's curve 1 (polar r1 at angle -2 pi alpha) agrees with gears.json
    th = -2 * np.pi * a
    xy = np.stack([r1 * np.cos(th), r1 * np.sin(th)], -1)
    assert np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T).sum() == pytest.approx(L[0], rel=1e-3)
    svg = ET.parse(out / "gears.svg").getroot()
    paths = {p.get("id"): p.get("d") for p in svg.iter("{http://www.w3.org/2000/svg}path")}
    assert {"gear1", "gear2"} <= set(paths) and paths["gear1"].count("L") > 20 * n


def test_old_column_names_are_read(tmp_path):
    prof = write_profile(tmp_path / "p.csv", [(0.5, 0.4)], header="input,output")
    assert main(["gears", "noncircular", str(prof), "--distance", "50", "--out", str(tmp_path / "o")]) == 0


@pytest.mark.parametrize("rows,args,field", [
    ([(0.3, 0.5), (0.35, 0.2)], [], "alpha2"),  # turns back
    ([(0.25, 0.15), (0.5, 0.5), (0.75, 0.85)], ["--teeth", "100"], "--teeth"),  # module under 1 mm
    ([(0.25, 0.15), (0.5, 0.5), (0.75, 0.85)], ["--teeth", "30", "--module", "1.5"], "--teeth"),  # N and m disagree
    ([(0.2, 0.1), (0.5, 0.5), (0.8, 0.9)], ["--teeth", "12"], "--teeth"),  # curvature too tight for the teeth
    ([(0.25, "x")], [], "alpha2"),
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, rows, args, field):
    prof = write_profile(tmp_path / "p.csv", rows)
    out = tmp_path / "out"
    assert main(["gears", "noncircular", str(prof), "--distance", "40", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(prof) in err[0] and field in err[0]
    assert not out.exists()


def test_missing_columns_and_bad_distance(tmp_path, capsys):
    bad = tmp_path / "p.csv"
    bad.write_text("a,b\n0.5,0.5\n")
    assert main(["gears", "noncircular", str(bad), "--distance", "40", "--out", str(tmp_path / "o")]) == 2
    assert "alpha1,alpha2" in capsys.readouterr().err
    good = write_profile(tmp_path / "q.csv", [(0.5, 0.5)])
    assert main(["gears", "noncircular", str(good), "--distance", "-1", "--out", str(tmp_path / "o")]) == 2
    assert "--distance" in capsys.readouterr().err and not (tmp_path / "o").exists()
