"""Bad input keeps its promise for every format in mechhw/files: through the CLI, exit 2 with
one line naming the file and the field, and nothing written."""

import json
from pathlib import Path

import numpy as np
import pytest

from mechhw.cli import main
from mechhw.design import mechanisms as M
from mechhw.files import database as FD
from mechhw.files import metric as FM

EXAMPLE = Path(__file__).resolve().parents[2] / "mechhw" / "examples"


@pytest.fixture(autouse=True)
def no_user_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def one_line(capsys, *words):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    return err


def curve_csv(path):
    mt = M.get("geared_fivebar_r-1")
    pts = mt.trace(mt.default, np.arange(16) / 16)[:, :2]
    path.write_text("x,y\n" + "".join(f"{x:.6f},{y:.6f}\n" for x, y in pts))
    return path


# ----- target curves (CSV, SVG) ----------------------------------------------------------------
TARGETS = {
    "short.csv": ("x,y\n0,0\n1,0\n1,1\n", "points"),
    "header.csv": ("u,v\n" + "1,2\n" * 8, "header"),
    "word.csv": ("x,y\n" + "1,2\n" * 6 + "1,two\n", "line 8, column y"),
    "nophase.csv": ("x,y,phase\n" + "".join(f"{k},{k * k % 5},nan\n" for k in range(8)), "phase"),
    "xml.svg": ("<svg><path d='M 0 0 L 1", "line 1"),
    "chars.svg": ("<svg xmlns='http://www.w3.org/2000/svg'><path d='M 0 0 L 9 9 ? 3'/></svg>", "path d"),
    "none.svg": ("<svg xmlns='http://www.w3.org/2000/svg'><g><text>hi</text></g></svg>", "path"),
}


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_bad_target_curve(tmp_path, capsys, name):
    text, field = TARGETS[name]
    f = tmp_path / name
    f.write_text(text)
    out = tmp_path / "out"
    assert main(["synthesize", str(f), "--out", str(out)]) == 2
    one_line(capsys, name, f": {field}:")
    assert not out.exists()


# ----- motion database (NPZ) -------------------------------------------------------------------
def _shipped():
    with np.load(FD.shipped_path(), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


DBS = {
    "format": lambda d: d.update(format=np.int64(7)),
    "curves": lambda d: d.pop("curves"),
    "anchors": lambda d: d.update(anchors=d["anchors"][:-1]),
    "type_index": lambda d: d.update(type_index=d["type_index"] + 100),
    "radius": lambda d: d.update(radius=np.float64(-1.0)),
    "weights": lambda d: d.update(weights=-np.ones(8)),
}


@pytest.mark.parametrize("field", sorted(DBS))
def test_bad_database(tmp_path, capsys, field):
    data = _shipped()
    DBS[field](data)
    db = tmp_path / "db.npz"
    np.savez(db, **data)
    out = tmp_path / "out"
    assert main(["synthesize", str(curve_csv(tmp_path / "c.csv")), "--db", str(db), "--out", str(out)]) == 2
    one_line(capsys, "db.npz", f": {field}:")
    assert not out.exists()


def test_database_that_is_not_npz(tmp_path, capsys):
    db = tmp_path / "db.npz"
    db.write_bytes(b"PK\x03\x04 not really a zip")
    out = tmp_path / "out"
    assert main(["synthesize", str(curve_csv(tmp_path / "c.csv")), "--db", str(db), "--out", str(out)]) == 2
    one_line(capsys, "db.npz", "cannot read a motion database")
    assert not out.exists()


# ----- metric file and labelled pairs (JSON) ------------------------------------------------------
def _metric_doc():
    from mechhw.design.metric import default_metric

    return FM.metric_to_json(default_metric())


METRICS = {
    "weights": lambda d: d.update(weights=[1, 2, -3, 4, 5, 6, 7, 8]),
    "names": lambda d: d.update(names=d["names"][::-1]),
    "gamma": lambda d: d.update(gamma=0),
    "format": lambda d: d.update(format=2),
    "n_samples": lambda d: d.update(n_samples=2.5),
}


@pytest.mark.parametrize("field", sorted(METRICS))
def test_bad_metric_file(tmp_path, capsys, field):
    doc = _metric_doc()
    METRICS[field](doc)
    m = tmp_path / "metric.json"
    m.write_text(json.dumps(doc))
    out = tmp_path / "db.npz"
    assert main(["db", "build", "--types", "geared_slider_r2", "--max-per-type", "5", "--metric", str(m),
                 "--out", str(out)]) == 2
    one_line(capsys, "metric.json", f": {field}:")
    assert not out.exists()


def test_metric_file_that_is_not_json(tmp_path, capsys):
    m = tmp_path / "metric.json"
    m.write_text('{"format": 1,\n "weights": [1, 2')
    out = tmp_path / "db.npz"
    assert main(["db", "build", "--max-per-type", "5", "--metric", str(m), "--out", str(out)]) == 2
    one_line(capsys, "metric.json", ": line 2:")
    assert not out.exists()


def test_a_good_metric_file_is_used(tmp_path, capsys):
    """The database records the weights of the metric it was explored with."""
    doc = _metric_doc()
    doc["weights"] = [3.0, 60.0, 0.5, 0, 0, 0, 10.0, 0]
    m = tmp_path / "metric.json"
    m.write_text(json.dumps(doc))
    out = tmp_path / "db.npz"
    assert main(["db", "build", "--types", "geared_slider_r2", "--max-per-type", "5", "--workers", "1",
                 "--metric", str(m), "--out", str(out)]) == 0
    np.testing.assert_array_equal(FD.load_database(out).weights, doc["weights"])


PAIRS = {
    "pairs[0].label": lambda d: d["pairs"][0].update(label="alike"),
    "pairs[0].b": lambda d: d["pairs"][0].update(b=10**6),
    "curves[0].points": lambda d: d["curves"][0].update(points=[[0, 0], [1, "x"]]),
}


@pytest.mark.parametrize("field", sorted(PAIRS))
def test_bad_pairs_file(tmp_path, capsys, field):
    from mechhw.design.metric import make_training_pairs

    doc = FM.pairs_to_json(make_training_pairs(1, n_similar=3, n_dissimilar=3))
    PAIRS[field](doc)
    p = tmp_path / "pairs.json"
    p.write_text(json.dumps(doc))
    out = tmp_path / "metric.json"
    assert main(["metric", "train", str(p), "--out", str(out)]) == 2
    one_line(capsys, "pairs.json", f": {field}:")
    assert not out.exists()


# ----- assembly (TOML) ---------------------------------------------------------------------------
ASSEMBLIES = {
    "format": lambda t: t.replace("format = 1", "format = 3", 1),
    "components[1].mass": lambda t: t.replace("mass = ", "mass = -", 1),
    "syntax": lambda t: t.replace("[[components]]", "[[components]", 1),
}


@pytest.mark.parametrize("case", sorted(ASSEMBLIES))
def test_bad_assembly(tmp_path, capsys, case):
    text = (EXAMPLE / "fourbar.toml").read_text()
    bad = ASSEMBLIES[case](text)
    assert bad != text
    f = tmp_path / "leg.toml"
    f.write_text(bad)
    out = tmp_path / "out"
    assert main(["simulate", str(f), "--out", str(out)]) == 2
    one_line(capsys, "leg.toml", "TOML syntax error" if case == "syntax" else f": {case}:")
    assert not out.exists()
