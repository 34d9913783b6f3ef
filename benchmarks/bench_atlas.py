"""The motion atlas at scale: exploration to saturation, query cost as the atlas grows, cost growth.

Writes the ``## Motion atlas at scale`` section of benchmarks/RESULTS.md and
``docs/img/atlas-scaling.png`` (log-log). Baselines are measured in the same run.

    python benchmarks/bench_atlas.py [--sizes 24000,240000,1000000]
    python benchmarks/bench_atlas.py --saturation [--budget S] [--compare-curves N]
    python benchmarks/bench_atlas.py --compare-only [--compare-curves N] [--compare-types ...]
    python benchmarks/bench_atlas.py --explore-speed [--curves N]

0. Exploration speed (``--explore-speed``): curves/s of ``database.explore`` through the
   general path (``types.ParamType.simulate`` with its design margins) against the
   closed-form exploration it replaced (``database.py`` of commit BASELINE_COMMIT, loaded
   from git into this process), interleaved in one run, same seeds.

1. Saturation: every database type explored (2-worker LocalCluster, one task per type) at
   the default radius and at half of it, until ``patience`` probes bring nothing new (the
   paper's stopping rule) or ``--budget`` seconds per type, whichever comes first.
   Before it, and alone with ``--compare-only``: curves/s of ``explore`` with the linear
   rejection test (``index_buffer=None``) against the k-d tree index, same run, same seed,
   the accepted sets compared.
2. Query: exact top-5 (``curves.nearest``, no approximation) plus the alignment of the 5
   (``placement.align``), against atlases of 24 k (explored), 240 k and 10^6 curves (grown
   synthetically: uniform parameters of the 8 types whose curve closes, not Poisson-disk). Baseline: the
   exact full scan (``curves.distances(exact=True)``) of the same atlas.
3. Growth: the same query cost, the plan's cost per pose against cycle length, components
   and batch size.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
from results import machine, write_section  # noqa: E402

from scipy.spatial import cKDTree  # noqa: E402

from mechhw.design import atlas as A  # noqa: E402
from mechhw.design import curves as cv  # noqa: E402
from mechhw.design import database as D  # noqa: E402
from mechhw.design import disk_index as DI  # noqa: E402
from mechhw.design import mechanisms as M  # noqa: E402
from mechhw.design import types as ty  # noqa: E402
from mechhw.design.metric import default_metric  # noqa: E402
from mechhw.design.placement import align  # noqa: E402

HEADING = "## Motion atlas at scale"
SAT_HEADING = "## Motion atlas: exploration to saturation"
PNG = ROOT.parent / "docs" / "img" / "atlas-scaling.png"


def _saturate(typ, weights, radius: float, budget: float) -> dict:
    """One type explored to saturation or for ``budget`` s (a cluster task): its figures and
    batch history only, so that no curve travels back and no database is assembled."""
    s = A.explore_shard(typ, 0, 1, weights, max_curves=None, radius=radius, seed=0, time_limit=budget)
    desc = descriptor_bytes_per_curve(cv.N_SAMPLES)
    return dict(name=s.type, accepted=s.accepted, probes=s.probes, infeasible=s.infeasible, rejected=s.rejected,
                seconds=s.seconds, saturated=s.saturated, batches=s.batches, peak=s.peak_bytes,
                recent=(s.recent_added, s.frontier), history=s.history,
                nbytes=s.params.nbytes + s.curves.nbytes + 2 * desc * s.accepted)


def saturation(budget: float, types=None, radii=(D.DEFAULT_RADIUS, D.DEFAULT_RADIUS / 2)):
    """Rows per radius and type (and one for all): every type a task on a 2-worker LocalCluster,
    explored to saturation or for ``budget`` s. Memory: the type's stored arrays (parameters,
    curves, the two descriptor sets a database keeps)."""
    from distributed import as_completed

    from mechhw.jobs import atlas
    from mechhw.jobs.db import parse_types

    typs = D.resolve_types(parse_types(types))  # names and mechanism-type files
    w = default_metric().weights
    rows = []
    with atlas.cluster_client(workers=2) as client:
        for radius in radii:
            t0 = time.perf_counter()
            futs = [client.submit(_saturate, D.shipped_arg(t), w, radius, budget, pure=False) for t in typs]
            got = {f.result()["name"]: f.result() for f in as_completed(futs)}
            wall = time.perf_counter() - t0
            for t in typs:
                g = got[t.name]
                rows.append((radius, t.name, g["accepted"], g["probes"], g["infeasible"], g["rejected"], g["seconds"],
                             g["saturated"], g["nbytes"], g["batches"], g["peak"], g["recent"], g["history"]))
            rows.append((radius, "all (2 workers, wall)", sum(g["accepted"] for g in got.values()),
                         sum(g["probes"] for g in got.values()), None, None, wall,
                         all(g["saturated"] for g in got.values()), None, None, None, None, None))
    return rows


SAT_PNG = ROOT.parent / "docs" / "img" / "atlas-saturation.png"


def plot_saturation(rows, window: int = 8):
    """docs/img/atlas-saturation.png: new curves per 1000 probes (over ``window`` batches)
    against the curves stored, log-log, one panel per radius."""
    from matplotlib.figure import Figure

    radii = sorted({r[0] for r in rows}, reverse=True)
    fig = Figure(figsize=(5.2 * len(radii), 4))
    axs = np.atleast_1d(fig.subplots(1, len(radii)))
    for ax, radius in zip(axs, radii):
        for r in rows:
            if r[0] != radius or r[-1] is None or not len(r[-1]):
                continue
            h = np.asarray(r[-1], float)
            k = len(h) // window * window
            if not k:
                continue
            probes, added = h[:k].reshape(-1, window, 2).sum(axis=1).T
            n = np.cumsum(added)
            rate = 1000 * added / probes
            ax.loglog(n[rate > 0], rate[rate > 0], "-", lw=1, label=f"{Path(r[1]).stem}{' (saturated)' if r[7] else ''}")
        ax.set_title(f"radius {radius:g}")
        ax.set_xlabel("curves stored")
        ax.set_ylabel(f"new curves per 1000 probes (windows of {window} batches)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(SAT_PNG, dpi=110)


def reject_speed(types, curves: int, radius: float = D.DEFAULT_RADIUS, repeat: int = 2):
    """Rows (type, curves, probes, s linear, s index, same accepted set): ``explore(type,
    max_curves=curves)`` with the linear rejection test (``index_buffer=None``, every stored curve
    bounded per probe: the test before the index) and with the k-d tree index, best of
    ``repeat`` (at most 2: each order once) in one process, same seed; the accepted parameters
    compared array for array."""
    rows = []
    for name in types:
        D.explore(name, max_curves=50, seed=1)  # warm-up (compiled kernels, caches)
        best = {None: np.inf, DI.BUFFER: np.inf}
        for order in ((None, DI.BUFFER), (DI.BUFFER, None))[:repeat]:  # interleaved, both orders
            for buf in order:
                t0 = time.perf_counter()
                got = D.explore(name, max_curves=curves, seed=0, radius=radius, index_buffer=buf)
                best[buf] = min(best[buf], time.perf_counter() - t0)
                if buf is None:
                    lin = got
                else:
                    idx = got
        same = np.array_equal(lin.params, idx.params) and lin.probes == idx.probes
        rows.append((Path(name).stem, idx.accepted, idx.probes, best[None], best[DI.BUFFER], same))
    return rows


REJECT_HEADING = "## Motion atlas: the Poisson-disk rejection test, linear and indexed"


def _speed_lines(speed, curves: int) -> list[str]:
    lines = [f"Rejection test before and after, same run: `database.explore(type, max_curves={curves}, seed=0)` "
             "with the linear test (`index_buffer=None`: `database.close_pairs` of every probe against every stored "
             "curve, the test before the index) and with the k-d tree of lower bounds plus a linear buffer of the "
             f"newest {DI.BUFFER} (`disk_index.DiskIndex`, the default), best of 2 in one process (each order once) "
             "after a warm-up; the accepted parameters compared array for array.", "",
             "| type | curves | probes | linear s | index s | linear curves/s | index curves/s | index / linear "
             "| same accepted set |", "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for name, n, pr, tl, ti, same in speed:
        lines.append(f"| {name} | {n} | {pr} | {tl:.1f} | {ti:.1f} | {n / tl:.0f} | {n / ti:.0f} | "
                     f"{tl / ti:.2f} | {'yes' if same else 'NO'} |")
    return lines


def descriptor_bytes_per_curve(n: int = 64) -> int:
    """Bytes of one curve's descriptors: features, points, kappa, l_max, rotation (float64)."""
    return 8 * (6 + 2 * n + n + 1 + 4)


