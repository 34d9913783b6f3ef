"""The mechanism library: every type builds, checks, simulates; bad parameters are refused."""

from __future__ import annotations

import numpy as np
import pytest

from mechhw.design import mechanisms as M
from mechhw.design.assembly import Driver, Fixed, Phase, Pin, PointOnLine
from mechhw.errors import AssemblyError, LockUp

NAMES = list(M.TYPES)


def solver():
    from mechhw.design import solver as S  # a broken import must fail, never skip

    return S


def world(asm, ref):
    """World position of a point at the drawn pose (library poses are translations only)."""
    c = asm.component(ref.component)
    assert np.all(c.euler == 0)
    return c.position + c.points[ref.point]


# ----- registry and parameters ---------------------------------------------------------------
def test_registry_has_the_papers_types():
    assert {"fourbar", "crank_slider", "jansen"} <= set(M.TYPES)
    assert len(M.DATABASE_TYPES) == 8
    for r in ("-2", "-1", "1", "2"):
        assert f"geared_fivebar_r{r}" in M.TYPES and f"geared_slider_r{r}" in M.TYPES
    assert M.get("geared_fivebar") is M.TYPES["geared_fivebar_r-1"]
    with pytest.raises(KeyError, match="known"):
        M.get("nope")


@pytest.mark.parametrize("name", NAMES)
def test_parameters_documented_and_bounded(name):
    mt = M.get(name)
    k = mt.nparams
    assert 6 <= k <= (13 if name == "jansen" else 12)  # Jansen keeps all 13 holy numbers
    assert mt.lower.shape == mt.upper.shape == mt.default.shape == (k,)
    assert np.all(mt.lower < mt.upper)
    assert np.all((mt.lower <= mt.default) & (mt.default <= mt.upper))
    assert set(mt.doc) == set(mt.param_names)
    assert mt.check(mt.default) is None
    np.testing.assert_allclose(mt.anchor(mt.default), 0.0)
    assert mt.as_dict(mt.params(**{mt.param_names[0]: 1.5}))[mt.param_names[0]] == 1.5


@pytest.mark.parametrize("name", M.DATABASE_TYPES)
def test_geared_types_carry_ratio_and_pitch_radii(name):
    mt = M.get(name)
    asm = mt.build(mt.default)
    (ph,) = [c for c in asm.connections if isinstance(c, Phase)]
    assert (ph.a, ph.b, ph.ratio) == ("gear2", "gear1", mt.gear_ratio)
    (drv,) = asm.drivers()
    assert drv.component == "gear1"
    r = M.gear_radii(asm)
    assert r["gear1"] / r["gear2"] == pytest.approx(abs(mt.gear_ratio))
    d = mt.as_dict(mt.default)["distance"]
    span = d if mt.gear_ratio < 0 else 2 * d / 3
    assert r["gear1"] + r["gear2"] == pytest.approx(span)


# ----- the drawn pose satisfies every constraint (no solver needed) -------------------------
@pytest.mark.parametrize("name", NAMES)
def test_drawn_pose_satisfies_constraints(name):
    mt = M.get(name)
    for p in [mt.default, *mt.sample(np.random.default_rng(1), 4)]:
        asm = mt.build(p)
        kinds = set()
        for conn in asm.all_connections():
            kinds.add(type(conn))
            if isinstance(conn, Pin):
                np.testing.assert_allclose(world(asm, conn.a), world(asm, conn.b), atol=1e-9)
            elif isinstance(conn, PointOnLine):
                d = conn.direction / np.linalg.norm(conn.direction)
                np.testing.assert_allclose(np.cross(d, world(asm, conn.a) - world(asm, conn.b)), 0, atol=1e-9)
            elif isinstance(conn, Fixed) and conn.free_phase:
                # a shaft turns its component about the frame origin: that must be the centre
                c = asm.component(conn.component)
                np.testing.assert_allclose(c.points["O"], 0.0)
                ground = [g.position + q for g in asm.components if g.fixed for q in g.points.values()]
                assert any(np.allclose(c.position, q) for q in ground)  # on a ground shaft point
            elif isinstance(conn, (Fixed, Phase, Driver)):
                assert getattr(conn, "offset", 0.0) == 0.0  # all phases zero at the drawn pose
        assert Driver in kinds
        # mass model: 1 g per 10 mm of bar, com at the bar middle
        for c in asm.components:
            if set(c.points) == {"A", "B"} or (len(c.points) == 2 and not c.fixed):
                (p0, p1) = c.points.values()
                L = np.linalg.norm(p1 - p0)
                assert c.mass == pytest.approx(1e-4 * L)
                np.testing.assert_allclose(c.com, (p0 + p1) / 2)
                np.testing.assert_allclose(c.inertia, [0, 0, 1e-4 * L * L**2 / 12])  # rod about its middle
            if "pitch" in c.points:  # gear: 3 mm PLA disc of the pitch radius
                r = np.linalg.norm(c.points["pitch"] - c.points["O"])
                assert c.mass == pytest.approx(1.24e-6 * 3 * np.pi * r**2)
                assert c.inertia[2] == pytest.approx(c.mass * r**2 / 2)
            if c.fixed:
                assert c.mass == 0.0


