"""Motion database and synthesis: exploration speed, query, end-to-end synthesis, IFT gradient,
and a path-generation problem from the literature.

Each figure has a baseline measured in the same run (these machines are noisy). Writes the
``## Motion database and synthesis`` section of benchmarks/RESULTS.md (other sections are
left as they are) and prints it.

    python benchmarks/bench_synthesis.py [--quick]
"""

from __future__ import annotations

import sys
import argparse
import collections
import contextlib
import os
import platform
import time
from pathlib import Path

import numpy as np

from mechhw.design import curves as cv
from mechhw.design.placement import align
from mechhw.design import database as D
from mechhw.design import mechanisms as M
from mechhw.design import synthesis as S
from mechhw.design.metric import default_metric
from mechhw.design.sensitivity import finite_difference_markers, sensitivities, type_sensitivities
sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import write_section as write_results_section  # noqa: E402

HEADING = "## Motion database and synthesis"

# Nine-point path synthesis problem (Wampler, Morgan & Sommese, "Complete solution of the
# nine-point path synthesis problem for four-bar linkages", ASME J. Mech. Des. 114(1), 1992,
# solved exactly by homotopy continuation: every real solution passes through all nine
# points). Points as published with HomotopyContinuation.jl's example,
# https://github.com/JuliaHomotopyContinuation/juliahomotopycontinuation.github.io,
# content/examples/9point.md (units: none; read here as mm x 100).
NINE_POINTS = np.array([[0.8961867, -0.09802917], [1.2156535, -1.18749100], [1.5151435, -0.85449808],
                        [1.6754775, -0.48768058], [1.7138690, -0.30099232], [1.7215236, 0.03269953],
                        [1.6642029, 0.33241088], [1.4984171, 0.74435576], [1.3011834, 0.92153806]])


def sequential_explore(type_name, n_probes, radius, seed=0):
    """Baseline: the same Poisson-disk test one probe at a time (check, trace, describe,
    curves.within against the stored set). Returns probes per second."""
    mt = M.get(type_name)
    w = default_metric().weights
    rng = np.random.default_rng(seed)
    t = np.arange(D.N_TRACE) / D.N_TRACE
    stored = None
    params = []
    t0 = time.perf_counter()
    for _ in range(n_probes):
        p = rng.uniform(mt.lower, mt.upper) if not params or rng.random() < 0.5 else np.clip(
            params[rng.integers(len(params))] + rng.uniform(-0.08, 0.08, mt.nparams) * (mt.upper - mt.lower),
            mt.lower, mt.upper)
        if mt.check(p) is not None:
            continue
        c = mt.trace(p, t)[:, :2]
        if not np.isfinite(c).all():
            continue
        d = cv.describe(c, np.zeros(2))
        if stored is not None and len(cv.within(d, stored, w, radius)[0]):
            continue
        params.append(p)
        stored = d if stored is None else cv.Descriptors.concat([stored, d])
    return n_probes / (time.perf_counter() - t0)


def recall(db, trials, seed):
    rng = np.random.default_rng(seed)
    hits = collections.Counter()
    for trial in range(trials):
        name = M.DATABASE_TYPES[trial % 8]
        mt = M.get(name)
        c = mt.trace(mt.sample(rng, 1)[0], np.arange(96) / 96)[:, :2]
        hits["curves"] += any(m.type == name for m in D.query(db, c, k=5))
        hits["types"] += any(m.type == name for m in D.query(db, c, k=5, per_type=1))
    return {k: v / trials for k, v in hits.items()}


