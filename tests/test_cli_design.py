"""`mechhw design` from the command line: one small character end to end, and bad input named
with its exit code and nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mechhw.cli import main

ROOT = Path(__file__).resolve().parents[1]
LEG = """format = 1
name = "one_leg"
body = "body"

[input]
position = [10, -215]

[gearbox]
center = [10, -170]
size = [260, 110]

[synthesis]
time_limit = 1.0

[[parts]]
name = "body"
outline = [[-18, -6], [18, -6], [18, 14], [-18, 14]]
points = { hip = [0, 0] }

[[parts]]
name = "thigh"
outline = [[-4, 0], [4, 0], [18, -56], [10, -56]]
points = { hip = [0, 0], knee = [14, -56] }

[[parts]]
name = "shin"
outline = [[10, -56], [18, -56], [24, -110], [16, -110]]
points = { knee = [14, -56], ankle = [4, -104], toe = [20, -110] }

[[pins]]
a = "body.hip"
b = "thigh.hip"

[[pins]]
a = "thigh.knee"
b = "shin.knee"

[[actuations]]
name = "foot"
point = "shin.toe"
attach = "shin.ankle"
curve = [[35, -96], [31.5, -92.5], [22, -90], [6, -89], [-10, -90], [-19.5, -92.5], [-23, -96],
         [-19.5, -97], [-10, -97.6], [6, -97.8], [22, -97.6], [31.5, -97]]
"""


def _run(tmp_path, text, capsys, name="leg.toml"):
    f = tmp_path / name
    f.write_text(text)
    out = tmp_path / "out"
    code = main(["design", str(f), "--out", str(out)])
    return code, capsys.readouterr(), out


def test_design_one_leg(tmp_path, capsys):
    code, cap, out = _run(tmp_path, LEG, capsys)
    assert code == 0, cap.err
    assert sorted(p.name for p in out.iterdir()) == ["cycle.gif", "design.json", "design.png", "design.toml"]
    info = json.loads((out / "design.json").read_text())
    (c,) = info["curves"]
    assert c["name"] == "foot" and c["rms_mm"] < 0.1 * c["span_mm"]
    assert info["statistics"]["drivers"] == 1
    assert "foot:" in cap.out and "wrote" in cap.out
    # the written assembly simulates through `mechhw simulate`
    assert main(["simulate", str(out / "design.toml"), "--out", str(tmp_path / "sim")]) == 0


@pytest.mark.parametrize("old, new, code, words", [
    ('point = "shin.toe"', 'point = "shinbone.toe"', 2, ["actuations[0].point", "shinbone"]),
    ('attach = "shin.ankle"', 'attach = "shin.heel"', 2, ["actuations[0].attach", "heel"]),
    ('b = "shin.knee"', 'b = "shin.kne"', 2, ["pins[1].b", "kne"]),
    ('format = 1', 'format = 2', 2, ["format"]),
    ('[gearbox]', '[gearbox]\ncolour = "red"', 2, ["gearbox.colour"]),
    ('[[35, -96]', '[[135, -96]', 2, ["actuations[0].curve", "foot", "point 1", "reach"]),
    ('size = [260, 110]', 'size = [40, 30]', 3, ["foot", "gear box"]),
])
def test_bad_input_is_named_and_nothing_is_written(tmp_path, capsys, old, new, code, words):
    assert old in LEG
    got, cap, out = _run(tmp_path, LEG.replace(old, new, 1), capsys)
    assert got == code, cap.err
    line = cap.err.strip().splitlines()[-1]  # after the progress bar, if the design had started
    assert line.startswith("mechhw design:")
    for w in words:
        assert w in line
    if code == 2:
        assert "leg.toml" in line
    assert not out.exists()


def test_a_character_file_that_does_not_exist(tmp_path, capsys):
    code = main(["design", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "out")])
    assert code == 2 and "no such file" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