def index_bytes_per_curve(n: int = 64) -> int:
    """Bytes per stored curve of the rejection index (``disk_index.DiskIndex``) at full capacity:
    descriptors, spectra, lower-bound coordinates, the tree's index entry."""
    return descriptor_bytes_per_curve(n) + 16 * 3 * (n // 2 + 1) + 8 * 2 + 8 * (10 + 3 * A.HARMONICS) + 8


def synthetic(n: int, seed: int = 0):
    """(curves (n, 96, 2) float32, shape descriptors) of uniform parameters of the 8 types that
    pass the general check (not Poisson-disk: only the query's cost matters)."""
    rng = np.random.default_rng(seed)
    per = -(-n // len(M.DATABASE_TYPES))
    curves = []
    for name in M.DATABASE_TYPES:
        mt = ty.builtin(name)
        got = 0
        while got < per:
            P = rng.uniform(mt.lower, mt.upper, (min(2 * (per - got), 20_000), mt.nparams))
            c, ok = D._trace_curves(mt, P, D.N_TRACE)
            c = c[ok][: per - got].astype(np.float32)
            curves.append(c)
            got += len(c)
    curves = np.concatenate(curves)[:n]
    parts = [cv.describe(curves[s:s + 50_000].astype(float), curves[s:s + 50_000].astype(float).mean(1))
             for s in range(0, n, 50_000)]
    return curves, cv.Descriptors.concat(parts)


def query_cost(curves, desc, targets, w, tree, repeat: int = 3, baseline: bool = True):
    """Median ms of exact top-5 + align through the k-d tree, through the linear bound pass
    (``curves.nearest``), and of the exact full scan (baseline)."""
    desc._fast()
    tq, tl, tb = [], [], []
    for x in targets:
        q = cv.describe(x, x.mean(0))
        for fn, out in ((lambda: A.nearest(q, desc, w, k=5, index=tree), tq), (lambda: cv.nearest(q, desc, w, k=5), tl)):
            best = []
            for _ in range(repeat):
                t1 = time.perf_counter()
                idx, _ = fn()
                for i in idx:
                    align(np.asarray(curves[i], float), x)
                best.append(time.perf_counter() - t1)
            out.append(min(best))
        if baseline:
            t1 = time.perf_counter()
            d = cv.distances(q, desc, w, exact=True)
            top = np.argsort(d)[:5]
            for i in top:
                align(np.asarray(curves[i], float), x)
            tb.append(time.perf_counter() - t1)
            assert np.allclose(np.sort(d[top]), np.sort(d[idx]), rtol=1e-9, atol=1e-12)  # exact top-5
    return 1e3 * np.median(tq), 1e3 * np.median(tl), (1e3 * np.median(tb) if tb else float("nan"))


def plan_growth():
    """Seconds per pose of ``simulate_type`` against cycle length, batch size and components."""
    out = []
    for name in ("fourbar", "geared_fivebar_r-1", "jansen"):
        typ = ty.builtin(name)
        P = np.repeat(typ.default[None], 1, 0)
        for T in (36, 360, 3600):
            t = _best(lambda: typ.simulate(P, T))
            out.append(("cycle length", name, T, t, t / T))
        for B in (1, 10, 100, 1000):
            Pb = np.repeat(typ.default[None], B, 0)
            t = _best(lambda: typ.simulate(Pb, 100))
            out.append(("batch size", name, B, t, t / (100 * B)))
    return out


BASELINE_COMMIT = "d698158"  # the last database.py that explored through the closed-form traces
SPEED_HEADING = "## Motion atlas: exploration through the general path"


def _git_module(commit: str, path: str, name: str):
    """The module at ``path`` as of ``commit``, as a separate module of this process."""
    import importlib.util
    import subprocess

    src = subprocess.run(["git", "show", f"{commit}:{path}"], cwd=ROOT.parent,
                         check=True, capture_output=True, text=True).stdout
    mod = importlib.util.module_from_spec(importlib.util.spec_from_loader(name, loader=None))
    sys.modules[name] = mod
    exec(compile(src, f"{commit}:{path}", "exec"), mod.__dict__)
    return mod


def _baseline_database():
    """``mechhw.design.database`` as of BASELINE_COMMIT (closed-form ``trace_batch`` and
    ``valid_batch``), as a separate module of this process (dataclasses look their module up)."""
    return _git_module(BASELINE_COMMIT, "mechhw/design/database.py", "baseline_database")


def explore_speed(curves: int, types, repeat: int = 2):
    """Rows (type, curves, probes, s general, s closed form, curves/s each), best of ``repeat``
    interleaved runs of ``explore(type, max_curves=curves)``, same seed."""
    old = _baseline_database()
    rows = []
    for name in types:
        best = {"new": (np.inf, None), "old": (np.inf, None)}
        for _ in range(repeat):
            for key, fn in (("old", old.explore), ("new", D.explore)):
                t0 = time.perf_counter()
                s = fn(name, max_curves=curves, seed=0)
                dt = time.perf_counter() - t0
                if dt < best[key][0]:
                    best[key] = (dt, s)
        (tn, sn), (to, so) = best["new"], best["old"]
        rows.append((name, sn.accepted, sn.probes, so.accepted, so.probes, tn, to))
    return rows


INDEX_BASELINE = "be59f89"  # disk_index.py before the any-close early exit
EXIT_HEADING = "## Motion atlas: the rejection test, every candidate against early exit"


def exit_speed(types, curves: int, radius: float = D.DEFAULT_RADIUS):
    """Rows (type, curves, probes, s before, s after, same accepted set): ``explore(type,
    max_curves=curves)`` with ``disk_index`` of INDEX_BASELINE (every candidate pair of a probe
    evaluated exactly) and with this tree's (candidates in order of their bound, a probe dropped
    once one is close), one run each, interleaved, same seed; accepted parameters compared."""
    old = _git_module(INDEX_BASELINE, "mechhw/design/disk_index.py", "baseline_disk_index")
    new = D.disk_index
    rows = []
    for name in types:
        D.explore(name, max_curves=50, seed=1)  # warm-up
        t = {}
        for key, mod in (("old", old), ("new", new)):
            D.disk_index = mod
            try:
                t0 = time.perf_counter()
                got = D.explore(name, max_curves=curves, seed=0, radius=radius)
                t[key] = (time.perf_counter() - t0, got)
            finally:
                D.disk_index = new
        (to, so), (tn, sn) = t["old"], t["new"]
        same = np.array_equal(so.params, sn.params) and so.probes == sn.probes
        rows.append((Path(name).stem, sn.accepted, sn.probes, to, tn, same))
    return rows


MERGE_HEADING = "## Motion atlas: merging shards, linear and indexed"


def merge_speed(name: str, shards: int, per_shard: int):
    """(curves in, kept, s linear, s index, same): ``atlas.merge_shards`` of INDEX_BASELINE
    (every curve of a shard bounded against every kept curve, ``database.close_pairs``) and of
    this tree (the kept curves in a ``disk_index.DiskIndex``), same parts, one run each."""
    old = _git_module(INDEX_BASELINE, "mechhw/design/atlas.py", "baseline_atlas")
    parts = [A.explore_shard(name, j, shards, default_metric().weights, max_curves=per_shard, seed=0)
             for j in range(shards)]
    w = default_metric().weights
    t0 = time.perf_counter()
    a = old.merge_shards(parts, w, D.DEFAULT_RADIUS)
    t_old = time.perf_counter() - t0
    t0 = time.perf_counter()
    b = A.merge_shards(parts, w, D.DEFAULT_RADIUS)
    t_new = time.perf_counter() - t0
    return sum(p.accepted for p in parts), b.accepted, t_old, t_new, np.array_equal(a.params, b.params)


def _best(fn, repeat=3):
    fn()
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _emit(heading: str, lines: list[str]) -> None:
    """Write the section ``heading`` of RESULTS.md and print it."""
    text = "\n".join(lines) + "\n"
    write_section(heading, text)
    print(text)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=20.0, help="s per type and radius for saturation")
    ap.add_argument("--sizes", default="24000,240000,1000000")
    ap.add_argument("--saturation", action="store_true", help="only the saturation section (its own heading)")
    ap.add_argument("--explore-speed", action="store_true", help="only the exploration-speed section")
    ap.add_argument("--curves", type=int, default=2000, help="explore speed: curves per type")
    ap.add_argument("--compare-curves", type=int, default=8000,
                    help="saturation: also time explore to this many curves, linear test against the index (0: skip)")
    ap.add_argument("--compare-only", action="store_true",
                    help="only that comparison, in its own section")
    ap.add_argument("--compare-types", nargs="+", help="saturation: types of that comparison (default fourbar geared_fivebar_r-1)")
    ap.add_argument("--early-exit", type=int, metavar="N",
                    help="only the early-exit comparison: explore --compare-types to N curves, index before and after")
    ap.add_argument("--history", metavar="NPZ", help="saturation: also write every type's batch history here")
    ap.add_argument("--plot-history", nargs="+", metavar="NPZ",
                    help="only redraw docs/img/atlas-saturation.png from --history files (every radius in them)")
    ap.add_argument("--merge", type=int, metavar="N", help="only the merge comparison: 4 shards of N curves each")
    ap.add_argument("--types", nargs="+", help="saturation: these types only (default the 8 database types)")
    ap.add_argument("--radii", default=f"{D.DEFAULT_RADIUS:g},{D.DEFAULT_RADIUS / 2:g}", help="saturation radii")
    args = ap.parse_args()
    t_start = time.perf_counter()
    w = default_metric().weights
    if args.explore_speed:
        types = args.types or ["fourbar", "jansen", "geared_fivebar_r-1", "geared_slider_r-1"]
        rows = explore_speed(args.curves, types)
        lines = [SPEED_HEADING, "", f"`python benchmarks/bench_atlas.py {' '.join(sys.argv[1:])}` on {machine()}; "
                 f"total {time.perf_counter() - t_start:.0f} s.", "",
                 f"`database.explore(type, max_curves={args.curves}, seed=0)`, best of 2 runs interleaved. General: "
                 "every probe through `types.ParamType.simulate(check=True)` (the plan's compiled program over "
                 "the parameter matrix, 96 phases, with the design margins of every dyad, slider and swivel). "
                 f"Baseline: `database.py` of commit {BASELINE_COMMIT} (the type's hand-written `valid_batch`, "
                 "then its closed-form `trace_batch`), loaded from git into the same process. The general "
                 "check runs at the 96 traced phases with its margins tightened by `database.CHECK_ALLOWANCE` "
                 "(0.5 deg, 0.25 mm), so it keeps a little less near the edges; the runs stop at 1000 curves or "
                 "at 60 probes per wanted curve (Jansen's general run reached that first).", "",
                 "| type | general: curves | probes | closed form: curves | probes | general s | closed form s | "
                 "general curves/s | closed form curves/s | general / closed form |",
                 "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for name, n, pr, no, po, tn, to in rows:
            lines.append(f"| {name} | {n} | {pr} | {no} | {po} | {tn:.2f} | {to:.2f} | {n / tn:.0f} | {no / to:.0f} | "
                         f"{(n / tn) / (no / to):.2f} |")
        _emit(SPEED_HEADING, lines)
        return
    cmp_types = args.compare_types or ["fourbar", "geared_fivebar_r-1"]
    if args.plot_history:
        rows = []
        for f in args.plot_history:
            with np.load(f) as z:
                for key in z.files:
                    if not key.endswith(("_seconds", "_saturated")):
                        radius, name = key[1:].split("_", 1)
                        sat = bool(z[key + "_saturated"]) if key + "_saturated" in z.files else False
                        rows.append((float(radius), name) + (None,) * 5 + (sat,) + (None,) * 5 + (z[key],))
        plot_saturation(rows)
        print(f"wrote {SAT_PNG}")
        return
    if args.merge:
        lines = [MERGE_HEADING, "", f"`python benchmarks/bench_atlas.py {' '.join(sys.argv[1:])}` on {machine()}.", "",
                 f"`atlas.merge_shards` of 4 shards of {args.merge} curves each (`explore_shard`, seed 0), merged in "
                 f"shard order; baseline: the merge of commit {INDEX_BASELINE} (each shard's curves against every kept "
                 "curve by `database.close_pairs`, one bound matrix), same parts, one run each.", "",
                 "| type | curves in | kept | linear s | index s | linear / index | same kept set |",
                 "|---|---:|---:|---:|---:|---:|---|"]
        for name in cmp_types:
            n_in, kept, to, tn, same = merge_speed(name, 4, args.merge)
            lines.append(f"| {name} | {n_in} | {kept} | {to:.2f} | {tn:.2f} | {to / tn:.1f} | {'yes' if same else 'NO'} |")
        _emit(MERGE_HEADING, lines)
        return
    if args.early_exit:
        rows = exit_speed(cmp_types, args.early_exit)
        lines = [EXIT_HEADING, "", f"`python benchmarks/bench_atlas.py {' '.join(sys.argv[1:])}` on {machine()}; "
                 f"total {time.perf_counter() - t_start:.0f} s.", "",
                 f"`database.explore(type, max_curves={args.early_exit}, seed=0)` with the rejection index of commit "
                 f"{INDEX_BASELINE} (every candidate pair the k-d tree and the buffer give a probe is evaluated "
                 "exactly; baseline) and with this tree's (a probe's candidates in order of their lower bound, in "
                 "rounds of ranks 1, 1, 2, 4, ...; a probe found close drops out), one run each in one process "
                 "after a warm-up, same seed; the accepted parameters compared array for array.", "",
                 "| type | curves | probes | before s | after s | before curves/s | after curves/s | after / before "
                 "| same accepted set |", "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
        for name, n, pr, to, tn, same in rows:
            lines.append(f"| {name} | {n} | {pr} | {to:.1f} | {tn:.1f} | {n / to:.0f} | {n / tn:.0f} | "
                         f"{to / tn:.2f} | {'yes' if same else 'NO'} |")
        _emit(EXIT_HEADING, lines)
        return
    if args.compare_only:
        speed = reject_speed(cmp_types, args.compare_curves)
        lines = [REJECT_HEADING, "", f"`python benchmarks/bench_atlas.py {' '.join(sys.argv[1:])}` on {machine()}; "
                 f"total {time.perf_counter() - t_start:.0f} s.", ""] + _speed_lines(speed, args.compare_curves)
        _emit(REJECT_HEADING, lines)
        return
    if args.saturation:
        speed = reject_speed(cmp_types, args.compare_curves) if args.compare_curves else []
        sat = saturation(args.budget, args.types, [float(r) for r in args.radii.split(",")])
        names = [Path(t).stem if t.endswith(".toml") else t for t in args.types or []]
        heading = SAT_HEADING + (f": {', '.join(names)}, {args.budget:g} s per type" if args.types else "")
        if args.types and args.radii != ap.get_default("radii"):
            heading += f", radius {args.radii}"
        lines = [heading, "", f"`python benchmarks/bench_atlas.py {' '.join(sys.argv[1:])}` on "
                 f"{machine()}; total {time.perf_counter() - t_start:.0f} s.", "",
                 f"Stopping rule (`mechhw db build --saturate`): 8 probe batches ({8 * D.BATCH} probes) in a row "
                  "without a new curve (saturated): if a probe still added a curve with probability p, 3072 "
                  "empty probes in a row would happen with probability (1 - p)^3072, under 5 % for p = 0.1 %; "
                  f"or {args.budget:g} s per type (budget). Every probe through the general path "
                  "(`types.ParamType.simulate(check=True)`). Memory: the stored arrays of the type (parameters, "
                  "curves, both descriptor sets). Rejection test: a k-d tree over the lower-bound coordinates of "
                  f"the stored curves (rebuilt when {DI.BUFFER} new ones have gathered in a linear buffer), a ball "
                  "query at the radius, the exact distance for the candidates only (`disk_index.DiskIndex`); "
                  f"rejection index: its arrays per type ({index_bytes_per_curve()} B a curve: descriptors, FFT "
                  "spectra, 19 coordinates; up to twice that while the arrays grow by doubling); largest test array: "
                  "the buffer's bounds of one batch, or the tree's candidate pairs.", "",
                  "| radius | type | curves | probes | batches | infeasible | rejected | s | curves/s | saturated | "
                  f"new curves in the last {8 * D.BATCH} probes | frontier left | memory | rejection index | "
                  "largest test array |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|"]
        per = index_bytes_per_curve()
        for r, t, n, pr, inf, rej, s, sat_, nb, nbat, peak, recent, _ in sat:
            lines.append(f"| {r:g} | {t} | {n} | {pr} | {'' if nbat is None else nbat} | {'' if inf is None else inf} | "
                         f"{'' if rej is None else rej} | {s:.1f} | {n / s:.0f} | {'yes' if sat_ else 'no (budget)'} | "
                         f"{'' if recent is None else recent[0]} | {'' if recent is None else recent[1]} | "
                         f"{'' if nb is None else f'{nb / 2**20:.1f} MiB'} | "
                         f"{'' if nb is None else f'{n * per / 2**20:.1f} MiB'} | "
                         f"{'' if peak is None else f'{peak / 2**20:.1f} MiB'} |")
        plot_saturation(sat)
        if args.history:  # every type's batch history, for a later look at the approach to saturation
            keep = [r for r in sat if r[-1] is not None]
            np.savez(args.history, **{f"r{r[0]:g}_{Path(r[1]).stem}": r[-1] for r in keep},
                     **{f"r{r[0]:g}_{Path(r[1]).stem}_seconds": np.array(r[6]) for r in keep},
                     **{f"r{r[0]:g}_{Path(r[1]).stem}_saturated": np.array(r[7]) for r in keep})
        lines += ["", f"![approach to saturation]({Path('../docs/img') / SAT_PNG.name})"]
        if speed:
            lines += [""] + _speed_lines(speed, args.compare_curves)
        _emit(heading, lines)
        return
    lines = [HEADING, "", f"`python benchmarks/bench_atlas.py --sizes {args.sizes}` on {machine()}.", ""]
    # ---- query cost as the atlas grows
    rng = np.random.default_rng(7)
    targets = []
    for j in range(10):
        mt = M.get(M.DATABASE_TYPES[j % 8])
        targets.append(mt.trace(mt.sample(rng, 1)[0], np.arange(64) / 64)[:, :2] * 1.7 + 12.0)
    sizes = [int(s) for s in args.sizes.split(",")]
    qrows = []
    for n in sizes:
        t0 = time.perf_counter()
        if n == 24000:
            db = D.build(max_per_type=3000, workers=2, seed=0)
            curves, desc, how = db.curves, db.shape, "explored (Poisson-disk, radius 0.3)"
        else:
            curves, desc = synthetic(n)
            how = "synthetic (uniform parameters)"
        tbuild = time.perf_counter() - t0
        desc._fast()
        t0 = time.perf_counter()
        tree = cKDTree(A.bound_coords(desc, w), balanced_tree=False, compact_nodes=False)  # as database.query
        tindex = time.perf_counter() - t0
        resident = (sum(getattr(desc, k).nbytes for k in ("features", "points", "kappa", "l_max", "rotation"))
                    + sum(v.nbytes for v in desc._cache.values()) + tree.data.nbytes + tree.indices.nbytes) / n
        tq, tl, tb = query_cost(curves, desc, targets, w, tree, baseline=n <= 240000)
        qrows.append((n, how, tq, tb, (resident, curves.shape[1] * curves.shape[2] * 8), tbuild, tl, tindex))
        del curves, desc
    lines += ["### Query cost as the atlas grows", "",
              "Exact top-5 by the metric (lower bounds, float32 sift with its proved error bound, float64 "
              "FFT; the top 5 checked equal to the full scan's) plus the similarity alignment of the 5; "
              "median of 10 targets, best of 3 each, one traversal direction (`database.query` tries both: "
              "twice this). In memory per curve: the shape descriptors, their spectra and float32 matrix, the "
              "k-d tree's data; the curve itself is only read for the 5 alignments, so it can stay on disk "
              "(`files.database.load_database(path, mmap=True)`). Baseline: the exact distance to every curve.", "",
              "| curves | atlas | top-5 + align, k-d tree | same, linear bound pass | exact full scan + align "
              "(same run) | full scan / tree | in memory per curve | curve (float64, mmap-able) | set-up, tree |",
              "|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for n, how, tq, tb, (res, cb), tbld, tl, tix in qrows:
        ratio = f"{tb / tq:.0f}x" if np.isfinite(tb) else ""
        lines.append(f"| {n:,} | {how} | {tq:.2f} ms | {tl:.2f} ms | {'' if not np.isfinite(tb) else f'{tb:.1f} ms'} | "
                     f"{ratio} | {res / 1024:.2f} KiB | {cb} B | {tbld:.0f} s, {tix:.1f} s |")
    lines.append("")
    # ---- growth with work
    growth = plan_growth()
    lines += ["### How cost grows with work", "", "| work | type | size | s | per unit |", "|---|---|---:|---:|---:|"]
    for what, name, size, t, per in growth:
        lines.append(f"| {what} | {name} | {size} | {1e3 * t:.2f} ms | {1e6 * per:.3f} us a pose |")
    for n, _, tq, *_ in qrows:
        lines.append(f"| atlas size | query | {n} | {tq:.2f} ms | {1e6 * tq / 1e3 / n:.4f} us a curve |")
    comps = {name: len(ty.builtin(name).model.comp_names) for name in ("fourbar", "geared_fivebar_r-1", "jansen")}
    lines += ["", "Components per type (the third axis of work): " + ", ".join(f"{k} {v}" for k, v in comps.items())
              + ".", "", f"![cost growth]({Path('../docs/img') / PNG.name})", "",
              f"Total {time.perf_counter() - t_start:.0f} s."]
    plot(growth, qrows, comps)
    _emit(HEADING, lines)


def plot(growth, qrows, comps):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.6))
    axs = fig.subplots(1, 3)
    for name in comps:
        g = [(s, t) for w_, n, s, t, _ in growth if w_ == "cycle length" and n == name]
        axs[0].loglog(*zip(*g), "o-", label=f"{name} ({comps[name]} comps)")
        g = [(s, t) for w_, n, s, t, _ in growth if w_ == "batch size" and n == name]
        axs[1].loglog(*zip(*g), "o-", label=name)
    axs[2].loglog([r[0] for r in qrows], [r[2] / 1e3 for r in qrows], "o-", label="exact top-5 + align (k-d tree)")
    axs[2].loglog([r[0] for r in qrows], [r[6] / 1e3 for r in qrows], "^-", label="same, linear bound pass")
    fin = [(r[0], r[3] / 1e3) for r in qrows if np.isfinite(r[3])]
    if fin:
        axs[2].loglog(*zip(*fin), "s--", label="full scan (baseline)")
    for ax, xl in zip(axs, ("phases per cycle", "members (100 phases)", "curves in the atlas")):
        ax.set_xlabel(xl)
        ax.set_ylabel("s")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(PNG, dpi=110)


if __name__ == "__main__":
    main()