def run(quick: bool) -> str:
    rows, notes = [], []
    per_type = 1000 if quick else 3000
    t0 = time.perf_counter()
    # ---- 1. exploration of one geared type
    name = "geared_fivebar_r-2"
    s = D.explore(name, max_curves=per_type, seed=0)
    base_rate = sequential_explore(name, 300 if quick else 800, D.DEFAULT_RADIUS)
    rate = s.probes / s.seconds
    rows.append((f"explore {name}: {s.accepted} curves (radius {D.DEFAULT_RADIUS})", f"{s.seconds:.1f} s, "
                 f"{s.accepted / s.seconds:.0f} curves/s, {rate:.0f} probes/s",
                 f"one probe at a time: {base_rate:.0f} probes/s", f"{rate / base_rate:.1f}x"))
    notes.append(f"- exploration of {name}: {s.probes} probes, {s.infeasible} infeasible "
                 f"({100 * s.infeasible / s.probes:.0f} %), {s.rejected} rejected by the metric "
                 f"(rejection rate {100 * s.rejection_rate:.0f} % of the feasible), saturated: {s.saturated}.")
    # ---- 2. full database, all types (2 workers), query
    tb = time.perf_counter()
    db = D.build(max_per_type=per_type, workers=2, seed=0)
    tbuild = time.perf_counter() - tb
    notes.append(f"- full database: {len(db)} curves of {len(db.types)} types in {tbuild:.1f} s with 2 "
                 f"worker processes; " + ", ".join(f"{t}: {v['accepted']}" for t, v in db.stats.items()) + ".")
    rng = np.random.default_rng(7)
    targets = []
    for j in range(40):
        mt = M.get(M.DATABASE_TYPES[j % 8])
        targets.append(mt.trace(mt.sample(rng, 1)[0], np.arange(64) / 64)[:, :2] * 1.7 + 12.0)
    D.query(db, targets[0], k=5)  # derived caches (spectra) once
    tq = []
    for x in targets:
        t1 = time.perf_counter()
        D.query(db, x, k=5)
        tq.append(time.perf_counter() - t1)
    w = db.weights

    def full_scan(x):
        q = cv.describe(x, x.mean(0))
        d = cv.distances(q, db.shape, w, exact=True)
        q2 = cv.describe(x[::-1], x[::-1].mean(0))
        d2 = cv.distances(q2, db.shape, w, exact=True)
        best = np.argsort(np.minimum(d, d2))[:5]
        return [align(db.curves[i], x) for i in best]

    tf = []
    for x in targets[:10]:
        t1 = time.perf_counter()
        full_scan(x)
        tf.append(time.perf_counter() - t1)
    rows.append((f"query {len(db)} curves, both directions, align top 5", f"{1e3 * np.median(tq):.2f} ms "
                 f"(p90 {1e3 * np.percentile(tq, 90):.2f})", f"exact full scan + align: {1e3 * np.median(tf):.1f} ms",
                 f"{np.median(tf) / np.median(tq):.1f}x"))
    tg = []
    for x in targets[:10]:
        t1 = time.perf_counter()
        D.query(db, x, k=5, per_type=1, gearbox=(400, 400))
        tg.append(time.perf_counter() - t1)
    notes.append(f"- query with a gear box 400 x 400 mm, distinct types (candidates simulated in chunks of 2 k: "
                 f"all component points over 72 phases, one batched solve per type): {1e3 * np.median(tg):.1f} ms "
                 f"median.")
    rc = recall(db, 200 if quick else 400, 1)
    notes.append(f"- recall (random parameters of a known type, own type in the top 5): "
                 f"{100 * rc['curves']:.0f} % of the top-5 curves, {100 * rc['types']:.0f} % of the top-5 distinct "
                 f"types (target asked: 95 %; several types trace the same simple loops).")
    # ---- 3. end to end synthesis for the largest database types (9 parameters + 4 placement)
    S.synthesize(targets[0], db, k=5)  # first call: numba cache load, spectra (reported apart)
    for big, seed in (("geared_fivebar_r-1", 21), ("geared_fivebar_r-2", 22), ("geared_slider_r2", 23)):
        mt = M.get(big)
        p_hidden = mt.sample(np.random.default_rng(seed), 1)[0]
        target = mt.trace(p_hidden, np.arange(32) / 32)[:, :2] * 2.0 + np.array([30.0, -10.0])
        span = np.ptp(target, axis=0).max()
        t1 = time.perf_counter()
        res = S.synthesize(target, db, k=5, time_limit=8.0)
        te2e = time.perf_counter() - t1
        b = res.best
        with assembly_path():
            t2 = time.perf_counter()
            r0 = S.synthesize(target, db, k=5, time_limit=8.0)
            tbase = time.perf_counter() - t2
        b0 = r0.best
        rows.append((f"synthesize a {mt.nparams}-parameter {big} curve (32 points, no timing), query + optimize",
                     f"{te2e:.2f} s, best {b.type}: rms {b.rms:.3f} mm, max {b.max_error:.3f} mm "
                     f"({100 * b.max_error / span:.2f} % of span {span:.0f} mm), {b.result.evaluations} solves",
                     f"Assembly per evaluation, BLAS threads as they are: {tbase:.2f} s, best {b0.type}: rms "
                     f"{b0.rms:.3f} mm, max {b0.max_error:.3f} mm, {b0.result.evaluations} solves",
                     f"{tbase / te2e:.1f}x faster"))
        notes.append(f"- synthesis of the {big} curve: query {1e3 * res.query_seconds:.1f} ms, optimization "
                     f"{res.optimize_seconds:.2f} s; seed rms {b.seed_rms:.3f} mm -> {b.rms:.3f} mm; alternatives: "
                     + ", ".join(f"{c.type} {c.rms:.2f} mm" for c in res.candidates[1:]) + ".")
    # optimizer: the paper's L-BFGS-B vs trust-region Gauss-Newton on the same seed and budget
    m0 = res.best.match
    build, feasible, lo, hi = S.type_problem(m0.type)
    sim = m0.similarity
    ropt = {}
    for method in ("trf", "lbfgsb"):
        t2 = time.perf_counter()
        ropt[method] = S.optimize(build, m0.params, lo, hi, target, similarity=sim, feasible=feasible,
                                  method=method, time_limit=8.0, param_type=S.param_type(m0.type))
        ropt[method].seconds = time.perf_counter() - t2
    a_, b2 = ropt["trf"], ropt["lbfgsb"]
    rows.append((f"optimizer on the best seed ({m0.type}), 8 s budget: trust-region Gauss-Newton (default)",
                 f"rms {a_.rms:.3f} mm in {a_.evaluations} solves, {a_.seconds:.1f} s",
                 f"L-BFGS-B (paper): rms {b2.rms:.3f} mm in {b2.evaluations} solves, {b2.seconds:.1f} s",
                 f"{b2.rms / max(a_.rms, 1e-12):.1f}x lower rms"))
    # ---- 4. gradient: IFT (Eq. 4) from the parameter matrix vs the Assembly path and FD
    from mechhw.design import types as ty
    from mechhw.design.model import compile_assembly
    from mechhw.design.solver import solve

    for name in ("fourbar", "geared_fivebar_r-1", "geared_slider_r1"):
        mt = M.get(name)
        p = mt.sample(np.random.default_rng(2), 1)[0]
        ph = np.arange(64) / 64
        typ = ty.builtin(name)

        def newton_ift():  # the motion by Gauss-Newton continuation, then the IFT on Assemblies
            tr = solve(compile_assembly(mt.build_fn(p)), ph, check_rank=False, closed_form=False).member(0)
            return sensitivities(mt.build_fn, p, ph, traj=tr)

        t_new = min(_timed(lambda: type_sensitivities(typ, p, ph)) for _ in range(5))
        t_asm = min(_timed(lambda: sensitivities(mt.build_fn, p, ph)) for _ in range(3))
        t_newton = min(_timed(newton_ift) for _ in range(3))
        t_fd = min(_timed(lambda: finite_difference_markers(mt.build_fn, p, ph)) for _ in range(3))
        g1 = type_sensitivities(typ, p, ph).dmarkers_dp
        g2 = finite_difference_markers(mt.build_fn, p, ph, rel_step=1e-5)
        rows.append((f"gradient dx/dp, {name} ({mt.nparams} params, 64 phases), IFT (Eq. 4) from the parameter "
                     f"matrix + plan", f"{1e3 * t_new:.2f} ms",
                     f"IFT on Assemblies: {1e3 * t_asm:.1f} ms (plan), {1e3 * t_newton:.1f} ms (Newton-solved); "
                     f"central FD of re-solves: {1e3 * t_fd:.1f} ms",
                     f"{t_asm / t_new:.1f}x / {t_newton / t_new:.1f}x / {t_fd / t_new:.0f}x "
                     f"(max diff to FD {np.abs(g1 - g2).max():.1e} mm)"))
    # ---- 5. literature: nine-point path synthesis (exact solutions exist, Wampler et al. 1992)
    tfb = time.perf_counter()
    fdb = D.build(["fourbar"], max_per_type=1000 if quick else 3000, seed=0)
    tfb = time.perf_counter() - tfb
    target = NINE_POINTS * 100.0
    span = np.ptp(target, axis=0).max()
    t1 = time.perf_counter()
    res = S.synthesize(target, fdb, k=5, time_limit=15.0)
    tl = time.perf_counter() - t1
    b = res.best
    # baseline: the seed of the same query, unoptimized
    rows.append(("nine-point problem (Wampler et al. 1992), four-bar, no timing",
                 f"max {b.max_error:.3f} mm = {100 * b.max_error / span:.2f} % of span ({span:.0f} mm), "
                 f"rms {b.rms:.3f} mm, {tl:.1f} s", f"published: 0 (exact, homotopy continuation); our "
                 f"database seed: max {b.seed_max:.2f} mm", f"seed/ours {b.seed_max / max(b.max_error, 1e-12):.0f}x"))
    notes.append(f"- nine-point problem: four-bar database of {len(fdb)} curves built in {tfb:.1f} s (the paper "
                 f"skips exploring the simple types; we use it as the seed source). Our four-bar type requires a "
                 f"full-turn crank and transmission angles >= 10 deg, which published exact solutions need not "
                 f"satisfy. Parameters: {M.get('fourbar').as_dict(b.result.params if b.result else b.match.params)}.")
    notes.append("- not found in the searchable sources: the point tables of Kunjur & Krishnamurty 1997 "
                 "(18-point closed curve), Cabrera et al. 2002 and Acharyya & Mandal 2009, so those "
                 "problems are not benchmarked here.")
    head = (f"`python benchmarks/bench_synthesis.py{' --quick' if quick else ''}` on {platform.machine()}, "
            f"{os.cpu_count()} CPUs, numpy {np.__version__}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
            f"total {time.perf_counter() - t0:.0f} s. Ratio = baseline / ours, both measured in this run.")
    lines = [HEADING, "", head, "", "| what | ours | baseline (same run) | ratio |", "|---|---|---|---|"]
    lines += [f"| {a} | {b_} | {c} | {d} |" for a, b_, c, d in rows]
    return "\n".join(lines + [""] + notes + [""])


@contextlib.contextmanager
def assembly_path():
    """The baseline: synthesis as before the fast path (an Assembly compiled and solved per
    evaluation and per perturbed parameter, BLAS left multi-threaded)."""
    saved = S.param_type, S.single_thread_blas
    S.param_type, S.single_thread_blas = (lambda name: None), contextlib.nullcontext
    try:
        yield
    finally:
        S.param_type, S.single_thread_blas = saved


def _timed(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def write_section(text: str) -> None:
    write_results_section(HEADING, text)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1000 curves per type instead of 3000")
    section = run(ap.parse_args().quick)
    write_section(section)
    print(section)
