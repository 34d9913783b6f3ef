"""Metric training (paper Sec. 5.2): optimality against an LP solver, files, CLI, helpers."""

import json

import numpy as np
import pytest
from scipy.optimize import linprog

from mechhw import cli
from mechhw.design import curves as cv
from mechhw.design import metric as mt
from mechhw.files import metric as mf
from mechhw.errors import InputError

DATA = mt.resources.files("mechhw") / "data"


def synthetic_terms(seed=0, n=200):
    """Squared difference vectors where only features 1 and 3 decide similarity."""
    rng = np.random.default_rng(seed)
    fa, fb = rng.uniform(0, 1, (n, 8)), rng.uniform(0, 1, (n, 8))
    T = (fa - fb) ** 2
    key = T[:, 0] + T[:, 2]
    return T[key < 0.02], T[key > 0.3]


def test_training_recovers_the_deciding_features():
    S, D = synthetic_terms()
    fit = mt.fit_weights(S, D, gamma=1.0, k_reg=1e-3)
    w = fit.weights
    others = np.delete(w, [0, 2])
    assert w[0] > 0 and w[2] > 0
    assert others.max() < 1e-6 * w[[0, 2]].max()
    assert fit.min_margin > -1e-8  # every dissimilar pair at least gamma apart
    assert np.sqrt(D @ w).min() >= 1 - 1e-8


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_slsqp_reaches_the_lp_optimum(seed):
    # (7)-(8) in squared form is a linear program: HiGHS gives the independent optimum.
    rng = np.random.default_rng(seed)
    S, D = rng.exponential(1.0, (40, 8)), rng.exponential(1.0, (60, 8))
    D[:, rng.integers(8)] *= 5
    gamma, k_reg = 1.5, 1e-2
    fit = mt.fit_weights(S, D, gamma, k_reg)
    lp = linprog(S.sum(0) + k_reg, A_ub=-D, b_ub=-np.full(len(D), gamma**2),
                 bounds=[(0, None)] * 8, method="highs")
    assert fit.objective == pytest.approx(lp.fun, rel=1e-6)
    assert fit.min_margin > -1e-7 and (fit.weights >= 0).all()


def test_training_rejects_unseparable_pairs():
    S, D = synthetic_terms()
    with pytest.raises(mt.TrainingError):
        mt.fit_weights(S, np.vstack([D, np.zeros(8)]))
    with pytest.raises(mt.TrainingError):
        mt.fit_weights(S, np.zeros((0, 8)))


def test_classify_is_monotone_with_thresholds_around_gamma():
    d = np.linspace(0, 3, 301)
    for gamma in (1.0, 2.0):
        rank = np.array([mt.CLASSES.index(c) for c in mt.classify(d * gamma, gamma)])
        assert (np.diff(rank) >= 0).all() and rank[0] == 0 and rank[-1] == 3
        assert mt.classify(0.99 * gamma, gamma) == "probably different"
        assert mt.classify(gamma, gamma) == "different"
        assert mt.classify(0.1 * gamma, gamma) == "similar"


def test_propose_pairs_distinct_and_excluding():
    rng = np.random.default_rng(0)
    p = mt.propose_pairs(range(9), rng, 20, exclude=[(1, 0), (2, 3)])
    assert p.shape == (20, 2) and (p[:, 0] < p[:, 1]).all()
    assert len({tuple(r) for r in p}) == 20
    assert not {(0, 1), (2, 3)} & {tuple(r) for r in p}
    assert len(mt.propose_pairs(range(4), rng, 50)) == 6  # only 6 pairs exist


def test_training_pairs_are_deterministic_and_shipped(tmp_path):
    a, b = mt.make_training_pairs(0), mt.make_training_pairs(0)
    assert json.dumps(mf.pairs_to_json(a)) == json.dumps(mf.pairs_to_json(b))
    mf.save_pairs(a, tmp_path / "p.json")
    shipped = (DATA / "metric_pairs.json").read_text()
    assert (tmp_path / "p.json").read_text() == shipped


def test_default_metric_is_the_one_trained_on_the_shipped_pairs():
    m = mt.default_metric()
    assert m.names == mt.NAMES and m.gamma == 1.0 and len(m.weights) == 8
    again = mt.train(mf.load_pairs(DATA / "metric_pairs.json"), m.gamma, m.k_reg, m.n_samples)
    np.testing.assert_allclose(again.weights, m.weights, rtol=1e-5, atol=1e-8)
    assert m.info["similar_below_gamma"] > 0.95


