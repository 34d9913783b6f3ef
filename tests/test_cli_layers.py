"""`mechhw layers`: the contract instance, bad files (exit 2, named, nothing written), an
infeasible instance (exit 3)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pysat")

from mechhw.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONTRACT = ROOT.parent / "shared" / "contract"


def _check(inst: dict, layers: dict) -> list[str]:
    """Constraint violations of an assignment, straight from the instance file's words."""
    bad = [f"{a}={b}" for a, b in inst["collide"] if layers[a] == layers[b]]
    for p in inst["pins"]:
        lo, hi = sorted((layers[p["a"]], layers[p["b"]]))
        bad += [f"{c} between {p['a']},{p['b']}" for c in p["crosses"] if lo <= layers[c] <= hi]
    return bad


@pytest.mark.skipif(not (CONTRACT / "layers_small.json").exists(), reason="shared contract not present")
def test_contract_small_instance(tmp_path):
    inst = json.loads((CONTRACT / "layers_small.json").read_text())
    want = json.loads((CONTRACT / "layers_small.expected.json").read_text())
    out = tmp_path / "res.json"
    proc = subprocess.run([sys.executable, "-m", "mechhw.cli", "layers", str(CONTRACT / "layers_small.json"),
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    assert (res["count"], res["pin_length"], res["optimal"]) == (want["count"], want["pin_length"], True)
    assert sorted(res["layers"]) == sorted(inst["components"])
    assert set(res["layers"].values()) == set(range(res["count"]))
    assert _check(inst, res["layers"]) == []
    assert sum(abs(res["layers"][p["a"]] - res["layers"][p["b"]]) for p in inst["pins"]) == res["pin_length"]
    assert res["seconds"] >= 0


def test_prints_result_without_out(tmp_path, capsys):
    f = tmp_path / "i.json"
    f.write_text(json.dumps({"components": ["a", "b", "c"], "collide": [["a", "b"], ["b", "c"], ["a", "c"]],
                             "pins": [{"a": "a", "b": "c", "crosses": ["b"]}]}))
    assert main(["layers", str(f), "--method", "lsu"]) == 0
    res = json.loads(capsys.readouterr().out)
    # a triangle needs 3 layers; b may not sit between a and c, so a-c are adjacent: length 1
    assert (res["count"], res["pin_length"], res["optimal"]) == (3, 1, True)
    assert res["layers"]["b"] in (0, 2)


BAD = [
    ("{not json", "", "JSON syntax error"),
    ('["a"]', "", "JSON object"),
    ('{"collide": []}', "components", "missing"),
    ('{"components": ["a", "a"]}', "components[1]", "duplicate"),
    ('{"components": ["a", 3]}', "components", "strings"),
    ('{"components": ["a", "b"], "collide": [["a", "x"]]}', "collide[0][1]", "unknown component 'x'"),
    ('{"components": ["a", "b"], "collide": [["a"]]}', "collide[0]", "pair"),
    ('{"components": ["a", "b"], "pins": [{"a": "a"}]}', "pins[0].b", "missing"),
    ('{"components": ["a", "b"], "pins": [{"a": "a", "b": "b", "crosses": ["a"]}]}', "pins[0].crosses[0]", "end"),
    ('{"components": ["a", "b"], "pins": [{"a": "a", "b": "b", "via": []}]}', "pins[0].via", "unknown key"),
    ('{"components": ["a"], "layers": 3}', "layers", "unknown key"),
]


@pytest.mark.parametrize("text,field,words", BAD)
def test_malformed_instance_exit_2_nothing_written(tmp_path, capsys, text, field, words):
    f = tmp_path / "bad.json"
    f.write_text(text)
    out = tmp_path / "res.json"
    assert main(["layers", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(f) in err and words in err
    if field:
        assert f": {field}:" in err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.json"]


def test_missing_file_exit_2(tmp_path, capsys):
    assert main(["layers", str(tmp_path / "none.json")]) == 2
    assert "none.json" in capsys.readouterr().err


def test_infeasible_instance_exit_3(tmp_path, capsys):
    # each pin crosses the third part: whatever the order, one part sits between the others
    f = tmp_path / "cyc.json"
    f.write_text(json.dumps({"components": ["a", "b", "c"], "collide": [],
                             "pins": [{"a": "a", "b": "b", "crosses": ["c"]}, {"a": "b", "b": "c", "crosses": ["a"]},
                                      {"a": "a", "b": "c", "crosses": ["b"]}]}))
    out = tmp_path / "res.json"
    assert main(["layers", str(f), "--out", str(out)]) == 3
    assert "no collision-free layering" in capsys.readouterr().err
    assert not out.exists()
