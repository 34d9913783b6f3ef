"""Exact top-5 query with alignment as the atlas grows (issue 12): 24 k, 240 k and 10^6 curves.

Writes the ``## Motion atlas: exact top-5 query`` section of benchmarks/RESULTS.md.

    python benchmarks/bench_query.py [--sizes 24000,240000,1000000] [--queries 200] [--atlas-dir DIR]

Atlases: 24 k explored (``database.build(max_per_type=3000, seed=0)``), 240 k synthetic
(``bench_atlas.synthetic``: uniform parameters of the 8 database types), 10^6 grown from the
240 k by perturbed copies of its curves (``grow``: a stretch and a smooth wobble each). With
``--atlas-dir`` each atlas is written once as ``atlas_N.npz`` (curves float32 and the shape
descriptors, no pickle) and reused by later runs; the descriptors are read as memory maps.

Per query (targets: traced curves of random parameters of the 8 types, scaled by 1.7 and
shifted, with 0.2 mm noise), interleaved in one run:

- new: ``atlas.nearest`` (best-first through the k-d tree: 32, then 256 smallest bounds, then a
  ball query, each only while needed; rows read only where evaluated) and
  ``placement.align_batch`` of the 5;
- baseline: the code before this change, kept below (``_old_nearest``: the 256 smallest
  bounds, a ball query, exact distances from spectra cached for the whole atlas) and
  ``placement.align`` of each of the 5.

Both use the same tree. Exactness: on a sample of queries the new top-5 equals the exact full
scan's (``curves.distances(exact=True)``, ties by index). The target's description (its
features, once per direction) is timed apart.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT.parent))
from results import machine, write_section  # noqa: E402

from scipy.spatial import cKDTree  # noqa: E402

from mechhw.design import atlas as A  # noqa: E402
from mechhw.design import curves as cv  # noqa: E402
from mechhw.design import mechanisms as M  # noqa: E402
from mechhw.design.metric import default_metric  # noqa: E402
from mechhw.design.placement import align, align_batch  # noqa: E402

HEADING = "## Motion atlas: exact top-5 query"
KEYS = ("features", "points", "kappa", "l_max", "rotation")


# ----- the baseline: atlas.nearest and curves._exact_sq as they were before this change -----------
def _old_exact_sq(query, db, w, idx):
    n = db.n
    sq, nq = query._spectra()
    sb, nb = db._spectra()
    prod = np.conj(sq) * sb[:, idx]
    corr = np.fft.irfft(np.stack([prod[0] + prod[1], prod[2]]), n, axis=-1)
    d2 = np.maximum(nq + nb[:, idx] - 2.0 * corr.max(axis=-1), 0.0)
    df = db.features[idx] - query.features[0]
    return (df * df) @ w[:6] + w[6] * d2[0] / n + w[7] * d2[1]


def _old_nearest(query, db, w, k, index, candidates=256):
    k = min(int(k), len(db))
    phi = A.bound_coords(query, w, (index.m - 10) // 3)[0]
    m = min(len(db), max(k, int(candidates)))
    first = np.atleast_1d(index.query(phi, k=m)[1])
    d2 = _old_exact_sq(query, db, w, first)
    kth = np.partition(d2, k - 1)[k - 1]
    ball = np.asarray(index.query_ball_point(phi, np.sqrt(kth) * (1 + 1e-9) + 1e-12), int)
    rest = np.setdiff1d(ball, first)
    if len(rest) > cv._EXACT_BUDGET:
        f2, err = cv._fast_sq(query, db, w, rest)
        kth = min(kth, np.partition(np.concatenate([d2, f2 + err]), k - 1)[k - 1])
        rest = rest[f2 - err <= kth]
    idx, d2 = np.concatenate([first, rest]), np.concatenate([d2, _old_exact_sq(query, db, w, rest)])
    order = np.lexsort((idx, d2))[:k]
    return idx[order], np.sqrt(d2[order]), len(first) + len(rest)


# ----- atlases ---------------------------------------------------------------------------------------
GROWN = 240_000  # atlases above this size: the synthetic 240 k atlas and perturbed copies of its curves


def grow(base, n: int, seed: int = 1):
    """(curves (n, 96, 2) float32, shape descriptors): ``base`` (m, 96, 2) and copies of its curves,
    each stretched by a factor in [0.9, 1.1] along a random axis and given a smooth wobble (random
    harmonics 1..3, 1 % of its extent): neighbours of the base curves, as a denser atlas has."""
    rng = np.random.default_rng(seed)
    m = len(base)
    src = np.asarray(base[rng.integers(0, m, n - m)], float)
    c = src - src.mean(1, keepdims=True)
    th = rng.uniform(0, np.pi, len(c))
    u = np.stack([np.cos(th), np.sin(th)], -1)[:, None]  # (B, 1, 2) stretch axis
    c = c + (rng.uniform(0.9, 1.1, (len(c), 1, 1)) - 1) * (c * u).sum(-1, keepdims=True) * u
    t = 2 * np.pi * np.arange(c.shape[1]) / c.shape[1]
    ext = np.ptp(c, axis=1).max(-1)[:, None, None]
    coef = rng.normal(0, 0.01 / 3, (len(c), 3, 2, 2))  # harmonic, cos/sin, x/y
    for h in range(3):
        c = c + ext * (np.cos((h + 1) * t)[None, :, None] * coef[:, h, 0][:, None]
                       + np.sin((h + 1) * t)[None, :, None] * coef[:, h, 1][:, None])
    curves = np.concatenate([np.asarray(base, np.float32), c.astype(np.float32)])
    parts = [cv.describe(curves[s:s + 50_000].astype(float), curves[s:s + 50_000].astype(float).mean(1))
             for s in range(0, n, 50_000)]
    return curves, cv.Descriptors.concat(parts)


def make_atlas(n: int, atlas_dir=None):
    """(curves (n, 96, 2), shape descriptors) explored (24 k), synthetic (240 k) or grown (above)."""
    if n == 24000:
        from mechhw.design import database as D

        db = D.build(max_per_type=3000, workers=2, seed=0)
        return db.curves.astype(np.float32), db.shape
    from bench_atlas import synthetic

    if n <= GROWN:
        return synthetic(n)
    base = load_atlas(GROWN, atlas_dir)[0] if atlas_dir else synthetic(GROWN)[0]
    return grow(base, n)


def load_atlas(n: int, atlas_dir):
    """(curves, descriptor arrays as memory maps, how), written to atlas_dir on first use."""
    from mechhw.files.database import _Mapped

    how = ("explored (Poisson-disk, radius 0.3)" if n == 24000 else "synthetic (uniform parameters)"
           if n <= GROWN else f"the {GROWN // 1000} k synthetic + perturbed copies")
    if atlas_dir is None:
        curves, d = make_atlas(n)
        return curves, {k: getattr(d, k) for k in KEYS}, how
    path = Path(atlas_dir) / f"atlas_{n}.npz"
    if not path.exists():
        curves, d = make_atlas(n, atlas_dir)
        tmp = path.with_suffix(".part.npz")
        np.savez(tmp, curves=curves, **d.to_arrays())
        tmp.replace(path)
    z = _Mapped(path)
    return z["curves"], {k: z[k] for k in KEYS}, how


def targets(count: int, seed: int = 7):
    """(count,) target curves (64, 2) mm: traced random mechanisms of the 8 types, 1.7x, +12 mm, noise."""
    rng = np.random.default_rng(seed)
    out = []
    for j in range(count):
        mt = M.get(M.DATABASE_TYPES[j % len(M.DATABASE_TYPES)])
        while True:
            try:
                c = mt.trace(mt.sample(rng, 1)[0], np.arange(64) / 64)[:, :2]
                break
            except Exception:  # a sample that does not close: draw again
                continue
        out.append(c * 1.7 + 12.0 + rng.normal(0, 0.2, c.shape))
    return out


def measure(n: int, args, w):
    curves, arrays, how = load_atlas(n, args.atlas_dir)
    t0 = time.perf_counter()
    new_db = cv.Descriptors(*(np.asarray(arrays[k]) for k in KEYS))  # memory maps (--atlas-dir): rows read on use
    tree = cKDTree(A.bound_coords(new_db, w), balanced_tree=False, compact_nodes=False)
    t_tree = time.perf_counter() - t0
    old_db = cv.Descriptors(*(np.asarray(arrays[k]) for k in KEYS))
    old_db._fast()  # the baseline's caches (spectra, float32 matrix), as bench_atlas built them
    tg = targets(args.queries)
    qs, t_desc = [], []
    for x in tg:
        t1 = time.perf_counter()
        qs.append(cv.describe(x, x.mean(0)))
        t_desc.append(time.perf_counter() - t1)

    def run_new(x, q):
        i, d = A.nearest(q, new_db, w, k=5, index=tree)
        align_batch(np.asarray(curves[i], float), x)
        return i, d

    def run_old(x, q):
        i, d, _ = _old_nearest(q, old_db, w, 5, tree)
        for j in i:
            align(np.asarray(curves[j], float), x)
        return i, d

    T = {key: [] for key in ("new", "old", "new_cpu", "old_cpu", "near_cpu")}
    for x, q in zip(tg, qs):
        best, res = dict.fromkeys(T, np.inf), {}
        for _ in range(args.repeat):  # interleaved; the best of the repeats (the machine is shared)
            for key, fn in (("new", run_new), ("old", run_old)):
                t0, c0 = time.perf_counter(), time.thread_time()
                res[key] = fn(x, q)
                best[key + "_cpu"] = min(best[key + "_cpu"], time.thread_time() - c0)
                best[key] = min(best[key], time.perf_counter() - t0)
            c0 = time.thread_time()
            A.nearest(q, new_db, w, k=5, index=tree)
            best["near_cpu"] = min(best["near_cpu"], time.thread_time() - c0)
        (i_new, d_new), (i_old, d_old) = res["new"], res["old"]
        assert np.array_equal(i_new, i_old) and np.allclose(d_new, d_old, rtol=1e-12, atol=1e-12)
        for key in T:
            T[key].append(best[key])
    checked = 0
    for x, q in list(zip(tg, qs))[: args.check]:  # exact full scan, ties by index
        full = cv.distances(q, old_db, w, exact=True)
        top = np.lexsort((np.arange(len(full)), full))[:5]
        i_new, d_new = A.nearest(q, new_db, w, k=5, index=tree)
        assert np.array_equal(i_new, top) and np.allclose(d_new, full[top], rtol=1e-12), (i_new, top)
        checked += 1
    resident = (tree.data.nbytes + tree.indices.nbytes) / n
    stored = sum(np.asarray(arrays[k][:1]).nbytes for k in KEYS)
    old_res = resident + stored + sum(v.nbytes for v in old_db._cache.values()) / n
    ms = lambda a, p: 1e3 * float(np.percentile(a, p))  # noqa: E731
    out = dict(n=n, how=how, checked=checked, tree=t_tree, resident=resident, stored=stored, old_res=old_res,
               desc50=ms(t_desc, 50), ratio=float(np.median(np.array(T["old_cpu"]) / np.array(T["new_cpu"]))))
    for key, v in T.items():
        out[key + "50"], out[key + "90"] = ms(v, 50), ms(v, 90)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="24000,240000,1000000")
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3, help="runs per query and method, best taken")
    ap.add_argument("--check", type=int, default=10, help="queries checked against the exact full scan")
    ap.add_argument("--atlas-dir", help="write/reuse the atlases here (atlas_N.npz)")
    ap.add_argument("--dry", action="store_true", help="print only, leave RESULTS.md alone")
    args = ap.parse_args()
    t_start = time.perf_counter()
    w = default_metric().weights
    rows = []
    for s in args.sizes.split(","):
        rows.append(measure(int(s), args, w))
        print(rows[-1], flush=True)
    lines = [HEADING, "", f"`python benchmarks/bench_query.py --sizes {args.sizes} --queries {args.queries}` on "
             f"{machine()}; total {time.perf_counter() - t_start:.0f} s.", "",
             f"{args.queries} queries per atlas, one traversal direction; per query new and baseline run "
             f"{args.repeat} times interleaved and the best of each is kept (same tree; same top-5 asserted for "
             f"every query, the first {args.check} also equal to the exact full scan's). Median and p90 over the "
             "queries, wall clock and CPU time of the thread (`time.thread_time`: on this shared machine the wall "
             "clock also counts the time other processes hold both cores). New: `atlas.nearest` best-first (the 32 "
             "smallest bounds; while the largest taken is below the 5th exact distance, the 256 smallest, then a "
             "ball query; exact distances from the rows evaluated only) + `placement.align_batch` of the 5. "
             "Baseline (same run): the "
             "code before, kept in the script (256 bounds + ball query, spectra cached for the whole atlas, 5 "
             "calls of `placement.align`). Describing the target (`curves.describe`, once per direction) is apart. "
             "In memory per curve: new, the k-d tree's coordinates and indices (the descriptors stay memory-mapped, "
             "their rows read when evaluated); baseline, also the descriptors, their spectra and float32 matrix.", "",
             "| curves | atlas | new wall: median | p90 | new CPU: median | p90 | of it top-5 search (CPU) | "
             "baseline wall: median | p90 | baseline CPU: median | p90 | baseline / new (CPU, median of ratios) | "
             "describe target | in memory per curve: new | baseline | read per curve evaluated | k-d tree build |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['n']:,} | {r['how']} | {r['new50']:.2f} ms | {r['new90']:.2f} ms | {r['new_cpu50']:.2f} ms | "
                     f"{r['new_cpu90']:.2f} ms | {r['near_cpu50']:.2f} ms | {r['old50']:.2f} ms | {r['old90']:.2f} ms | "
                     f"{r['old_cpu50']:.2f} ms | {r['old_cpu90']:.2f} ms | {r['ratio']:.2f}x | {r['desc50']:.2f} ms | "
                     f"{r['resident']:.0f} B | {r['old_res'] / 1024:.2f} KiB | {r['stored']} B | {r['tree']:.1f} s |")
    text = "\n".join(lines) + "\n"
    if not args.dry:
        write_section(HEADING, text)
    print(text)


if __name__ == "__main__":
    main()
