"""`mechhw build` from the command line on the bundled examples: the files a printer takes, checked
from the files alone (STL meshes placed by motion.csv, intersected with manifold3d), the design
file that still simulates, the report; bad input named with exit 2 and nothing written."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest

from mechhw.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "configs" / "examples"
trimesh = pytest.importorskip("trimesh")
m3 = pytest.importorskip("manifold3d")


def _build(tmp_path_factory, name: str) -> Path:
    out = tmp_path_factory.mktemp(name) / "out"
    assert main(["build", str(EXAMPLES / f"{name}.toml"), "--out", str(out), "--check-phases", "8"]) == 0
    return out


@pytest.fixture(scope="module")
def jansen(tmp_path_factory):
    return _build(tmp_path_factory, "jansen")


@pytest.fixture(scope="module")
def fivebar(tmp_path_factory):
    return _build(tmp_path_factory, "geared_fivebar")


def read_motion(out: Path):
    """phases (T,), part names (P,), placements (T, P, 4, 4) parsed with the csv module."""
    with open(out / "motion.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["phase", "part"] + [f"m{i}{j}" for i in range(3) for j in range(4)]
    phases = sorted({float(r[0]) for r in rows[1:]})
    names = list(dict.fromkeys(r[1] for r in rows[1:]))
    M = np.zeros((len(phases), len(names), 4, 4))
    M[..., 3, 3] = 1
    pi, ni = {p: k for k, p in enumerate(phases)}, {n: k for k, n in enumerate(names)}
    for r in rows[1:]:
        M[pi[float(r[0])], ni[r[1]], :3, :] = np.array(r[2:], float).reshape(3, 4)
    return np.array(phases), names, M


def stem(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_")


def solids(out: Path, names):
    """manifold3d solids of every part's STL, in its print frame."""
    res = []
    for n in names:
        mesh = trimesh.load(out / "parts" / f"{stem(n)}.stl", force="mesh")
        res.append(m3.Manifold(m3.Mesh(vert_properties=np.asarray(mesh.vertices, np.float32),
                                       tri_verts=np.asarray(mesh.faces, np.uint32))))
    return res


def overlaps(out: Path, every: int):
    """(a, b, phase, volume) of every pair of placed parts meeting by > 1e-3 mm^3 at every
    ``every``-th phase of motion.csv; a pin and its own cap are one pressed unit."""
    phases, names, M = read_motion(out)
    sol = solids(out, names)
    bad = []
    for t in range(0, len(phases), every):
        placed = [s.transform(M[t, i, :3, :]) for i, s in enumerate(sol)]
        box = np.array([np.asarray(p.bounding_box()) for p in placed])  # (P, 6)
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                if names[i].split(":", 1)[-1] == names[j].split(":", 1)[-1] and {names[i].split(":")[0], names[j].split(":")[0]} <= {"pin", "cap", "shaft"}:
                    continue
                if np.any(np.minimum(box[i, 3:], box[j, 3:]) <= np.maximum(box[i, :3], box[j, :3])):
                    continue
                v = (placed[i] ^ placed[j]).volume()
                if v > 1e-3:
                    bad.append((names[i], names[j], phases[t], v))
    return bad


@pytest.mark.parametrize("which", ["jansen", "fivebar"])
def test_every_file_and_every_part_watertight(which, request):
    out = request.getfixturevalue(which)
    for f in ("assembly.3mf", "motion.csv", "layers.svg", "layers.dxf", "design.toml", "animation.gif",
              "layers.png", "report.md"):
        assert (out / f).stat().st_size > 0, f
    phases, names, _ = read_motion(out)
    assert len(phases) == 72 and np.allclose(phases, np.arange(72) / 72, atol=1e-6)
    stls = sorted((out / "parts").glob("*.stl"))
    assert sorted(stem(n) + ".stl" for n in names) == [p.name for p in stls]
    for p in stls:
        mesh = trimesh.load(p, force="mesh")
        assert mesh.is_watertight and mesh.volume > 0, p.name
    scene = trimesh.load(out / "assembly.3mf")
    assert len(scene.geometry) == len(stls)
    ezdxf = pytest.importorskip("ezdxf")
    doc = ezdxf.readfile(out / "layers.dxf")
    used = {e.dxf.layer for e in doc.modelspace()}
    count = int(re.search(r"- (\d+) layers for", (out / "report.md").read_text()).group(1))
    walls = {"wall_" + n.split(":", 1)[1] for n in names if n.startswith("wall:")}
    assert used == {f"layer_{k}" for k in range(count)} | walls
    svg = (out / "layers.svg").read_text()
    assert all(f'id="{n}"' in svg for n in used)


@pytest.mark.parametrize("which", ["jansen", "fivebar"])
def test_parts_disjoint_on_a_subset_of_phases(which, request):
    assert overlaps(request.getfixturevalue(which), every=9) == []


