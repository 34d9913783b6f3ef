"""Layer assignment (paper Sec. 6.2): proven optimum against the paper's sampling, same run.

Instances: 100 components with a planted 11-layer assignment and a planted 11-clique (so
at least 11 layers are needed and 11 suffice), 300 colliding pairs, 100 pins. Every pin
joins two colliding components (pinned parts overlap at the pin) in adjacent planted
layers, except a fraction ``long`` of them two layers apart; each pin crosses 2 components
lying outside its span in the planted assignment. So every pin costs >= 1 and the optimum
lies between 100 and the planted cost; it is not known in advance.

Ours: clique bound, SAT count search, RC2 MaxSAT on the order encoding (proven).
Baseline (the paper's way): count up from m = 4 with SAT, then draw 1000 distinct
solutions at the first feasible count (blocking clauses on the layer variables) and keep
the one with the least pin length (no proof). Writes the "Layering" section of
benchmarks/RESULTS.md.

    python benchmarks/bench_layering.py [--quick]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from results import machine, write_section  # noqa: E402

from mechhw.design import layering as L  # noqa: E402

CAP_S = 60.0  # a run that takes longer is stopped and reported as such


def planted(seed: int, long: float, n=100, m=11, n_col=300, n_pin=100, cross=2) -> L.Instance:
    rng = np.random.default_rng(seed)
    lay = rng.integers(0, m, n)
    lay[:m] = np.arange(m)
    col = {(i, j) for i in range(m) for j in range(i + 1, m)}
    pins = []
    while len(pins) < n_pin:
        a, b = (int(v) for v in rng.integers(0, n, 2))
        span = 2 if rng.random() < long else 1
        if a == b or abs(lay[a] - lay[b]) != span:
            continue
        lo, hi = sorted((lay[a], lay[b]))
        cs = rng.choice(np.flatnonzero((lay < lo) | (lay > hi)), size=cross, replace=False)
        pins.append((a, b, cs))
        col.add((min(a, b), max(a, b)))
    while len(col) < n_col:
        a, b = (int(v) for v in rng.integers(0, n, 2))
        if lay[a] != lay[b]:
            col.add((min(a, b), max(a, b)))
    return L.Instance([f"c{i}" for i in range(n)], np.array(sorted(col)), np.array([p[0] for p in pins]),
                      np.array([p[1] for p in pins]), [np.asarray(p[2]) for p in pins])


def ours(inst):
    t = time.perf_counter()
    r = L.solve(inst, method="rc2")
    return {"s": time.perf_counter() - t, "count": r.count, "lb": r.lower_bound, "cost": r.pin_length,
            "optimal": r.optimal, "valid": not L.check(inst, r.layers)}


def paper(inst, samples=1000):
    from pysat.solvers import Solver

    t = time.perf_counter()
    m = 4
    while L.feasible(inst, m) is None:
        m += 1
    t_count = time.perf_counter() - t
    enc = L.Encoding(inst, m)  # no symmetry breaking: the paper sampled plain solutions
    var = enc.layer_vars()
    best, drawn = None, 0
    with Solver(name=L.SAT_SOLVER, bootstrap_with=enc.hard()) as s:
        while drawn < samples and s.solve():
            model = s.get_model()
            drawn += 1
            lay = enc.decode(model)
            c = L.pin_length(inst, lay)
            best = c if best is None else min(best, c)
            val = np.asarray(model)[var - 1] > 0
            s.add_clause(np.where(val, -var, var).tolist())
    return {"s": time.perf_counter() - t, "count_s": t_count, "count": m, "cost": best, "drawn": drawn}


def _child(fn, inst, q):
    q.put(fn(inst))


def capped(fn, inst):
    """Run fn(inst) in a child process stopped after CAP_S seconds (RC2 has no budget)."""
    q = mp.Queue()
    p = mp.Process(target=_child, args=(fn, inst, q))
    p.start()
    p.join(CAP_S)
    if p.is_alive():
        p.terminate()
        p.join()
        return None
    return q.get()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="one instance, no RESULTS.md")
    args = ap.parse_args()
    cases = [(0, 0.05)] if args.quick else [(s, f) for f in (0.05, 0.10) for s in range(3)]
    rows = []
    for seed, frac in cases:
        inst = planted(seed, frac)
        o = capped(ours, inst)
        b = paper(inst)
        rows.append((seed, frac, o, b))
        print(seed, frac, o, b, flush=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    load = os.getloadavg()
    if args.quick:
        return
    lines = ["## Layering (Sec. 6.2)", "",
             f"`python benchmarks/bench_layering.py` on {machine()}.", "",
             "100 components, 300 colliding pairs, 100 pins each crossing 2 parts; planted 11-layer "
             "solution with an 11-clique; a fraction of the pins spans two planted layers "
             "(the rest one). Ours: clique bound + SAT count + RC2 MaxSAT (proven optimum). "
             "Paper's way: SAT count from m = 4, then 1000 distinct SAT solutions, best kept (no proof). "
             f"Runs of ours stopped after {CAP_S:.0f} s are marked. Where the count equals the clique "
             "bound no count needed refuting; the paper's way refutes m = 4 .. count-1 by SAT "
             "(inside its time). Every pin joins colliding parts, so 100 is a floor on the pin length.", "",
             "| seed | long pins | layers (clique bound) | ours: pin length, proven | ours: s | "
             "paper's way: best of 1000 | paper's way: s | ours / paper's time |",
             "|---|---|---|---|---|---|---|---|"]
    for seed, frac, o, b in rows:
        if o is None:
            lines.append(f"| {seed} | {frac:.0%} | {b['count']} | stopped | > {CAP_S:.0f} | {b['cost']} | "
                         f"{b['s']:.2f} | - |")
            continue
        lines.append(f"| {seed} | {frac:.0%} | {o['count']} ({o['lb']}) | {o['cost']}, "
                     f"{'yes' if o['optimal'] and o['valid'] else 'NO'} | {o['s']:.2f} | {b['cost']} | "
                     f"{b['s']:.2f} | {o['s'] / b['s']:.2f} |")
    lines += ["", f"Peak resident memory of the benchmark process: {peak:.0f} MB (the RC2 runs are in "
              f"child processes). Load average at the end (1, 5, 15 min): {load[0]:.1f}, {load[1]:.1f}, "
              f"{load[2]:.1f} on {os.cpu_count()} CPUs: compare the ratios, not the seconds."]
    write_section("## Layering (Sec. 6.2)", "\n".join(lines))


if __name__ == "__main__":
    main()