def test_planar_degrees_of_freedom():
    """Gruebler count in the plane: every library mechanism has exactly the input DOF."""
    for name in NAMES:
        asm = M.get(name).build(M.get(name).default)
        moving = [c for c in asm.components if not c.fixed]
        rows = 0
        for conn in asm.all_connections():
            if isinstance(conn, Fixed) and asm.component(conn.component).fixed:
                continue
            rows += {Pin: 2, PointOnLine: 1, Phase: 1, Driver: 1}.get(type(conn), 0)
            if isinstance(conn, Fixed):
                rows += 2 if conn.free_phase else 3
        assert rows == 3 * len(moving), name


# ----- validity checks ---------------------------------------------------------------------
@pytest.mark.parametrize("name,overrides,words", [
    ("fourbar", dict(crank=30, coupler=20, rocker=20, ground=40), "Grashof"),
    ("fourbar", dict(crank=12, coupler=70, rocker=12, ground=40), "cannot turn"),
    ("fourbar", dict(crank=15, coupler=30, rocker=30, ground=44.85), "transmission"),
    ("crank_slider", dict(crank=30, rod=32, offset=10), "unreachable"),
    ("crank_slider", dict(crank=30, rod=42.3, offset=12), "transmission"),
    ("geared_fivebar_r-1", dict(link1=15, link2=15), "unreachable"),
    ("geared_fivebar_r2", dict(link1=60, link2=10), "unreachable"),
    ("geared_slider_r1", dict(distance=20, crank1=10, crank2=10, phase2=np.pi), "unreachable"),
    ("geared_slider_r-2", dict(length=40), "link too short"),
    ("jansen", dict(k=66.0, c=37.0), "cannot close"),
    ("fourbar", dict(crank=-1.0), "outside its bounds"),
])
def test_invalid_parameters_rejected_with_reason(name, overrides, words):
    mt = M.get(name)
    p = mt.params(**overrides)
    reason = mt.check(p)
    assert reason is not None and words in reason, reason
    with pytest.raises(M.InvalidParameters, match=words):
        mt.build(p)


def test_check_batch_agrees_with_check():
    mt = M.get("geared_fivebar_r-2")
    P = mt.sample(np.random.default_rng(5), 40, valid_only=False)
    assert mt.check_batch(P) == [mt.check(p) for p in P]


@pytest.mark.parametrize("name", NAMES)
def test_sampled_parameters_are_valid(name):
    mt = M.get(name)
    P = mt.sample(np.random.default_rng(2), 16)
    assert P.shape == (16, mt.nparams)
    assert all(r is None for r in mt.check_batch(P))


def test_fourbar_check_matches_sampled_closed_form():
    """The four-bar's closed-form check agrees with a dense phase sweep of the loop."""
    mt = M.get("fourbar")
    P = mt.sample(np.random.default_rng(11), 300, valid_only=False)
    t = np.arange(3600) / 3600
    path = mt.trace_batch(P, t)
    closes = ~np.isnan(path).any(axis=(1, 2))
    for ok, reason in zip(closes, mt.check_batch(P)):
        if reason is None:
            assert ok
        elif "cannot turn" in reason:
            assert not ok


# ----- simulation ------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_default_simulates_a_cycle(name):
    S = solver()
    mt = M.get(name)
    traj = S.simulate(mt.build(mt.default), steps=90)
    m = traj.marker(mt.marker)
    assert m.shape[1] == 3 and np.all(np.isfinite(m))
    assert len(traj.phases) == m.shape[0] >= 90


@pytest.mark.parametrize("name", NAMES)
def test_random_valid_parameters_simulate(name):
    """>= 90 % of random draws that pass ``check`` run a whole cycle without lock-up."""
    S = solver()
    mt = M.get(name)
    P = mt.sample(np.random.default_rng(2024), 20)
    t = np.arange(120) / 120
    ok = 0
    failures = []
    for p in P:
        try:
            got = S.simulate(mt.build(p), phases=t).marker(mt.marker)
            ok += bool(np.allclose(got, mt.trace(p, t), atol=1e-5))
        except (LockUp, AssemblyError) as e:
            failures.append(str(e))
    assert ok >= 0.9 * len(P), failures[:3]


def test_simulate_batch_over_one_type():
    S = solver()
    if not hasattr(S, "simulate_batch"):
        pytest.skip("no simulate_batch")
    mt = M.get("geared_fivebar_r2")
    P = mt.sample(np.random.default_rng(9), 8)
    t = np.arange(60) / 60
    res = S.simulate_batch([mt.build(p) for p in P], t)
    assert res.ok.mean() >= 0.9
    for b in np.flatnonzero(res.ok):
        np.testing.assert_allclose(res.markers[b, :, 0], mt.trace(P[b], t), atol=1e-5)


