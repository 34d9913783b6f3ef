"""Gear trains (Sec. 6.1): every mesh at m (z1 + z2) / 2 turning at -z1/z2, exact angular velocities,
no overlap in a plane (brute force), analytic Jacobians against finite differences, named failures."""

import itertools
import math
from fractions import Fraction as F

import numpy as np
import pytest

from mechhw.design.gears.train import GearTrain
from mechhw.errors import GearTrainError


def character_train(jacobian="analytic"):
    """An input driver and four driving gears: two in its plane, one 10 mm deeper, one on its axis."""
    t = GearTrain(module=1.5, face_width=5.0, jacobian=jacobian)
    t.add_gear("input", [0, 0, 0], 1, target_radius=15)
    t.add_gear("leg1", [80, 10, 0], -1, target_radius=15)
    t.add_gear("leg3", [10, -70, 10], F(-1, 2), target_radius=20)
    t.add_gear("leg4", [-50, -50, 0], F(1, 2), target_radius=20)
    t.add_gear("head", [0, 0, -12], 1, target_radius=10)
    for b in ("leg1", "leg3", "leg4", "head"):
        t.connect("input", b)
    return t


def check_train(gears, required, h=5.0):
    by = {g["name"]: g for g in gears}
    m = gears[0]["module"]
    assert all(g["module"] == m and isinstance(g["teeth"], int) and g["teeth"] >= 17 for g in gears)
    omega = {g["name"]: F(g["omega"]) for g in gears}
    for g in gears:
        for other in g["meshes_with"]:
            o = by[other]
            assert g["name"] in o["meshes_with"]
            d = math.dist(g["center"][:2], o["center"][:2])
            assert d == pytest.approx(m * (g["teeth"] + o["teeth"]) / 2, abs=1e-9)  # meshes exactly
            assert g["center"][2] == o["center"][2]
            assert omega[other] == -omega[g["name"]] * F(g["teeth"], o["teeth"])  # exact
    # a shaft: one axis, one angular velocity, faces apart
    shafts = {}
    for g in gears:
        shafts.setdefault(g["shaft"], []).append(g)
    for members in shafts.values():
        for a, b in itertools.combinations(members, 2):
            assert a["center"][:2] == pytest.approx(b["center"][:2], abs=1e-9)
            assert omega[a["name"]] == omega[b["name"]]
            assert abs(a["center"][2] - b["center"][2]) >= h
    # brute force: no two gears of one plane overlap unless they mesh (tip circles r + m apart)
    for a, b in itertools.combinations(gears, 2):
        if abs(a["center"][2] - b["center"][2]) < h and b["name"] not in a["meshes_with"]:
            d = math.dist(a["center"][:2], b["center"][:2])
            assert d >= m * (a["teeth"] + b["teeth"]) / 2 + 2 * m - 1e-6, (a["name"], b["name"])
    for name, w in required.items():
        assert omega[name] == F(w)
    # everything is connected to the input through meshes and shafts
    reach, todo = set(), ["input"]
    while todo:
        n = todo.pop()
        if n in reach:
            continue
        reach.add(n)
        todo += by[n]["meshes_with"] + [g["name"] for g in shafts[by[n]["shaft"]]]
    assert reach == set(by)


def test_a_character_train_meshes_turns_exactly_and_does_not_overlap():
    t = character_train()
    gears = t.result()
    check_train(gears, {"input": 1, "leg1": -1, "leg3": F(-1, 2), "leg4": F(1, 2), "head": 1})
    by = {g["name"]: g for g in gears}
    assert by["head"]["shaft"] == by["input"]["shaft"]  # same axis: a parallel connection
    assert any(g["role"] == "shaft" and g["center"][2] == 10 for g in gears)  # combined: a gear on the input's shaft
    # signs decide the idler count: same direction -> odd, opposite -> even
    def idlers(b):
        return sum(1 for g in gears if g["role"] == "idler" and g["name"].startswith(f"input~{b}#"))

    assert idlers("leg1") % 2 == 0 and idlers("leg4") % 2 == 1
    assert idlers("leg3") % 2 == 0  # from the input's shaft gear (omega 1) to leg3 (omega -1/2)


def test_ten_gears_in_a_row_of_steps():
    t = GearTrain(module=1.0)
    t.add_gear("input", [0, 0, 0], 1, target_radius=12)
    rng = np.random.default_rng(3)
    want = {"input": 1}
    for k in range(4):
        ang = 2 * np.pi * k / 4 + 0.3
        w = F(int(rng.choice([-2, -1, 1, 2])), int(rng.choice([1, 2])))
        name = f"m{k}"
        t.add_gear(name, [70 * math.cos(ang), 70 * math.sin(ang), 0], w, target_radius=12)
        want[name] = w
        t.connect("input", name)
    gears = t.result()
    assert len(gears) >= 10
    check_train(gears, want)