def test_parts_disjoint_at_all_72_phases(fivebar):
    assert overlaps(fivebar, every=1) == []


def test_meshing_gears_share_a_layer_and_turn_together(fivebar):
    _, names, M = read_motion(fivebar)
    g1, g2 = names.index("gear1"), names.index("gear2")
    assert M[0, g1, 2, 3] == M[0, g2, 2, 3]
    a1 = np.unwrap(np.arctan2(M[:, g1, 1, 0], M[:, g1, 0, 0]))
    a2 = np.unwrap(np.arctan2(M[:, g2, 1, 0], M[:, g2, 0, 0]))
    assert np.allclose(a2 - a2[0], -(a1 - a1[0]), atol=1e-5)  # ratio -1 of the file


@pytest.mark.parametrize("which, name", [("jansen", "jansen"), ("fivebar", "geared_fivebar")])
def test_design_toml_simulates_the_same_motion(which, name, request):
    from mechhw.design.solver import simulate
    from mechhw.files.assembly import load_assembly

    built = simulate(load_assembly(request.getfixturevalue(which) / "design.toml"), steps=72)
    orig = simulate(load_assembly(EXAMPLES / f"{name}.toml"), steps=72)
    assert np.allclose(built.markers[..., :2], orig.markers[..., :2], atol=1e-6)
    assert len(np.unique(np.round(built.states[0, :, 2], 6))) > 2  # the layers' z offsets are applied


def test_report_lists_what_it_should(fivebar):
    text = (fivebar / "report.md").read_text()
    for s in ("Statistics (paper Table 1)", "| driving mechanisms | components | connections |", "proven optimal",
              "## Pins and shafts", "Unsupported shafts: none", "## Warnings", "(layers.png)", "(animation.gif)"):
        assert s in text, s
    m = re.search(r"- (\d+) layers for", text)
    _, names, M = read_motion(fivebar)
    plates = [i for i, n in enumerate(names) if ":" not in n]
    assert int(m.group(1)) == len(np.unique(np.round(M[0, plates, 2, 3], 6)))  # distinct layer heights
    vol = sum(trimesh.load(p, force="mesh").volume for p in (fivebar / "parts").glob("*.stl")) / 1000
    g = float(re.search(r"about ([0-9.]+) g of filament at 1.24", text).group(1))
    assert abs(g - round(vol * 1.24, 1)) <= 0.051


def test_blocked_crank_shaft_is_reported_unsupported(jansen):
    """The Jansen crank sits between its two links, which both sweep across the crank axis at
    some phase: measured here on the placed STL meshes, the shaft cannot reach a wall."""
    text = (jansen / "report.md").read_text()
    assert "Unsupported shafts: `shaft crank`" in text
    phases, names, M = read_motion(jansen)
    sol = dict(zip(names, solids(jansen, names)))
    crank = names.index("crank")
    lo = M[0, crank, 2, 3]
    hi = lo + np.asarray(sol["crank"].bounding_box())[5]
    r = 2.2  # the shaft's bearing radius (profile default 2.0 + 0.2)
    below = m3.Manifold.cylinder(lo - 1e-3 + 50, r, r, 64).translate((0, 0, -50))
    above = m3.Manifold.cylinder(50, r, r, 64).translate((0, 0, hi + 1e-3))
    hit_b = hit_a = False
    for t in range(len(phases)):
        for n in ("link_j", "link_k"):
            p = sol[n].transform(M[t, names.index(n), :3, :])
            hit_b |= (p ^ below).volume() > 1e-6
            hit_a |= (p ^ above).volume() > 1e-6
    assert hit_b and hit_a