# ----- the assembly writer ------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_dump_is_valid_toml(name):
    import tomllib

    from mechhw.files.assembly import dump_assembly

    mt = M.get(name)
    asm = mt.build(mt.default)
    doc = tomllib.loads(dump_assembly(asm))
    assert doc["format"] == 1 and doc["units"] == "mm"
    assert [c["name"] for c in doc["components"]] == [c.name for c in asm.components]
    assert len(doc["connections"]) == len(asm.connections)
    assert doc["markers"][0] == {"name": "P", "point": str(asm.markers[0].point)}
    assert doc["gravity"]["vector"] == [0.0, -9.81, 0.0]


def _loader():
    import mechhw.files.assembly

    return mechhw.files.assembly


@pytest.mark.parametrize("name", NAMES)
def test_dump_round_trip_through_loader(name, tmp_path):
    files = _loader()
    from mechhw.files.assembly import dump_assembly

    mt = M.get(name)
    asm = mt.build(mt.default)
    path = tmp_path / "a.toml"
    path.write_text(dump_assembly(asm))
    back = files.load_assembly(path)
    assert [c.name for c in back.components] == [c.name for c in asm.components]
    for c0, c1 in zip(asm.components, back.components):
        assert set(c0.points) == set(c1.points)
        for k in c0.points:
            np.testing.assert_allclose(c1.points[k], c0.points[k], atol=1e-12)
        assert c1.mass == pytest.approx(c0.mass) and c1.fixed == c0.fixed
        np.testing.assert_allclose(c1.centre_of_mass(), c0.centre_of_mass(), atol=1e-12)
        if c0.inertia is None:
            assert c1.inertia is None
        else:
            np.testing.assert_allclose(c1.inertia, c0.inertia, rtol=1e-12)
        np.testing.assert_allclose(c1.position, c0.position, atol=1e-12)
        np.testing.assert_allclose(c1.euler, c0.euler, atol=1e-12)
    assert [type(c) for c in back.connections] == [type(c) for c in asm.connections]
    for k0, k1 in zip(asm.connections, back.connections):
        for f in ("a", "b", "component", "ratio", "offset", "free_phase", "lock_rotation"):
            if hasattr(k0, f):
                v0, v1 = getattr(k0, f), getattr(k1, f)
                assert (v1 == pytest.approx(v0, abs=1e-12)) if isinstance(v0, float) else v1 == v0, f
        if isinstance(k0, PointOnLine):
            np.testing.assert_allclose(k1.direction / np.linalg.norm(k1.direction), k0.direction, atol=1e-12)
    assert [(m.name, str(m.point)) for m in back.markers] == [(m.name, str(m.point)) for m in asm.markers]
    np.testing.assert_allclose(back.gravity, asm.gravity)
    np.testing.assert_allclose(M.gear_radii(back).get("gear1", 0), M.gear_radii(asm).get("gear1", 0))


@pytest.mark.parametrize("name", ["fourbar", "crank_slider", "jansen", "geared_fivebar_r2", "geared_slider_r-1"])
def test_written_file_simulates_like_the_closed_form(name, tmp_path):
    """build -> dump_assembly -> load_assembly -> simulate reproduces the closed-form path."""
    S = solver()
    files = _loader()
    from mechhw.files.assembly import write_assembly

    mt = M.get(name)
    p = mt.sample(np.random.default_rng(4), 1)[0]
    write_assembly(mt.build(p), tmp_path / "a.toml")
    t = np.arange(48) / 48
    got = S.simulate(files.load_assembly(tmp_path / "a.toml"), phases=t).marker(mt.marker)
    np.testing.assert_allclose(got, mt.trace(p, t), atol=1e-6)


def test_dump_rejects_what_format_1_cannot_say():
    from mechhw.files.assembly import dump_assembly

    asm = M.get("geared_fivebar_r-1").build(M.get("geared_fivebar_r-1").default)
    for c in asm.connections:
        if isinstance(c, Phase):
            c.profile = lambda a: (a, np.ones_like(a))
    with pytest.raises(ValueError, match="plain callable"):
        dump_assembly(asm)


def test_format_doc_snippets_are_valid_toml():
    """Every ```toml block of docs/assembly-format.md parses, and connection examples use only
    the keys the loader accepts for their type."""
    import pathlib
    import re
    import tomllib

    text = (pathlib.Path(__file__).resolve().parents[2] / "docs" / "assembly-format.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 8
    from mechhw.files.assembly import CONNECTION_KEYS, COMPONENT_KEYS

    kinds = set()
    for b in blocks:
        doc = tomllib.loads(b)
        for c in doc.get("connections", []):
            kinds.add(c["type"])
            assert set(c) <= CONNECTION_KEYS[c["type"]], c
        for c in doc.get("components", []):
            assert set(c) <= COMPONENT_KEYS, c
    assert kinds == {"pin", "point_on_line", "phase", "fixed", "driver"}
