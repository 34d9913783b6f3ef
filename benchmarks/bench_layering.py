"""Layer assignment (paper Sec. 6.2): proven optimum against the paper's sampling, same run.

Instances: 100 components with a planted 11-layer assignment and a planted 11-clique (so
at least 11 layers are needed and 11 suffice), 300 colliding pairs, 100 pins. Every pin
joins two colliding components (pinned parts overlap at the pin) in adjacent planted
layers, except a fraction ``long`` of them two layers apart; each pin crosses 2 components
lying outside its span in the planted assignment. So every pin costs >= 1 and the optimum
lies between 100 and the planted cost; it is not known in advance.

Ours: clique bound, SAT count search, RC2 MaxSAT on the order encoding with parity
clauses (proven). Before: the same pipeline as it was at git revision ``BEFORE`` (the
order encoding without parity clauses), loaded from git and run in the same process.
Baseline (the paper's way): count up from m = 4 with SAT, then draw 1000 distinct
solutions at the first feasible count (blocking clauses on the layer variables) and keep
the one with the least pin length (no proof). Writes the "Layering" section of
benchmarks/RESULTS.md.

    python benchmarks/bench_layering.py [--quick] [--before REV]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from results import machine, write_section  # noqa: E402

from mechhw.design import layering as L  # noqa: E402

CAP_S = 60.0  # a run that takes longer is stopped and reported as such
BEFORE = "d698158"  # the layering module before the parity clauses
ROOT = Path(__file__).resolve().parents[1]
OLD = None  # the module at BEFORE, set in main (the capped children are forked and inherit it)


def old_module(rev: str):
    """mechhw.design.layering as it was at git revision ``rev`` (None without git history)."""
    try:
        src = subprocess.run(["git", "show", f"{rev}:mechhw/design/layering.py"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    mod = types.ModuleType("layering_before")
    sys.modules[mod.__name__] = mod  # dataclasses look their module up there
    exec(compile(src, f"layering@{rev}", "exec"), mod.__dict__)
    return mod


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


def before(inst):
    t = time.perf_counter()
    r = OLD.solve(OLD.Instance(inst.names, inst.collide, inst.pin_a, inst.pin_b, inst.crosses), method="rc2")
    return {"s": time.perf_counter() - t, "count": r.count, "cost": r.pin_length, "optimal": r.optimal,
            "valid": not L.check(inst, r.layers)}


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
    ap.add_argument("--before", default=BEFORE, help="git revision of the 'before' layering module")
    args = ap.parse_args()
    global OLD
    OLD = old_module(args.before)
    cases = [(0, 0.05)] if args.quick else [(s, f) for f in (0.05, 0.10) for s in range(3)]
    rows = []
    for seed, frac in cases:
        inst = planted(seed, frac)
        w = capped(before, inst) if OLD is not None else None
        o = capped(ours, inst)
        b = paper(inst)
        rows.append((seed, frac, o, w, b))
        print(seed, frac, o, w, b, flush=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    load = os.getloadavg()
    if args.quick:
        return
    lines = ["## Layering (Sec. 6.2)", "",
             f"`python benchmarks/bench_layering.py` on {machine()}.", "",
             "100 components, 300 colliding pairs, 100 pins each crossing 2 parts; planted 11-layer "
             "solution with an 11-clique; a fraction of the pins spans two planted layers "
             "(the rest one). Ours: clique bound + SAT count + RC2 MaxSAT on the order encoding with parity "
             f"clauses (proven optimum). Before: the same at git revision {args.before} (no parity clauses), "
             "run in the same process just before ours. "
             "Paper's way: SAT count from m = 4, then 1000 distinct SAT solutions, best kept (no proof). "
             f"Runs of ours stopped after {CAP_S:.0f} s are marked. Where the count equals the clique "
             "bound no count needed refuting; the paper's way refutes m = 4 .. count-1 by SAT "
             "(inside its time). Every pin joins colliding parts, so 100 is a floor on the pin length.", "",
             "| seed | long pins | layers (clique bound) | ours: pin length, proven | ours: s | before: s | "
             "ours / before | paper's way: best of 1000 | paper's way: s | ours / paper's time |",
             "|---|---|---|---|---|---|---|---|---|---|"]

    def secs(r, ran=True):
        if not ran:
            return "-"
        return f"> {CAP_S:.0f} (stopped)" if r is None else f"{r['s']:.2f}"

    for seed, frac, o, w, b in rows:
        ratio = "-" if o is None or w is None else f"{o['s'] / w['s']:.2f}"
        if w is None and o is not None and OLD is not None:
            ratio = f"< {o['s'] / CAP_S:.2f}"
        if o is None:
            lines.append(f"| {seed} | {frac:.0%} | {b['count']} | stopped | {secs(o)} | {secs(w, OLD is not None)} | {ratio} | "
                         f"{b['cost']} | {b['s']:.2f} | - |")
            continue
        if w is not None and (w["count"], w["cost"]) != (o["count"], o["cost"]):
            raise AssertionError(f"seed {seed}: before {w['count']}/{w['cost']}, ours {o['count']}/{o['cost']}")
        lines.append(f"| {seed} | {frac:.0%} | {o['count']} ({o['lb']}) | {o['cost']}, "
                     f"{'yes' if o['optimal'] and o['valid'] else 'NO'} | {secs(o)} | {secs(w, OLD is not None)} | {ratio} | "
                     f"{b['cost']} | {b['s']:.2f} | {o['s'] / b['s']:.2f} |")
    lines += ["", f"Peak resident memory of the benchmark process: {peak:.0f} MB (the RC2 runs are in "
              f"child processes). Load average at the end (1, 5, 15 min): {load[0]:.1f}, {load[1]:.1f}, "
              f"{load[2]:.1f} on {os.cpu_count()} CPUs: compare the ratios, not the seconds."]
    write_section("## Layering (Sec. 6.2)", "\n".join(lines))


if __name__ == "__main__":
    main()
