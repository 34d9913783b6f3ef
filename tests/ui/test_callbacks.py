"""The progress / cancel callables the GUI's workers pass to the library (no Qt here).

Truth used: counts of calls and evaluations (an always-true cancel allows exactly the start
evaluation and the first trust-region evaluation), monotonicity and bounds of progress,
the database explorer's batch size.
"""

from __future__ import annotations

import numpy as np

from mechhw.design import database
from mechhw.design import mechanisms as mech
from mechhw.design.synthesis import optimize, synthesize, type_problem


def fourbar_problem(m: int = 24):
    """A target traced by the four-bar at 8 % longer links: the start is off, an optimum exists."""
    mt = mech.get("fourbar")
    build, feasible, lo, hi = type_problem("fourbar")
    truth = mt.default * 1.08
    target = mt.trace(truth, np.arange(m) / m)[:, :2]
    return build, feasible, lo, hi, mt.default.copy(), target


def test_optimize_reports_progress_and_finishes_at_one():
    build, feasible, lo, hi, p0, target = fourbar_problem()
    seen = []
    r = optimize(build, p0, lo, hi, target, feasible=feasible, maxiter=6, outer=1, method="trf",
                 progress=lambda d, msg: seen.append((d, msg)))
    d = np.array([s[0] for s in seen])
    # one report per trust-region evaluation and a final one; the start's evaluation and the
    # re-pairing's (outer = 1: one) are not reported
    assert len(seen) == r.evaluations - 2 + 1
    assert np.all((d >= 0) & (d <= 1)) and np.all(np.diff(d) >= 0) and d[-1] == 1.0
    assert seen[-1][1].startswith("done") and r.message != "cancelled"
    assert r.F < r.F0


def test_optimize_cancel_stops_at_the_next_evaluation():
    build, feasible, lo, hi, p0, target = fourbar_problem()
    for method in ("trf", "lbfgsb"):
        r = optimize(build, p0, lo, hi, target, feasible=feasible, maxiter=50, outer=3, method=method,
                     cancel=lambda: True)
        assert r.message == "cancelled"
        # the start's evaluation, and (trf) the first trust-region one; then nothing more
        assert r.evaluations <= 2, (method, r.evaluations)
        assert r.F <= r.F0 and len(r.history) == 2


def test_optimize_cancel_midway_keeps_the_best_point():
    build, feasible, lo, hi, p0, target = fourbar_problem()
    calls = []

    def cancel():
        calls.append(1)
        return len(calls) > 4

    r = optimize(build, p0, lo, hi, target, feasible=feasible, maxiter=100, outer=3, method="trf", cancel=cancel)
    assert r.message == "cancelled" and r.evaluations <= 6
    assert r.F <= r.F0


def test_synthesize_cancelled_before_the_first_run_optimizes_nothing():
    mt = mech.get("fourbar")
    P = mt.sample(np.random.default_rng(1), 40)
    curves = mt.trace_batch(P, np.arange(database.N_TRACE) / database.N_TRACE)[..., :2]
    samples = [database.TypeSamples("fourbar", P, curves, len(P), 0, 0, 0.0, False)]
    from mechhw.design.metric import default_metric

    db = database.MotionDatabase.from_samples(samples, default_metric(), database.DEFAULT_RADIUS)
    target = curves[3] * 1.1 + 5.0
    seen = []
    res = synthesize(target, db, k=2, cancel=lambda: True, progress=lambda d, m: seen.append((d, m)))
    assert res.candidates and all(c.result is None for c in res.candidates)
    assert seen == [(1.0, "cancelled")]


def test_explore_cancel_ends_after_one_batch():
    calls = []

    def cancel():
        calls.append(1)
        return len(calls) > 1  # the loop's first check passes, the second stops it

    s = database.explore("fourbar", max_curves=10_000, cancel=cancel)
    assert s.probes <= database.BATCH and 0 < s.accepted <= s.probes
    assert len(calls) == 2
    assert database.build(["fourbar"], max_per_type=50, cancel=lambda: True).curves.shape[0] == 0
