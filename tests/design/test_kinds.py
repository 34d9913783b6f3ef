"""The connection-kind table: analytic Jacobians of every kind against finite differences
(planar and spatial, random states, near the chart re-decomposition), and every kind
through the assembly file and back.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechhw.design import assembly as A
from mechhw.design import kinds as K
from mechhw.design.constraints import Planar, Spatial, dense, plain_states, rechart
from mechhw.design.model import compile_assembly
from mechhw.design.solver import simulate
from mechhw.files.assembly import dump_assembly, load_assembly

PROFILE_IN = np.array([0.2, 0.45, 0.7])
PROFILE_OUT = np.array([0.15, 0.5, 0.72])


def _unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def every_kind(rng, planar: bool) -> A.Assembly:
    """An assembly with every connection kind (not meant to assemble: only C(s) is evaluated).

    Planar: axes along z, line directions in xy; spatial: random axes and directions.
    """
    def pts(*names):
        return {n: rng.uniform(-60, 60, 3) * ([1, 1, 0] if planar else 1) for n in names}

    comps = [A.Component("ground", pts("O", "C", "L"), fixed=True), A.Component("crank", pts("O", "A")),
             A.Component("coupler", pts("A", "B", "Q")), A.Component("rocker", pts("B", "C")),
             A.Component("slider", pts("S", "T")), A.Component("gear1", pts("G")), A.Component("gear2", pts("G")),
             A.Component("shaft", pts("H"))]
    ax = (lambda: np.array([0.0, 0.0, 1.0])) if planar else (lambda: _unit(rng))
    direction = (lambda: np.r_[_unit(rng)[:2], 0.0]) if planar else (lambda: _unit(rng))
    R = A.PointRef
    conns = [A.Pin(R("ground", "O"), R("crank", "O"), ax()), A.Pin(R("crank", "A"), R("coupler", "A"), ax()),
             A.Pin(R("coupler", "B"), R("rocker", "B"), ax()), A.Pin(R("rocker", "C"), R("ground", "C"), ax()),
             A.PointOnLine(R("slider", "S"), R("ground", "L"), direction(), True, ax()),
             A.PointOnLine(R("coupler", "Q"), R("slider", "T"), direction(), False, ax()),
             A.Phase("gear1", "crank", ratio=-2.0, offset=0.3),
             A.Phase("gear2", "gear1", offset=-0.2, profile=K.profile_from_samples(PROFILE_IN, PROFILE_OUT)),
             A.Fixed("gear1", free_phase=True), A.Fixed("shaft"), A.Driver("crank", ratio=1.5, offset=0.1)]
    return A.Assembly("every-kind", comps, conns, [A.Marker("P", R("coupler", "Q"))])


def _fd_jacobian(form, p, S, th, base=None, h=1e-6):
    """Central differences of the residual C(S) (B, m) by every state column -> (B, m, n)."""
    B = S.shape[0]
    flat = S.reshape(B, -1)
    J = np.empty((B, form.m, flat.shape[1]))
    for j in range(flat.shape[1]):
        hi, lo = flat.copy(), flat.copy()
        hi[:, j] += h
        lo[:, j] -= h
        args = {} if base is None else {"base": base}
        Ch, _ = form.evaluate(p, hi.reshape(S.shape), th, jac=False, **args)
        Cl, _ = form.evaluate(p, lo.reshape(S.shape), th, jac=False, **args)
        J[:, :, j] = (Ch - Cl) / (2 * h)
    return J


def _random_rotations(rng, shape):
    q = rng.normal(size=shape + (4,))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                     2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                     2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1).reshape(shape + (3, 3))


def test_every_connection_class_has_one_table_entry():
    classes = {A.Pin, A.PointOnLine, A.Phase, A.Fixed, A.Driver}
    assert {k.cls for k in K.KINDS.values()} == classes
    assert list(K.KINDS) == ["pin", "point_on_line", "phase", "fixed", "driver"]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_planar_jacobian_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    model = compile_assembly(every_kind(rng, planar=True))
    assert model.planar
    form = Planar(model)
    B = 3
    p = model.params.take(np.zeros(B, int))
    S = np.concatenate([rng.uniform(-80, 80, (B, model.n_comp, 2)), rng.uniform(-7, 7, (B, model.n_comp, 1))], -1)
    th = rng.uniform(-7, 7, (B, 1))
    C, vals = form.evaluate(p, S, th)
    assert C.shape == (B, form.m) and len(form.row_conn) == form.m
    np.testing.assert_allclose(dense(form, vals), _fd_jacobian(form, p, S, th), atol=2e-6, rtol=1e-7)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), tilt=st.sampled_from([-1.0, 1.0]),
       delta=st.floats(1e-7, 3e-2), charted=st.booleans())
def test_spatial_jacobian_matches_finite_differences_near_gimbal_lock(seed, tilt, delta, charted):
    """beta = +-90 deg - delta: the plain Euler chart is nearly singular there, which is where
    the solver re-decomposes (``rechart``); the rows and their Jacobian must stay exact both in
    the plain chart and in a random chart ``base``."""
    rng = np.random.default_rng(seed)
    model = compile_assembly(every_kind(rng, planar=False))
    form = Spatial(model)
    B, N = 2, model.n_comp
    p = model.params.take(np.zeros(B, int))
    S = np.concatenate([rng.uniform(-80, 80, (B, N, 3)), rng.uniform(-3, 3, (B, N, 3))], -1)
    S[..., 4] = tilt * (np.pi / 2 - delta)
    base = _random_rotations(rng, (B, N)) if charted else None
    th = rng.uniform(-7, 7, (B, 1))
    _, vals = form.evaluate(p, S, th, base=base)
    np.testing.assert_allclose(dense(form, vals), _fd_jacobian(form, p, S, th, base), atol=2e-6, rtol=1e-7)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), delta=st.floats(0.0, 1e-3))
def test_rechart_keeps_every_pose_and_residual(seed, delta):
    """Folding the tilt into the chart changes coordinates, not the bodies: world rotations,
    the residual and the plain states (R = Rx Ry Rz) are the same before and after."""
    rng = np.random.default_rng(seed)
    model = compile_assembly(every_kind(rng, planar=False))
    form = Spatial(model)
    B, N = 2, model.n_comp
    p = model.params.take(np.zeros(B, int))
    S = np.concatenate([rng.uniform(-80, 80, (B, N, 3)), rng.uniform(-3, 3, (B, N, 3))], -1)
    S[..., 4] = np.pi / 2 - delta
    base = _random_rotations(rng, (B, N))
    th = rng.uniform(-7, 7, (B, 1))
    S2, base2 = rechart(S, base, model.chartable())
    R1, _ = Spatial.rotations(S, base)
    R2, _ = Spatial.rotations(S2, base2)
    np.testing.assert_allclose(R2, R1, atol=1e-12)
    assert np.all(S2[:, model.chartable(), 3:5] == 0.0)
    C1, _ = form.evaluate(p, S, th, jac=False, base=base)
    C2, _ = form.evaluate(p, S2, th, jac=False, base=base2)
    np.testing.assert_allclose(C2, C1, atol=1e-9)
    plain = plain_states(S2, base2)
    np.testing.assert_allclose(Spatial.rotations(plain)[0], R1, atol=1e-9)


def test_every_kind_round_trips_through_the_assembly_file(tmp_path):
    rng = np.random.default_rng(3)
    asm = every_kind(rng, planar=True)
    path = tmp_path / "every.toml"
    path.write_text(dump_assembly(asm))
    back = load_assembly(path)
    assert [type(c) for c in back.connections] == [type(c) for c in asm.connections]
    for c0, c1 in zip(asm.connections, back.connections):
        t0, t1 = K.kind_of(c0).write(c0, 0), K.kind_of(c1).write(c1, 0)
        assert t0.keys() == t1.keys()
        for key in t0:
            if isinstance(t0[key], float):
                assert t1[key] == pytest.approx(t0[key], rel=1e-12, abs=1e-12), key
            else:
                assert t1[key] == t0[key], key
    # the non-circular profile came back as a profile with the same samples
    prof = back.connections[7].profile
    s_in, s_out = K.profile_samples(prof)
    np.testing.assert_array_equal(s_in, PROFILE_IN)
    np.testing.assert_array_equal(s_out, PROFILE_OUT)


def test_non_circular_phase_written_and_read_turns_by_its_profile(tmp_path):
    """A driven gear and a non-circular follower on fixed shafts, through the file: the
    follower's marker sits at angle offset + 2 pi f(t) on its circle, with f the timing law
    interpolated from the samples (f(0) = 0, f(1) = 1, passing through every sample)."""
    R = A.PointRef
    prof = K.profile_from_samples(PROFILE_IN, PROFILE_OUT)
    comps = [A.Component("ground", {"O1": [0, 0, 0], "O2": [50, 0, 0]}, fixed=True),
             A.Component("g1", {"O": [0, 0, 0]}), A.Component("g2", {"O": [50, 0, 0], "M": [70, 0, 0]})]
    conns = [A.Pin(R("ground", "O1"), R("g1", "O")), A.Pin(R("ground", "O2"), R("g2", "O")),
             A.Phase("g2", "g1", offset=0.25, profile=prof), A.Driver("g1")]
    asm = A.Assembly("timed", comps, conns, [A.Marker("M", R("g2", "M"))])
    path = tmp_path / "timed.toml"
    path.write_text(dump_assembly(asm))
    t = np.r_[0.0, PROFILE_IN, 0.9]
    got = simulate(load_assembly(path), phases=t).marker("M")
    f = np.r_[0.0, PROFILE_OUT, np.nan]
    ang = 0.25 + 2 * math.pi * f
    want = np.stack([50 + 20 * np.cos(ang), 20 * np.sin(ang)], -1)
    np.testing.assert_allclose(got[:-1, :2], want[:-1], atol=1e-7)
    # between samples: the angle from the file's profile equals the original's
    a9 = 0.25 + prof(np.array([2 * math.pi * 0.9]))[0][0]
    np.testing.assert_allclose(got[-1, :2], [50 + 20 * math.cos(a9), 20 * math.sin(a9)], atol=1e-7)


def test_a_plain_callable_profile_cannot_be_written():
    asm = every_kind(np.random.default_rng(0), planar=True)
    asm.connections[7].profile = lambda a: (a, np.ones_like(a))
    with pytest.raises(ValueError, match="connection 7"):
        dump_assembly(asm)


@pytest.mark.parametrize("profile, field", [
    ("{ input = [0.2, 0.5], output = [0.3] }", "connections[0].profile.output"),
    ("{ input = [0.5, 0.52], output = [0.5, 0.1] }", "connections[0].profile"),
    ("{ input = [0.5], outputs = [0.5] }", "connections[0].profile.outputs"),
    ("[0.5]", "connections[0].profile"),
])
def test_bad_profile_names_its_field(profile, field, tmp_path):
    from mechhw.errors import InputError

    text = f"""format = 1
name = "x"
units = "mm"
[[components]]
name = "g1"
points = {{ O = [0, 0] }}
[[components]]
name = "g2"
points = {{ O = [50, 0] }}
[[connections]]
type = "phase"
a = "g2"
b = "g1"
profile = {profile}
[[connections]]
type = "driver"
component = "g1"
"""
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as e:
        load_assembly(path)
    assert e.value.field == field
