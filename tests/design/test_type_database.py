"""Mechanism types from files in the database, in synthesis, and exploration to saturation.

Independent truths: the built-in types' hand-written checks (``mechanism_library``) for the
general design margins; Newton continuation (``solve(closed_form=False)``, not the plan the
database runs) for the stored curves of a file-defined type; a known member's own curve for
synthesis (error as % of the curve's span); fresh uniform probes for saturation.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mechhw.cli import main
from mechhw.design import curves as cv
from mechhw.design import database as D
from mechhw.design import mechanisms as M
from mechhw.design import types as ty
from mechhw.design.fit import curve_distance
from mechhw.design.metric import default_metric
from mechhw.design.model import compile_batch
from mechhw.design.solver import simulate, solve
from mechhw.errors import AssemblyError, InputError
from mechhw.files import database as FD
from mechhw.files import load_assembly
from mechhw.files.mechanism_type import load_type, type_from_dict, type_from_text

ROOT = Path(__file__).resolve().parents[2]
SIXBAR = ROOT / "configs" / "mechanisms" / "stephenson_sixbar.toml"
FOURBAR = ROOT / "configs" / "mechanisms" / "fourbar.toml"
W = default_metric().weights


@pytest.fixture(autouse=True)
def no_user_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


# ----- the general check against the hand-written ones ----------------------------------------------
@pytest.mark.parametrize("name", M.DATABASE_TYPES + ("fourbar", "jansen"))
def test_general_check_agrees_with_the_hand_written_check(name):
    """Same verdict on 600 uniform probes at the same 720 phases; the exploration's check (96
    phases, margins tightened by CHECK_ALLOWANCE) never keeps a probe the hand-written one refuses."""
    mt, typ = M.get(name), ty.builtin(name)
    P = np.random.default_rng(11).uniform(mt.lower, mt.upper, (600, mt.nparams))
    hand = mt.valid_batch(P)
    assert 0.1 < hand.mean() < 0.95  # both verdicts occur
    np.testing.assert_array_equal(np.array([r is None for r in typ.check_batch(P)]), hand)
    _, explored = D._trace_curves(typ, P, D.N_TRACE)
    assert not (explored & ~hand).any()
    assert explored.sum() >= 0.9 * hand.sum()  # and the allowance costs little


@pytest.mark.parametrize("name", ["geared_slider_r2", "geared_fivebar_r-2", "jansen", "fourbar"])
def test_a_members_assembly_traces_the_closed_form(name):
    """``ParamType.build`` (what synthesis writes for a file type): Newton continuation on the
    built assembly against the hand-written closed-form trace of the same parameters."""
    mt, typ = M.get(name), ty.builtin(name)
    P = mt.sample(np.random.default_rng(5), 4)
    t = np.arange(36) / 36
    res = solve(compile_batch([typ.build(p) for p in P]), t, check_rank=False, closed_form=False)
    assert res.ok.all()
    np.testing.assert_allclose(res.markers[:, :, 0], mt.trace_batch(P, t), atol=1e-6)


def test_swivel_margins_are_read_off_the_drawing():
    typ = ty.builtin("geared_slider_r-1")
    mt = M.get("geared_slider_r-1")
    short = mt.params(length=30.0)  # Q travels up to ~50 mm from B: the link must be longer
    assert "link too short" in mt.check(short) and "link too short" in typ.check(short)
    near = mt.params(distance=25.0, crank1=12.0, crank2=12.0, ground_angle=0.0, phase2=np.pi)
    assert "within" in mt.check(near) and "within" in typ.check(near)


# ----- a type defined in a file in `db build` ---------------------------------------------------------
@pytest.fixture(scope="module")
def sixbar_db(tmp_path_factory):
    """fourbar and the Stephenson six-bar file, 250 curves each, through the CLI."""
    out = tmp_path_factory.mktemp("db") / "db.npz"
    code = main(["db", "build", "--types", f"fourbar,{SIXBAR}", "--max-per-type", "250", "--workers", "1",
                 "--out", str(out)])
    assert code == 0
    return out


def test_db_build_stores_a_file_type_self_contained(sixbar_db):
    with np.load(sixbar_db, allow_pickle=False) as z:
        assert [str(t) for t in z["types"]] == ["fourbar", "stephenson_sixbar"]
        text = SIXBAR.read_text()
        assert [str(s) for s in z["type_source"]] == ["", text]
        assert str(z["type_sha256"][1]) == hashlib.sha256(text.encode()).hexdigest()
    db = FD.load_database(sixbar_db)
    assert db.count("fourbar") == db.count("stephenson_sixbar") == 250
    typ = db.definitions["stephenson_sixbar"]
    assert typ.param_names == ("crank", "coupler", "rocker", "ground", "e_along", "e_left", "link5", "link6", "u", "v")
    assert typ.min_transmission == pytest.approx(np.radians(10)) and typ.source == SIXBAR.read_text()
    # every stored curve is what Newton continuation traces for the stored parameters
    sel = db.select(["stephenson_sixbar"])[:12]
    model = compile_batch([typ.build(db.params_of(i)) for i in sel])
    res = solve(model, np.arange(D.N_TRACE) / D.N_TRACE, check_rank=False, closed_form=False)
    assert res.ok.all()
    np.testing.assert_allclose(res.markers[:, :, 0, :2], db.curves[sel], atol=1e-6)
    # a Poisson-disk set: no two curves of the type closer than the radius
    all6 = db.select(["stephenson_sixbar"])
    d = cv.describe(db.curves[all6], db.anchors[all6])
    ia, ib = np.triu_indices(len(all6), 1)
    assert np.sqrt(cv.squared_differences(d[ia], d[ib]) @ W).min() >= db.radius


def test_a_stored_definition_is_checked_against_its_hash(sixbar_db, tmp_path):
    with np.load(sixbar_db, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["type_source"] = np.array(["", SIXBAR.read_text().replace("bounds = [5, 20]", "bounds = [5, 21]")])
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(InputError, match="type_sha256"):
        FD.load_database(bad)


def test_another_definition_under_a_known_name_is_refused():
    data = tomllib.loads(FOURBAR.read_text())
    data["type"]["name"] = "fourbar"  # a built-in's name
    with pytest.raises(AssemblyError, match="built-in"):
        ty.register(type_from_dict(data, "x.toml", source="x"))
    data["type"]["name"] = "fourbar_variant_test"
    ty.register(type_from_text(_dumps(data, 3), "a.toml"))
    with pytest.raises(AssemblyError, match="another definition"):
        ty.register(type_from_text(_dumps(data, 4), "b.toml"))


def _dumps(data, crank_hi):
    import tomli_w

    d = json.loads(json.dumps(data))
    d["parameters"]["crank"]["bounds"] = [3, crank_hi * 10]
    return tomli_w.dumps(d)


def test_process_pool_ships_a_file_type_and_matches_serial():
    typ = load_type(SIXBAR)
    a = D.build([typ], max_per_type=60, workers=1, seed=2)
    b = D.build(["geared_fivebar_r-1", typ], max_per_type=60, workers=2, seed=2)
    sa, sb = a.select(["stephenson_sixbar"]), b.select(["stephenson_sixbar"])
    np.testing.assert_array_equal(a.params[sa], b.params[sb][:, : typ.nparams])
    np.testing.assert_array_equal(a.curves[sa], b.curves[sb])


def test_bad_type_arguments_exit_2_and_write_nothing(tmp_path):
    out = tmp_path / "db.npz"
    assert main(["db", "build", "--types", "no_such_type", "--out", str(out)]) == 2
    assert main(["db", "build", "--types", "crank_slider", "--out", str(out)]) == 2  # closed form only
    bad = tmp_path / "t.toml"
    bad.write_text(SIXBAR.read_text().replace("bounds = [5, 20]", "bounds = [20, 5]"))
    assert main(["db", "build", "--types", str(bad), "--out", str(out)]) == 2
    assert main(["db", "build", "--types", f"{SIXBAR},{SIXBAR}", "--out", str(out)]) == 2
    assert not out.exists()


# ----- synthesize back a known member of the file type --------------------------------------------------
def test_synthesize_recovers_a_known_sixbar_curve(sixbar_db, tmp_path):
    typ = load_type(SIXBAR)
    rng = np.random.default_rng(8)
    while True:  # a member the database did not store (drawn afresh), that passes the check
        p = rng.uniform(typ.lower, typ.upper)
        if typ.check(p) is None:
            break
    truth = simulate(typ.build(p), steps=48).marker("P")[:, :2]  # the solver on the member's own assembly
    ang = 0.7
    R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    target = 1.4 * truth @ R.T + np.array([30.0, -12.0])
    f = tmp_path / "t.csv"
    f.write_text("x,y\n" + "\n".join(f"{x:.9f},{y:.9f}" for x, y in target) + "\n")
    out = tmp_path / "out"
    assert main(["synthesize", str(f), "--db", str(sixbar_db), "--types", str(SIXBAR), "--top", "3", "--gearbox", "500,500",
                 "--time-limit", "6", "--out", str(out)]) == 0
    info = json.loads((out / "result.json").read_text())
    assert info["best"]["type"] == "stephenson_sixbar"
    assert set(info["best"]["parameters"]) == set(typ.param_names)
    span = float(np.max(np.ptp(target, axis=0)))
    assert info["best"]["max_mm"] <= 0.01 * span  # within 1 % of the span
    # the written assembly traces the target (the solver, 720 phases)
    asm = load_assembly(out / "assembly.toml")
    curve = simulate(asm, steps=720).marker("P")[:, :2]
    assert curve_distance(target, curve).max() <= 0.01 * span


# ----- saturation -------------------------------------------------------------------------------------
def _narrow(name):
    """The four-bar file with a small box: few distinct curves, so it saturates in seconds."""
    data = tomllib.loads(FOURBAR.read_text())
    data["type"]["name"] = name
    for k, b in {"crank": [11, 13], "coupler": [34, 36], "rocker": [29, 31], "ground": [39, 41],
                 "ground_angle": [-5, 5], "u": [10, 20], "v": [8, 14]}.items():
        data["parameters"][k]["bounds"] = b
    return data


def test_exploration_to_saturation_leaves_nothing_to_find():
    typ = type_from_dict(_narrow("fourbar_narrow_test"), "narrow.toml")
    s = D.explore(typ, max_curves=None, seed=0, patience=3 * D.BATCH)
    assert s.saturated and 5 < s.accepted < 2000
    assert s.batches >= 3 and s.probes >= 3 * D.BATCH
    # fresh uniform probes: hardly any is farther than the radius from every stored curve
    P = np.random.default_rng(99).uniform(typ.lower, typ.upper, (1500, typ.nparams))
    c, ok = D._trace_curves(typ, P, D.N_TRACE)
    d_new = cv.describe(c[ok], typ.anchor)
    d_old = cv.describe(s.curves, typ.anchor)
    far = ~D.close_pairs(d_new, d_old, W, D.DEFAULT_RADIUS).any(axis=1)
    assert far.mean() < 0.01
    # the history adds up to the totals; after the last batch that added a curve came at least
    # the patience in probes, and the reported window (the last batches that hold it) is empty
    assert s.history.shape == (s.batches, 2)
    assert s.history[:, 0].sum() == s.probes and s.history[:, 1].sum() == s.accepted
    last = np.flatnonzero(s.history[:, 1])[-1]
    assert s.history[last + 1:, 0].sum() >= 3 * D.BATCH > s.history[last + 1:-1, 0].sum()
    assert s.recent_added == 0 and 3 * D.BATCH <= s.recent_probes <= s.history[last + 1:, 0].sum()


def test_exploration_stops_at_its_time_limit_unsaturated():
    """A limit shorter than one batch: exactly one batch runs, and it is reported as not
    saturated, with what that batch added as its recent window."""
    typ = type_from_dict(_narrow("fourbar_narrow_limit"), "narrow.toml")
    s = D.explore(typ, max_curves=None, seed=0, time_limit=1e-9)
    assert s.batches == 1 and not s.saturated and s.accepted > 0
    assert (s.recent_probes, s.recent_added) == (D.BATCH, s.accepted)
    assert s.frontier == s.accepted  # the first batch is uniform: no accepted sample probed around yet


def test_cli_saturate_has_no_cap(tmp_path):
    import tomli_w

    f = tmp_path / "narrow.toml"
    f.write_text(tomli_w.dumps(_narrow("fourbar_narrow_cli")))
    out = tmp_path / "db.npz"
    assert main(["db", "build", "--types", str(f), "--saturate", "--patience", "2", "--max-per-type", "3",
                 "--workers", "1", "--out", str(out)]) == 0
    st = FD.load_database(out).stats["fourbar_narrow_cli"]
    assert st["saturated"] and st["accepted"] > 3  # --max-per-type is ignored
    assert st["recent_probes"] >= 2 * D.BATCH and st["recent_added"] == 0


def test_cli_time_limit(tmp_path, capsys):
    import tomli_w

    f = tmp_path / "narrow.toml"
    f.write_text(tomli_w.dumps(_narrow("fourbar_narrow_time")))
    out = tmp_path / "db.npz"
    assert main(["db", "build", "--types", str(f), "--saturate", "--time-limit", "1e-9", "--workers", "1",
                 "--out", str(out)]) == 0
    st = FD.load_database(out).stats["fourbar_narrow_time"]
    assert not st["saturated"] and st["batches"] == 1
    assert (f"(not saturated: {st['accepted']} new curves in the last {D.BATCH} probes)"
            in capsys.readouterr().out)
    out2 = tmp_path / "none.npz"
    assert main(["db", "build", "--types", str(f), "--time-limit", "0", "--out", str(out2)]) == 2
    assert "--time-limit: must be > 0" in capsys.readouterr().err and not out2.exists()
