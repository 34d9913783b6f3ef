"""Mechanism types as data (mechhw.design.types, configs/mechanisms): against closed forms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mechhw
from mechhw.design import mechanisms
from mechhw.design.types import Parameter, ParamType, builtin, simulate_type
from mechhw.errors import AssemblyError, InputError
from mechhw.files.mechanism_type import load_type, type_from_dict
from mechhw.files.toml import read_toml
from mechhw.design.assembly import Component, PointOnLine, PointRef
from tests.design.linkages import fourbar, fourbar_closed_form

ROOT = Path(__file__).resolve().parents[2]
FOURBAR_FILE = ROOT / "configs" / "mechanisms" / "fourbar.toml"


def _fourbar_rows(rng, n):
    """n crank-rockers with D on the +x axis (ground_angle 0): Grashof, crank shortest."""
    rows = []
    while len(rows) < n:
        a, b, c, d = rng.uniform(5, 15), rng.uniform(30, 60), rng.uniform(30, 60), rng.uniform(30, 60)
        s, l = min(a, b, c, d), max(a, b, c, d)
        if s == a and s + l < a + b + c + d - s - l - 2 and abs(b - c) < d - a - 2 and b + c > d + a + 2:
            rows.append([a, b, c, d, 0.0, rng.uniform(-20, 20), rng.uniform(-20, 20)])
    return np.array(rows)


def test_file_fourbar_equals_closed_form_to_1e_9_mm():
    typ = load_type(FOURBAR_FILE)
    assert typ.param_names == ("crank", "coupler", "rocker", "ground", "ground_angle", "u", "v")
    P = _fourbar_rows(np.random.default_rng(4), 40)
    res = typ.simulate(P, steps=72)
    assert res.ok.all() and res.markers.shape == (40, 72, 1, 3)
    theta = 2 * np.pi * np.arange(72) / 72
    for b, (a, bb, c, d, _, u, v) in enumerate(P):
        want, h2 = fourbar_closed_form(a, bb, c, d, u, v, 1.0, theta)
        assert h2.min() > 0
        np.testing.assert_allclose(res.markers[b, :, 0, :2], want, atol=1e-9, rtol=0)
    assert np.all(res.markers[..., 2] == 0.0)


def test_file_type_measures_its_default_and_reads_bounds_in_degrees():
    typ = load_type(FOURBAR_FILE)
    ref = mechanisms.get("fourbar")
    np.testing.assert_allclose(typ.default, ref.default, atol=1e-12)
    np.testing.assert_allclose(typ.lower, ref.lower, atol=1e-12)  # ground_angle: -180 deg -> -pi
    np.testing.assert_allclose(typ.upper, ref.upper, atol=1e-12)


@pytest.mark.parametrize("name", ["fourbar", "jansen", "geared_fivebar_r-2", "geared_fivebar_r-1",
                                  "geared_fivebar_r1", "geared_fivebar_r2", "geared_slider_r-2",
                                  "geared_slider_r-1", "geared_slider_r1", "geared_slider_r2"])
def test_builtin_types_through_the_data_path_match_their_closed_forms(name):
    mt = mechanisms.get(name)
    typ = builtin(name)
    assert typ.param_names == mt.param_names
    np.testing.assert_allclose(typ.default, mt.default, atol=1e-9)
    P = mt.sample(np.random.default_rng(7), 60)  # valid for the type's own check
    res = simulate_type(name, P, 50)
    assert res.ok.all()
    want = mt.trace_batch(P, np.arange(50) / 50)
    np.testing.assert_allclose(res.markers[:, :, 0], want, atol=1e-9, rtol=0)


def test_jansen_links_keep_their_lengths():
    """Conservation: every link of every member keeps its parameter length at every phase."""
    mt = mechanisms.get("jansen")
    P = mt.default * (1 + np.random.default_rng(3).uniform(-0.02, 0.02, (30, 13)))
    res = simulate_type("jansen", P, 40)
    m, p = res.model, res.model.params
    S = res.states  # (B, T, N, 3)

    def world(name):
        k = m.point_names.index(name)
        c = m.point_comp[k]
        ang = S[:, :, c, 2]
        x, y = p.points[:, k, 0, None], p.points[:, k, 1, None]
        return np.stack([S[:, :, c, 0] + np.cos(ang) * x - np.sin(ang) * y,
                         S[:, :, c, 1] + np.sin(ang) * x + np.cos(ang) * y], -1)

    col = dict(zip(mt.param_names, P.T))
    for a, b, n in [("link_j.M", "link_j.J1", "j"), ("upper.Z", "upper.J1", "b"), ("upper.Z", "upper.J3", "d"),
                    ("upper.J1", "upper.J3", "e"), ("leg.J2", "leg.F", "i"), ("leg.J4", "leg.F", "h"),
                    ("crank.O", "crank.M", "m")]:
        L = np.linalg.norm(world(a) - world(b), axis=-1)
        ok = res.ok
        np.testing.assert_allclose(L[ok], np.broadcast_to(col[n][ok, None], L[ok].shape), atol=1e-9)
    # and the pins hold: link_j.J1 on upper.J1, leg.F is the marker
    np.testing.assert_allclose(world("link_j.J1")[res.ok], world("upper.J1")[res.ok], atol=1e-9)
    np.testing.assert_allclose(world("leg.F")[res.ok], res.markers[res.ok][:, :, 0, :2], atol=1e-12)


def test_a_member_that_cannot_assemble_is_nan_and_flagged_not_raised():
    fb = mechanisms.get("fourbar")
    P = np.repeat(fb.default[None], 4, axis=0)
    P[1, 2] = 5.0  # rocker 5 mm: |coupler - rocker| = 30 > |B - D| = 28 at the drawn pose
    P[2, 0] = 29.0  # crank 29 mm with coupler 35, rocker 30, ground 40: breaks during the cycle
    res = simulate_type("fourbar", P, 36)
    assert res.ok.tolist() == [True, False, False, True]
    assert np.isnan(res.markers[1]).all() and np.isnan(res.states[2]).all()
    assert "drawn pose" in res.failures[1] and "phase" in res.failures[2]
    want = fb.trace(fb.default, np.arange(36) / 36)
    np.testing.assert_allclose(res.markers[3, :, 0], want, atol=1e-9)  # neighbours untouched


def test_public_api_takes_a_name_or_a_file_and_checks_the_shape():
    P = mechanisms.get("fourbar").default * np.array([[1.0], [1.04]])
    a = mechhw.simulate_type("fourbar", P, steps=30)
    b = mechhw.simulate_type(str(FOURBAR_FILE), P, steps=30)
    np.testing.assert_allclose(a.markers, b.markers, atol=1e-9)
    with pytest.raises(ValueError, match=r"\(B, 7\)"):
        mechhw.simulate_type("fourbar", np.zeros((2, 6)))
    with pytest.raises(KeyError, match="closed form only"):
        builtin("crank_slider")


def _fourbar_data():
    return read_toml(FOURBAR_FILE)


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["parameters"]["crank"].pop("bounds"), "parameters.crank.bounds"),
    (lambda d: d["parameters"]["crank"].update(radius="crank.B"), "parameters.crank"),
    (lambda d: d["parameters"]["u"].pop("frame"), "parameters.u.frame"),
    (lambda d: d["parameters"]["ground"].update(about=7), "parameters.ground.about"),
    (lambda d: d["parameters"]["crank"].update(bounds=[30, 3]), "parameters.crank.bounds"),
    (lambda d: d["parameters"]["crank"].update(length=["crank.A", "rocker.C"]), "parameters"),
    (lambda d: d["type"].update(colour="red"), "type.colour"),
    (lambda d: d["type"].update(min_transmission=95), "type.min_transmission"),
    (lambda d: d["type"].update(min_slot="5 mm"), "type.min_slot"),
    (lambda d: d.pop("type"), "type"),
])
def test_bad_type_files_name_the_field(edit, field):
    d = _fourbar_data()
    edit(d)
    with pytest.raises(InputError) as e:
        type_from_dict(d, "fourbar.toml")
    assert e.value.field == field and e.value.file == "fourbar.toml"


def test_a_type_the_plan_cannot_place_is_refused():
    # a block held by two points on a ground line and nothing else: no closed-form step reaches it
    asm = fourbar()
    asm.components.append(Component("block", {"S": [50.0, 0.0, 0.0], "T": [60.0, 0.0, 0.0]}))
    asm.components[0].points["L"] = np.array([50.0, 0.0, 0.0])
    asm.connections.append(PointOnLine(PointRef("block", "S"), PointRef("ground", "L"), [1, 0, 0]))
    asm.connections.append(PointOnLine(PointRef("block", "T"), PointRef("ground", "L"), [1, 0, 0]))
    with pytest.raises(AssemblyError, match="cannot place block"):
        ParamType("slab", asm, [Parameter("crank", "length", "crank.B", ("crank.A",))])
    tilted = fourbar()
    for c in tilted.components:
        c.euler = np.array([0.3, 0.0, 0.0])
    with pytest.raises(AssemblyError, match="not planar"):
        ParamType("tilted", tilted, [Parameter("crank", "length", "crank.B", ("crank.A",))])
