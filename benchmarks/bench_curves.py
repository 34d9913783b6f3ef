"""Curve metric speed: features, one-vs-many distance, alignment, metric training.

Each figure is compared with a baseline measured in the same run (these machines are noisy,
ratios travel better than milliseconds). Writes the ``## Curve metric`` section of
benchmarks/RESULTS.md (other sections are left as they are) and prints it.

    python benchmarks/bench_curves.py [--quick]
"""

from __future__ import annotations

import sys
import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from mechhw.design import curves as cv
from mechhw.design.placement import align
from mechhw.design import metric as mt
sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import best_of, write_section as write_results_section  # noqa: E402

HEADING = "## Curve metric"


def coupler_like_curves(B, m=96, seed=0):
    """B smooth closed curves (random Fourier shapes, some with loops) and anchors, mm."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, m, endpoint=False)
    k = np.arange(1, 4)[:, None]
    ax, bx = rng.normal(0, 1, (B, 3, 1)) / k, rng.normal(0, 1, (B, 3, 1)) / k
    ay, by = rng.normal(0, 1, (B, 3, 1)) / k, rng.normal(0, 1, (B, 3, 1)) / k
    x = (ax * np.cos(k * t) + bx * np.sin(k * t)).sum(1)
    y = (ay * np.cos(k * t) + by * np.sin(k * t)).sum(1)
    return 20 * np.stack([x, y], -1), rng.normal(0, 30, (B, 2))


# ----- baselines: the obvious Python code ---------------------------------------------------
def loop_features(curves, anchors):
    return np.stack([cv.features(c, a) for c, a in zip(curves, anchors)])


def loop_offsets_distances(q, db, w):
    """d_pos / d_angle by a Python loop over the n start offsets (vectorized over curves)."""
    best_p = np.full(len(db), np.inf)
    best_k = np.full(len(db), np.inf)
    for l in range(db.n):
        dp = ((q.points - np.roll(db.points, -l, axis=1)) ** 2).sum((1, 2)) / db.n
        dk = ((q.kappa - np.roll(db.kappa, -l, axis=1)) ** 2).sum(1)
        best_p, best_k = np.minimum(best_p, dp), np.minimum(best_k, dk)
    df = db.features - q.features
    return np.sqrt((df * df) @ w[:6] + w[6] * best_p + w[7] * best_k)


def loop_align(src, tgt):
    """Umeyama by SVD for every cyclic offset in a Python loop; best rms wins."""
    N = max(len(src), len(tgt))
    a, b = cv.resample(src, N), cv.resample(tgt, N)
    a0, b0 = a - a.mean(0), b - b.mean(0)
    best = (np.inf, None)
    for l in range(N):
        ash = np.roll(a0, -l, axis=0)
        U, S, Vt = np.linalg.svd(b0.T @ ash)
        D = np.diag([1, np.sign(np.linalg.det(U @ Vt))])
        R = U @ D @ Vt
        s = (S * np.diag(D)).sum() / (ash**2).sum()
        rms = np.sqrt(((b0 - s * ash @ R.T) ** 2).sum(1).mean())
        best = min(best, (rms, l), key=lambda r: r[0])
    return best


def fit_without_jacobians(S, D, gamma=1.0, k_reg=1e-3):
    c = S.sum(0) + k_reg
    x0 = np.full(8, 1.02 * gamma**2 / D.sum(1).min())
    sc = 1.0 / (c @ x0)
    return minimize(lambda a: sc * (c @ a), x0, method="SLSQP", bounds=[(0, None)] * 8,
                    constraints=[{"type": "ineq", "fun": lambda a: D @ a - gamma**2}],
                    options={"maxiter": 500, "ftol": 1e-12})


# ----- the run -------------------------------------------------------------------------------
def run(quick: bool = False) -> str:
    rows = []
    w = mt.default_metric().weights

    # 1. features of 3000 curves
    curves, anchors = coupler_like_curves(3000)
    t_vec = best_of(lambda: cv.describe(curves, anchors), repeat=3)
    nb = 300 if quick else 3000
    t_loop = best_of(lambda: loop_features(curves[:nb], anchors[:nb]), repeat=1) * 3000 / nb
    rows.append(("describe 3000 curves (features + resampled points + curvature), 96 -> 64 pts",
                 f"{t_vec * 1e3:.0f} ms", f"per-curve Python loop {t_loop * 1e3:.0f} ms", t_loop / t_vec))

    # 2. one query against 24000 stored curves (n = 64)
    big, big_a = coupler_like_curves(24000, seed=1)
    t_db = best_of(lambda: cv.describe(big, big_a), repeat=1)
    db = cv.describe(big, big_a)
    q = cv.describe(*coupler_like_curves(1, seed=2))
    db._fast()  # the stored matrices are built once per database, not per query
    t_fast = best_of(lambda: cv.distances(q, db, w), repeat=20)
    t_exact = best_of(lambda: cv.distances(q, db, w, exact=True), repeat=10)
    t_naive = best_of(lambda: loop_offsets_distances(q, db, w), repeat=2)
    t_near = best_of(lambda: cv.nearest(q, db, w, k=5), repeat=20)
    ones = np.ones(8)
    t_near1 = best_of(lambda: cv.nearest(q, db, ones, k=5), repeat=20)
    t_within = best_of(lambda: cv.within(q, db, w, 0.5), repeat=20)
    fast, exact = cv.distances(q, db, w), cv.distances(q, db, w, exact=True)
    err = np.abs(fast - exact).max()
    same_top = np.array_equal(np.argsort(exact, kind="stable")[:5], cv.nearest(q, db, w, 5)[0])
    lb = cv.lower_bounds(q, db, w)
    evaluated = int((lb <= cv.nearest(q, db, w, 5)[1][-1] ** 2).sum())
    rows.append(("query vs 24000 curves, all offsets, float32 circulant GEMM (default)",
                 f"{t_fast * 1e3:.1f} ms", f"Python loop over 64 offsets {t_naive * 1e3:.0f} ms",
                 t_naive / t_fast))
    rows.append(("query vs 24000 curves, exact float64 FFT cross-correlation",
                 f"{t_exact * 1e3:.1f} ms", "same loop", t_naive / t_exact))
    rows.append(("nearest(k=5), exact: lower-bound pruning + float64 FFT, default metric",
                 f"{t_near * 1e3:.2f} ms", "same loop", t_naive / t_near))
    rows.append(("nearest(k=5), exact, all weights 1", f"{t_near1 * 1e3:.2f} ms", "same loop",
                 t_naive / t_near1))
    rows.append(("within(radius 0.5), exact (Poisson-disk rejection test)", f"{t_within * 1e3:.2f} ms",
                 "same loop", t_naive / t_within))

    # 3. alignment of the top-5 matches onto the query
    top = cv.nearest(q, db, w, k=5)[0]
    qc = coupler_like_curves(1, seed=2)[0][0]
    t_align = best_of(lambda: [align(big[i], qc) for i in top], repeat=10)
    t_align_loop = best_of(lambda: [loop_align(big[i], qc) for i in top], repeat=2)
    ok = all(align(big[i], qc).offset == loop_align(big[i], qc)[1] for i in top)
    rows.append(("align top-5 onto the query (96 pts, all offsets by FFT)",
                 f"{t_align * 1e3:.2f} ms", f"SVD per offset loop {t_align_loop * 1e3:.1f} ms",
                 t_align_loop / t_align))

    # 4. SLSQP training on ~100 labelled pairs
    pairs = mt.make_training_pairs(seed=11, n_similar=50, n_dissimilar=50)
    t_terms = best_of(lambda: mt.pair_terms(pairs), repeat=3)
    T = mt.pair_terms(pairs)
    S, D = T[pairs.similar], T[~pairs.similar]
    t_fit = best_of(lambda: mt.fit_weights(S, D), repeat=5)
    t_fd = best_of(lambda: fit_without_jacobians(S, D), repeat=3)
    rows.append(("SLSQP (7)-(8), 100 pairs, analytic Jacobians", f"{t_fit * 1e3:.1f} ms",
                 f"finite-difference Jacobians {t_fd * 1e3:.1f} ms", t_fd / t_fit))

    lines = [HEADING, "",
             f"`python benchmarks/bench_curves.py{' --quick' if quick else ''}` on {platform.machine()}, "
             f"{os.cpu_count()} CPUs, numpy {np.__version__}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. "
             "Best of several runs; ratio = baseline / ours, both measured in this run.", "",
             "| what | ours | baseline (same run) | ratio |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {r:.1f}x |" for a, b, c, r in rows]
    lines += ["",
              f"- describing the 24000-curve database once: {t_db:.2f} s.",
              f"- fast (float32) vs exact distance to all 24000: max |difference| {err:.1e}; "
              f"nearest() top-5 equals the exact full-scan top-5: {same_top}; its bound left "
              f"{evaluated} of 24000 curves to evaluate exactly (plus 256 seeds).",
              f"- pair feature terms for the 100 pairs (describe 200 curves): {t_terms * 1e3:.0f} ms.",
              f"- align picks the same offset as the SVD loop on all 5: {ok}.",
              "- target <= 10 ms per query over 24000 curves including the pairwise indicators: "
              "nearest()/within() are exact and need no approximate prefilter (the feature part "
              "and norm gaps bound the distance from below); a full scan of all 24000 distances is "
              "the GEMM row, load-dependent on this shared machine.", ""]
    return "\n".join(lines)


def write_section(text: str) -> None:
    write_results_section(HEADING, text)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller baselines (extrapolated)")
    section = run(ap.parse_args().quick)
    write_section(section)
    print(section)