def test_malformed_design_exit_2_nothing_written(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((EXAMPLES / "geared_fivebar.toml").read_text().replace('b = "link1.B"', 'b = "link1.Q"'))
    out = tmp_path / "out"
    assert main(["build", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "connections" in err[0]
    assert not out.exists()


def test_malformed_character_exit_2_nothing_written(tmp_path, capsys):
    bad = tmp_path / "char.toml"
    bad.write_text('format = 1\nbody = "body"\n[input]\nposition = [0, 0]\n'
                   '[[parts]]\nname = "body"\noutline = [[0, 0], [1, 0]]\n')
    out = tmp_path / "out"
    assert main(["build", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "char.toml" in err[0] and "parts[0]" in err[0]
    assert not out.exists()


def test_crank_pin_through_its_shaft_exit_3_names_pair_and_phase(tmp_path, capsys):
    """gear2's crank pin moved to 3.5 mm from its axis: the pin (radius 1.5) and the shaft
    (radius 2) overlap by construction, whatever the layers."""
    text = (EXAMPLES / "geared_fivebar.toml").read_text()
    text = text.replace("B = [0.0, 10.0, 0.0], pitch", "B = [0.0, 3.5, 0.0], pitch").replace(
        "B = [40.0, 10.0, 0.0], J", "B = [40.0, 3.5, 0.0], J")
    bad = tmp_path / "close.toml"
    bad.write_text(text)
    out = tmp_path / "out"
    assert main(["build", str(bad), "--out", str(out), "--check-phases", "8"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "pin:gear2.B-link2.B and shaft:gear2 intersect" in err[0] and "at phase 0.0000" in err[0]
    assert not out.exists()


@pytest.fixture(scope="module")
def one_leg(tmp_path_factory):
    """A one-curve character (the design test's), designed and built end to end."""
    from tests.test_cli_design import LEG

    d = tmp_path_factory.mktemp("leg")
    (d / "leg.toml").write_text(LEG)
    assert main(["build", str(d / "leg.toml"), "--out", str(d / "out"), "--check-phases", "4"]) == 0
    return d / "out"


def _area(poly) -> float:
    p = np.asarray(poly, float)
    return 0.5 * abs(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def test_character_builds_with_its_parts_as_plates(one_leg):
    import tomllib

    from tests.test_cli_design import LEG

    char = tomllib.loads(LEG)
    text = (one_leg / "report.md").read_text()
    row = text.split("| driving mechanisms |")[1].splitlines()[2]
    assert row.startswith(f"| {len(char['actuations'])} |")
    for part in char["parts"]:
        name = part["name"]
        stl = one_leg / "parts" / (f"wall_{name}.stl" if name == char["body"] else f"{name}.stl")
        mesh = trimesh.load(stl, force="mesh")
        assert mesh.is_watertight
        full = _area(part["outline"]) * part.get("thickness", 3.0)  # the outline extruded ...
        holes = len(part["points"]) * np.pi * 2.21 ** 2 * part.get("thickness", 3.0)  # ... less a hole per point (at most a 2.21 mm bearing)
        assert full - holes - 1e-6 <= mesh.volume <= full + 1e-6, name
    assert overlaps(one_leg, every=18) == []
    from mechhw.design.solver import simulate
    from mechhw.files.assembly import load_assembly

    tr = simulate(load_assembly(one_leg / "design.toml"), steps=72)
    assert tr.markers.shape == (72, len(char["actuations"]), 3)


def test_walls_chosen_on_the_command_line(tmp_path, capsys):
    """``--walls`` with no slot: the shaft the top wall held in the automatic build is now
    unsupported, and the report says which slots could have held it."""
    out = tmp_path / "out"
    assert main(["build", str(EXAMPLES / "jansen.toml"), "--out", str(out), "--check-phases", "1", "--walls", ""]) == 0
    text = (out / "report.md").read_text()
    assert "0 support wall(s) in slots []" in text
    assert "`shaft upper + shaft link_c`: it can be held only in slot(s) [" in text
    assert not [n for n in read_motion(out)[1] if n.startswith("wall:")]


@pytest.mark.parametrize("args, field", [(["--walls", "1,x"], "--walls"), (["--walls", "0,9"], "walls")])
def test_bad_wall_slots_exit_2_nothing_written(tmp_path, capsys, args, field):
    out = tmp_path / "out"
    assert main(["build", str(EXAMPLES / "jansen.toml"), "--out", str(out), "--check-phases", "1", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and ("0..4" in err[0] or "commas" in err[0]), err
    assert not out.exists()


def test_bad_supports_table_of_a_character_exit_2_nothing_written(tmp_path, capsys):
    src = (ROOT / "configs" / "characters" / "froggy.toml").read_text()
    bad = tmp_path / "froggy.toml"
    bad.write_text(src + '\n[supports]\nwalls = [0, -1]\n')
    out = tmp_path / "out"
    assert main(["build", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "froggy.toml" in err[0] and "supports.walls" in err[0], err
    assert not out.exists()


def test_supports_table_reads_auto_or_slots():
    from mechhw.errors import InputError
    from mechhw.files.character import supports_walls

    assert supports_walls({}) is None
    assert supports_walls({"supports": {"walls": "auto"}}) is None
    assert supports_walls({"supports": {"walls": [7, 0, 3, 0]}}) == [0, 3, 7]
    assert supports_walls({"supports": {"walls": []}}) == []
    for bad, field in (({"walls": [1.5]}, "supports.walls"), ({"walls": "all"}, "supports.walls"),
                       ({"walls": [True]}, "supports.walls"), ({"wall": [0]}, "supports")):
        with pytest.raises(InputError) as e:
            supports_walls({"supports": bad}, "c.toml")
        assert e.value.file == "c.toml" and e.value.field.startswith(field), (bad, e.value)