def test_default_metric_generalizes_to_held_out_pairs():
    m = mt.default_metric()
    held = mt.make_training_pairs(seed=7)
    d = np.sqrt(mt.pair_terms(held, m.n_samples) @ m.weights)
    assert (d[held.similar] < m.gamma).mean() > 0.9
    assert (d[~held.similar] >= m.gamma).mean() > 0.8


def test_retrain_adds_pairs_and_bumps_version():
    pairs = mt.make_training_pairs(3, n_similar=15, n_dissimilar=15)
    m1 = mt.train(pairs)
    rng = np.random.default_rng(5)
    curves, anchors, _ = mt.random_curves(rng, 2)
    more = pairs.add(curves[0], anchors[0], curves[1], anchors[1], similar=False)
    m2 = mt.retrain(m1, more)
    assert m2.version == m1.version + 1 and m2.info["dissimilar"] == 16
    d = np.sqrt(mt.pair_terms(more) @ m2.weights)
    assert d[~more.similar].min() >= m2.gamma - 1e-6
    assert set(mt.to_reconfirm(m2, more)) <= set(range(len(more)))
    assert len(more.drop([0, 1])) == len(more) - 2


def test_metric_file_roundtrip_and_validation(tmp_path):
    m = mt.Metric(np.arange(8.0), gamma=1.0, k_reg=1e-3, version=3)
    mf.save_metric(m, tmp_path / "m.json")
    back = mf.load_metric(tmp_path / "m.json")
    np.testing.assert_array_equal(back.weights, m.weights)
    assert back.version == 3
    bad = mf.metric_to_json(m)
    bad["weights"] = [1, 2, -3, 4, 5, 6, 7, 8]
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(InputError, match="weights"):
        mf.load_metric(tmp_path / "bad.json")


def curve_obj(n=20, r=1.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return {"points": np.column_stack([r * np.cos(t), 0.5 * r * np.sin(t)]).tolist(), "anchor": [2, 0]}


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.pop("pairs"), "pairs"),
    (lambda d: d["pairs"][0].update(label="same"), "pairs[0].label"),
    (lambda d: d["pairs"][1].update(b=99), "pairs[1].b"),
    (lambda d: d["curves"][1].update(points=[[0, 0], [1, 1]]), "curves[1].points"),
    (lambda d: d["curves"][0].update(anchor=[1]), "curves[0].anchor"),
    (lambda d: d["pairs"][0].update(a={"points": [[0, 0]] * 5}), "pairs[0].a.points"),
    (lambda d: d.update(format=9), "format"),
])
def test_bad_pairs_file_names_the_field(tmp_path, mutate, field):
    data = {"format": 1, "curves": [curve_obj(), curve_obj(r=2.0)],
            "pairs": [{"a": 0, "b": 1, "label": "similar"}, {"a": 0, "b": curve_obj(30, 5.0), "label": "dissimilar"}]}
    mf.pairs_from_json(json.loads(json.dumps(data)), "ok.json")  # the unmutated file is fine
    mutate(data)
    path = tmp_path / "pairs.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError) as e:
        mf.load_pairs(path)
    assert e.value.field == field and e.value.file == str(path)


def test_cli_train_writes_metric_and_bad_input_writes_nothing(tmp_path, capsys):
    pairs = tmp_path / "pairs.json"
    mf.save_pairs(mt.make_training_pairs(2, n_similar=10, n_dissimilar=10), pairs)
    out = tmp_path / "metric.json"
    assert cli.main(["metric", "train", str(pairs), "--out", str(out)]) == 0
    m = mf.load_metric(out)
    assert m.info["pairs"] == 20
    bad = tmp_path / "bad.json"
    bad.write_text('{"pairs": [{"a": 0, "b": 1, "label": "similar"}')
    out2 = tmp_path / "never.json"
    assert cli.main(["metric", "train", str(bad), "--out", str(out2)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.json" in err[0]
    assert not out2.exists()
    # identical curves labelled dissimilar: no metric exists -> input error, nothing written
    same = {"curves": [curve_obj()], "pairs": [{"a": 0, "b": 0, "label": "dissimilar"}]}
    bad.write_text(json.dumps(same))
    assert cli.main(["metric", "train", str(bad), "--out", str(out2)]) == 2
    assert not out2.exists()


def test_families_are_closed_counter_clockwise_curves():
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    for fam in mt.FAMILIES:
        for s in (0.0, 0.5, 1.0):
            f = cv.features(mt.family_curve(fam, s, t))
            expected_crossings = 1 if fam == "figure_eight" else 0
            assert f[5] == expected_crossings, (fam, s)
            if fam != "figure_eight":
                assert f[1] > 0, (fam, s)