def test_analytic_jacobians_match_finite_differences():
    t = GearTrain(module=1.5)
    t.add_gear("a", [0, 0, 0], 1, target_radius=15)
    t.add_gear("b", [85, 20, 0], -1, target_radius=15)
    t.add_gear("c", [40, -40, 0], 1, target_radius=20, teeth=30)
    from mechhw.design.gears.train import TrainGear, _arch

    idl = [TrainGear(f"i{k}", np.array([*p, 0.0]), F(-1 if k == 0 else 1), None, 13.0, None, "idler", f"i{k}")
           for k, p in enumerate(_arch(np.zeros(2), np.array([85.0, 20.0]), np.array([28.0, 26, 28]), 1)[1:-1])]
    step = t._build_step(["a", "i0", "i1", "b"], idl, [], {"a": 15.0, "b": 15.0})
    step.p0[:, :2] += np.random.default_rng(0).normal(0, 0.5, (len(step.names), 2)) * step.free[:, :2]
    _, obj, obj_jac, eq, eq_jac, ineq, ineq_jac, *_ = t._functions(step)
    x = step.p0.ravel()[step.free.ravel()] + 0.01
    h = 1e-6

    def fd(f):
        return np.stack([(np.atleast_1d(f(x + h * e)) - np.atleast_1d(f(x - h * e))) / (2 * h) for e in np.eye(len(x))], -1)

    np.testing.assert_allclose(eq_jac(x), fd(eq), atol=1e-6)
    np.testing.assert_allclose(ineq_jac(x), fd(ineq), atol=1e-6)
    np.testing.assert_allclose(obj_jac(x), fd(obj)[0], atol=1e-6)
    assert any(n == "c" for n in step.names)  # a fixed gear of the plane is an obstacle


def test_failures_name_the_pair_and_the_constraint():
    t = GearTrain(module=1.5)
    t.add_gear("input", [0, 0, 0], 1, teeth=20)
    t.add_gear("fast", [-60, 40, 0], 2, target_radius=12)
    with pytest.raises(GearTrainError, match="min radius") as e:  # would need 10 teeth
        t.connect("input", "fast")
    assert e.value.pair == ("input", "fast") and e.value.exit_code == 3
    t.add_gear("near", [30, 30, 3], -1, target_radius=15)
    with pytest.raises(GearTrainError, match="depth"):  # planes 3 mm apart, face width 5
        t.connect("input", "near")
    t.add_gear("coaxial", [0, 0, 20], 2, target_radius=15)
    with pytest.raises(GearTrainError, match="angular velocity"):
        t.connect("input", "coaxial")
    t.add_gear("tight", [33, 0, 0], -1, teeth=20)  # 33 mm apart: tips (16.5 + 16.5 + 1 mm clearance) overlap
    with pytest.raises(GearTrainError, match="input -> tight") as e:
        t.connect("input", "tight")
    assert e.value.constraint == "non-intersection"
    assert "input~tight#1" not in t.gears  # a failed step adds nothing


def test_a_second_connection_into_the_same_plane_reuses_the_shaft_gear():
    t = GearTrain(module=1.5)
    t.add_gear("input", [0, 0, 0], 1, target_radius=15)
    t.add_gear("a", [10, -70, 10], F(-1, 2), target_radius=20)
    t.add_gear("b", [-60, 30, 10], -1, target_radius=15)
    t.connect("input", "a")
    added = t.connect("input", "b")
    gears = t.result()
    check_train(gears, {"input": 1, "a": F(-1, 2), "b": -1})
    on_input = [g for g in gears if g["shaft"] == "input"]
    assert sorted(g["center"][2] for g in on_input) == [0.0, 10.0]  # one gear per plane on the shaft
    assert all(not n.startswith("input>b") for n in added)


@pytest.mark.parametrize("y_obstacle", [0.0, 8.0, -5.0])
def test_the_chain_goes_around_a_gear_in_its_way(y_obstacle):
    t = GearTrain(module=1.5)
    t.add_gear("input", [0, 0, 0], 1, target_radius=15)
    t.add_gear("leg", [100, 0, 0], -1, target_radius=15)
    t.add_gear("obstacle", [50, y_obstacle, 0], 3, teeth=30)  # another mechanism's gear, already placed
    t.connect("input", "leg")
    gears = t.result()
    by = {g["name"]: g for g in gears}
    assert by["obstacle"]["meshes_with"] == [] and by["obstacle"]["center"] == [50, y_obstacle, 0]
    for a, b in itertools.combinations(gears, 2):
        d = math.dist(a["center"][:2], b["center"][:2])
        pitch = 1.5 * (a["teeth"] + b["teeth"]) / 2
        if b["name"] in a["meshes_with"]:
            assert d == pytest.approx(pitch, abs=1e-9)
        else:
            assert d >= pitch + 2 * 1.5 + 1.0 - 1e-6  # tip circles plus the 1 mm clearance
    assert F(by["leg"]["omega"]) == -1


def test_a_step_ends_on_its_equalities_even_when_the_sqp_stops_early():
    """SLSQP stops on its objective tolerance (here after 3 iterations), near the mesh and shaft
    equalities but not on them; the step still ends on them to 1e-10 (the Newton polish), or
    fails naming a constraint: never a train that almost meshes."""
    from mechhw.design.gears.train import TrainGear, _arch

    t = GearTrain(module=1.5)
    t.add_gear("a", [0, 0, 0], 1, target_radius=15)
    t.add_gear("b", [85, 20, 0], -1, target_radius=15)
    idl = [TrainGear(f"i{k}", np.array([*p, 0.0]), F(-1 if k == 0 else 1), None, 13.0, None, "idler", f"i{k}")
           for k, p in enumerate(_arch(np.zeros(2), np.array([85.0, 20.0]), np.array([28.0, 26, 28]), 1)[1:-1])]
    step = t._build_step(["a", "i0", "i1", "b"], idl, [], {"a": 15.0, "b": 15.0})
    step.p0[:, :2] += np.random.default_rng(0).normal(0, 2.0, (len(step.names), 2)) * step.free[:, :2]
    _, _, _, eq, _, ineq, *_ = t._functions(step)
    free = step.free.ravel()
    p = t._solve(step, ("a", "b"), maxiter=3)
    x = p.ravel()[free]
    assert np.abs(eq(x)).max() <= 1e-10 and ineq(x).min() >= -1e-10
